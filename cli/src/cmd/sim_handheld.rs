//! `arch3d sim handheld`: a simulated Tele-3D handheld scan of an arch — the laser-line frames,
//! the IMU log and the truth (plugins/sim/handheld); `arch3d sim handheld-calib`: its
//! calibration session (chessboard stations and the IMU's tumble).

use std::path::PathBuf;

use arch3d_engine::handheld::calib_capture::CALIB_MANIFEST;
use arch3d_engine::{Error, Result};
use arch3d_plugins::sim::arch::Jaw;
use arch3d_plugins::sim::handheld::calib::{simulate_handheld_calib, CalibConfig};
use arch3d_plugins::sim::handheld::{simulate_handheld, HandheldConfig};
use clap::Args;

use crate::cmd::{prepare_output_dir, threads};

/// `arch3d sim handheld`.
#[derive(Args, Debug)]
pub(crate) struct SimHandheldArgs {
    /// Which arch: lower or upper.
    #[arg(long, default_value = "lower")]
    arch: String,
    /// Length of the recording, s (the first 2 s with the scanner at rest).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the arch, the hand and the sensors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Camera frames per second.
    #[arg(long, default_value_t = 60.0)]
    fps: f64,
    /// Output folder (created; must be empty unless --force).
    #[arg(short, long)]
    output: PathBuf,
    /// Write into a folder that is not empty.
    #[arg(long)]
    force: bool,
}

pub(crate) fn sim_handheld(a: SimHandheldArgs) -> Result<()> {
    let jaw: Jaw = a.arch.parse().map_err(Error::Usage)?;
    let mut config = HandheldConfig::new(jaw, a.seconds, a.seed);
    config.fps = a.fps;
    prepare_output_dir(&a.output, a.force)?;
    let bar = indicatif::ProgressBar::new(0);
    let out = simulate_handheld(&config, &a.output, threads(), &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    println!(
        "{} frames ({} with the line in view), {} IMU samples, a {:.0} mm path along the {} arch swept 4 times: {}",
        out.frames,
        out.frames_with_line,
        out.imu_samples,
        out.path_mm,
        a.arch,
        a.output.join("handheld.json").display()
    );
    Ok(())
}

/// `arch3d sim handheld-calib`.
#[derive(Args, Debug)]
pub(crate) struct SimHandheldCalibArgs {
    /// Seed of the scanner (the same as a `sim handheld` seed is the same scanner).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stations over the chessboard.
    #[arg(long, default_value_t = 10)]
    stations: usize,
    /// Images without sensor noise and speckle.
    #[arg(long)]
    clean: bool,
    /// Output folder (created; must be empty unless --force).
    #[arg(short, long)]
    output: PathBuf,
    /// Write into a folder that is not empty.
    #[arg(long)]
    force: bool,
}

pub(crate) fn sim_handheld_calib(a: SimHandheldCalibArgs) -> Result<()> {
    let mut config = CalibConfig::new(a.seed);
    config.stations = a.stations;
    config.noise = !a.clean;
    prepare_output_dir(&a.output, a.force)?;
    let out = simulate_handheld_calib(&config, &a.output, threads(), &|_, _| {})?;
    println!(
        "{} stations over a {}x{} board of {} mm squares, {} IMU samples over {:.1} s (rest, tumble, stations): {}",
        out.stations,
        config.board.0,
        config.board.1,
        config.square_mm,
        out.imu_samples,
        out.seconds,
        a.output.join(CALIB_MANIFEST).display()
    );
    Ok(())
}
