//! The simulated scanner from capture to mesh as one library call, for every front end: the
//! stage calibrated from its marked board (as a clinic does at installation), the arch captured
//! view by view, the engine's pipeline (reconstruct, place, register, fuse), the mesh written.
//! `arch3d scan --plugin sim` and the viewer's *Scan* panel both call [`scan_to_mesh`];
//! progress is reported at every step and a [`Cancel`] stops the work at the next frame or view.

use std::path::{Path, PathBuf};

use arch3d_engine::calib::stage::{calibrate_stage, detect_stage_target, StageFit};
use arch3d_engine::io::{ScanMetadata, VertexColours};
use arch3d_engine::kernels::Compute;
use arch3d_engine::reconstruct::Reconstructor;
use arch3d_engine::scan::{
    self, Cancel, PipelineOptions, PipelineProgress, PipelineResult, StagePlacer,
};
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{formats, Result};

use super::scan::{sim_filters, simulate_scan_until, SimProgress, SimScanConfig, SimScanOutput};
use super::target::{simulate_stage_target_until, StageTargetConfig};

/// Positions of the marked board the stage is calibrated from, and its square side, mm.
pub const STAGE_GRID: [usize; 2] = [5, 4];
const STAGE_SQUARE_MM: f64 = 1.5;

/// What [`scan_to_mesh`] is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LiveProgress<'a> {
    /// The stage's marked board captured at `done` of `of` positions.
    StageTarget {
        /// Positions captured.
        done: usize,
        /// Positions in all.
        of: usize,
    },
    /// Solving the stage calibration from the board.
    StageSolve,
    /// The scan's capture.
    Capture(SimProgress),
    /// The engine's pipeline.
    Pipeline(PipelineProgress<'a>),
}

/// A scan to run.
pub struct LiveScan {
    /// The simulated arch, rig and effects.
    pub config: SimScanConfig,
    /// Folder it writes (views, rig, stage calibration, `arch.stl|ply|glb`).
    pub output: PathBuf,
    /// Place the views by this stage calibration instead of calibrating the stage first.
    pub stage: Option<StageCalibration>,
    /// The pipeline's options.
    pub pipeline: PipelineOptions,
}

/// What a scan made.
pub struct LiveResult {
    /// The simulation (views, truth).
    pub sim: SimScanOutput,
    /// The stage calibration's fit, when the stage was calibrated.
    pub stage_fit: Option<StageFit>,
    /// The pipeline's result.
    pub result: PipelineResult,
    /// The mesh files written: `arch.stl`, `arch.ply`, `arch.glb`.
    pub meshes: Vec<PathBuf>,
}

/// The stage target of `config`'s arch, rig and effects: the board of `square_mm` squares at a
/// `grid` of stage positions.
pub fn stage_target_config(
    config: &SimScanConfig,
    grid: [usize; 2],
    square_mm: f64,
) -> StageTargetConfig {
    let mut target = StageTargetConfig::new(config.jaw, config.seed);
    target.capture_seed = config.capture_seed;
    target.preset = config.preset;
    target.effects = config.effects.clone();
    target.faults = config.faults.clone();
    target.grid = grid;
    target.square_mm = square_mm;
    target
}

/// Calibrates the simulated stage for `config`'s scan: the marked board captured into
/// `dir/stage_target/` (`progress(done, of)` per position), the stage solved from it into
/// `dir/stage_calibrated.json` and its report beside the captures; `cancel` stops it at the
/// next position.
pub fn calibrate_sim_stage(
    config: &SimScanConfig,
    dir: &Path,
    threads: usize,
    (progress, cancel): (&mut dyn FnMut(usize, usize), &Cancel),
) -> Result<StageFit> {
    let target_dir = dir.join("stage_target");
    let target = stage_target_config(config, STAGE_GRID, STAGE_SQUARE_MM);
    let out = simulate_stage_target_until(&target, &target_dir, threads, progress, cancel)?;
    let rig = arch3d_engine::rig::Rig::load(&out.rig_path)?;
    let (target, observations) = detect_stage_target(&out.manifest, &rig, threads)?;
    let fit = calibrate_stage(&rig, &target, &observations)?;
    fit.calibration.save(&dir.join("stage_calibrated.json"))?;
    formats::write(&target_dir.join("calibration_report.json"), &fit.report)?;
    Ok(fit)
}

/// Runs `scan` on `compute`: the stage calibrated (unless given), the views captured, the
/// pipeline run and the mesh written as STL, PLY and GLB into `scan.output` with its record
/// (`scan.json`, [`scan::ScanRecord`]).
pub fn scan_to_mesh(
    scan: &LiveScan,
    compute: Compute,
    progress: &mut dyn FnMut(LiveProgress<'_>),
    cancel: &Cancel,
) -> Result<LiveResult> {
    let threads = scan.pipeline.threads.max(1);
    let (calibration, stage_fit) = match &scan.stage {
        Some(c) => (c.clone(), None),
        None => {
            let fit = calibrate_sim_stage(
                &scan.config,
                &scan.output,
                threads,
                (
                    &mut |done, of| progress(LiveProgress::StageTarget { done, of }),
                    cancel,
                ),
            )?;
            progress(LiveProgress::StageSolve);
            (fit.calibration.clone(), Some(fit))
        }
    };
    if cancel.is_cancelled() {
        return Err(arch3d_engine::Error::Cancelled);
    }
    let sim = simulate_scan_until(
        &scan.config,
        &scan.output,
        threads,
        &mut |p| progress(LiveProgress::Capture(p)),
        cancel,
    )?;
    let rig = arch3d_engine::rig::Rig::load(&sim.rig_path)?;
    let rig_geometry = super::scan::config_rig(&scan.config);
    let reconstructor = Reconstructor::new(compute)?.with_filters(&sim_filters(&rig_geometry));
    let placer = StagePlacer {
        calibration,
        tilt_rad: sim.tilt_rad,
        plate: sim.plate,
    };
    let manifests: Vec<PathBuf> = sim.views.iter().map(|v| v.manifest.clone()).collect();
    let result = scan::run_pipeline(
        &reconstructor,
        (&rig, &sim.rig_path),
        &manifests,
        &placer,
        &scan.pipeline,
        (&mut |p| progress(LiveProgress::Pipeline(p)), cancel),
    )?;
    let metadata = ScanMetadata::fused_quality(&manifests, scan.pipeline.fuse.voxel_um);
    let meshes: Vec<PathBuf> = ["arch.stl", "arch.ply", "arch.glb"]
        .iter()
        .map(|n| scan.output.join(n))
        .collect();
    for path in &meshes {
        scan::write_mesh(path, &result.surface, &VertexColours::Quality, &metadata)?;
    }
    scan::ScanRecord::of(
        &sim.rig_path,
        &reconstructor,
        &scan.pipeline.fuse,
        &result.placed,
    )
    .write(&scan.output)?;
    Ok(LiveResult {
        sim,
        stage_fit,
        result,
        meshes,
    })
}
