//! Where a view goes in the arch frame: a [`ViewPlacer`] gives each view's `T_arch_scanner`.

use nalgebra::Isometry3;

use crate::capture::CaptureManifest;
use crate::device::Plate;
use crate::stage::StageCalibration;
use crate::{Error, Result};

/// A view's place in the arch frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Maps the view's scanner frame into the arch frame.
    pub t_arch_scanner: Isometry3<f64>,
    /// The stage position it was placed by, motor steps per axis (when a stage placed it).
    pub stage_steps: Option<Vec<i64>>,
}

/// Places views in the arch frame.
pub trait ViewPlacer {
    /// The place of the view that `manifest` describes.
    fn place(&self, manifest: &CaptureManifest) -> Result<Placement>;
}

/// Places each view by the slider stage position its manifest records, through a stage
/// calibration (Arch3D §4.4): `T_arch_scanner = T_arch_plate_stage · T_stage_head(steps) ·
/// T_head_scanner`.
#[derive(Debug, Clone)]
pub struct StagePlacer {
    /// The stage's calibration.
    pub calibration: StageCalibration,
    /// Head tilt about the stage's x axis, radians.
    pub tilt_rad: f64,
    /// The plate the head sits on.
    pub plate: Plate,
}

impl ViewPlacer for StagePlacer {
    fn place(&self, manifest: &CaptureManifest) -> Result<Placement> {
        let steps = manifest
            .view_pose
            .as_ref()
            .and_then(|p| p.stage_steps.clone())
            .filter(|s| s.len() == 2)
            .ok_or_else(|| {
                Error::invalid(&manifest.path, "view_pose.stage_steps", "two axes expected")
            })?;
        Ok(Placement {
            t_arch_scanner: self.calibration.t_arch_scanner(
                [steps[0], steps[1]],
                self.tilt_rad,
                self.plate,
            ),
            stage_steps: Some(steps),
        })
    }
}

/// Places each view where its manifest's `view_pose.T_arch_scanner` says (what the capture loop
/// recorded through the stage calibration it had).
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordedPlacer;

impl ViewPlacer for RecordedPlacer {
    fn place(&self, manifest: &CaptureManifest) -> Result<Placement> {
        let pose = manifest.view_pose.as_ref();
        let t_arch_scanner = pose.and_then(|p| p.t_arch_scanner).ok_or_else(|| {
            Error::invalid(
                &manifest.path,
                "view_pose.T_arch_scanner",
                "missing: give the stage calibration to place the view by its stage position",
            )
        })?;
        Ok(Placement {
            t_arch_scanner,
            stage_steps: pose.and_then(|p| p.stage_steps.clone()),
        })
    }
}
