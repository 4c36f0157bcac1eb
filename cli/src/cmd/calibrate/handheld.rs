//! `arch3d calibrate laser` and `arch3d calibrate imu`: the handheld scanner's laser plane and
//! attitude sensor from a calibration session (`arch3d-handheld-calib/1`).

use std::path::PathBuf;

use arch3d_engine::handheld::calib_capture::HandheldCalibCapture;
use arch3d_engine::handheld::imu_calib::{calibrate_imu, rig_with_imu};
use arch3d_engine::handheld::laser_calib::{
    calibrate_laser_plane, rig_with_laser_plane, LaserCalibOptions,
};
use arch3d_engine::kernels::laser_line::LineLimits;
use arch3d_engine::rig::Rig;
use arch3d_engine::{formats, fsutil, Error, Result};
use clap::Args;

use crate::cmd::{compute_from, threads};

/// `arch3d calibrate laser`.
#[derive(Args, Debug)]
pub(crate) struct CalibrateLaserArgs {
    /// The calibration session's folder (handheld_calib.json).
    session: PathBuf,
    /// The scanner's rig (its camera calibrated; a handheld block is kept but for its plane).
    #[arg(long)]
    rig: PathBuf,
    /// The IMU's centre in the camera frame, mm, X,Y,Z (from the scanner's drawing), for a rig
    /// without a handheld block yet.
    #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
    sensor_offset_mm: Option<[f64; 3]>,
    /// Output rig (arch3d-rig/1) with the laser plane.
    #[arg(short, long)]
    output: PathBuf,
    /// Optional report (arch3d-laser-calibration/1).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Compute path of the line kernel: auto, gpu or cpu (default: ARCH3D_COMPUTE or auto).
    #[arg(long)]
    compute: Option<String>,
}

/// `arch3d calibrate imu`.
#[derive(Args, Debug)]
pub(crate) struct CalibrateImuArgs {
    /// The calibration session's folder (handheld_calib.json).
    session: PathBuf,
    /// The scanner's rig with its handheld block (calibrate laser writes it).
    #[arg(long)]
    rig: PathBuf,
    /// Output rig (arch3d-rig/1) with R_sensor_camera and the magnetometer's correction.
    #[arg(short, long)]
    output: PathBuf,
    /// Optional report (arch3d-imu-calibration/1).
    #[arg(long)]
    report: Option<PathBuf>,
}

fn parse_xyz(s: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("{p:?}: {e}")))
        .collect::<std::result::Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("{s:?}: expected X,Y,Z in mm")),
    }
}

fn camera(rig: &Rig, path: &std::path::Path) -> Result<arch3d_engine::camera::PinholeModel> {
    rig.cameras
        .first()
        .map(|c| c.model)
        .ok_or_else(|| Error::invalid(path, "cameras", "no camera"))
}

pub(crate) fn calibrate_laser(a: CalibrateLaserArgs) -> Result<()> {
    fsutil::check_writable(std::iter::once(a.output.as_path()).chain(a.report.as_deref()))?;
    let rig = Rig::load(&a.rig)?;
    let model = camera(&rig, &a.rig)?;
    let compute = compute_from(a.compute.as_deref())?;
    let session = HandheldCalibCapture::open(&a.session)?;
    let views = session.laser_views(&compute, &model, &LineLimits::default())?;
    let cal = calibrate_laser_plane(
        &model,
        &session.board,
        &views,
        &LaserCalibOptions::default(),
    )?;
    let out = rig_with_laser_plane(&rig, &a.rig, cal.plane, a.sensor_offset_mm)?;
    if let Some(path) = &a.report {
        formats::write(path, &cal.report())?;
    }
    out.save(&a.output)?;
    for v in &cal.views {
        println!(
            "  {}: board {:.3} px, line {} samples, {} on the board, {} used, {:.3} px RMS",
            v.name, v.board_rms_px, v.samples, v.on_board, v.used, v.rms_px
        );
    }
    let n = cal.plane.n();
    println!(
        "laser plane: normal ({:.6}, {:.6}, {:.6}), offset {:.4} mm; {:.3} px RMS ({:.2} µm) -> {}",
        n.x,
        n.y,
        n.z,
        cal.plane.offset_mm,
        cal.rms_px,
        1000.0 * cal.rms_mm,
        a.output.display()
    );
    Ok(())
}

pub(crate) fn calibrate_imu_cmd(a: CalibrateImuArgs) -> Result<()> {
    fsutil::check_writable(std::iter::once(a.output.as_path()).chain(a.report.as_deref()))?;
    let rig = Rig::load(&a.rig)?;
    let model = camera(&rig, &a.rig)?;
    let session = HandheldCalibCapture::open(&a.session)?;
    let cal = calibrate_imu(&session, &model, threads())?;
    let out = rig_with_imu(&rig, &a.rig, &cal)?;
    if let Some(path) = &a.report {
        formats::write(path, &cal.report())?;
    }
    out.save(&a.output)?;
    let m = &cal.magnetometer;
    let hard = m.calibration.hard_iron_ut;
    println!(
        "magnetometer: hard iron ({:.3}, {:.3}, {:.3}) µT, field {:.2} µT ± {:.3} µT over {} readings (coverage {:.3})",
        hard[0], hard[1], hard[2], m.field_ut, m.residual_ut, m.used, m.coverage
    );
    let (roll, pitch, yaw) = cal.r_sensor_camera.euler_angles();
    println!(
        "R_sensor_camera: roll {:.3}°, pitch {:.3}°, yaw {:.3}°; {} stations, {:.4}° RMS (worst {:.4}°) -> {}",
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees(),
        cal.station_residual_deg.len(),
        cal.rms_deg,
        cal.station_residual_deg.iter().copied().fold(0.0, f64::max),
        a.output.display()
    );
    Ok(())
}
