//! `arch3d sim scan|sweep|stage-target` and `arch3d demo`: the simulated scanner end to end.

use std::path::{Path, PathBuf};
use std::time::Instant;

use arch3d_engine::calib::stage::StageFit;
use arch3d_engine::device::CaptureProgress;
use arch3d_engine::formats::{self, Versioned};
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::reconstruct::{self, Reconstructor};
use arch3d_engine::report::{SweepRecord, SweepReport};
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{ply, scan, Error, Result};
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::effects::Effects;
use arch3d_plugins::sim::rig::Preset;
use arch3d_plugins::sim::scan::{simulate_scan, SimProgress, SimScanConfig, SimScanOutput};
use arch3d_plugins::sim::sweep::SIM_MIN_SUPPORT;
use arch3d_plugins::sim::target::{simulate_stage_target, StageTargetConfig, StageTargetOutput};
use clap::{Args, Subcommand};

use super::{compute_from, threads};

/// The simulated scanner.
#[derive(Subcommand, Debug)]
pub(crate) enum SimCommand {
    /// Simulate a scan: captures per view, rig.json, stage.json and truth/.
    Scan(SimScanArgs),
    /// Single-view trueness with each image-formation effect turned up alone (a table).
    Sweep(SimSweepArgs),
    /// Simulate the stage calibration's captures: the marked chessboard at a grid of stage
    /// positions (stage_target.json, pos_NNN/camK.png, rig.json, stage.json, truth/).
    StageTarget(SimStageTargetArgs),
    /// A guidance case: a scanned arch (scan.stl), its CT tooth surface (ct.stl), a plan the
    /// robot reaches (plan.json, CT frame) and landmark pairs (landmarks.json).
    GuideCase(super::sim_robot::GuideCaseArgs),
    /// Drill tips a calibration measures on a simulated robot (arch3d-tip-observations/1).
    RobotTips(super::sim_robot::RobotTipsArgs),
    /// A simulated robot controller on a pseudo-terminal, for `guide --robot serial:PORT`.
    RobotFirmware(super::sim_robot::RobotFirmwareArgs),
    /// A Tele-3D handheld scan: laser-line frames, the IMU log (x-io CSV), handheld.json and
    /// truth/.
    Handheld(super::sim_handheld::SimHandheldArgs),
    /// The handheld scanner's calibration session: chessboard stations (board and laser-line
    /// images), the IMU log with a tumble for the magnetometer, handheld_calib.json, rig.json
    /// and truth/.
    HandheldCalib(super::sim_handheld::SimHandheldCalibArgs),
}

/// Runs one simulator command.
pub(crate) fn run(command: SimCommand) -> Result<()> {
    match command {
        SimCommand::Scan(a) => sim_scan(a, threads()),
        SimCommand::Sweep(a) => sim_sweep(a, threads()),
        SimCommand::StageTarget(a) => sim_stage_target(a, threads()),
        SimCommand::GuideCase(a) => super::sim_robot::guide_case(a),
        SimCommand::RobotTips(a) => super::sim_robot::robot_tips(a),
        SimCommand::RobotFirmware(a) => super::sim_robot::robot_firmware(a),
        SimCommand::Handheld(a) => super::sim_handheld::sim_handheld(a),
        SimCommand::HandheldCalib(a) => super::sim_handheld::sim_handheld_calib(a),
    }
}

/// Options shared by `sim scan` and `demo`.
#[derive(Args, Debug)]
pub(crate) struct SimOptions {
    /// Seed of the arch (and of the capture, unless --capture-seed).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Seed of the capture: the image noise and the stage's random faults (default: --seed);
    /// two scans of one arch with two capture seeds measure the precision.
    #[arg(long)]
    pub(crate) capture_seed: Option<u64>,
    /// Rig preset: modern (1280x800 projector, 1280x1024 cameras) or arch3d-paper (800x600,
    /// 352x288).
    #[arg(long, default_value = "modern")]
    preset: String,
    /// Image-formation knobs as a JSON file (the fields of sim.json's "effects"; missing ones
    /// keep their defaults).
    #[arg(long)]
    effects: Option<PathBuf>,
    /// Scale every noise source (shot noise on/off, read noise): 0 turns noise off.
    #[arg(long)]
    noise: Option<f64>,
    /// Write into a non-empty output folder, replacing an earlier simulation there.
    #[arg(long)]
    pub(crate) force: bool,
}

/// `arch3d sim scan`.
#[derive(Args, Debug)]
pub struct SimScanArgs {
    /// Which arch: lower or upper.
    #[arg(long, default_value = "lower")]
    arch: String,
    /// Views spread along the arch.
    #[arg(long, default_value_t = 10)]
    views: usize,
    /// Lateral tilt of the optical head (the Arch3D cam that shows molar collars), degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    tilt_deg: f64,
    #[command(flatten)]
    options: SimOptions,
    /// Output folder.
    #[arg(short, long)]
    output: PathBuf,
}

/// `arch3d sim stage-target`.
#[derive(Args, Debug)]
pub struct SimStageTargetArgs {
    /// The arch whose scan the stage is calibrated for: lower or upper (its crowns set the
    /// height of the board).
    #[arg(long, default_value = "lower")]
    arch: String,
    /// Stage positions, NXxNY.
    #[arg(long, default_value = "5x4", value_parser = super::parse_size)]
    grid: (u32, u32),
    /// Board square side, mm.
    #[arg(long, default_value_t = 1.5)]
    square_mm: f64,
    #[command(flatten)]
    options: SimOptions,
    /// Output folder.
    #[arg(short, long)]
    output: PathBuf,
}

/// `arch3d sim sweep`.
#[derive(Args, Debug)]
pub struct SimSweepArgs {
    /// Rig preset: modern or arch3d-paper.
    #[arg(long, default_value = "modern")]
    preset: String,
    /// Seed of the arch and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the table as JSON here.
    #[arg(short, long)]
    output: Option<PathBuf>,
}

/// `arch3d sim sweep`: single-view trueness with each effect turned up alone, as a table.
pub fn sim_sweep(a: SimSweepArgs, threads: usize) -> Result<()> {
    let preset: Preset = a
        .preset
        .parse()
        .map_err(|m| Error::Usage(format!("--preset: {m}")))?;
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let t = Instant::now();
    let rows = arch3d_plugins::sim::sweep::sweep(preset, a.seed, threads, &mut |label| {
        bar.set_message(label.to_string())
    })?;
    bar.finish_and_clear();
    println!(
        "single view over tooth 36, preset {}, seed {}, true pose:",
        a.preset, a.seed
    );
    println!("| effect | points | RMS µm | p95 µm | coverage seen % | coverage ≤75° % |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} |",
            r.label,
            r.points,
            1000.0 * r.rms_mm,
            1000.0 * r.p95_mm,
            100.0 * r.coverage_seen,
            100.0 * r.coverage_measurable
        );
    }
    println!("({:.0} s)", t.elapsed().as_secs_f64());
    if let Some(path) = &a.output {
        let doc = SweepReport {
            format: SweepReport::FORMAT.into(),
            preset: a.preset.clone(),
            seed: a.seed,
            rows: rows
                .iter()
                .map(|r| SweepRecord {
                    effect: r.label.clone(),
                    points: r.points,
                    rms_mm: r.rms_mm,
                    p95_mm: r.p95_mm,
                    coverage_seen: r.coverage_seen,
                    coverage_measurable: r.coverage_measurable,
                })
                .collect(),
        };
        formats::write(path, &doc)?;
    }
    Ok(())
}

/// `arch3d demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Views along the lower arch.
    #[arg(long, default_value_t = 10)]
    views: usize,
    #[command(flatten)]
    options: SimOptions,
    /// Compute path for reconstruction: auto, gpu or cpu (default: ARCH3D_COMPUTE or auto).
    #[arg(long)]
    compute: Option<String>,
    /// Output folder.
    #[arg(short, long, default_value = "out/demo")]
    output: PathBuf,
}

pub(crate) fn config_from(jaw: &str, views: usize, o: &SimOptions) -> Result<SimScanConfig> {
    let jaw: Jaw = jaw.parse().map_err(Error::Usage)?;
    let preset: Preset = o
        .preset
        .parse()
        .map_err(|m| Error::Usage(format!("--preset: {m}")))?;
    let mut config = SimScanConfig::new(jaw, views, o.seed);
    config.capture_seed = o.capture_seed.unwrap_or(o.seed);
    config.preset = preset;
    if let Some(path) = &o.effects {
        let text = arch3d_engine::fsutil::read_to_string_limited(
            path,
            arch3d_engine::fsutil::limits::DESCRIPTION_BYTES,
        )?;
        let doc = arch3d_engine::json_fields::parse(path, &text)?;
        config.effects = serde_json::from_value::<Effects>(doc)
            .map_err(|e| Error::invalid(path, "effects", e.to_string()))?;
        config
            .effects
            .validate()
            .map_err(|m| Error::invalid(path, "effects", m))?;
    }
    if let Some(scale) = o.noise {
        if !(scale >= 0.0 && scale.is_finite()) {
            return Err(Error::Usage(format!(
                "--noise must be a non-negative number, found {scale}"
            )));
        }
        config.effects.read_noise_e *= scale;
        config.effects.shot_noise &= scale > 0.0;
    }
    config.validate()?;
    Ok(config)
}

/// Makes `dir` ready for a simulation: created when missing; when it holds anything, refused
/// unless `force`, and then only the simulator's own outputs are removed.
pub(crate) fn prepare_sim_dir(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() {
        let entries: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .filter_map(|e| e.ok())
            .collect();
        if !entries.is_empty() && !force {
            return Err(Error::Usage(format!(
                "{} exists and is not empty (use --force to replace the simulation in it)",
                dir.display()
            )));
        }
        for e in entries {
            let name = e.file_name().to_string_lossy().into_owned();
            let ours = name.starts_with("view_")
                || name.starts_with(".view_")
                || name.starts_with("pos_")
                || name.starts_with("refused_")
                || matches!(
                    name.as_str(),
                    "truth"
                        | "rig.json"
                        | "stage.json"
                        | "sim.json"
                        | "merged.ply"
                        | "report.json"
                        | "trueness.json"
                        | "stage_target.json"
                        | "stage_target"
                        | "stage_calibrated.json"
                        | "arch.stl"
                        | "arch.ply"
                        | "arch.glb"
                        | "scan.json"
                );
            if ours {
                let p = e.path();
                let r = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else {
                    std::fs::remove_file(&p)
                };
                r.map_err(|err| Error::io(&p, err))?;
            }
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

pub(crate) fn run_simulation(
    config: &SimScanConfig,
    dir: &Path,
    threads: usize,
) -> Result<SimScanOutput> {
    let views = config.targets_mm.as_ref().map_or(config.views, |t| t.len());
    let bar = indicatif::ProgressBar::new(views as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:28} [{bar:30}] {pos}/{len} views {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let out = simulate_scan(config, dir, threads, &mut |p| match p {
        SimProgress::Scene => bar.set_message("generating the arch"),
        SimProgress::Capture(CaptureProgress::Moving { view, .. }) => {
            bar.set_position(view as u64);
            bar.set_message("moving the stage");
        }
        SimProgress::Capture(CaptureProgress::Frame { frame, frames }) => {
            bar.set_message(format!("capturing frame {frame}/{frames}"))
        }
    });
    bar.finish_and_clear();
    out
}

/// `arch3d sim scan`.
pub fn sim_scan(a: SimScanArgs, threads: usize) -> Result<()> {
    let mut config = config_from(&a.arch, a.views, &a.options)?;
    if !(a.tilt_deg.abs() <= 30.0) {
        return Err(Error::Usage(format!(
            "--tilt-deg {} is outside the head's ±30°",
            a.tilt_deg
        )));
    }
    config.tilt_rad = a.tilt_deg.to_radians();
    prepare_sim_dir(&a.output, a.options.force)?;
    let t = Instant::now();
    let out = run_simulation(&config, &a.output, threads)?;
    println!(
        "simulated {} of the {} arch ({} triangles) in {:.1} s -> {}",
        arch3d_engine::words::count(out.views.len(), "view"),
        a.arch,
        out.arch.mesh.triangles.len(),
        t.elapsed().as_secs_f64(),
        a.output.display()
    );
    Ok(())
}

/// The stage-target settings of `a`'s options (the same rig, effects and faults as a scan's).
fn stage_target_config(
    jaw: &str,
    grid: (u32, u32),
    square_mm: f64,
    o: &SimOptions,
) -> Result<StageTargetConfig> {
    Ok(arch3d_plugins::sim::live::stage_target_config(
        &config_from(jaw, 1, o)?,
        [grid.0 as usize, grid.1 as usize],
        square_mm,
    ))
}

fn run_stage_target(
    config: &StageTargetConfig,
    dir: &Path,
    threads: usize,
) -> Result<StageTargetOutput> {
    let bar = stage_target_bar(config.grid[0] * config.grid[1]);
    let out = simulate_stage_target(config, dir, threads, &mut |done, _| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    out
}

/// Calibrates the simulated stage as a clinic does at installation (the plugins' library call,
/// with a progress bar): the marked board captured into `dir/stage_target/`, the stage solved
/// from it into `dir/stage_calibrated.json` (and its report beside the captures).
pub(crate) fn calibrate_sim_stage(
    jaw: &str,
    options: &SimOptions,
    dir: &Path,
    threads: usize,
) -> Result<(StageCalibration, StageFit)> {
    let config = config_from(jaw, 1, options)?;
    let positions = arch3d_plugins::sim::live::STAGE_GRID
        .iter()
        .product::<usize>();
    let bar = stage_target_bar(positions);
    let fit = arch3d_plugins::sim::live::calibrate_sim_stage(
        &config,
        dir,
        threads,
        (
            &mut |done, _| bar.set_position(done as u64),
            &scan::Cancel::new(),
        ),
    );
    bar.finish_and_clear();
    let fit = fit?;
    print_stage_fit(&fit, dir);
    Ok((fit.calibration.clone(), fit))
}

/// The bar of a stage target's capture.
pub(crate) fn stage_target_bar(positions: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(positions as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "stage target [{bar:30}] {pos}/{len} positions {elapsed}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// What a stage calibration into `dir` fitted.
pub(crate) fn print_stage_fit(fit: &StageFit, dir: &Path) {
    println!(
        "stage calibrated from {} images ({} corners, RMS {:.3} px) -> {}",
        fit.report.views.len(),
        fit.report.corners,
        fit.report.rms_px,
        dir.join("stage_calibrated.json").display()
    );
}

/// `arch3d sim stage-target`.
pub fn sim_stage_target(a: SimStageTargetArgs, threads: usize) -> Result<()> {
    let config = stage_target_config(&a.arch, a.grid, a.square_mm, &a.options)?;
    prepare_sim_dir(&a.output, a.options.force)?;
    let t = Instant::now();
    let out = run_stage_target(&config, &a.output, threads)?;
    println!(
        "simulated the stage target at {}x{} positions in {:.1} s -> {}",
        a.grid.0,
        a.grid.1,
        t.elapsed().as_secs_f64(),
        out.manifest.display()
    );
    Ok(())
}

/// Voxel edge of the demo's merged cloud, mm.
const MERGE_VOXEL_MM: f64 = 0.05;

/// `arch3d demo`: simulate a lower arch, reconstruct every view, place each by its stage
/// position, merge, and report trueness against the ground truth.
pub(crate) fn demo(a: DemoArgs) -> Result<()> {
    let compute = compute_from(a.compute.as_deref())?;
    let threads = threads();
    let config = config_from("lower", a.views, &a.options)?;
    prepare_sim_dir(&a.output, a.options.force)?;
    let started = Instant::now();
    let (calibration, fit) = calibrate_sim_stage("lower", &a.options, &a.output, threads)?;
    let calibrate_s = started.elapsed().as_secs_f64();
    let t = Instant::now();
    let sim = run_simulation(&config, &a.output, threads)?;
    let simulate_s = t.elapsed().as_secs_f64();

    let rig = arch3d_engine::rig::Rig::load(&sim.rig_path)?;
    let placer = scan::StagePlacer {
        calibration,
        tilt_rad: sim.tilt_rad,
        plate: sim.plate,
    };
    let nominal = StageCalibration::load(&sim.stage_path)?;
    let (near, far) = sim.working_depth_mm;
    let rec = Reconstructor::new(compute)?
        .with_min_incidence_cosine(reconstruct::GRAZING_LIMIT_COSINE)
        .with_depth_range(near as f32, far as f32)
        .with_min_support(SIM_MIN_SUPPORT);
    let bar = indicatif::ProgressBar::new(sim.views.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:28} [{bar:30}] {pos}/{len} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("reconstructing");
    let manifests: Vec<PathBuf> = sim.views.iter().map(|v| v.manifest.clone()).collect();
    let fuse_options = arch3d_engine::fuse::FuseOptions::default();
    let mut result = scan::run_pipeline(
        &rec,
        (&rig, &sim.rig_path),
        &manifests,
        &placer,
        &scan::PipelineOptions {
            registration: Some(scan::ScanRegistrationOptions::default()),
            fuse: fuse_options.clone(),
            threads,
        },
        (
            &mut |p| match p {
                scan::PipelineProgress::Views(scan::Progress::Views { done, .. }) => {
                    bar.set_position(done as u64)
                }
                scan::PipelineProgress::Registration(
                    arch3d_engine::register::GraphProgress::Pairs { done, of },
                ) => {
                    bar.set_message("registering view pairs");
                    bar.set_length(of as u64);
                    bar.set_position(done as u64);
                }
                scan::PipelineProgress::Registration(_) => {
                    bar.set_message("refining every view together")
                }
                scan::PipelineProgress::Fusion(_) => bar.set_message("fusing"),
            },
            &scan::Cancel::new(),
        ),
    )?;
    bar.finish_and_clear();
    // Before the views are taken back to the stage's placement below: the record keeps where
    // they were fused.
    scan::ScanRecord::of(&sim.rig_path, &rec, &fuse_options, &result.placed).write(&a.output)?;
    let (reconstruct_s, register_s, fuse_s) = (
        result.seconds.reconstruct,
        result.seconds.register,
        result.seconds.fuse,
    );
    let registration = result
        .registration
        .as_ref()
        .ok_or_else(|| Error::Internal("the demo registers its views".into()))?;
    // The stage-placed cloud: every view taken back from where registration put it to where
    // the calibrated stage did (the mesh is fused already, so in place, not a copy).
    let undo: Vec<nalgebra::Isometry3<f64>> = result
        .stage_placements
        .iter()
        .zip(&result.placed.placements)
        .map(|(stage, now)| stage * now.inverse())
        .collect();
    scan::apply_corrections(&mut result.placed, &undo);
    let (placed, surface, volume_bytes) = (&result.placed, &result.surface, result.volume_bytes);
    let truth_poses: Vec<nalgebra::Isometry3<f64>> =
        sim.truth.iter().map(|t| t.t_arch_scanner).collect();
    let nominal_poses: Vec<nalgebra::Isometry3<f64>> = sim
        .views
        .iter()
        .map(|v| nominal.t_arch_scanner(v.stage_steps, sim.tilt_rad, sim.plate))
        .collect();
    let stage_record = scan::StageRecord {
        calibration: a.output.join("stage_calibrated.json"),
        rms_px: fit.report.rms_px,
        placement_error_nominal_mm: scan::placement_error_mm(placed, &nominal_poses, &truth_poses),
        placement_error_calibrated_mm: scan::placement_error_mm(
            placed,
            &result.stage_placements,
            &truth_poses,
        ),
    };
    let raw_points = placed.points.len();
    let merged = arch3d_engine::cloud::voxel_merge(&placed.points, MERGE_VOXEL_MM);
    let merged_path = a.output.join("merged.ply");
    ply::write_cloud(
        &merged_path,
        &merged,
        true,
        "arch3d demo: every view placed by the calibrated stage, mm, arch frame",
    )?;

    let t = Instant::now();
    let seen = TriangleMesh::load(&a.output.join("truth").join("seen.ply"))?;
    let measurable = TriangleMesh::load(&a.output.join("truth").join("measurable.ply"))?;
    let measures = scan::measure(
        &scan::positions(&merged),
        &sim.arch.mesh,
        &seen,
        &measurable,
    );
    let (placed_t, fitted) = (&measures.placed, &measures.fitted);
    let coverage_measurable = measures.coverage_of_measurable;
    let mesh_measures = scan::measure(&surface.mesh.vertices, &sim.arch.mesh, &seen, &measurable);
    let report_s = t.elapsed().as_secs_f64();
    let mesh_files = vec![
        a.output.join("arch.stl"),
        a.output.join("arch.ply"),
        a.output.join("arch.glb"),
    ];
    surface.mesh.write_stl(&mesh_files[0])?;
    arch3d_engine::io::write_surface_ply(
        &mesh_files[1],
        &surface,
        "arch3d demo: fused mesh, mm, arch frame; quality per vertex",
    )?;
    let truth_index = arch3d_engine::report::trueness::Reference::new(&sim.arch.mesh);
    let deviation: Vec<f32> =
        arch3d_engine::kernels::par::map(&surface.mesh.vertices, threads, |v| {
            truth_index.closest(v).map_or(0.0, |(d, _, _)| d as f32)
        });
    arch3d_engine::io::write_glb(
        &mesh_files[2],
        &surface,
        &arch3d_engine::io::VertexColours::Deviation {
            deviation_mm: deviation,
            range_mm: 0.05,
        },
        &arch3d_engine::io::ScanMetadata {
            units: "mm".into(),
            frame: "arch".into(),
            captures: placed
                .views
                .iter()
                .map(|v| v.manifest.display().to_string())
                .collect(),
            trueness_rms_mm: Some(mesh_measures.placed.rms_mm),
            voxel_um: fuse_options.voxel_um,
            colours: "signed deviation from the ground truth, blue -50 µm, green 0, red +50 µm"
                .into(),
        },
    )?;
    // The second half of the paper: an implant planned on the arch's CT, guided onto the
    // scanned mesh by the calibrated robot.
    let t = Instant::now();
    let errors = arch3d_plugins::sim::guide::TrialErrors::default();
    let case = arch3d_plugins::sim::guide::draw_case(
        (0, a.options.seed),
        (
            &sim.arch,
            arch3d_plugins::sim::arch::Jaw::Lower,
            surface.mesh.clone(),
        ),
        &errors,
    )?;
    let guided = arch3d_plugins::sim::guide::guided_trial(
        (0, a.options.seed),
        &case,
        &errors,
        rec.compute(),
        &mut |_| {},
    )?;
    let guide_s = t.elapsed().as_secs_f64();
    let report = scan::DemoReport {
        format: scan::DemoReport::FORMAT.into(),
        stage: stage_record,
        views: placed.views.clone(),
        points_per_view_total: raw_points,
        points: merged.len(),
        merge_voxel_mm: MERGE_VOXEL_MM,
        trueness_stage_placement: placed_t.to_file(),
        trueness_best_fit: fitted.to_file(),
        coverage_reference: "truth/seen.ply (the arch surface the simulated views saw lit)".into(),
        coverage_of_measurable: coverage_measurable,
        coverage_measurable_reference: "truth/measurable.ply (lit within 75° of the normal)".into(),
        guided_implant: guided.record.clone(),
        registration: scan::RegistrationRecord::of(registration),
        mesh: scan::MeshRecord {
            files: mesh_files.clone(),
            vertices: surface.mesh.vertices.len(),
            triangles: surface.mesh.triangles.len(),
            voxel_um: fuse_options.voxel_um,
            volume_bytes,
        },
        trueness_mesh: mesh_measures.placed.to_file(),
        trueness_mesh_best_fit: mesh_measures.fitted.to_file(),
        coverage_mesh_of_measurable: mesh_measures.coverage_of_measurable,
        seconds: scan::DemoSeconds {
            calibrate_stage: calibrate_s,
            simulate: simulate_s,
            reconstruct: reconstruct_s,
            register: register_s,
            fuse: fuse_s,
            report: report_s,
            guide: guide_s,
            total: started.elapsed().as_secs_f64(),
        },
        compute: rec.compute().describe(),
    };
    formats::write(&a.output.join("report.json"), &report)?;
    println!(
        "demo: {}, {} points -> {}",
        arch3d_engine::words::count(sim.views.len(), "view"),
        merged.len(),
        merged_path.display()
    );
    println!(
        "stage placement error against the true poses: nominal calibration {:.1} µm, calibrated {:.1} µm RMS",
        1e3 * report.stage.placement_error_nominal_mm,
        1e3 * report.stage.placement_error_calibrated_mm
    );
    println!("placed by the calibrated stage:\n{}", placed_t.summary());
    println!("after a best fit:\n{}", fitted.summary());
    println!(
        "coverage of the surface lit within 75° of its normal: {:.1} %",
        100.0 * coverage_measurable
    );
    println!(
        "registered over {} of {} pairs (RMS {:.4} mm); fused at {} µm into {} triangles -> {}",
        report.registration.pairs_kept,
        report.registration.pairs_tried,
        report.registration.rms_mm,
        fuse_options.voxel_um,
        surface.mesh.triangles.len(),
        mesh_files[0].display()
    );
    println!("the mesh as it is:\n{}", mesh_measures.placed.summary());
    println!(
        "the mesh after a best fit:\n{}",
        mesh_measures.fitted.summary()
    );
    println!(
        "the mesh covers {:.1} % of the surface lit within 75° of its normal",
        100.0 * mesh_measures.coverage_of_measurable
    );
    let g = &guided.record;
    println!(
        "implant at site {} guided onto the mesh (CT registered to {:.3} mm RMS, robot calibrated to {:.3} mm): entry {:.3} mm, apex {:.3} mm, angle {:.3}° from the plan",
        g.fdi,
        g.ct_registration_mm,
        g.calibration_rms_mm[1],
        g.deviations.entry_mm,
        g.deviations.apex_mm,
        g.deviations.angle_deg
    );
    println!(
        "simulate {simulate_s:.1} s, reconstruct {reconstruct_s:.1} s, register {register_s:.1} s, fuse {fuse_s:.1} s, report {report_s:.1} s, guide {guide_s:.1} s, total {:.1} s -> {}",
        started.elapsed().as_secs_f64(),
        a.output.join("report.json").display()
    );
    Ok(())
}
