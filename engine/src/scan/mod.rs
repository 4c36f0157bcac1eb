//! The scan pipeline: the views of a scan reconstructed camera by camera, each placed in the
//! arch frame by a [`ViewPlacer`], gathered, merged, and measured against a reference. The CLI's
//! `demo`, the viewer and the server call these functions; registration (the full-arch issue)
//! plugs in as another placer.

mod pipeline;
mod place;
mod record;
mod refine;
mod report;

use std::path::{Path, PathBuf};

use nalgebra::Point3;

use crate::capture::{shared_root, CaptureManifest, FrameStack};
use crate::mesh::TriangleMesh;
use crate::ply::CloudPoint;
use crate::reconstruct::{self, Reconstructor};
use crate::report::{coverage, trueness_with_coverage, TruenessOptions, TruenessReport};
use crate::rig::Rig;
use crate::Result;

pub use pipeline::{
    run_pipeline, view_manifests, write_mesh, MeshFormat, PipelineOptions, PipelineProgress,
    PipelineResult, PipelineSeconds,
};
pub use place::{Placement, RecordedPlacer, StagePlacer, ViewPlacer};
pub use record::{refuse, view_points, FusedView, ScanRecord, SCAN_RECORD_FILE};
pub use refine::{apply_corrections, fuse_placed, register_placed, ScanRegistrationOptions};

/// A flag another thread (a viewer's button, a server's `$/cancelRequest`) raises to stop a
/// pipeline; the pipeline looks at it between views and returns [`crate::Error::Cancelled`].
#[derive(Debug, Clone, Default)]
pub struct Cancel(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Cancel {
    /// A flag not raised.
    pub fn new() -> Self {
        Self::default()
    }

    /// Raises the flag.
    pub fn cancel(&self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// Whether the flag is raised.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// [`crate::Error::Cancelled`] once the flag is raised.
    pub fn check(&self) -> Result<()> {
        if self.is_cancelled() {
            return Err(crate::Error::Cancelled);
        }
        Ok(())
    }
}
pub use report::{
    DemoReport, DemoSeconds, MeshRecord, RegistrationRecord, StageRecord, ViewRecord,
};

/// What the pipeline has done, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress<'a> {
    /// `done` of `of` views are reconstructed and placed.
    Views {
        /// Views finished.
        done: usize,
        /// Views in all.
        of: usize,
        /// The view just finished: its points where it was placed (arch frame, mm), for a
        /// display that shows each view as it comes.
        points: &'a [CloudPoint],
    },
}

/// The views of a scan, each reconstructed and placed.
#[derive(Debug, Default)]
pub struct PlacedViews {
    /// Every view's points in the arch frame, view after view (mm).
    pub points: Vec<CloudPoint>,
    /// Per view: its manifest, stage position and point count.
    pub views: Vec<ViewRecord>,
    /// Per view: `T_arch_scanner` it was placed by.
    pub placements: Vec<nalgebra::Isometry3<f64>>,
    /// Per view: its points' range in `points`.
    pub ranges: Vec<std::ops::Range<usize>>,
}

/// Reconstructs every camera of each view in `manifests` (capture manifests of one rig, `rig`
/// read from `rig_path`) with `reconstructor`, places each view's points in the arch frame with
/// `placer`, and gathers them; `progress` hears of each view as it is done, and `cancel` stops
/// the work before the next camera.
pub fn reconstruct_views(
    reconstructor: &Reconstructor,
    (rig, rig_path): (&Rig, &Path),
    manifests: &[PathBuf],
    placer: &dyn ViewPlacer,
    threads: usize,
    (progress, cancel): (&mut dyn FnMut(Progress<'_>), &Cancel),
) -> Result<PlacedViews> {
    let mut out = PlacedViews::default();
    for (k, path) in manifests.iter().enumerate() {
        cancel.check()?;
        let manifest = CaptureManifest::load(path, &shared_root())?;
        let cams = reconstruct::match_cameras(&manifest, rig_path, rig)?;
        let placement = placer.place(&manifest)?;
        let mut count = 0;
        let view_start = out.points.len();
        for (frames, &rig_index) in manifest.cameras.iter().zip(&cams) {
            cancel.check()?;
            reconstruct::check_frame_size(&frames.files, rig_path, rig, rig_index)?;
            let stack = FrameStack::load(&frames.files, manifest.bit_depth, threads)?;
            let start = out.points.len();
            reconstructor.reconstruct_camera_into(
                rig,
                rig_index,
                &stack,
                &manifest,
                &mut out.points,
            )?;
            reconstruct::transform_points(&mut out.points[start..], &placement.t_arch_scanner);
            count += out.points.len() - start;
        }
        out.placements.push(placement.t_arch_scanner);
        out.ranges.push(view_start..out.points.len());
        out.views.push(ViewRecord {
            manifest: path.clone(),
            stage_steps: placement.stage_steps,
            points: count,
        });
        progress(Progress::Views {
            done: k + 1,
            of: manifests.len(),
            points: &out.points[view_start..],
        });
    }
    Ok(out)
}

/// RMS distance (mm) between where `poses` and where `truth` put the views' points (every
/// 16th point of each view, taken back into its scanner frame through `placed.placements`).
pub fn placement_error_mm(
    placed: &PlacedViews,
    poses: &[nalgebra::Isometry3<f64>],
    truth: &[nalgebra::Isometry3<f64>],
) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (((range, placement), pose), true_pose) in placed
        .ranges
        .iter()
        .zip(&placed.placements)
        .zip(poses)
        .zip(truth)
    {
        let to_scanner = placement.inverse();
        for p in placed.points[range.clone()].iter().step_by(16) {
            let s = to_scanner * Point3::from(p.position).cast::<f64>();
            sum += (pose * s - true_pose * s).norm_squared();
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

/// A cloud against its reference: trueness as placed and after a best fit, both with the
/// coverage of the surface the views saw, and the coverage of the measurable surface.
#[derive(Debug, Clone)]
pub struct Measures {
    /// Trueness as placed.
    pub placed: TruenessReport,
    /// Trueness after a best fit onto the reference.
    pub fitted: TruenessReport,
    /// Share of the measurable surface covered.
    pub coverage_of_measurable: f64,
}

/// Measures `points` (arch frame, mm) against the reference mesh `truth`; coverage is of
/// `seen` (the surface the views saw) and of `measurable` (the surface a scan can measure).
/// The distances are those of an even stride of at most [`TRUENESS_POINTS`] points, the
/// coverage that of every point (a stride would leave gaps wider than the coverage radius).
pub fn measure(
    points: &[Point3<f64>],
    truth: &TriangleMesh,
    seen: &TriangleMesh,
    measurable: &TriangleMesh,
) -> Measures {
    let stride = points.len().div_ceil(TRUENESS_POINTS).max(1);
    let sample: Vec<Point3<f64>> = points.iter().step_by(stride).copied().collect();
    measure_points(&sample, points, truth, (seen, measurable))
}

/// Points whose trueness statistics are taken (an even stride of a larger cloud or mesh):
/// 300,000 distances fix an RMS to a fraction of a percent.
pub const TRUENESS_POINTS: usize = 300_000;

/// The positions of `points`, for [`measure`].
pub fn positions(points: &[CloudPoint]) -> Vec<Point3<f64>> {
    points
        .iter()
        .map(|p| Point3::new(p.position[0], p.position[1], p.position[2]).cast())
        .collect()
}

/// Trueness of `sample`, coverage of `all` (placed, and as the best fit aligns `sample`).
fn measure_points(
    sample: &[Point3<f64>],
    all: &[Point3<f64>],
    truth: &TriangleMesh,
    (seen, measurable): (&TriangleMesh, &TriangleMesh),
) -> Measures {
    let options = TruenessOptions::default();
    let mut placed = trueness_with_coverage(sample, truth, Some(seen), &options);
    let mut fitted = trueness_with_coverage(
        sample,
        truth,
        Some(seen),
        &TruenessOptions {
            best_fit: true,
            ..Default::default()
        },
    );
    if sample.len() != all.len() {
        placed.coverage = coverage(all, seen, &options);
        let aligned: Vec<Point3<f64>> = all.iter().map(|p| fitted.alignment * p).collect();
        fitted.coverage = coverage(&aligned, seen, &options);
    }
    Measures {
        placed,
        fitted,
        coverage_of_measurable: coverage(all, measurable, &options),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A raised flag stops the pipeline before it reads anything (the manifests named do not
    /// exist: reading one would be an I/O error instead).
    #[test]
    fn a_cancelled_scan_stops_before_the_next_view() {
        let cancel = Cancel::new();
        let shared = cancel.clone();
        shared.cancel();
        let rig = Rig {
            cameras: Vec::new(),
            projector: None,
            length_unit: "mm".into(),
            handheld: None,
        };
        struct Nowhere;
        impl ViewPlacer for Nowhere {
            fn place(&self, _: &CaptureManifest) -> Result<Placement> {
                unreachable!("no view is placed once cancelled")
            }
        }
        let rec = Reconstructor::new(arch3d_kernels::Compute::cpu()).expect("cpu path");
        let mut heard = 0;
        let r = reconstruct_views(
            &rec,
            (&rig, Path::new("rig.json")),
            &[PathBuf::from("/nonexistent/view_000/capture.json")],
            &Nowhere,
            1,
            (&mut |_| heard += 1, &cancel),
        );
        assert!(matches!(r, Err(crate::Error::Cancelled)), "{r:?}");
        assert_eq!(heard, 0);
    }
}
