//! After placement: the views registered together (their stage placements corrected by ICP
//! and the joint refinement) and fused into one mesh. Library steps of the scan pipeline that
//! the CLI's `demo` and `scan`, the viewer and the server call.

use arch3d_kernels::Compute;
use nalgebra::{Isometry3, Point3, Vector3};

use super::{Cancel, PlacedViews};
use crate::fuse::{fuse, FuseOptions, FuseProgress, FusionView, SurfaceMesh};
use crate::ply::CloudPoint;
use crate::register::{
    register_views, GraphOptions, GraphProgress, PosePrior, ViewCloud, ViewsRegistration,
};
use crate::rig::Rig;
use crate::Result;

/// A view's points and normals as registration takes them (arch frame, mm).
fn registration_cloud(points: &[CloudPoint]) -> (Vec<[f32; 4]>, Vec<[f32; 4]>) {
    points
        .iter()
        .map(|p| {
            let n = p.normal;
            let known = n[0] * n[0] + n[1] * n[1] + n[2] * n[2] > 0.25;
            (
                [p.position[0], p.position[1], p.position[2], 1.0],
                [n[0], n[1], n[2], if known { 1.0 } else { 0.0 }],
            )
        })
        .unzip()
}

/// How a scan's placed views are registered.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanRegistrationOptions {
    /// Each view is thinned to one averaged point per cube of this side (mm) for registration
    /// (a megapixel view has a point every 20–40 µm; ICP needs far fewer).
    pub sample_mm: f64,
    /// The registration.
    pub graph: GraphOptions,
}

impl Default for ScanRegistrationOptions {
    /// Views thinned to 0.1 mm; ICP over 1, 0.3 and 0.1 mm (a stage places views within a
    /// tenth of a millimetre, so 1 mm already holds every true match), the rest as
    /// [`GraphOptions::default`] with pairs kept up to a third of the finest radius and 500
    /// correspondences a pair (a pair of 0.1 mm views is flat enough that more add nothing), and the
    /// whole held to the stage's placements as known to 0.1 mm and 1 mrad each (a slider
    /// stage's backlash and lost steps), so that the arch keeps the stage's size and place.
    fn default() -> Self {
        let mut graph = GraphOptions::default();
        graph.icp.schedule_mm = vec![1.0, 0.3, 0.1];
        graph.max_pair_rms_mm = 0.1 / 3.0;
        graph.samples_per_pair = 500;
        graph.prior = Some(PosePrior {
            sigma_mm: 0.1,
            sigma_rad: 1e-3,
        });
        Self {
            sample_mm: 0.1,
            graph,
        }
    }
}

/// Registers the placed views together: per view, the correction `T_arch_placed` that carries
/// its placed points to where the joint refinement puts them.
pub fn register_placed(
    compute: &Compute,
    placed: &PlacedViews,
    options: &ScanRegistrationOptions,
    (progress, cancel): (&mut dyn FnMut(GraphProgress), &Cancel),
) -> Result<ViewsRegistration> {
    let clouds: Vec<(Vec<[f32; 4]>, Vec<[f32; 4]>)> = placed
        .ranges
        .iter()
        .map(|r| {
            registration_cloud(&crate::cloud::voxel_merge(
                &placed.points[r.clone()],
                options.sample_mm,
            ))
        })
        .collect();
    let names: Vec<String> = placed
        .views
        .iter()
        .map(|v| v.manifest.display().to_string())
        .collect();
    let views = ViewCloud::list(&clouds, &names);
    let initial = vec![Isometry3::identity(); views.len()];
    register_views(
        compute,
        &views,
        &initial,
        &options.graph,
        (progress, cancel),
    )
}

/// Moves each view's points (and normals) by its correction, and its placement with them.
pub fn apply_corrections(placed: &mut PlacedViews, corrections: &[Isometry3<f64>]) {
    for ((range, placement), c) in placed
        .ranges
        .iter()
        .zip(placed.placements.iter_mut())
        .zip(corrections)
    {
        for p in &mut placed.points[range.clone()] {
            let q = c * Point3::new(
                f64::from(p.position[0]),
                f64::from(p.position[1]),
                f64::from(p.position[2]),
            );
            let n = c.rotation
                * Vector3::new(
                    f64::from(p.normal[0]),
                    f64::from(p.normal[1]),
                    f64::from(p.normal[2]),
                );
            p.position = [q.x as f32, q.y as f32, q.z as f32];
            p.normal = [n.x as f32, n.y as f32, n.z as f32];
        }
        *placement = c * *placement;
    }
}

/// Fuses the placed views (of the cameras of `rig`) into one mesh.
pub fn fuse_placed(
    compute: &Compute,
    rig: &Rig,
    placed: &PlacedViews,
    options: &FuseOptions,
    (progress, cancel): (&mut dyn FnMut(FuseProgress), &Cancel),
) -> Result<SurfaceMesh> {
    let views: Vec<FusionView> = placed
        .ranges
        .iter()
        .zip(&placed.placements)
        .map(|(r, t)| FusionView {
            points: &placed.points[r.clone()],
            t_arch_scanner: *t,
        })
        .collect();
    fuse(compute, rig, &views, options, (progress, cancel))
}
