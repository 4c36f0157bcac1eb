//! Pose optimisation: the stage's x, y and the crank and roll that bring the drill axis onto a
//! planned axis, as a sequence of Clarabel QPs (the bounded Levenberg–Marquardt of
//! `solve::lm`) with exact bounds — the stage's travel and the joints' ranges — and a bound on
//! each step (the joints' rates: how far one iteration may move them). The residuals are the
//! planned entry's and apex's offsets from the robot's axis, so when the axis cannot be reached
//! the optimum is the nearest reachable one in their least-squares sense, and its remaining
//! entry, apex and angle deviations are reported.

use nalgebra::{DMatrix, Point3, Unit, Vector3};

use super::kinematics::{Axis, Joints, Robot};
use crate::solve::{levenberg_marquardt, numeric_jacobian, LeastSquares, LmOptions};
use crate::{Error, Result};

/// The most one QP step may move each joint: 2 mm of stage, 0.05 rad of crank or roll (so the
/// linearisation holds across a step, and a trajectory through the steps respects the rates).
pub const STEP_BOUND: [f64; 4] = [2.0, 2.0, 0.05, 0.05];

/// An axis is reached when the entry and apex lie within this of it (mm): far under a motor
/// step's effect, so what remains is the encoders' and the calibration's.
pub const REACHED_MM: f64 = 1e-6;

/// What the optimiser found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSolution {
    /// The joints.
    pub joints: Joints,
    /// The robot's axis at them (arch frame).
    pub axis: Axis,
    /// The slide's reading with the tip at the planned entry's foot on the axis (mm).
    pub slide_entry_mm: f64,
    /// The same at the planned apex (mm).
    pub slide_apex_mm: f64,
    /// Distance of the planned entry from the axis (mm).
    pub entry_deviation_mm: f64,
    /// Distance of the planned apex from the axis (mm).
    pub apex_deviation_mm: f64,
    /// Angle between the axis and the planned one (rad).
    pub angle_deviation_rad: f64,
    /// Whether the planned axis is reached (both deviations under [`REACHED_MM`]).
    pub reached: bool,
    /// QP steps taken.
    pub iterations: usize,
}

/// A residual (mm) standing for a setting where the linkage does not close.
const UNREACHED_MM: f64 = 1e3;

struct AxisProblem<'a> {
    robot: &'a Robot,
    entry: Point3<f64>,
    apex: Point3<f64>,
}

fn joints_of(x: &[f64]) -> Joints {
    Joints {
        stage_mm: [x[0], x[1]],
        crank_rad: x[2],
        roll_rad: x[3],
    }
}

/// The offset of `p` from `axis`, perpendicular to it.
fn offset(axis: &Axis, p: &Point3<f64>) -> Vector3<f64> {
    let d = p - axis.point;
    d - axis.direction.into_inner() * d.dot(&axis.direction)
}

impl AxisProblem<'_> {
    fn residuals(&self, x: &[f64], r: &mut [f64]) {
        match self.robot.forward(&joints_of(x)) {
            Ok(axis) => {
                let (e, a) = (offset(&axis, &self.entry), offset(&axis, &self.apex));
                r[..3].copy_from_slice(e.as_slice());
                r[3..].copy_from_slice(a.as_slice());
            }
            Err(_) => r.fill(UNREACHED_MM),
        }
    }
}

impl LeastSquares for AxisProblem<'_> {
    fn parameter_count(&self) -> usize {
        4
    }
    fn residual_count(&self) -> usize {
        6
    }
    fn residuals_per_observation(&self) -> usize {
        3
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        self.residuals(x, r);
        numeric_jacobian(&|x, r| self.residuals(x, r), x, 1e-7, jac);
    }
}

/// Starting points: the closed-form inverse where it succeeds, else a 3 × 3 grid over the
/// crank's and roll's ranges with the stage at the middle of its travel.
fn starts(robot: &Robot, entry: &Point3<f64>, direction: &Unit<Vector3<f64>>) -> Vec<Joints> {
    if let Ok((joints, _)) = robot.inverse(entry, direction) {
        return vec![joints];
    }
    let l = &robot.limits;
    let mid = |r: [f64; 2], k: usize| r[0] + (r[1] - r[0]) * (0.2 + 0.3 * k as f64);
    let mut out = Vec::new();
    for i in 0..3 {
        for j in 0..3 {
            out.push(Joints {
                stage_mm: [mid(l.stage_mm[0], 1), mid(l.stage_mm[1], 1)],
                crank_rad: mid(l.crank_rad, i),
                roll_rad: mid(l.roll_rad, j),
            });
        }
    }
    out
}

/// The joints that bring `robot`'s axis onto the line from `entry` to `apex` (arch frame), or
/// as near as its ranges allow.
pub fn optimise_pose(
    robot: &Robot,
    entry: &Point3<f64>,
    apex: &Point3<f64>,
) -> Result<PoseSolution> {
    let direction = Unit::try_new(apex - entry, 1e-9)
        .ok_or_else(|| Error::Usage("the planned entry and apex coincide".into()))?;
    let problem = AxisProblem {
        robot,
        entry: *entry,
        apex: *apex,
    };
    let l = &robot.limits;
    let mut options = LmOptions::new(4);
    options.bounds = vec![
        (l.stage_mm[0][0], l.stage_mm[0][1]),
        (l.stage_mm[1][0], l.stage_mm[1][1]),
        (l.crank_rad[0], l.crank_rad[1]),
        (l.roll_rad[0], l.roll_rad[1]),
    ];
    options.step_bound = STEP_BOUND.to_vec();
    options.relative_tolerance = 1e-20;
    options.max_iterations = 100;
    let mut best: Option<(f64, crate::solve::LmReport)> = None;
    for start in starts(robot, entry, &direction) {
        let x0 = [
            start.stage_mm[0].clamp(l.stage_mm[0][0], l.stage_mm[0][1]),
            start.stage_mm[1].clamp(l.stage_mm[1][0], l.stage_mm[1][1]),
            start.crank_rad,
            start.roll_rad,
        ];
        let Ok(report) = levenberg_marquardt(&problem, &x0, &options) else {
            continue;
        };
        if best.as_ref().is_none_or(|(c, _)| report.sum_squares < *c) {
            best = Some((report.sum_squares, report));
        }
    }
    let (_, report) = best.ok_or_else(|| Error::solve("pose optimisation: no start converged"))?;
    let joints = joints_of(&report.x);
    let axis = robot
        .forward(&joints)
        .map_err(|e| Error::solve(format!("pose optimisation ended where {e}")))?;
    let entry_deviation_mm = axis.distance(entry);
    let apex_deviation_mm = axis.distance(apex);
    let along = |p: &Point3<f64>| (p - axis.point).dot(&axis.direction);
    Ok(PoseSolution {
        joints,
        axis,
        slide_entry_mm: along(entry),
        slide_apex_mm: along(apex),
        entry_deviation_mm,
        apex_deviation_mm,
        angle_deviation_rad: axis.direction.dot(&direction).clamp(-1.0, 1.0).acos(),
        reached: entry_deviation_mm.max(apex_deviation_mm) < REACHED_MM,
        iterations: report.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::kinematics::tests::robot;

    /// An axis the robot reaches is reached to 1e-6 mm with the joints found again; one 0.1
    /// rad past the roll range (no closed-form start: the QPs start from the grid) ends on the
    /// roll's bound with its remaining deviations named.
    #[test]
    fn reachable_axes_are_reached_and_unreachable_ones_come_nearest() {
        let r = robot();
        let truth = Joints {
            stage_mm: [5.0, -3.0],
            crank_rad: 1.7,
            roll_rad: 0.2,
        };
        let axis = r.forward(&truth).expect("forward");
        let entry = axis.point + axis.direction.into_inner() * 40.0;
        let apex = entry + axis.direction.into_inner() * 11.0;
        let s = optimise_pose(&r, &entry, &apex).expect("solved");
        assert!(s.reached, "{s:?}");
        assert!((s.joints.crank_rad - truth.crank_rad).abs() < 1e-8);
        assert!((s.slide_apex_mm - s.slide_entry_mm - 11.0).abs() < 1e-6);
        // Off the closed form: tilt the axis past the roll limit by 0.1 rad.
        let tilted = Joints {
            roll_rad: 0.6,
            ..truth
        };
        let mut wide = r;
        wide.limits.roll_rad = [-0.7, 0.7];
        let axis = wide.forward(&tilted).expect("forward");
        let entry = axis.point + axis.direction.into_inner() * 40.0;
        let apex = entry + axis.direction.into_inner() * 11.0;
        let s = optimise_pose(&r, &entry, &apex).expect("nearest");
        assert!(!s.reached);
        assert!((s.joints.roll_rad - 0.5).abs() < 1e-9, "{:?}", s.joints);
        // The best a 0.1 rad shortfall in roll allows: the angle deviation is close to it.
        assert!(
            s.angle_deviation_rad > 0.05 && s.angle_deviation_rad < 0.1,
            "{}",
            s.angle_deviation_rad
        );
        assert!(s.entry_deviation_mm > 0.01 && s.apex_deviation_mm > 0.01);
    }
}
