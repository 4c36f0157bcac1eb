//! Attitude from a gyroscope, an accelerometer and a magnetometer (Tele-3D §2: the handheld
//! scanner's inertial and magnetic sensor): [`AttitudeFilter`] integrates the gyro, estimates its
//! bias, and corrects towards gravity and, for heading only, the magnetic field, trusting each
//! only while it looks undisturbed. Logs are read from the BROAD benchmark's MAT files
//! ([`broad`]) and x-io's CSV ([`xio`]); [`errors`] is BROAD's error metric.

pub mod accelerometer;
pub mod bench;
pub mod broad;
mod filter;
pub mod magnetometer;
pub mod mat;
mod metric;
pub mod xio;

pub use filter::{AttitudeFilter, FilterParams, FilterState};
pub use metric::{errors, OrientationErrors};

/// How evenly `directions` (any lengths but zero) spread over the sphere: the smallest
/// eigenvalue of their unit vectors' second moment (1/3 when even, 0 when all in one plane).
/// A calibration of a sensor's three axes needs each turned several ways.
pub(crate) fn coverage(directions: impl Iterator<Item = nalgebra::Vector3<f64>>) -> f64 {
    let (mut moment, mut count) = (nalgebra::Matrix3::zeros(), 0usize);
    for d in directions {
        let u = d.normalize();
        moment += u * u.transpose();
        count += 1;
    }
    nalgebra::SymmetricEigen::new(moment / count.max(1) as f64)
        .eigenvalues
        .min()
}

/// One sample of a 9-axis IMU, in its own body axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time, s.
    pub t_s: f64,
    /// Angular rate, rad/s.
    pub gyro_rad_s: [f64; 3],
    /// Specific force (up at rest), any unit: only its direction and its size relative to the
    /// log's gravity are used.
    pub acc: [f64; 3],
    /// Magnetic field, µT.
    pub mag_ut: [f64; 3],
}

/// A log's samples, in time order.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuLog {
    /// The samples.
    pub samples: Vec<ImuSample>,
    /// The accelerometer's reading of gravity in the log's unit (9.81 for m/s², 1 for g).
    pub gravity: f64,
}

/// Refuses a log whose clock is not increasing or has a gap of more than `max_gap_s`, naming
/// `path` and the sample.
pub fn check_clock(path: &std::path::Path, log: &ImuLog, max_gap_s: f64) -> crate::Result<()> {
    for (k, w) in log.samples.windows(2).enumerate() {
        let dt = w[1].t_s - w[0].t_s;
        if !(dt > 0.0) {
            return Err(crate::Error::invalid(
                path,
                format!("sample {}", k + 1),
                format!(
                    "time {} s does not follow {} s: the clock is not increasing",
                    w[1].t_s, w[0].t_s
                ),
            ));
        }
        if dt > max_gap_s {
            return Err(crate::Error::invalid(
                path,
                format!("sample {}", k + 1),
                format!(
                    "a gap of {:.3} s after {} s (at most {max_gap_s} s): samples are missing",
                    dt, w[0].t_s
                ),
            ));
        }
    }
    Ok(())
}

/// Reads an IMU log by its extension: a BROAD trial (`.mat`, with its reference) or an x-io CSV
/// (`.csv`, without).
pub fn read_log(path: &std::path::Path) -> crate::Result<(ImuLog, Option<broad::BroadTrial>)> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("mat") => {
            let trial = broad::read_trial(path)?;
            Ok((trial.log.clone(), Some(trial)))
        }
        Some("csv") => Ok((xio::read_log(path)?, None)),
        _ => Err(crate::Error::invalid(
            path,
            "extension",
            "an IMU log is a BROAD trial (.mat) or an x-io CSV (.csv)",
        )),
    }
}
