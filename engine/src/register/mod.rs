//! Registration: views brought into one frame. Pairwise ICP (point to plane or point to point,
//! robust, coarse to fine) on the `nn` and `icp` kernels, every view refined together over
//! the pairs that overlap (a pose graph), normals for clouds that carry none, and the error of
//! a pose against a reference; and the CT's tooth surface onto the scanned arch (`ct.rs`).

mod cloud;
mod ct;
mod files;
mod graph;
mod icp;
mod normals;
mod pipeline;

pub use cloud::{load_cloud, typical_spacing, Cloud, Units};
pub use ct::{
    register_ct_surface, rigid_fit, CoarseStart, CtRegistration, LandmarkPair, LandmarksFile,
};
pub use files::{
    checked_pose, read_pair_pose, read_view_poses, PairPoseFile, PairRecord, ViewPose,
    ViewPosesFile, ORTHONORMAL_TOLERANCE,
};
pub use graph::{
    register_views, GraphOptions, GraphProgress, PairEdge, PosePrior, ViewCloud, ViewsRegistration,
};
pub use icp::{register_pair, rigid34, IcpOptions, IcpProgress, PairRegistration};
pub use normals::{estimate_normals, MIN_NORMAL_NEIGHBOURS};
pub use pipeline::{normals_of, register_clouds, register_view_files, NORMAL_RADIUS_OVER_SPACING};

pub use arch3d_kernels::icp::Metric;

use nalgebra::Isometry3;

/// The RMS distance (mm) between the valid `points` carried by `estimate` and by `truth`: how
/// far a registration puts the points themselves, the measure the bunny's reference is held to.
pub fn point_rms_error(
    points: &[[f32; 4]],
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
) -> f64 {
    let (mut sq, mut n) = (0.0, 0usize);
    for p in points.iter().filter(|p| p[3] > 0.0) {
        let q = nalgebra::Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        sq += (estimate * q - truth * q).norm_squared();
        n += 1;
    }
    (sq / n.max(1) as f64).sqrt()
}
