//! The registration's files: `arch3d-pose/1` (one pair) and `arch3d-view-poses/1` (every view),
//! each read back with its rotations checked.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::formats::{PoseJson, Versioned};
use crate::{Error, Result};

/// How far from orthonormal a rotation read from a file may be (RᵀR − I, largest entry): six
/// decimals written, so rounding leaves about 1e-6.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-5;

/// `arch3d-pose/1`: one registered pair, `T_target_source` in mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairPoseFile {
    /// `"arch3d-pose/1"`.
    pub format: String,
    /// The cloud moved.
    pub source: PathBuf,
    /// The cloud it was moved onto.
    pub target: PathBuf,
    /// Source coordinates into the target's frame (mm).
    pub t_target_source: PoseJson,
    /// RMS residual of the matches (mm).
    pub rms_mm: f64,
    /// Share of the source's points matched.
    pub overlap: f64,
    /// `point-to-plane` or `point-to-point`.
    pub metric: String,
    /// Gauss–Newton steps taken.
    pub iterations: usize,
}

impl Versioned for PairPoseFile {
    const FORMAT: &'static str = "arch3d-pose/1";
}

/// One view of `arch3d-view-poses/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewPose {
    /// The view's cloud.
    pub file: PathBuf,
    /// The view's coordinates into the anchor's frame (mm).
    pub t_anchor_view: PoseJson,
}

/// One pair tried, in `arch3d-view-poses/1` and the demo report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    /// Index of the source view.
    pub source: usize,
    /// Index of the target view.
    pub target: usize,
    /// RMS residual (mm), when ICP converged.
    pub rms_mm: Option<f64>,
    /// Share of the source matched, when ICP converged.
    pub overlap: Option<f64>,
    /// Why it was left out of the refinement; absent when it is in.
    pub rejected: Option<String>,
}

impl PairRecord {
    /// The record of a pair of the registration graph.
    pub fn of(edge: &super::PairEdge) -> Self {
        Self {
            source: edge.source,
            target: edge.target,
            rms_mm: edge.rms_mm,
            overlap: edge.overlap,
            rejected: edge.rejected.clone(),
        }
    }
}

/// `arch3d-view-poses/1`: every view's pose after the joint refinement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewPosesFile {
    /// `"arch3d-view-poses/1"`.
    pub format: String,
    /// Index of the view whose pose was held.
    pub anchor: usize,
    /// Every view, in the order given.
    pub views: Vec<ViewPose>,
    /// Every pair tried.
    pub pairs: Vec<PairRecord>,
    /// RMS point-to-plane residual of the refinement (mm).
    pub rms_mm: f64,
}

impl Versioned for ViewPosesFile {
    const FORMAT: &'static str = "arch3d-view-poses/1";
}

/// The transform `pose` holds, refused (naming `path` and `field`) unless its rotation is
/// orthonormal with determinant +1 within [`ORTHONORMAL_TOLERANCE`] and every number finite.
pub fn checked_pose(pose: &PoseJson, path: &Path, field: &str) -> Result<Isometry3<f64>> {
    let r = Matrix3::from_fn(|i, j| pose.rotation[i][j]);
    let t = Vector3::from(pose.translation);
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) {
        return Err(Error::invalid(path, field, "a number is not finite"));
    }
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > ORTHONORMAL_TOLERANCE || r.determinant() < 0.0 {
        return Err(Error::invalid(
            path,
            format!("{field}.rotation"),
            format!(
                "not a rotation: RᵀR differs from I by {off:.2e} (at most {ORTHONORMAL_TOLERANCE:.0e}), determinant {:.6}",
                r.determinant()
            ),
        ));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::from(t), rot))
}

/// The initial `T_target_source` of a pair from a pose file: `arch3d-pose/1`.
pub fn read_pair_pose(path: &Path) -> Result<Isometry3<f64>> {
    let f: PairPoseFile = crate::formats::read(path)?;
    checked_pose(&f.t_target_source, path, "t_target_source")
}

/// Every view's `T_anchor_view` from `arch3d-view-poses/1`, checked against `count` views.
pub fn read_view_poses(path: &Path, count: usize) -> Result<Vec<Isometry3<f64>>> {
    let f: ViewPosesFile = crate::formats::read(path)?;
    if f.views.len() != count {
        return Err(Error::invalid(
            path,
            "views",
            format!("{} poses for {count} views", f.views.len()),
        ));
    }
    f.views
        .iter()
        .enumerate()
        .map(|(i, v)| checked_pose(&v.t_anchor_view, path, &format!("views[{i}].t_anchor_view")))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_file_round_trips_and_a_sheared_rotation_is_refused() {
        let t = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        let file = PairPoseFile {
            format: PairPoseFile::FORMAT.into(),
            source: "a.ply".into(),
            target: "b.ply".into(),
            t_target_source: PoseJson::of(&t),
            rms_mm: 0.1,
            overlap: 0.9,
            metric: "point-to-plane".into(),
            iterations: 12,
        };
        let back = crate::formats::tests::round_trip(&file);
        assert_eq!(back, file);
        let got = checked_pose(&back.t_target_source, Path::new("p.json"), "t").unwrap();
        assert!((got.to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-12);
        let mut sheared = back.t_target_source;
        sheared.rotation[0][1] += 0.01;
        let e = checked_pose(&sheared, Path::new("p.json"), "t_target_source")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("p.json") && e.contains("t_target_source.rotation"),
            "{e}"
        );
        let mut mirrored = PoseJson::of(&Isometry3::identity());
        mirrored.rotation[2][2] = -1.0;
        assert!(checked_pose(&mirrored, Path::new("p.json"), "t").is_err());
    }

    #[test]
    fn view_poses_round_trip_and_must_match_the_views() {
        let t = Isometry3::new(Vector3::new(-1.0, 0.5, 2.0), Vector3::new(0.0, 0.3, 0.0));
        let file = ViewPosesFile {
            format: ViewPosesFile::FORMAT.into(),
            anchor: 0,
            views: vec![
                ViewPose {
                    file: "a.ply".into(),
                    t_anchor_view: PoseJson::of(&Isometry3::identity()),
                },
                ViewPose {
                    file: "b.ply".into(),
                    t_anchor_view: PoseJson::of(&t),
                },
            ],
            pairs: vec![PairRecord {
                source: 1,
                target: 0,
                rms_mm: Some(0.01),
                overlap: Some(0.5),
                rejected: None,
            }],
            rms_mm: 0.01,
        };
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("v.json");
        crate::formats::write(&path, &file).expect("written");
        let poses = read_view_poses(&path, 2).expect("read back");
        assert!((poses[1].to_homogeneous() - t.to_homogeneous()).abs().max() < 1e-12);
        let e = read_view_poses(&path, 3).unwrap_err().to_string();
        assert!(
            e.contains("views") && e.contains("2 poses for 3 views"),
            "{e}"
        );
    }
}
