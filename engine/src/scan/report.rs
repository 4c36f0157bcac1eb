//! `arch3d-demo-report/5`: what `arch3d demo` measured.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::formats::Versioned;
use crate::register::PairRecord;
use crate::report::TruenessFile;

/// `arch3d-demo-report/5`: a simulated stage calibrated, a scan reconstructed, placed by the
/// calibrated stage, registered, fused into a mesh, and measured at each step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoReport {
    /// `arch3d-demo-report/5`.
    pub format: String,
    /// The stage calibration and how well it places the views.
    pub stage: StageRecord,
    /// Per view: its manifest, stage position and point count.
    pub views: Vec<ViewRecord>,
    /// Points of all views before the merge.
    pub points_per_view_total: usize,
    /// Points of the merged cloud.
    pub points: usize,
    /// Voxel edge of the merge, mm.
    pub merge_voxel_mm: f64,
    /// Trueness as placed by the stage.
    pub trueness_stage_placement: TruenessFile,
    /// Trueness after a best fit.
    pub trueness_best_fit: TruenessFile,
    /// What the trueness reports' coverage is of.
    pub coverage_reference: String,
    /// Share of the measurable surface the stage-placed cloud covers.
    pub coverage_of_measurable: f64,
    /// The views registered together.
    pub registration: RegistrationRecord,
    /// The fused mesh.
    pub mesh: MeshRecord,
    /// The mesh's trueness as it is (stage, registration and fusion, no best fit).
    pub trueness_mesh: TruenessFile,
    /// The mesh's trueness after a best fit.
    pub trueness_mesh_best_fit: TruenessFile,
    /// Share of the measurable surface the mesh covers.
    pub coverage_mesh_of_measurable: f64,
    /// What the measurable surface is.
    pub coverage_measurable_reference: String,
    /// An implant planned on the arch's simulated CT and guided on the simulated robot onto
    /// the fused mesh: its deviations from the plan, the CT registration and the robot
    /// calibration.
    pub guided_implant: crate::guide::TrialRecord,
    /// Wall times.
    pub seconds: DemoSeconds,
    /// The compute path.
    pub compute: String,
}

impl Versioned for DemoReport {
    const FORMAT: &'static str = "arch3d-demo-report/5";
}

/// The demo's stage calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    /// The calibration file the views were placed by.
    pub calibration: PathBuf,
    /// RMS reprojection error of its bundle, pixels.
    pub rms_px: f64,
    /// RMS distance of the views' points from where the true stage puts them, placed by the
    /// nominal calibration, mm.
    pub placement_error_nominal_mm: f64,
    /// The same, placed by the calibrated stage, mm.
    pub placement_error_calibrated_mm: f64,
}

/// The registration of a scan's views.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegistrationRecord {
    /// Pairs tried.
    pub pairs_tried: usize,
    /// Pairs kept in the joint refinement.
    pub pairs_kept: usize,
    /// RMS point-to-plane residual of the refinement, mm.
    pub rms_mm: f64,
    /// Every pair tried, kept or not: the viewer plots each view's residual and overlap.
    pub pairs: Vec<PairRecord>,
}

impl RegistrationRecord {
    /// The record of `registration`.
    pub fn of(registration: &crate::register::ViewsRegistration) -> Self {
        Self {
            pairs_tried: registration.edges.len(),
            pairs_kept: registration
                .edges
                .iter()
                .filter(|e| e.rejected.is_none())
                .count(),
            rms_mm: registration.rms_mm,
            pairs: registration.edges.iter().map(PairRecord::of).collect(),
        }
    }

    /// Per view of `views`: the mean residual (mm) and the largest overlap of the kept pairs
    /// it is in (`None` for a view in no kept pair).
    pub fn per_view(&self, views: usize) -> Vec<Option<(f64, f64)>> {
        (0..views)
            .map(|v| {
                let kept: Vec<&PairRecord> = self
                    .pairs
                    .iter()
                    .filter(|p| p.rejected.is_none() && (p.source == v || p.target == v))
                    .collect();
                let rms: Vec<f64> = kept.iter().filter_map(|p| p.rms_mm).collect();
                let overlap = kept.iter().filter_map(|p| p.overlap).fold(0.0, f64::max);
                (!rms.is_empty()).then(|| (rms.iter().sum::<f64>() / rms.len() as f64, overlap))
            })
            .collect()
    }
}

/// The fused mesh of a scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeshRecord {
    /// Files written (STL, PLY, GLB).
    pub files: Vec<PathBuf>,
    /// Vertices.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Voxel side of the fusion, µm.
    pub voxel_um: f64,
    /// Bytes the TSDF volume took.
    pub volume_bytes: usize,
}

/// One view of a scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewRecord {
    /// Its capture manifest.
    pub manifest: PathBuf,
    /// The stage position it was placed by, motor steps per axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stage_steps: Option<Vec<i64>>,
    /// Points it gave.
    pub points: usize,
}

/// Wall times of the demo's stages, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct DemoSeconds {
    pub calibrate_stage: f64,
    pub simulate: f64,
    pub reconstruct: f64,
    pub register: f64,
    pub fuse: f64,
    pub report: f64,
    pub guide: f64,
    pub total: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A view's residual is the mean over the kept pairs it is in, its overlap their largest;
    /// rejected pairs and pairs that did not converge count for neither.
    #[test]
    fn per_view_figures_come_from_the_kept_pairs() {
        let pair = |source, target, rms: Option<f64>, overlap, rejected: Option<&str>| PairRecord {
            source,
            target,
            rms_mm: rms,
            overlap,
            rejected: rejected.map(String::from),
        };
        let record = RegistrationRecord {
            pairs_tried: 4,
            pairs_kept: 2,
            rms_mm: 0.008,
            pairs: vec![
                pair(1, 0, Some(0.006), Some(0.4), None),
                pair(2, 1, Some(0.010), Some(0.3), None),
                pair(2, 0, Some(0.1), Some(0.9), Some("residual")),
                pair(3, 2, None, None, Some("no convergence")),
            ],
        };
        let v = record.per_view(4);
        assert_eq!(v[0], Some((0.006, 0.4)));
        let (rms, overlap) = v[1].expect("view 1");
        assert!((rms - 0.008).abs() < 1e-12 && overlap == 0.4);
        assert_eq!(v[2], Some((0.010, 0.3)));
        assert_eq!(v[3], None);
    }
}
