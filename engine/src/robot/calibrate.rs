//! Robot calibration: the linkage's bars, the drill axis on the rocker, the robot's mounting
//! and the crank encoder's zero, identified from drill-tip positions the scanner measured at
//! several joint settings, by the Clarabel-based Levenberg–Marquardt the camera calibration
//! uses. Two parameters are held: the ground bar (the four-bar's angles are the same for every
//! scale of its bars, and the mounting's translation takes up where D sits, so one length must
//! be given: the frame's, the one machined between two bores) and the roll encoder's zero (the
//! same thing as the mounting's rotation about the roll axis).

use nalgebra::{DMatrix, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::kinematics::Robot;
use crate::formats::Versioned;
use crate::solve::{levenberg_marquardt, numeric_jacobian, LeastSquares, LmOptions, Loss};
use crate::{Error, Result};

/// The drill tip the scanner saw at one joint setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TipObservation {
    /// The stage's step counters (x, y).
    pub stage_steps: [i64; 2],
    /// The crank and roll encoders' counts.
    pub encoder_counts: [i64; 2],
    /// The slide's reading (mm along the drill axis).
    pub slide_mm: f64,
    /// The tip's centre as the scanner measured it, arch frame (mm).
    pub tip_arch_mm: [f64; 3],
}

/// `arch3d-tip-observations/1`: what `arch3d robot calibrate` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TipObservationsFile {
    /// `arch3d-tip-observations/1`.
    pub format: String,
    /// The measurements.
    pub observations: Vec<TipObservation>,
}

impl Versioned for TipObservationsFile {
    const FORMAT: &'static str = "arch3d-tip-observations/1";
}

/// The names of the calibration's parameters, in its vector's order.
pub const PARAMETERS: [&str; 15] = [
    "four_bar.ground_mm",
    "four_bar.crank_mm",
    "four_bar.coupler_mm",
    "four_bar.rocker_mm",
    "tool.along_mm",
    "tool.offset_mm",
    "tool.angle_rad",
    "mount.rotation_x_rad",
    "mount.rotation_y_rad",
    "mount.rotation_z_rad",
    "mount.x_mm",
    "mount.y_mm",
    "mount.z_mm",
    "encoder_zero.crank_rad",
    "encoder_zero.roll_rad",
];

/// Indices of the parameters held at their nominal values (see the module's notes).
const HELD: [usize; 2] = [0, 14];

/// One identified parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibratedParameter {
    /// Which (see [`PARAMETERS`]).
    pub name: String,
    /// Its value in the starting description.
    pub nominal: f64,
    /// Its identified value.
    pub value: f64,
    /// Its standard deviation (0 when held).
    pub std_dev: f64,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
pub struct RobotCalibration {
    /// The robot with the identified parameters.
    pub robot: Robot,
    /// RMS distance between measured and predicted tips with the starting description (mm).
    pub rms_before_mm: f64,
    /// The same after calibration (mm).
    pub rms_after_mm: f64,
    /// Largest distance after calibration (mm).
    pub max_after_mm: f64,
    /// Every parameter, nominal and identified.
    pub parameters: Vec<CalibratedParameter>,
}

/// The parameter vector of `robot`, about the mounting rotation `base` (the rotation entries
/// are a rotation vector applied after it).
fn parameters_of(robot: &Robot, base: &UnitQuaternion<f64>) -> Vec<f64> {
    let f = &robot.four_bar;
    let t = &robot.tool;
    let m = &robot.t_arch_robot_home;
    let w = (base.inverse() * m.rotation).scaled_axis();
    let p = m.translation.vector;
    vec![
        f.ground_mm,
        f.crank_mm,
        f.coupler_mm,
        f.rocker_mm,
        t.along_mm,
        t.offset_mm,
        t.angle_rad,
        w.x,
        w.y,
        w.z,
        p.x,
        p.y,
        p.z,
        robot.drive.encoder_zero_rad[0],
        robot.drive.encoder_zero_rad[1],
    ]
}

/// `nominal` with the parameters `x`.
fn robot_with(nominal: &Robot, base: &UnitQuaternion<f64>, x: &[f64]) -> Robot {
    let mut r = *nominal;
    r.four_bar.ground_mm = x[0];
    r.four_bar.crank_mm = x[1];
    r.four_bar.coupler_mm = x[2];
    r.four_bar.rocker_mm = x[3];
    r.tool.along_mm = x[4];
    r.tool.offset_mm = x[5];
    r.tool.angle_rad = x[6];
    r.t_arch_robot_home = Isometry3::from_parts(
        Translation3::new(x[10], x[11], x[12]),
        base * UnitQuaternion::from_scaled_axis(Vector3::new(x[7], x[8], x[9])),
    );
    r.drive.encoder_zero_rad = [x[13], x[14]];
    r
}

/// Where `robot` puts the tip of observation `o` (arch frame), if its linkage closes there.
pub fn predicted_tip(robot: &Robot, o: &TipObservation) -> Option<Point3<f64>> {
    let joints = robot.joints_at(o.stage_steps, o.encoder_counts);
    let axis = robot.forward(&joints).ok()?;
    Some(axis.point + axis.direction.into_inner() * o.slide_mm)
}

/// A tip the linkage cannot reach costs this residual (mm) per axis, so the solver turns away.
const UNREACHED_MM: f64 = 1e3;
/// Central-difference step of the numerical Jacobian (mm or rad: the parameters are near 1–50
/// in those units, and the model is smooth to far below this).
const JACOBIAN_STEP: f64 = 1e-6;

struct TipProblem<'a> {
    nominal: &'a Robot,
    base: UnitQuaternion<f64>,
    observations: &'a [TipObservation],
}

impl TipProblem<'_> {
    fn residuals(&self, x: &[f64], r: &mut [f64]) {
        let robot = robot_with(self.nominal, &self.base, x);
        for (o, out) in self.observations.iter().zip(r.chunks_mut(3)) {
            match predicted_tip(&robot, o) {
                Some(p) => {
                    for k in 0..3 {
                        out[k] = p[k] - o.tip_arch_mm[k];
                    }
                }
                None => out.fill(UNREACHED_MM),
            }
        }
    }
}

impl LeastSquares for TipProblem<'_> {
    fn parameter_count(&self) -> usize {
        PARAMETERS.len()
    }
    fn residual_count(&self) -> usize {
        3 * self.observations.len()
    }
    fn residuals_per_observation(&self) -> usize {
        3
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        self.residuals(x, r);
        numeric_jacobian(&|x, r| self.residuals(x, r), x, JACOBIAN_STEP, jac);
    }
}

fn rms_and_max(r: &[f64]) -> (f64, f64) {
    let norms: Vec<f64> = r
        .chunks(3)
        .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
        .collect();
    let rms = (norms.iter().map(|n| n * n).sum::<f64>() / norms.len().max(1) as f64).sqrt();
    (rms, norms.iter().copied().fold(0.0, f64::max))
}

/// The least number of observations: 13 free parameters need 13 residual triples to be
/// overdetermined by a factor of three, and a spread of settings besides.
pub const MIN_OBSERVATIONS: usize = 13;

/// Identifies `nominal`'s bars, tool, mounting and crank encoder zero from `observations`
/// (Huber loss at 0.1 mm, ten times a tip's measurement noise, so one bad sphere fit does not
/// pull the rest). Fails with too few observations or when the solver cannot converge.
pub fn calibrate(nominal: &Robot, observations: &[TipObservation]) -> Result<RobotCalibration> {
    if observations.len() < MIN_OBSERVATIONS {
        return Err(Error::Usage(format!(
            "robot calibration needs at least {MIN_OBSERVATIONS} tip observations, got {}",
            observations.len()
        )));
    }
    let base = nominal.t_arch_robot_home.rotation;
    let problem = TipProblem {
        nominal,
        base,
        observations,
    };
    let x0 = parameters_of(nominal, &base);
    let mut before = vec![0.0; problem.residual_count()];
    problem.residuals(&x0, &mut before);
    let mut options = LmOptions::new(x0.len());
    for &i in &HELD {
        options.bounds[i] = (x0[i], x0[i]);
    }
    // Bars and offsets move by at most 2 mm a step and angles by 0.05 rad: the linkage stays
    // on its branch while the model is far off.
    for (i, b) in options.step_bound.iter_mut().enumerate() {
        *b = if PARAMETERS[i].ends_with("_rad") {
            0.05
        } else {
            2.0
        };
    }
    options.loss = Loss::Huber { delta: 0.1 };
    options.relative_tolerance = 1e-12;
    let report = levenberg_marquardt(&problem, &x0, &options)?;
    let robot = robot_with(nominal, &base, &report.x);
    let (rms_before_mm, _) = rms_and_max(&before);
    let (rms_after_mm, max_after_mm) = rms_and_max(&report.residuals);
    if report.residuals.iter().any(|r| r.abs() >= UNREACHED_MM) {
        return Err(Error::solve(
            "robot calibration: an observed setting cannot close the calibrated linkage",
        ));
    }
    let parameters = PARAMETERS
        .iter()
        .enumerate()
        .map(|(i, name)| CalibratedParameter {
            name: (*name).into(),
            nominal: x0[i],
            value: report.x[i],
            std_dev: report.std_dev[i],
        })
        .collect();
    Ok(RobotCalibration {
        robot,
        rms_before_mm,
        rms_after_mm,
        max_after_mm,
        parameters,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::tests::robot;

    /// A robot whose bars, tool, mounting and crank zero are off from the nominal by a few
    /// tenths, measured at 5 × 5 settings and two slide positions with no noise, is found
    /// again: each parameter to 1e-6 (the LM converges to the exact optimum when the data are
    /// exact) and the tips to 1e-6 mm.
    #[test]
    fn exact_tips_give_back_the_true_robot() {
        let nominal = robot();
        let base = nominal.t_arch_robot_home.rotation;
        let mut truth_x = parameters_of(&nominal, &base);
        let offsets = [
            0.0, 0.2, -0.3, 0.25, 0.4, -0.2, 0.01, 0.004, -0.006, 0.003, 0.5, -0.4, 0.3, 0.008, 0.0,
        ];
        for (x, d) in truth_x.iter_mut().zip(offsets) {
            *x += d;
        }
        let truth = robot_with(&nominal, &base, &truth_x);
        let mut observations = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                let crank = 0.7 + 1.7 * i as f64 / 4.0;
                let roll = -0.45 + 0.9 * j as f64 / 4.0;
                let counts = truth.drive.encoder_counts(crank, roll);
                let stage_steps = [(i as i64 - 2) * 2000, (j as i64 - 2) * 1500];
                for slide_mm in [0.0, 25.0] {
                    let mut o = TipObservation {
                        stage_steps,
                        encoder_counts: counts,
                        slide_mm,
                        tip_arch_mm: [0.0; 3],
                    };
                    let Some(tip) = predicted_tip(&truth, &o) else {
                        continue;
                    };
                    o.tip_arch_mm = tip.coords.into();
                    observations.push(o);
                }
            }
        }
        assert!(observations.len() > 40);
        let cal = calibrate(&nominal, &observations).expect("calibrate");
        assert!(cal.rms_before_mm > 0.3, "{}", cal.rms_before_mm);
        assert!(cal.rms_after_mm < 1e-6, "{}", cal.rms_after_mm);
        let found = parameters_of(&cal.robot, &base);
        for (i, (a, b)) in found.iter().zip(&truth_x).enumerate() {
            assert!((a - b).abs() < 1e-6, "{}: {a} vs {b}", PARAMETERS[i]);
        }
    }

    /// Too few observations are refused before any solving.
    #[test]
    fn too_few_observations_are_refused() {
        let e = calibrate(&robot(), &[]).expect_err("refused");
        assert!(e.to_string().contains("at least 13"), "{e}");
    }
}
