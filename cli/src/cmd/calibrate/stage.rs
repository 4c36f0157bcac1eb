//! `arch3d calibrate stage`: the slider stage from views of the marked chessboard.

use std::path::PathBuf;

use arch3d_engine::calib::stage::{calibrate_stage, detect_stage_targets};
use arch3d_engine::{formats, fsutil, Result};
use clap::Args;

use crate::cmd::threads;

/// `arch3d calibrate stage`.
#[derive(Args, Debug)]
pub(crate) struct CalibrateStageArgs {
    /// `arch3d-stage-target/1` manifests (what `arch3d sim stage-target` writes), of one target.
    #[arg(required = true, num_args = 1..)]
    captures: Vec<PathBuf>,
    /// The scanner's rig (its cameras' lens models and poses are held fixed).
    #[arg(long)]
    rig: PathBuf,
    /// Output stage calibration (arch3d-stage/1).
    #[arg(short, long)]
    output: PathBuf,
    /// Optional report (arch3d-stage-calibration-report/1): every parameter with its standard
    /// deviation and each image's RMS.
    #[arg(long)]
    report: Option<PathBuf>,
}

/// Detects the board in every capture, solves the stage and writes it (and the report).
pub(crate) fn calibrate(a: CalibrateStageArgs) -> Result<()> {
    fsutil::check_writable(std::iter::once(a.output.as_path()).chain(a.report.as_deref()))?;
    let rig = arch3d_engine::rig::Rig::load(&a.rig)?;
    let (target, observations) = detect_stage_targets(&a.captures, &rig, threads())?;
    let fit = calibrate_stage(&rig, &target, &observations)?;
    fit.calibration.save(&a.output)?;
    if let Some(path) = &a.report {
        formats::write(path, &fit.report)?;
    }
    println!(
        "stage calibrated from {} images, {} corners: RMS {:.3} px",
        observations.len(),
        fit.report.corners,
        fit.report.rms_px
    );
    for p in &fit.report.parameters {
        println!("  {:22} {:>16.9} ± {:.2e}", p.name, p.value, p.std_dev);
    }
    println!("-> {}", a.output.display());
    Ok(())
}
