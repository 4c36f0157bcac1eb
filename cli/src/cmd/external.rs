//! `arch3d scan --plugin exec:PROGRAM`: a scanner behind a driver process (the engine's
//! [`ExternalScanner`]) captured view by view into the output folder, each view reconstructed
//! into `view_NNN/cloud.ply` as `arch3d reconstruct` would, and with several views and a stage
//! calibration fused into a mesh. A failure anywhere removes what the scan wrote.

use std::path::{Path, PathBuf};
use std::time::Duration;

use arch3d_engine::capture::Filters;
use arch3d_engine::device::{
    capture_views, CaptureProgress, DriverTimeouts, ExternalScanner, Plate, ScanPlan, StageMotion,
};
use arch3d_engine::fsutil::JobFolder;
use arch3d_engine::reconstruct::{self, Reconstructor};
use arch3d_engine::scan::{self, Cancel, RecordedPlacer};
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::{ply, Error, Result};

use super::{compute_from, threads};

/// What an exec scan is asked for.
pub(crate) struct ExecScan<'a> {
    pub rig: Option<&'a Path>,
    pub steps: &'a [[i64; 2]],
    pub stage: Option<&'a Path>,
    pub timeout_s: f64,
    pub compute: Option<&'a str>,
    pub output: &'a Path,
}

/// Runs the scan; on failure the output folder is left as it was found.
pub(crate) fn scan_exec(program: &str, a: ExecScan<'_>) -> Result<()> {
    let rig = a.rig.ok_or_else(|| {
        Error::Usage("--plugin exec:PROGRAM needs --rig (the driver's calibration)".into())
    })?;
    if !(a.timeout_s > 0.0 && a.timeout_s.is_finite()) {
        return Err(Error::Usage(format!(
            "--driver-timeout-s must be positive, found {}",
            a.timeout_s
        )));
    }
    let stage = a.stage.map(StageCalibration::load).transpose()?;
    let folder = JobFolder::new(a.output)?;
    match run(program, rig, stage, &a, &folder.path) {
        Ok(()) => Ok(()),
        Err(e) => {
            folder.discard();
            Err(e)
        }
    }
}

fn run(
    program: &str,
    rig: &Path,
    stage: Option<StageCalibration>,
    a: &ExecScan<'_>,
    out: &Path,
) -> Result<()> {
    let timeouts = DriverTimeouts {
        request: Duration::from_secs_f64(a.timeout_s),
        capture: Duration::from_secs_f64(3.0 * a.timeout_s),
    };
    let patterns = out.join(".patterns");
    let mut scanner = ExternalScanner::start(program, &patterns, timeouts)?;
    let info = scanner.info().clone();
    let stage_steps = match (a.steps.is_empty(), info.stage) {
        (true, false) => vec![[0, 0]],
        (true, true) => {
            return Err(Error::Usage(
                "the driver has a stage: give the views' positions with --steps X,Y".into(),
            ))
        }
        (false, false) => {
            return Err(Error::Usage(
                "--steps: the driver has no stage (it captures one view where it stands)".into(),
            ))
        }
        (false, true) => a.steps.to_vec(),
    };
    let plan = ScanPlan {
        codec: info.codec.clone(),
        decode: info.decode,
        stage_steps,
        tilt_rad: 0.0,
        plate: Plate::Lower,
        motion: StageMotion {
            approach_steps: 0,
            settle_timeout: Duration::from_secs(60),
            poll_interval: Duration::from_millis(20),
        },
        stage_calibration: stage.clone(),
        filters: Filters::default(),
    };
    let frames = info
        .codec
        .frame_count(info.projector_size.0, info.projector_size.1);
    let views = capture_views(&mut scanner, &plan, out, &mut |p| {
        if let CaptureProgress::Moving { view, views } = p {
            eprintln!("capturing view {} of {views} ({frames} frames)", view + 1);
        }
    })?;
    scanner.finish()?;
    std::fs::remove_dir_all(&patterns).map_err(|e| Error::io(&patterns, e))?;
    for v in &views {
        let cloud = reconstruct_view(&v.manifest, rig, a.compute)?;
        println!("{} -> {}", v.manifest.display(), cloud.display());
    }
    if views.len() > 1 && stage.is_some() {
        let manifests: Vec<PathBuf> = views.iter().map(|v| v.manifest.clone()).collect();
        let rig_file = arch3d_engine::rig::Rig::load(rig)?;
        let rec = Reconstructor::new(compute_from(a.compute)?)?;
        let options = scan::PipelineOptions {
            threads: threads(),
            ..Default::default()
        };
        let result = scan::run_pipeline(
            &rec,
            (&rig_file, rig),
            &manifests,
            &RecordedPlacer,
            &options,
            (&mut |_| {}, &Cancel::new()),
        )?;
        let metadata =
            arch3d_engine::io::ScanMetadata::fused_quality(&manifests, options.fuse.voxel_um);
        for name in ["arch.stl", "arch.ply", "arch.glb"] {
            let path = out.join(name);
            scan::write_mesh(
                &path,
                &result.surface,
                &arch3d_engine::io::VertexColours::Quality,
                &metadata,
            )?;
            println!("-> {}", path.display());
        }
        scan::ScanRecord::of(rig, &rec, &options.fuse, &result.placed).write(out)?;
    }
    Ok(())
}

/// Reconstructs the view of `manifest` into `cloud.ply` beside it, as `arch3d reconstruct`
/// does (scanner frame, the manifest's filters).
fn reconstruct_view(manifest: &Path, rig: &Path, compute: Option<&str>) -> Result<PathBuf> {
    let inputs = reconstruct::load_capture_inputs(manifest, rig, None)?;
    let rec = Reconstructor::new(compute_from(compute)?)?.with_filters(&inputs.manifest.filters);
    let cloud = reconstruct::reconstruct_capture(
        &rec,
        (&inputs, rig),
        threads(),
        (&mut |_| {}, &Cancel::new()),
    )?;
    let path = manifest.with_file_name("cloud.ply");
    let comment = format!(
        "arch3d scan {}\nunits {} in the scanner frame",
        manifest.display(),
        inputs.rig.length_unit
    );
    ply::write_cloud(
        &path,
        &cloud.points,
        inputs.manifest.cameras.len() > 1,
        &comment,
    )?;
    Ok(path)
}
