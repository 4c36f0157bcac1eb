//! The attitude sensor's calibration from a handheld calibration session: the magnetometer's
//! hard and soft iron fitted to the whole log ([`fit_magnetometer`]), the accelerometer's scale
//! and bias to its rests ([`fit_accelerometer`]), then Eq. 5
//! `W_T_C = W_T_T · T_T_R · R_T_C` on rotations: at each station the board gives `W_T_C` (the
//! board is the world), gravity and the corrected field over the station's still window give
//! `T_T_R` (the sensor in Earth's frame, as the attitude filter defines it), and the rotation-only
//! hand–eye finds `R_T_C` and `W_T_T`, refined over all stations. `R_T_C`'s translation (the
//! sensor's place on the body) is not observable from rotations and stays the drawing's.

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::calib_capture::{HandheldCalibCapture, STILL_HALF_S};
use crate::attitude::accelerometer::{fit_accelerometer, AccelerometerFit};
use crate::attitude::magnetometer::{fit_magnetometer, MagnetometerFit};
use crate::attitude::{AttitudeFilter, ImuLog, ImuSample};
use crate::calib::camera::board_pose;
use crate::calib::handeye::closed_form_rotations;
use crate::camera::PinholeModel;
use crate::solve::{levenberg_marquardt, LmOptions, NumericProblem};
use crate::{Error, Result};

/// The calibrated sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuCalibration {
    /// The magnetometer's fit.
    pub magnetometer: MagnetometerFit,
    /// The accelerometer's fit.
    pub accelerometer: AccelerometerFit,
    /// `R_T_C`'s rotation: camera axes into the sensor's.
    pub r_sensor_camera: UnitQuaternion<f64>,
    /// `W_T_T`'s rotation: Earth's axes (as the filter holds them) into the board's.
    pub r_world_earth: UnitQuaternion<f64>,
    /// Each station's angle between the board's `W_T_C` and the chain's, degrees.
    pub station_residual_deg: Vec<f64>,
    /// Their RMS, degrees.
    pub rms_deg: f64,
}

/// The sensor's orientation at rest about `t_s` (Earth ENU with magnetic north, as the
/// attitude filter holds it) from the accelerometer's and the corrected magnetometer's means
/// over `t_s ± STILL_HALF_S` (TRIAD: up from gravity, east across the field): at rest these
/// two say it all, without the gyro's history since the tumble.
fn still_orientation(log: &ImuLog, t_s: f64) -> Option<UnitQuaternion<f64>> {
    let (mut acc, mut mag) = (Vector3::zeros(), Vector3::zeros());
    for s in log
        .samples
        .iter()
        .filter(|s| (s.t_s - t_s).abs() <= STILL_HALF_S)
    {
        acc += Vector3::from(s.acc);
        mag += Vector3::from(s.mag_ut);
    }
    if acc.norm() < 1e-12 || mag.cross(&acc).norm() < 1e-12 {
        return None;
    }
    Some(AttitudeFilter::triad(&ImuSample {
        t_s,
        gyro_rad_s: [0.0; 3],
        acc: acc.into(),
        mag_ut: mag.into(),
    }))
}

/// The refinement: small turns of `R_W_T` and `R_C_R` from their closed-form start.
struct ChainProblem<'a> {
    r_camera_world: &'a [UnitQuaternion<f64>],
    r_sensor_earth: &'a [UnitQuaternion<f64>],
    x0: UnitQuaternion<f64>,
    z0: UnitQuaternion<f64>,
}

impl ChainProblem<'_> {
    fn turned(&self, p: &[f64]) -> (UnitQuaternion<f64>, UnitQuaternion<f64>) {
        (
            self.x0 * UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2])),
            self.z0 * UnitQuaternion::from_scaled_axis(Vector3::new(p[3], p[4], p[5])),
        )
    }

    fn residuals(&self, p: &[f64], r: &mut [f64]) {
        let (x, z) = self.turned(p);
        for (i, (a, b)) in self
            .r_camera_world
            .iter()
            .zip(self.r_sensor_earth)
            .enumerate()
        {
            let e = ((z * b).inverse() * (a * x)).scaled_axis();
            r[3 * i..3 * i + 3].copy_from_slice(e.as_slice());
        }
    }
}

/// Calibrates the attitude sensor from `capture`, the camera `model` held fixed, on `threads`.
pub fn calibrate_imu(
    capture: &HandheldCalibCapture,
    model: &PinholeModel,
    threads: usize,
) -> Result<ImuCalibration> {
    let imu_path = capture.imu_path();
    let magnetometer = fit_magnetometer(&capture.imu)
        .map_err(|e| Error::invalid(&imu_path, "magnetometer", e.to_string()))?;
    let accelerometer = fit_accelerometer(&capture.imu)
        .map_err(|e| Error::invalid(&imu_path, "accelerometer", e.to_string()))?;
    let log = accelerometer
        .calibration
        .apply_log(&magnetometer.calibration.apply_log(&capture.imu));
    let corners = capture.board_corners(model, threads)?;
    let mut r_camera_world = Vec::with_capacity(corners.len());
    let mut r_sensor_earth = Vec::with_capacity(corners.len());
    for ((found, (board_path, _)), station) in corners
        .into_iter()
        .zip(&capture.images)
        .zip(&capture.manifest.stations)
    {
        let (t_cam_board, _) = board_pose(model, &capture.board, &found)
            .map_err(|e| Error::invalid(board_path, "board pose", e.to_string()))?;
        r_camera_world.push(t_cam_board.rotation);
        let r_earth_sensor = still_orientation(&log, station.t_s).ok_or_else(|| {
            Error::invalid(
                &capture.path,
                "stations",
                format!(
                    "at {} s the accelerometer or the magnetometer reads zero",
                    station.t_s
                ),
            )
        })?;
        r_sensor_earth.push(r_earth_sensor.inverse());
    }
    // A_i X = Z B_i with A_i = R_C_W, B_i = R_R_T: X = R_W_T, Z = R_C_R.
    let (x, z) = closed_form_rotations(&r_camera_world, &r_sensor_earth)?;
    let quaternion = |m| UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    let problem = ChainProblem {
        r_camera_world: &r_camera_world,
        r_sensor_earth: &r_sensor_earth,
        x0: quaternion(x),
        z0: quaternion(z),
    };
    let numeric = NumericProblem {
        parameters: 6,
        residuals: 3 * r_camera_world.len(),
        per_observation: 3,
        step: 1e-7,
        f: |x: &[f64], r: &mut [f64]| problem.residuals(x, r),
    };
    let rep = levenberg_marquardt(&numeric, &[0.0; 6], &LmOptions::new(6))?;
    let (x, z) = problem.turned(&rep.x);
    let station_residual_deg: Vec<f64> = rep
        .residuals
        .chunks(3)
        .map(|e| Vector3::new(e[0], e[1], e[2]).norm().to_degrees())
        .collect();
    let rms_deg = (station_residual_deg.iter().map(|e| e * e).sum::<f64>()
        / station_residual_deg.len() as f64)
        .sqrt();
    Ok(ImuCalibration {
        magnetometer,
        accelerometer,
        r_sensor_camera: z.inverse(),
        r_world_earth: x,
        station_residual_deg,
        rms_deg,
    })
}

/// `arch3d-imu-calibration/1`: what `arch3d calibrate imu` found, for the record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuCalibrationReport {
    /// `arch3d-imu-calibration/1`.
    pub format: String,
    /// The magnetometer's fit.
    pub magnetometer: MagnetometerFit,
    /// The accelerometer's fit.
    pub accelerometer: AccelerometerFit,
    /// `R_T_C`'s rotation, row-major.
    #[serde(rename = "R_sensor_camera")]
    pub r_sensor_camera: [[f64; 3]; 3],
    /// `W_T_T`'s rotation, row-major.
    #[serde(rename = "R_world_earth")]
    pub r_world_earth: [[f64; 3]; 3],
    /// Each station's residual, degrees.
    pub station_residual_deg: Vec<f64>,
    /// Their RMS, degrees.
    pub rms_deg: f64,
}

impl crate::formats::Versioned for ImuCalibrationReport {
    const FORMAT: &'static str = "arch3d-imu-calibration/1";
}

/// A rotation's rows.
fn rows(q: &UnitQuaternion<f64>) -> [[f64; 3]; 3] {
    let m = q.to_rotation_matrix().into_inner();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

impl ImuCalibration {
    /// The report.
    pub fn report(&self) -> ImuCalibrationReport {
        ImuCalibrationReport {
            format: <ImuCalibrationReport as crate::formats::Versioned>::FORMAT.into(),
            magnetometer: self.magnetometer,
            accelerometer: self.accelerometer,
            r_sensor_camera: rows(&self.r_sensor_camera),
            r_world_earth: rows(&self.r_world_earth),
            station_residual_deg: self.station_residual_deg.clone(),
            rms_deg: self.rms_deg,
        }
    }
}

/// `rig` with the attitude sensor's calibration: `R_T_C`'s rotation and the magnetometer's
/// correction in its handheld block (which `calibrate laser` writes first; `rig_path` names
/// the rig when it has none).
pub fn rig_with_imu(
    rig: &crate::rig::Rig,
    rig_path: &std::path::Path,
    calibration: &ImuCalibration,
) -> Result<crate::rig::Rig> {
    let mut out = rig.clone();
    let mount = out.handheld.as_mut().ok_or_else(|| {
        Error::invalid(
            rig_path,
            "handheld",
            "no handheld block: run arch3d calibrate laser first",
        )
    })?;
    mount.r_sensor_camera = Some(calibration.r_sensor_camera);
    mount.magnetometer = Some(calibration.magnetometer.calibration);
    mount.accelerometer = Some(calibration.accelerometer.calibration);
    Ok(out)
}
