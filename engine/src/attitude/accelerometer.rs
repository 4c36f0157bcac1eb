//! The accelerometer's bias and scale from the rests of a calibration session (the multi-
//! position calibration): at rest it reads gravity alone, so the corrected readings of every
//! rest must have gravity's magnitude whatever the orientation. Rests found in the log where
//! the gyro and the specific force stay steady; six unknowns (a bias and a scale per axis)
//! fitted with the LM to the rests' means. The rests must face many ways: a bias along an axis
//! is seen only from rests that turn that axis up and down.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::ImuLog;
use crate::solve::{levenberg_marquardt, LmOptions, NumericProblem};
use crate::{Error, Result};

/// An accelerometer's correction: `corrected = scale ∘ reading − bias`, in the log's unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccelerometerCalibration {
    /// Per-axis scale.
    pub scale: [f64; 3],
    /// Bias, in the log's unit (g for x-io logs), after the scale.
    pub bias: [f64; 3],
}

impl AccelerometerCalibration {
    /// One reading corrected.
    pub fn apply(&self, reading: &[f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| self.scale[k] * reading[k] - self.bias[k])
    }

    /// The log with every accelerometer reading corrected.
    pub fn apply_log(&self, log: &ImuLog) -> ImuLog {
        let mut out = log.clone();
        for s in &mut out.samples {
            s.acc = self.apply(&s.acc);
        }
        out
    }
}

/// A fitted calibration and its evidence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccelerometerFit {
    /// The correction.
    pub calibration: AccelerometerCalibration,
    /// Rests found and used.
    pub rests: usize,
    /// RMS of the corrected rests' magnitudes about gravity, in the log's unit.
    pub residual: f64,
    /// … and before the correction.
    pub residual_before: f64,
    /// The smallest share of the rests' directions along any axis (see the magnetometer's).
    pub coverage: f64,
}

/// A rest: the gyro under this (rad/s) for at least [`REST_S`].
const REST_GYRO_RAD_S: f64 = 0.02;
/// The shortest rest, s; its first and last tenth are left out.
const REST_S: f64 = 0.6;
/// Rests needed, and their least coverage.
const MIN_RESTS: usize = 9;
const MIN_COVERAGE: f64 = 0.08;

/// The mean specific force of every rest in `log`.
fn rests(log: &ImuLog) -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    let close = |from: usize, to: usize, out: &mut Vec<Vector3<f64>>| {
        let (t0, t1) = (log.samples[from].t_s, log.samples[to].t_s);
        if t1 - t0 >= REST_S {
            let trim = 0.1 * (t1 - t0);
            let inner: Vec<Vector3<f64>> = log.samples[from..=to]
                .iter()
                .filter(|s| s.t_s >= t0 + trim && s.t_s <= t1 - trim)
                .map(|s| Vector3::from(s.acc))
                .collect();
            if !inner.is_empty() {
                out.push(inner.iter().sum::<Vector3<f64>>() / inner.len() as f64);
            }
        }
    };
    for (k, s) in log.samples.iter().enumerate() {
        let still = Vector3::from(s.gyro_rad_s).norm() < REST_GYRO_RAD_S;
        match (still, start) {
            (true, None) => start = Some(k),
            (false, Some(from)) => {
                close(from, k - 1, &mut out);
                start = None;
            }
            _ => {}
        }
    }
    if let Some(from) = start {
        close(from, log.samples.len() - 1, &mut out);
    }
    out
}

/// Each rest's corrected magnitude less gravity, for the correction `x` (scale, then bias).
fn gravity_residuals(rests: &[Vector3<f64>], gravity: f64, x: &[f64], r: &mut [f64]) {
    let (scale, bias) = (
        Vector3::new(x[0], x[1], x[2]),
        Vector3::new(x[3], x[4], x[5]),
    );
    for (ri, a) in r.iter_mut().zip(rests) {
        *ri = (a.component_mul(&scale) - bias).norm() - gravity;
    }
}

/// Fits the accelerometer's scale and bias to the rests of `log`. Refuses a log with too few
/// rests or rests that all face one way.
pub fn fit_accelerometer(log: &ImuLog) -> Result<AccelerometerFit> {
    let found = rests(log);
    if found.len() < MIN_RESTS {
        return Err(Error::solve(format!(
            "{} rests in the log: at least {MIN_RESTS} are needed (hold the scanner still for a second in each of many orientations)",
            found.len()
        )));
    }
    let coverage = super::coverage(found.iter().copied());
    if coverage < MIN_COVERAGE {
        return Err(Error::solve(format!(
            "the rests face too few ways (coverage {coverage:.3}, at least {MIN_COVERAGE}): turn each axis up and down"
        )));
    }
    let identity = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0];
    let problem = NumericProblem {
        parameters: 6,
        residuals: found.len(),
        per_observation: 1,
        step: 1e-8,
        f: |x: &[f64], r: &mut [f64]| gravity_residuals(&found, log.gravity, x, r),
    };
    let rep = levenberg_marquardt(&problem, &identity, &LmOptions::new(6))?;
    let rms = |r: &[f64]| (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
    let mut before = vec![0.0; found.len()];
    gravity_residuals(&found, log.gravity, &identity, &mut before);
    Ok(AccelerometerFit {
        calibration: AccelerometerCalibration {
            scale: [rep.x[0], rep.x[1], rep.x[2]],
            bias: [rep.x[3], rep.x[4], rep.x[5]],
        },
        rests: found.len(),
        residual: rms(&rep.residuals),
        residual_before: rms(&before),
        coverage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::ImuSample;

    /// A log resting 1 s in each of `readings` (accelerometer), a turn of 0.2 s between.
    fn rests_log(readings: impl Iterator<Item = Vector3<f64>>) -> ImuLog {
        let mut samples = Vec::new();
        let mut t = 0.0;
        for reading in readings {
            for (still, n) in [(true, 100), (false, 20)] {
                for _ in 0..n {
                    samples.push(ImuSample {
                        t_s: t,
                        gyro_rad_s: if still { [0.0; 3] } else { [1.0, 0.0, 0.0] },
                        acc: reading.into(),
                        mag_ut: [0.0, 20.0, -40.0],
                    });
                    t += 0.01;
                }
            }
        }
        ImuLog {
            samples,
            gravity: 1.0,
        }
    }

    #[test]
    fn bias_and_scale_are_found_from_rests_facing_every_way() {
        let scale = Vector3::new(1.004, 0.997, 1.002);
        let bias = Vector3::new(0.002, -0.0015, 0.001);
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        // The readings whose corrections are 16 ups spread evenly: (up + bias) / scale.
        let log = rests_log((0..16).map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / 16.0;
            let r = (1.0 - z * z).sqrt();
            let up = Vector3::new(
                r * (golden * k as f64).cos(),
                r * (golden * k as f64).sin(),
                z,
            );
            (up + bias).component_div(&scale)
        }));
        let fit = fit_accelerometer(&log).unwrap();
        let c = fit.calibration;
        assert_eq!(fit.rests, 16);
        assert!((Vector3::from(c.scale) - scale).norm() < 1e-7, "{c:?}");
        assert!((Vector3::from(c.bias) - bias).norm() < 1e-7, "{c:?}");
    }

    #[test]
    fn rests_that_all_face_one_way_are_refused() {
        // Twelve rests a few degrees apart, all with z up: the x and y biases cannot be told.
        let log = rests_log((0..12).map(|k| {
            let a = 0.05 * k as f64;
            Vector3::new(0.05 * a.cos(), 0.05 * a.sin(), 1.0).normalize()
        }));
        let err = fit_accelerometer(&log).unwrap_err().to_string();
        assert!(err.contains("face too few ways"), "{err}");
    }
}
