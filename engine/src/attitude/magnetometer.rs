//! The magnetometer's hard- and soft-iron calibration: turned through every direction in a
//! steady field, an ideal sensor's readings lie on a sphere; iron on the scanner's body offsets
//! it (hard iron, a constant field carried with the sensor) and stretches it into an ellipsoid
//! (soft iron). A quadric is fitted to the readings by linear least squares; its centre is the
//! hard-iron offset and the symmetric square root of its shape maps the ellipsoid back onto a
//! sphere. Only the symmetric part of the soft iron is observable (a rotation of the field is
//! the sensor's own misalignment, which `R_T_C` holds).

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use super::ImuLog;
use crate::solve::{levenberg_marquardt, LmOptions, NumericProblem};
use crate::{Error, Result};

/// A magnetometer's correction: `field = soft_iron · (reading − hard_iron)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MagnetometerCalibration {
    /// The hard-iron offset, µT, sensor axes.
    pub hard_iron_ut: [f64; 3],
    /// The soft-iron correction, row-major (symmetric).
    pub soft_iron_row_major: [f64; 9],
}

impl MagnetometerCalibration {
    /// The correction's matrix.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_row_slice(&self.soft_iron_row_major)
    }

    /// One reading corrected, µT.
    pub fn apply(&self, reading_ut: &[f64; 3]) -> [f64; 3] {
        (self.matrix() * (Vector3::from(*reading_ut) - Vector3::from(self.hard_iron_ut))).into()
    }

    /// The log with every magnetometer reading corrected.
    pub fn apply_log(&self, log: &ImuLog) -> ImuLog {
        let mut out = log.clone();
        for s in &mut out.samples {
            s.mag_ut = self.apply(&s.mag_ut);
        }
        out
    }
}

/// A fitted calibration and how well the corrected readings lie on a sphere.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MagnetometerFit {
    /// The correction.
    pub calibration: MagnetometerCalibration,
    /// The field's magnitude after correction, µT (the ellipsoid's mean radius).
    pub field_ut: f64,
    /// RMS of the corrected magnitudes about it, µT.
    pub residual_ut: f64,
    /// Readings used (one per 2 µT cell of readings), after leaving out those more than 5 %
    /// off the sphere.
    pub used: usize,
    /// The smallest share of the readings' directions along any axis (1/3 for directions
    /// spread evenly over the sphere, 0 for readings all in one plane).
    pub coverage: f64,
}

/// Below this coverage the ellipsoid is not determined: the sensor was not turned enough.
pub const MIN_COVERAGE: f64 = 0.08;

/// Side of the cells readings are thinned in, µT.
const CELL_UT: f64 = 1.0;

/// The readings thinned to one (the mean) per cell of [`CELL_UT`]: a log spends most of its
/// time in a few orientations (at rest, at the stations), which would otherwise outweigh the
/// tumble that gives the fit its shape.
fn thinned(log: &ImuLog) -> Vec<Vector3<f64>> {
    let mut cells: std::collections::HashMap<[i64; 3], (Vector3<f64>, usize)> =
        std::collections::HashMap::new();
    let mut order = Vec::new();
    for s in &log.samples {
        let m = Vector3::from(s.mag_ut);
        if !m.iter().all(|v| v.is_finite()) {
            continue;
        }
        let key = [0, 1, 2].map(|k| (m[k] / CELL_UT).floor() as i64);
        let cell = cells.entry(key).or_insert_with(|| {
            order.push(key);
            (Vector3::zeros(), 0)
        });
        cell.0 += m;
        cell.1 += 1;
    }
    order
        .iter()
        .map(|k| {
            let (sum, n) = cells[k];
            sum / n as f64
        })
        .collect()
}

/// Fits the quadric `mᵀ A m + 2 gᵀ m = 1` to `readings` (scaled to about 1 for conditioning).
fn fit_quadric(readings: &[Vector3<f64>]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let mut m = DMatrix::<f64>::zeros(readings.len(), 9);
    for (i, r) in readings.iter().enumerate() {
        let (x, y, z) = (r.x, r.y, r.z);
        let row = [
            x * x,
            y * y,
            z * z,
            2.0 * x * y,
            2.0 * x * z,
            2.0 * y * z,
            2.0 * x,
            2.0 * y,
            2.0 * z,
        ];
        for (j, v) in row.iter().enumerate() {
            m[(i, j)] = *v;
        }
    }
    let ones = DVector::from_element(readings.len(), 1.0);
    let p = m.svd(true, true).solve(&ones, 1e-12).ok()?;
    let a = Matrix3::new(p[0], p[3], p[4], p[3], p[1], p[5], p[4], p[5], p[2]);
    Some((a, Vector3::new(p[6], p[7], p[8])))
}

/// The calibration from a quadric: centre, then the normalised shape's symmetric root.
fn from_quadric(a: &Matrix3<f64>, g: &Vector3<f64>) -> Option<(Vector3<f64>, Matrix3<f64>, f64)> {
    let centre = -a.try_inverse()? * g;
    let k = 1.0 + centre.dot(&(a * centre));
    let shape = a / k;
    let eig = SymmetricEigen::new(shape);
    if eig.eigenvalues.iter().any(|l| !(*l > 0.0)) {
        return None;
    }
    let radius = eig
        .eigenvalues
        .iter()
        .map(|l| l.sqrt().recip())
        .product::<f64>()
        .cbrt();
    let root = eig.eigenvectors
        * Matrix3::from_diagonal(&eig.eigenvalues.map(f64::sqrt))
        * eig.eigenvectors.transpose();
    Some((centre, root * radius, radius))
}

/// The geometric refinement: the LM on every reading's distance from the sphere of `radius`
/// (the algebraic fit weighs readings by the quadric's value, which partial coverage and noise
/// turn into a bias of the centre).
fn refine_geometric(
    readings: &[Vector3<f64>],
    centre: Vector3<f64>,
    w: Matrix3<f64>,
    radius: f64,
) -> Result<(Vector3<f64>, Matrix3<f64>)> {
    fn unpack(x: &[f64]) -> (Vector3<f64>, Matrix3<f64>) {
        (
            Vector3::new(x[0], x[1], x[2]),
            Matrix3::new(x[3], x[6], x[7], x[6], x[4], x[8], x[7], x[8], x[5]),
        )
    }
    let problem = NumericProblem {
        parameters: 9,
        residuals: readings.len(),
        per_observation: 1,
        step: 1e-7,
        f: |x: &[f64], r: &mut [f64]| {
            let (c, w) = unpack(x);
            for (ri, m) in r.iter_mut().zip(readings) {
                *ri = (w * (m - c)).norm() - radius;
            }
        },
    };
    let x0 = [
        centre.x,
        centre.y,
        centre.z,
        w[(0, 0)],
        w[(1, 1)],
        w[(2, 2)],
        w[(0, 1)],
        w[(0, 2)],
        w[(1, 2)],
    ];
    let mut options = LmOptions::new(9);
    options.max_iterations = 50;
    let rep = levenberg_marquardt(&problem, &x0, &options)?;
    Ok(unpack(&rep.x))
}

/// Fits the hard- and soft-iron calibration to the magnetometer readings of `log`, refitting
/// once without readings more than 5 % off the first fit's sphere (a passing disturbance).
/// Refuses readings whose directions do not cover the sphere.
pub fn fit_magnetometer(log: &ImuLog) -> Result<MagnetometerFit> {
    let readings = thinned(log);
    if readings.len() < 50 {
        return Err(Error::solve(format!(
            "{} distinct magnetometer readings: at least 50 are needed (turn the scanner through every direction)",
            readings.len()
        )));
    }
    let scale = readings.iter().map(|r| r.norm()).sum::<f64>() / readings.len() as f64;
    if !(scale > 0.0) {
        return Err(Error::solve("the magnetometer reads zero"));
    }
    let scaled: Vec<Vector3<f64>> = readings.iter().map(|r| r / scale).collect();
    let ellipsoid = |points: &[Vector3<f64>]| {
        let (a, g) = fit_quadric(points)
            .ok_or_else(|| Error::solve("no quadric fits the magnetometer's readings"))?;
        from_quadric(&a, &g).ok_or_else(|| {
            Error::solve("the magnetometer's readings do not lie on an ellipsoid: turn the scanner through every direction, away from metal")
        })
    };
    let near = |(centre, w, radius): (Vector3<f64>, Matrix3<f64>, f64)| -> Vec<Vector3<f64>> {
        scaled
            .iter()
            .filter(|r| ((w * (*r - centre)).norm() / radius - 1.0).abs() < 0.05)
            .copied()
            .collect()
    };
    let first = ellipsoid(&scaled)?;
    let (centre, w, radius) = ellipsoid(&near(first))?;
    let used = near((centre, w, radius));
    let (centre, w) = refine_geometric(&used, centre, w, radius)?;
    let coverage = super::coverage(used.iter().map(|r| w * (r - centre)));
    if coverage < MIN_COVERAGE {
        return Err(Error::solve(format!(
            "the magnetometer's readings cover too few directions (coverage {coverage:.3}, at least {MIN_COVERAGE}): turn the scanner through every direction"
        )));
    }
    let calibration = MagnetometerCalibration {
        hard_iron_ut: (centre * scale).into(),
        soft_iron_row_major: std::array::from_fn(|k| w[(k / 3, k % 3)]),
    };
    let field_ut = radius * scale;
    let residual_ut = (used
        .iter()
        .map(|r| ((w * (r - centre)).norm() * scale - field_ut).powi(2))
        .sum::<f64>()
        / used.len() as f64)
        .sqrt();
    Ok(MagnetometerFit {
        calibration,
        field_ut,
        residual_ut,
        used: used.len(),
        coverage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::ImuSample;

    fn log_of(readings: impl Iterator<Item = Vector3<f64>>) -> ImuLog {
        ImuLog {
            samples: readings
                .enumerate()
                .map(|(k, m)| ImuSample {
                    t_s: k as f64 * 0.01,
                    gyro_rad_s: [0.0; 3],
                    acc: [0.0, 0.0, 1.0],
                    mag_ut: m.into(),
                })
                .collect(),
            gravity: 1.0,
        }
    }

    #[test]
    fn an_ellipsoid_is_mapped_back_onto_the_sphere() {
        let soft = Matrix3::new(1.08, 0.03, -0.02, 0.03, 0.95, 0.04, -0.02, 0.04, 1.01);
        let hard = Vector3::new(12.0, -7.0, 20.0);
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let n = 400;
        let log = log_of((0..n).map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let u = Vector3::new(
                r * (golden * k as f64).cos(),
                r * (golden * k as f64).sin(),
                z,
            );
            soft * (u * 48.0) + hard
        }));
        let fit = fit_magnetometer(&log).unwrap();
        let c = fit.calibration;
        assert!(
            (Vector3::from(c.hard_iron_ut) - hard).norm() < 1e-6,
            "{c:?}"
        );
        // The correction undoes the (symmetric) soft iron up to the field's scale.
        let undone = c.matrix() * soft * (48.0 / fit.field_ut);
        assert!((undone - Matrix3::identity()).norm() < 1e-6, "{undone}");
        assert!(fit.residual_ut < 1e-6 && fit.coverage > 0.3);
    }

    #[test]
    fn readings_in_one_plane_are_refused() {
        let log = log_of((0..200).map(|k| {
            let a = k as f64 * 0.1;
            Vector3::new(40.0 * a.cos(), 40.0 * a.sin(), 5.0)
        }));
        assert!(fit_magnetometer(&log).is_err());
    }
}
