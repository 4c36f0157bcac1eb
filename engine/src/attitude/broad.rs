//! A BROAD trial (`../shared/data/imu/broad-laidig/`): the IMU's gyro (rad/s), accelerometer
//! (m/s²) and magnetometer (µT) at 285.7 Hz, the optical reference orientation (sensor to ENU
//! Earth, north magnetic), and the motion phases the errors are computed over.

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion};

use super::{mat::read_mat, ImuLog, ImuSample};
use crate::{Error, Result};

/// One trial.
#[derive(Debug, Clone)]
pub struct BroadTrial {
    /// The IMU's samples.
    pub log: ImuLog,
    /// Per sample, the optical reference (sensor to Earth), `None` where markers were lost.
    pub reference: Vec<Option<UnitQuaternion<f64>>>,
    /// Per sample, whether it lies in a motion phase.
    pub moving: Vec<bool>,
}

/// Reads the trial at `path`.
pub fn read_trial(path: &Path) -> Result<BroadTrial> {
    let vars = read_mat(path)?;
    let get = |name: &str, cols: usize| {
        let m = vars
            .get(name)
            .ok_or_else(|| Error::invalid(path, name, "missing: not a BROAD trial"))?;
        if m.cols != cols {
            return Err(Error::invalid(
                path,
                name,
                format!("{} columns, expected {cols}", m.cols),
            ));
        }
        Ok(m)
    };
    let (gyr, acc, mag) = (get("imu_gyr", 3)?, get("imu_acc", 3)?, get("imu_mag", 3)?);
    let (quat, movement, rate) = (
        get("opt_quat", 4)?,
        get("movement", 1)?,
        get("sampling_rate", 1)?,
    );
    let n = gyr.rows;
    if [acc.rows, mag.rows, quat.rows, movement.rows]
        .iter()
        .any(|r| *r != n)
    {
        return Err(Error::invalid(
            path,
            "imu_acc",
            "the arrays differ in length",
        ));
    }
    let hz = rate.data.first().copied().unwrap_or(0.0);
    if !(hz > 0.0 && hz.is_finite()) {
        return Err(Error::invalid(path, "sampling_rate", format!("{hz} Hz")));
    }
    let row = |m: &super::mat::Matrix, r: usize| [m.at(r, 0), m.at(r, 1), m.at(r, 2)];
    let samples = (0..n)
        .map(|r| ImuSample {
            t_s: r as f64 / hz,
            gyro_rad_s: row(gyr, r),
            acc: row(acc, r),
            mag_ut: row(mag, r),
        })
        .collect();
    let reference = (0..n)
        .map(|r| {
            let q = Quaternion::new(quat.at(r, 0), quat.at(r, 1), quat.at(r, 2), quat.at(r, 3));
            (q.coords.iter().all(|v| v.is_finite()) && q.norm() > 0.5)
                .then(|| UnitQuaternion::from_quaternion(q))
        })
        .collect();
    let moving = (0..n).map(|r| movement.at(r, 0) != 0.0).collect();
    Ok(BroadTrial {
        log: ImuLog {
            samples,
            gravity: 9.81,
        },
        reference,
        moving,
    })
}
