//! Slider-stage kinematics: where the scanner is, in the model's frame, for a stage position in
//! motor steps, a head tilt and a plate orientation. This is the nominal model a stage
//! calibration provides (`arch3d-stage/1`); the real stage's faults (backlash, lost steps, axis
//! errors) are what registration later has to absorb.
//!
//! `T_arch_scanner = T_arch_plate · T_plate_stage · Trans(x · axis_x + y · axis_y) · Ry(tilt)
//! · T_head_scanner`, with x, y = steps × mm_per_step, `T_plate_stage` the identity for the
//! lower arch and a half turn about the arch frame's x axis for the upper one.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};

use crate::device::Plate;
use crate::error::Result;
use crate::fsutil;
use crate::json_fields::{self, Fields};

/// The format tag of a stage calibration.
pub const STAGE_FORMAT: &str = "arch3d-stage/1";

/// A stage calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct StageCalibration {
    /// Carriage travel per motor step of the x and the y axis, mm.
    pub mm_per_step: [f64; 2],
    /// Direction of the x axis's travel in the stage frame (unit).
    pub axis_x: Vector3<f64>,
    /// Direction of the y axis's travel in the stage frame (unit).
    pub axis_y: Vector3<f64>,
    /// `T_arch_stage` for the lower arch: the stage frame at steps (0, 0), zero tilt.
    pub t_arch_stage: Isometry3<f64>,
    /// `T_head_scanner`: the scanner (first camera) in the optical head's frame, whose origin
    /// is on the tilt axis.
    pub t_head_scanner: Isometry3<f64>,
}

impl StageCalibration {
    /// `T_arch_stage` with the plate turned as `plate` says.
    pub fn t_arch_plate_stage(&self, plate: Plate) -> Isometry3<f64> {
        match plate {
            Plate::Lower => self.t_arch_stage,
            Plate::Upper => {
                Isometry3::rotation(Vector3::x() * std::f64::consts::PI) * self.t_arch_stage
            }
        }
    }

    /// `T_stage_head` at `steps` and `tilt_rad` on these axes.
    pub fn t_stage_head(&self, steps: [i64; 2], tilt_rad: f64) -> Isometry3<f64> {
        let travel = self.axis_x * (steps[0] as f64 * self.mm_per_step[0])
            + self.axis_y * (steps[1] as f64 * self.mm_per_step[1]);
        Isometry3::from_parts(
            Translation3::from(travel),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt_rad),
        )
    }

    /// `T_arch_scanner` for a view at `steps`, `tilt_rad` and `plate`.
    pub fn t_arch_scanner(&self, steps: [i64; 2], tilt_rad: f64, plate: Plate) -> Isometry3<f64> {
        self.t_arch_plate_stage(plate) * self.t_stage_head(steps, tilt_rad) * self.t_head_scanner
    }

    /// Stage steps that bring the head's origin closest to `head_in_arch` (a point in the arch
    /// frame), at zero tilt.
    pub fn steps_for(&self, head_in_arch: &nalgebra::Point3<f64>, plate: Plate) -> [i64; 2] {
        let p = self.t_arch_plate_stage(plate).inverse() * head_in_arch;
        // Least squares on the two (possibly non-orthogonal) axes.
        let a = nalgebra::Matrix3x2::from_columns(&[self.axis_x, self.axis_y]);
        let xy = (a.transpose() * a)
            .try_inverse()
            .map(|inv| inv * a.transpose() * p.coords)
            .unwrap_or_default();
        [
            (xy.x / self.mm_per_step[0]).round() as i64,
            (xy.y / self.mm_per_step[1]).round() as i64,
        ]
    }

    /// The calibration as `arch3d-stage/1` JSON.
    pub fn to_json(&self) -> Value {
        json!({
            "format": STAGE_FORMAT,
            "mm_per_step": self.mm_per_step,
            "axis_x": [self.axis_x.x, self.axis_x.y, self.axis_x.z],
            "axis_y": [self.axis_y.x, self.axis_y.y, self.axis_y.z],
            "T_arch_stage": pose_json(&self.t_arch_stage),
            "T_head_scanner": pose_json(&self.t_head_scanner),
        })
    }

    /// Writes the calibration atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        fsutil::write_json(path, &self.to_json())
    }

    /// Reads an `arch3d-stage/1` file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::DESCRIPTION_BYTES)?;
        let doc = json_fields::parse(path, &text)?;
        let root = Fields::root(path, &doc)?;
        root.expect_format(STAGE_FORMAT)?;
        // One number (both axes alike, as nominal files have it) or one per axis.
        let mm_per_step = match root.f64("mm_per_step") {
            Ok(both) => [both, both],
            Err(_) => root.f64_array::<2>("mm_per_step")?,
        };
        if !mm_per_step.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return Err(root.error("mm_per_step", "must be positive"));
        }
        let unit = |key: &str| -> Result<Vector3<f64>> {
            let v = Vector3::from(root.f64_array::<3>(key)?);
            if !((v.norm() - 1.0).abs() < 1e-6) {
                return Err(root.error(key, "must be a unit vector"));
            }
            Ok(v)
        };
        Ok(Self {
            mm_per_step,
            axis_x: unit("axis_x")?,
            axis_y: unit("axis_y")?,
            t_arch_stage: read_pose(&root, "T_arch_stage")?,
            t_head_scanner: read_pose(&root, "T_head_scanner")?,
        })
    }
}

/// A pose as `{"rotation_row_major": [9 numbers], "translation": [3 numbers]}` (mm): the
/// layout of [`crate::formats::PoseRowMajor`].
pub fn pose_json(t: &Isometry3<f64>) -> Value {
    // Plain numbers serialise without error (a non-finite one becomes null, as json! made it).
    serde_json::to_value(crate::formats::PoseRowMajor::of(t)).unwrap_or(Value::Null)
}

/// Reads the pose `key` of `f` written by [`pose_json`].
pub fn read_pose(f: &Fields, key: &str) -> Result<Isometry3<f64>> {
    let at = f.name(key);
    let p = f.object(key, &at)?;
    let r = p.f64_array::<9>("rotation_row_major")?;
    let t = p.f64_array::<3>("translation")?;
    crate::rig::isometry_from(Matrix3::from_row_slice(&r), Vector3::from(t))
        .map_err(|m| p.error("rotation_row_major", m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn round_trips_and_inverts_its_kinematics() {
        let cal = StageCalibration {
            mm_per_step: [0.005, 0.005],
            axis_x: Vector3::x(),
            axis_y: Vector3::y(),
            t_arch_stage: Isometry3::new(Vector3::new(0.0, 0.0, 48.0), Vector3::x() * 3.0),
            t_head_scanner: Isometry3::new(Vector3::new(-22.0, 0.0, 0.0), Vector3::y() * 0.4),
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stage.json");
        cal.save(&p).unwrap();
        let back = StageCalibration::load(&p).unwrap();
        assert!(
            (back.t_arch_stage.translation.vector - cal.t_arch_stage.translation.vector).norm()
                < 1e-12
        );
        for plate in [Plate::Lower, Plate::Upper] {
            let target = Point3::new(12.0, 30.0, -2.0);
            let steps = cal.steps_for(&target, plate);
            let at = cal.t_stage_head(steps, 0.0) * Point3::origin();
            let want = cal.t_arch_plate_stage(plate).inverse() * target;
            // Within half a step of the wanted point in the stage plane.
            let off = at - want;
            assert!(off.x.abs() <= 0.0026 && off.y.abs() <= 0.0026, "{off:?}");
        }
        std::fs::write(&p, r#"{"format": "arch3d-stage/1", "mm_per_step": -1}"#).unwrap();
        let e = StageCalibration::load(&p).unwrap_err().to_string();
        assert!(e.contains("stage.json") && e.contains("mm_per_step"), "{e}");
    }
}
