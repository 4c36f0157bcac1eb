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

use arch3d_engine::device::CaptureProgress;
use arch3d_plugins::sim::live::{scan_to_mesh, LiveProgress, LiveScan};
use arch3d_plugins::sim::scan::SimProgress;

use super::sim::{config_from, prepare_sim_dir, print_stage_fit, SimOptions};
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
    /// The scanner: `sim` (the simulator), or `exec:PROGRAM`, a driver process spoken to over
    /// its standard input and output (docs/protocol.md; PROGRAM is a shell command line).
    #[arg(long)]
    plugin: String,
    /// With exec: the rig the driver's cameras and projector are calibrated in (arch3d-rig/1
    /// or an OpenCV calibration).
    #[arg(long)]
    rig: Option<PathBuf>,
    /// With exec: a stage position to capture a view at, motor steps X,Y (repeat for more
    /// views); without, a driver with no stage captures one view where it stands.
    #[arg(long = "steps", value_parser = parse_steps)]
    steps: Vec<[i64; 2]>,
    /// With exec: seconds the driver may take to answer a request (a capture: three times
    /// this).
    #[arg(long, default_value_t = 10.0)]
    driver_timeout_s: f64,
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

fn parse_steps(s: &str) -> std::result::Result<[i64; 2], String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("expected X,Y motor steps, found '{s}'"))?;
    let n = |v: &str| {
        v.trim()
            .parse::<i64>()
            .map_err(|_| format!("bad step count in '{s}'"))
    };
    Ok([n(x)?, n(y)?])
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

/// `arch3d scan`: captures with the plugin scanner, then runs the pipeline to a mesh (the
/// plugins' library call, with a progress bar).
pub(crate) fn scan_command(a: ScanArgs) -> Result<()> {
    if let Some(program) = a.plugin.strip_prefix("exec:") {
        return super::external::scan_exec(
            program,
            super::external::ExecScan {
                rig: a.rig.as_deref(),
                steps: &a.steps,
                stage: a.stage.as_deref(),
                timeout_s: a.driver_timeout_s,
                compute: a.pipeline.compute.as_deref(),
                output: &a.output,
            },
        );
    }
    if a.plugin != "sim" {
        return Err(Error::Usage(format!(
            "--plugin '{}': the scanners known are sim and exec:PROGRAM",
            a.plugin
        )));
    }
    let config = config_from(&a.arch, a.views, &a.options)?;
    let compute = compute_from(a.pipeline.compute.as_deref())?;
    let stage = a.stage.as_deref().map(StageCalibration::load).transpose()?;
    prepare_sim_dir(&a.output, a.options.force)?;
    let live = LiveScan {
        config,
        output: a.output.clone(),
        stage,
        pipeline: pipeline_options(&a.pipeline),
    };
    let bar = progress_bar(a.views);
    let t = Instant::now();
    let out = scan_to_mesh(
        &live,
        compute,
        &mut |p| match p {
            LiveProgress::StageTarget { done, of } => {
                bar.set_message("stage target");
                bar.set_length(of as u64);
                bar.set_position(done as u64);
            }
            LiveProgress::StageSolve => bar.set_message("calibrating the stage"),
            LiveProgress::Capture(SimProgress::Scene) => bar.set_message("generating the arch"),
            LiveProgress::Capture(SimProgress::Capture(CaptureProgress::Moving {
                view, ..
            })) => {
                bar.set_message("capturing views");
                bar.set_length(a.views as u64);
                bar.set_position(view as u64);
            }
            LiveProgress::Capture(_) => {}
            LiveProgress::Pipeline(p) => show_pipeline(&bar, p),
        },
        &scan::Cancel::new(),
    );
    bar.finish_and_clear();
    let out = out?;
    if let Some(fit) = &out.stage_fit {
        print_stage_fit(fit, &a.output);
    }
    print_summary(&out.result, out.sim.views.len(), &live.pipeline, t);
    for m in &out.meshes {
        println!("-> {}", m.display());
    }
    Ok(())
}

/// Refuses outputs whose format is unknown or whose folder cannot be written, before any work.
fn check_outputs(outputs: &[PathBuf]) -> Result<()> {
    for p in outputs {
        MeshFormat::of(p)?;
    }
    arch3d_engine::fsutil::check_writable(outputs.iter().map(|p| p.as_path()))
}

/// The engine's pipeline options of `a`.
fn pipeline_options(a: &PipelineArgs) -> PipelineOptions {
    PipelineOptions {
        registration: (!a.no_register).then(Default::default),
        fuse: FuseOptions {
            voxel_um: a.voxel_um,
            island_share: a.island_share,
            fill_radius_px: a.fill_px,
            ..Default::default()
        },
        threads: threads(),
    }
}

/// A bar for `views` views.
fn progress_bar(views: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(views as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:28} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// The pipeline's progress on `bar`.
fn show_pipeline(bar: &indicatif::ProgressBar, p: PipelineProgress<'_>) {
    match p {
        PipelineProgress::Views(scan::Progress::Views { done, of, .. }) => {
            bar.set_message("reconstructing views");
            bar.set_length(of as u64);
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
    }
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
    let options = pipeline_options(a);
    let bar = progress_bar(manifests.len());
    let t = Instant::now();
    let result = scan::run_pipeline(
        &rec,
        (&rig, rig_path),
        manifests,
        placer,
        &options,
        (&mut |p| show_pipeline(&bar, p), &scan::Cancel::new()),
    );
    bar.finish_and_clear();
    let result = result?;
    print_summary(&result, manifests.len(), &options, t);
    Ok(result)
}

/// What the pipeline did, in a line, and its total time since `started`.
fn print_summary(
    result: &PipelineResult,
    views: usize,
    options: &PipelineOptions,
    started: Instant,
) {
    let kept = result.registration.as_ref().map(|r| {
        (
            r.edges.iter().filter(|e| e.rejected.is_none()).count(),
            r.edges.len(),
            r.rms_mm,
        )
    });
    println!(
        "{} reconstructed in {:.1} s ({} points){}; fused at {} µm in {:.1} s ({:.0} MiB volume): {} triangles",
        arch3d_engine::words::count(views, "view"),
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
    println!("total {:.1} s", started.elapsed().as_secs_f64());
}

fn write_outputs(outputs: &[PathBuf], result: &PipelineResult, a: &PipelineArgs) -> Result<()> {
    let manifests: Vec<PathBuf> = result
        .placed
        .views
        .iter()
        .map(|v| v.manifest.clone())
        .collect();
    let metadata = ScanMetadata::fused_quality(&manifests, a.voxel_um);
    for path in outputs {
        scan::write_mesh(path, &result.surface, &VertexColours::Quality, &metadata)?;
        println!("-> {}", path.display());
    }
    Ok(())
}
