//! The simulated slider stage: open-loop step motors whose step counters are what the stage
//! reports, while the carriage itself suffers backlash, now and then a lost step, and axes that
//! are not quite where the calibration says. The true carriage pose is kept as ground truth.

use arch3d_engine::device::{Plate, Stage, StageStatus};
use arch3d_engine::stage::StageCalibration;
use arch3d_engine::Result;
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use super::rng::Rng;

/// The stage's mechanical faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StageFaults {
    /// Dead band of each lead screw, mm: after a reversal the carriage lags by this much.
    pub backlash_mm: f64,
    /// Chance that any one step of a move is lost (the counter still counts it).
    pub lost_step_rate: f64,
    /// Rotation of both axes about the stage's z axis from where the calibration puts them,
    /// radians.
    pub yaw_rad: f64,
    /// Squareness error: the y axis's further rotation about z, radians.
    pub squareness_rad: f64,
    /// Out-of-plane pitch of the y axis, radians.
    pub pitch_rad: f64,
    /// Relative error of each lead screw's pitch: the carriage travels `(1 + e)` times what
    /// the calibration's mm per step says.
    pub scale_error: [f64; 2],
    /// How the optical head sits on the carriage against the drawing: a rotation vector
    /// (radians) and a translation (mm) in the head's frame, `T_carriage_head`.
    pub mount_error: [f64; 6],
}

impl Default for StageFaults {
    fn default() -> Self {
        Self {
            backlash_mm: 0.02,
            lost_step_rate: 2e-4,
            yaw_rad: 0.15f64.to_radians(),
            squareness_rad: 0.1f64.to_radians(),
            pitch_rad: 0.05f64.to_radians(),
            scale_error: [3e-4, -2e-4],
            mount_error: [
                0.04f64.to_radians(),
                -0.03f64.to_radians(),
                0.05f64.to_radians(),
                0.03,
                -0.02,
                0.04,
            ],
        }
    }
}

impl StageFaults {
    /// A perfect stage.
    pub fn none() -> Self {
        Self {
            backlash_mm: 0.0,
            lost_step_rate: 0.0,
            yaw_rad: 0.0,
            squareness_rad: 0.0,
            pitch_rad: 0.0,
            scale_error: [0.0; 2],
            mount_error: [0.0; 6],
        }
    }
}

/// The simulated stage.
pub struct SimStage {
    calibration: StageCalibration,
    faults: StageFaults,
    rng: Rng,
    /// Step counters (what the controller reports).
    counter: [i64; 2],
    /// Steps lost so far per axis (signed: in the direction of the move that lost them).
    lost: [i64; 2],
    /// Carriage position along each true axis, mm.
    carriage_mm: [f64; 2],
    tilt_rad: f64,
    plate: Plate,
}

impl SimStage {
    /// A stage at steps (0, 0) whose calibration is `calibration`.
    pub fn new(calibration: StageCalibration, faults: StageFaults, seed: u64) -> Self {
        Self {
            calibration,
            faults,
            rng: Rng::stream(seed, &[0x57A6E]),
            counter: [0, 0],
            lost: [0, 0],
            carriage_mm: [0.0, 0.0],
            tilt_rad: 0.0,
            plate: Plate::Lower,
        }
    }

    /// The true `T_arch_head`, faults included.
    pub fn true_t_arch_head(&self) -> Isometry3<f64> {
        let (ax, ay) = self.true_axes();
        let travel = ax * self.carriage_mm[0] + ay * self.carriage_mm[1];
        let t_stage_head = Isometry3::from_parts(
            travel.into(),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.tilt_rad),
        );
        self.calibration.t_arch_plate_stage(self.plate) * t_stage_head * self.mount()
    }

    /// The true directions of the x and y axes' travel in the stage frame (unit).
    pub fn true_axes(&self) -> (Vector3<f64>, Vector3<f64>) {
        let c = &self.calibration;
        let yaw =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.faults.yaw_rad);
        let ax = yaw * c.axis_x;
        let square = nalgebra::UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            self.faults.squareness_rad,
        );
        let pitch = nalgebra::UnitQuaternion::from_axis_angle(&ax_unit(&ax), self.faults.pitch_rad);
        (ax, pitch * square * yaw * c.axis_y)
    }

    /// The true stage as a calibration would ideally find it for positions reached from below
    /// on both axes (as [`arch3d_engine::device::StageMotion`] reaches them): the faulted axes,
    /// the true screw pitches, and the head's true place on the carriage with the backlash lag
    /// of such an approach (half the dead band along each axis) folded in, at the current tilt.
    /// Lost steps are not in it (they depend on the moves).
    pub fn true_calibration(&self) -> StageCalibration {
        let (axis_x, axis_y) = self.true_axes();
        let c = &self.calibration;
        let lag = -(axis_x + axis_y) * (self.faults.backlash_mm / 2.0);
        let tilt = Isometry3::rotation(Vector3::y() * self.tilt_rad);
        StageCalibration {
            mm_per_step: [0, 1].map(|a| c.mm_per_step[a] * (1.0 + self.faults.scale_error[a])),
            axis_x,
            axis_y,
            t_arch_stage: c.t_arch_stage,
            t_head_scanner: tilt.inverse()
                * Isometry3::translation(lag.x, lag.y, lag.z)
                * tilt
                * self.mount()
                * c.t_head_scanner,
        }
    }

    /// `T_carriage_head`: the head's mounting error.
    fn mount(&self) -> Isometry3<f64> {
        let m = &self.faults.mount_error;
        Isometry3::new(
            Vector3::new(m[3], m[4], m[5]),
            Vector3::new(m[0], m[1], m[2]),
        )
    }

    fn move_axis(&mut self, axis: usize, target: i64) {
        let delta = target - self.counter[axis];
        if delta == 0 {
            return;
        }
        let lost = self
            .rng
            .poisson(delta.unsigned_abs() as f64 * self.faults.lost_step_rate)
            as i64;
        self.lost[axis] += lost * delta.signum();
        self.counter[axis] = target;
        // The nut follows the screw outside a dead band of `backlash_mm`.
        let screw = (self.counter[axis] - self.lost[axis]) as f64
            * self.calibration.mm_per_step[axis]
            * (1.0 + self.faults.scale_error[axis]);
        let half = self.faults.backlash_mm / 2.0;
        let c = &mut self.carriage_mm[axis];
        if screw > *c + half {
            *c = screw - half;
        } else if screw < *c - half {
            *c = screw + half;
        }
    }
}

fn ax_unit(v: &Vector3<f64>) -> nalgebra::Unit<Vector3<f64>> {
    nalgebra::Unit::new_normalize(*v)
}

impl Stage for SimStage {
    fn start_move(&mut self, target_steps: [i64; 2]) -> Result<()> {
        self.move_axis(0, target_steps[0]);
        self.move_axis(1, target_steps[1]);
        Ok(())
    }

    fn status(&mut self) -> Result<StageStatus> {
        Ok(StageStatus {
            steps: self.counter,
            moving: false,
        })
    }

    fn set_tilt(&mut self, tilt_rad: f64) -> Result<()> {
        self.tilt_rad = tilt_rad;
        Ok(())
    }

    fn set_plate(&mut self, plate: Plate) -> Result<()> {
        self.plate = plate;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calibration() -> StageCalibration {
        StageCalibration {
            mm_per_step: [0.005, 0.005],
            axis_x: Vector3::x(),
            axis_y: Vector3::y(),
            t_arch_stage: Isometry3::identity(),
            t_head_scanner: Isometry3::identity(),
        }
    }

    #[test]
    fn backlash_lags_after_a_reversal_and_counters_hide_lost_steps() {
        let faults = StageFaults {
            backlash_mm: 0.02,
            ..StageFaults::none()
        };
        let mut s = SimStage::new(calibration(), faults, 1);
        s.start_move([2000, 0]).unwrap();
        let x1 = s.true_t_arch_head().translation.x;
        assert!((x1 - (10.0 - 0.01)).abs() < 1e-12, "{x1}");
        s.start_move([1000, 0]).unwrap();
        let x2 = s.true_t_arch_head().translation.x;
        assert!((x2 - (5.0 + 0.01)).abs() < 1e-12, "{x2}");
        let lossy = StageFaults {
            lost_step_rate: 0.01,
            ..StageFaults::none()
        };
        let mut s = SimStage::new(calibration(), lossy, 2);
        s.start_move([10_000, 0]).unwrap();
        assert_eq!(s.status().unwrap().steps, [10_000, 0]);
        let short = 50.0 - s.true_t_arch_head().translation.x;
        // About 100 of 10,000 steps lost (Poisson: ±30 at 3σ), 5 µm each.
        assert!((0.35..0.65).contains(&short), "{short}");
    }
}
