//! The robot's drive (Arch3D §5: "two step motors that, through two worm gears, move two rods
//! acting in directions mutually parallel on the first bar"): each motor turns a lead screw
//! through a worm gear, and the screw moves its rod `mm_per_step` a step. The rods push the
//! crank at `lever_mm` from its pivot, `spacing_mm` apart across the roll axis: their common
//! travel turns the crank, (s₁ + s₂)/2 = lever · sin(θ − θ_home); their difference rolls the
//! frame, s₁ − s₂ = spacing · sin φ. Two encoders read θ and φ.

use serde::{Deserialize, Serialize};

/// The drive's dimensions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Drive {
    /// Rod travel per motor step: screw lead / (worm ratio × steps per motor turn) (mm).
    pub mm_per_step: f64,
    /// Distance from the crank's pivot to where the rods push it (mm).
    pub lever_mm: f64,
    /// Distance between the two rods across the roll axis (mm).
    pub spacing_mm: f64,
    /// Crank angle with both rods at zero travel (degrees in the file, radians here).
    pub crank_home_rad: f64,
    /// Encoder counts per turn, both encoders.
    pub encoder_counts_per_turn: u32,
    /// The slider stage's travel per motor step, x and y (mm).
    pub stage_mm_per_step: [f64; 2],
    /// The crank and roll angles at encoder count zero (rad; the robot calibration finds the
    /// crank's, the roll's is the mounting's roll and stays at zero).
    pub encoder_zero_rad: [f64; 2],
}

/// Why joint angles have no motor steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveFault {
    /// The rods cannot reach: common travel beyond the lever, or difference beyond the spacing.
    BeyondRods,
}

impl Drive {
    /// The rods' travels (mm) for crank θ and roll φ.
    pub fn rod_travel(&self, crank_rad: f64, roll_rad: f64) -> [f64; 2] {
        let common = self.lever_mm * (crank_rad - self.crank_home_rad).sin();
        let difference = self.spacing_mm * roll_rad.sin();
        [common + 0.5 * difference, common - 0.5 * difference]
    }

    /// Crank θ and roll φ for the rods' travels (mm).
    pub fn joint_angles(&self, travel_mm: [f64; 2]) -> Result<(f64, f64), DriveFault> {
        let common = 0.5 * (travel_mm[0] + travel_mm[1]) / self.lever_mm;
        let difference = (travel_mm[0] - travel_mm[1]) / self.spacing_mm;
        if common.abs() > 1.0 || difference.abs() > 1.0 {
            return Err(DriveFault::BeyondRods);
        }
        Ok((self.crank_home_rad + common.asin(), difference.asin()))
    }

    /// The nearest motor steps to crank θ and roll φ.
    pub fn steps(&self, crank_rad: f64, roll_rad: f64) -> [i64; 2] {
        self.rod_travel(crank_rad, roll_rad)
            .map(|s| (s / self.mm_per_step).round() as i64)
    }

    /// Crank θ and roll φ at motor steps `steps`.
    pub fn angles_at(&self, steps: [i64; 2]) -> Result<(f64, f64), DriveFault> {
        self.joint_angles(steps.map(|n| n as f64 * self.mm_per_step))
    }

    /// The crank and roll encoders' nearest counts at crank θ and roll φ.
    pub fn encoder_counts(&self, crank_rad: f64, roll_rad: f64) -> [i64; 2] {
        let per_rad = f64::from(self.encoder_counts_per_turn) / std::f64::consts::TAU;
        let angles = [crank_rad, roll_rad];
        [0, 1].map(|k| ((angles[k] - self.encoder_zero_rad[k]) * per_rad).round() as i64)
    }

    /// The crank and roll angles the encoders' counts stand for (rad).
    pub fn encoder_angles(&self, counts: [i64; 2]) -> [f64; 2] {
        [0, 1].map(|k| self.encoder_zero_rad[k] + counts[k] as f64 * self.encoder_rad_per_count())
    }

    /// The nearest stage steps to a stage position (mm, x and y).
    pub fn stage_steps(&self, stage_mm: [f64; 2]) -> [i64; 2] {
        [0, 1].map(|k| (stage_mm[k] / self.stage_mm_per_step[k]).round() as i64)
    }

    /// The stage position (mm) at step counts `steps`.
    pub fn stage_mm(&self, steps: [i64; 2]) -> [f64; 2] {
        [0, 1].map(|k| steps[k] as f64 * self.stage_mm_per_step[k])
    }

    /// One encoder count (rad).
    pub fn encoder_rad_per_count(&self) -> f64 {
        std::f64::consts::TAU / f64::from(self.encoder_counts_per_turn)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 1 mm lead screw behind a 1:20 worm on a 200-step motor: 0.25 µm a step.
    pub(crate) fn drive() -> Drive {
        Drive {
            mm_per_step: 1.0 / (20.0 * 200.0),
            lever_mm: 15.0,
            spacing_mm: 24.0,
            crank_home_rad: 1.4,
            encoder_counts_per_turn: 4 * 4096,
            stage_mm_per_step: [0.0025, 0.0025],
            encoder_zero_rad: [0.01, 0.0],
        }
    }

    /// Angles to steps and back land within a step's worth of angle; steps to angles and back
    /// are exact; rods asked beyond their lever are refused; an encoder rounds to its count.
    #[test]
    fn steps_and_angles_invert() {
        let d = drive();
        for (crank, roll) in [(0.9, -0.4), (1.4, 0.0), (2.3, 0.45)] {
            let steps = d.steps(crank, roll);
            let (c, r) = d.angles_at(steps).expect("within the rods");
            // A step is 0.25 µm at a 15 mm lever (cos ≥ 0.5 here): under 4e-5 rad.
            assert!(
                (c - crank).abs() < 4e-5 && (r - roll).abs() < 4e-5,
                "{c} {r}"
            );
            assert_eq!(d.steps(c, r), steps);
        }
        assert_eq!(d.joint_angles([20.0, 20.0]), Err(DriveFault::BeyondRods));
        let counts = d.encoder_counts(0.5, -0.2);
        let back = d.encoder_angles(counts);
        let half_count = std::f64::consts::PI / 16384.0;
        assert!((back[0] - 0.5).abs() <= half_count && (back[1] + 0.2).abs() <= half_count);
    }
}
