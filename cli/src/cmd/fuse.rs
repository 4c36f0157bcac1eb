//! `arch3d fuse` (captured views to one mesh) and `arch3d scan` (a plugin scanner from capture
//! to mesh): both run the engine's pipeline and write its mesh.

use std::path::{Path, PathBuf};
use std::time::Instant;

use arch3d_engine::capture::{shared_root, CaptureManifest};
use arch3d_engine::device::Plate;
use arch3d_engine::fuse::FuseOptions;
use arch3d_engine::io::{ScanMetadata, VertexColours};
use arch3d_engine::reconstruct::Reconstructor;
use arch3d_engine::scan::{
    self, MeshFormat, PipelineOptions, PipelineProgress, PipelineResult, RecordedPlacer,
    StagePlacer, ViewPlacer,
};
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{Error, Result};
use clap::Args;

use super::sim::{calibrate_sim_stage, config_from, prepare_sim_dir, run_simulation, SimOptions};
use super::{compute_from, threads};

/// How the pipeline runs: shared by `fuse` and `scan`.
#[derive(Args, Debug)]
pub(crate) struct PipelineArgs {
    /// Voxel side of the fusion, µm.
    #[arg(long, default_value_t = FuseOptions::default().voxel_um)]
    voxel_um: f64,
    /// Mesh components smaller than this share of the largest are removed as islands.
    #[arg(long, default_value_t = FuseOptions::default().island_share)]
    island_share: f64,
    /// Range-image holes up to this many pixels from a seen pixel are filled from it before
    /// fusion (0: none).
    #[arg(long, default_value_t = FuseOptions::default().fill_radius_px)]
    fill_px: u32,
    /// Fuse the views where the stage put them, without registration.
    #[arg(long)]
    no_register: bool,
    /// Compute path: auto, gpu or cpu (default: ARCH3D_COMPUTE or auto).
    #[arg(long)]
    compute: Option<String>,
}

/// `arch3d fuse`.
#[derive(Args, Debug)]
pub(crate) struct FuseArgs {
    /// Views: capture.json files, view folders, or scan folders of view_NNN/ folders.
    #[arg(required = true, num_args = 1..)]
    views: Vec<PathBuf>,
    /// The rig.
    #[arg(long)]
    rig: PathBuf,
    /// Place each view by its stage position through this stage calibration (default: the
    /// T_arch_scanner each manifest recorded).
    #[arg(long)]
    stage: Option<PathBuf>,
    /// Head tilt during the scan, degrees (with --stage).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    tilt_deg: f64,
    /// The plate's orientation during the scan (with --stage): lower or upper.
    #[arg(long, default_value = "lower")]
    plate: String,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Output meshes (.stl, .ply or .glb; several allowed).
    #[arg(short, long, required = true, num_args = 1..)]
    output: Vec<PathBuf>,
}

/// `arch3d scan`.
#[derive(Args, Debug)]
pub(crate) struct ScanArgs {
    /// The scanner: `sim` (the simulator).
    #[arg(long)]
    plugin: String,
    /// Which arch: lower or upper.
    #[arg(long, default_value = "lower")]
    arch: String,
    /// Views along the arch.
    #[arg(long, default_value_t = 10)]
    views: usize,
    /// The stage calibration to place views by (default for the simulator: calibrate the
    /// stage first from its marked-board target, into DIR/stage_target/).
    #[arg(long)]
    stage: Option<PathBuf>,
    #[command(flatten)]
    options: SimOptions,
    #[command(flatten)]
    pipeline: PipelineArgs,
    /// Output folder: the captures (view_NNN/, rig.json, stage_target/, …) and the mesh as
    /// arch.stl, arch.ply and arch.glb.
    #[arg(short, long)]
    output: PathBuf,
}

fn parse_plate(s: &str) -> Result<Plate> {
    match s {
        "lower" => Ok(Plate::Lower),
        "upper" => Ok(Plate::Upper),
        _ => Err(Error::Usage(format!(
            "--plate '{s}': expected lower or upper"
        ))),
    }
}

/// `arch3d fuse`: reconstructs, places, registers and fuses the views, and writes the mesh.
pub(crate) fn fuse(a: FuseArgs) -> Result<()> {
    check_outputs(&a.output)?;
    let manifests = scan::view_manifests(&a.views)?;
    let placer: Box<dyn ViewPlacer> = match &a.stage {
        Some(path) => Box::new(StagePlacer {
            calibration: StageCalibration::load(path)?,
            tilt_rad: a.tilt_deg.to_radians(),
            plate: parse_plate(&a.plate)?,
        }),
        None => Box::new(RecordedPlacer),
    };
    let result = pipeline(&a.rig, &manifests, placer.as_ref(), &a.pipeline)?;
    write_outputs(&a.output, &result, &a.pipeline)
}

/// `arch3d scan`: captures with the plugin scanner, then runs the pipeline to a mesh.
pub(crate) fn scan_command(a: ScanArgs) -> Result<()> {
    if a.plugin != "sim" {
        return Err(Error::Usage(format!(
            "--plugin '{}': the scanners known are: sim",
            a.plugin
        )));
    }
    let config = config_from(&a.arch, a.views, &a.options)?;
    prepare_sim_dir(&a.output, a.options.force)?;
    let meshes = ["arch.stl", "arch.ply", "arch.glb"].map(|n| a.output.join(n));
    let calibration = match &a.stage {
        Some(path) => StageCalibration::load(path)?,
        None => calibrate_sim_stage(&a.arch, &a.options, &a.output, threads())?.0,
    };
    let sim = run_simulation(&config, &a.output, threads())?;
    let placer = StagePlacer {
        calibration,
        tilt_rad: sim.tilt_rad,
        plate: sim.plate,
    };
    let manifests: Vec<PathBuf> = sim.views.iter().map(|v| v.manifest.clone()).collect();
    let result = pipeline(&sim.rig_path, &manifests, &placer, &a.pipeline)?;
    write_outputs(&meshes, &result, &a.pipeline)
}

/// Refuses outputs whose format is unknown or whose folder cannot be written, before any work.
fn check_outputs(outputs: &[PathBuf]) -> Result<()> {
    for p in outputs {
        MeshFormat::of(p)?;
    }
    arch3d_engine::fsutil::check_writable(outputs.iter().map(|p| p.as_path()))
}

fn pipeline(
    rig_path: &Path,
    manifests: &[PathBuf],
    placer: &dyn ViewPlacer,
    a: &PipelineArgs,
) -> Result<PipelineResult> {
    let rig = arch3d_engine::rig::Rig::load(rig_path)?;
    let first = CaptureManifest::load(&manifests[0], &shared_root())?;
    let rec = Reconstructor::new(compute_from(a.compute.as_deref())?)?.with_filters(&first.filters);
    let options = PipelineOptions {
        registration: (!a.no_register).then(Default::default),
        fuse: FuseOptions {
            voxel_um: a.voxel_um,
            island_share: a.island_share,
            fill_radius_px: a.fill_px,
            ..Default::default()
        },
        threads: threads(),
    };
    let bar = indicatif::ProgressBar::new(manifests.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:28} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("reconstructing views");
    let t = Instant::now();
    let result = scan::run_pipeline(
        &rec,
        (&rig, rig_path),
        manifests,
        placer,
        &options,
        (
            &mut |p| match p {
                PipelineProgress::Views(scan::Progress::Views { done, .. }) => {
                    bar.set_position(done as u64)
                }
                PipelineProgress::Registration(arch3d_engine::register::GraphProgress::Pairs {
                    done,
                    of,
                }) => {
                    bar.set_message("registering view pairs");
                    bar.set_length(of as u64);
                    bar.set_position(done as u64);
                }
                PipelineProgress::Registration(_) => bar.set_message("refining every view"),
                PipelineProgress::Fusion(_) => bar.set_message("fusing"),
            },
            &scan::Cancel::new(),
        ),
    )?;
    bar.finish_and_clear();
    let kept = result.registration.as_ref().map(|r| {
        (
            r.edges.iter().filter(|e| e.rejected.is_none()).count(),
            r.edges.len(),
            r.rms_mm,
        )
    });
    println!(
        "{} reconstructed in {:.1} s ({} points){}; fused at {} µm in {:.1} s ({:.0} MiB volume): {} triangles",
        arch3d_engine::words::count(manifests.len(), "view"),
        result.seconds.reconstruct,
        result.placed.points.len(),
        kept.map_or(String::new(), |(k, n, rms)| format!(
            "; registered over {k} of {n} pairs (RMS {rms:.4} mm) in {:.1} s",
            result.seconds.register
        )),
        options.fuse.voxel_um,
        result.seconds.fuse,
        result.volume_bytes as f64 / (1 << 20) as f64,
        result.surface.mesh.triangles.len(),
    );
    println!("total {:.1} s", t.elapsed().as_secs_f64());
    Ok(result)
}

fn write_outputs(outputs: &[PathBuf], result: &PipelineResult, a: &PipelineArgs) -> Result<()> {
    let metadata = ScanMetadata {
        units: "mm".into(),
        frame: "arch".into(),
        captures: result
            .placed
            .views
            .iter()
            .map(|v| v.manifest.display().to_string())
            .collect(),
        trueness_rms_mm: None,
        voxel_um: a.voxel_um,
        colours: "decoding quality and fusion weight: dark weak, white strong".into(),
    };
    for path in outputs {
        scan::write_mesh(path, &result.surface, &VertexColours::Quality, &metadata)?;
        println!("-> {}", path.display());
    }
    Ok(())
}
