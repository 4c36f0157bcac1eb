//! The scan pipeline: the views of a scan reconstructed camera by camera, each placed in the
//! arch frame by a [`ViewPlacer`], gathered, merged, and measured against a reference. The CLI's
//! `demo`, the viewer and the server call these functions; registration (the full-arch issue)
//! plugs in as another placer.

mod place;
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

pub use place::{Placement, StagePlacer, ViewPlacer};
pub use report::{DemoReport, DemoSeconds, ViewRecord};

/// What the pipeline has done, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// `done` of `of` views are reconstructed and placed.
    Views {
        /// Views finished.
        done: usize,
        /// Views in all.
        of: usize,
    },
}

/// The views of a scan, each reconstructed and placed.
#[derive(Debug, Default)]
pub struct PlacedViews {
    /// Every view's points in the arch frame, view after view (mm).
    pub points: Vec<CloudPoint>,
    /// Per view: its manifest, stage position and point count.
    pub views: Vec<ViewRecord>,
}

/// Reconstructs every camera of each view in `manifests` (capture manifests of one rig, `rig`
/// read from `rig_path`) with `reconstructor`, places each view's points in the arch frame with
/// `placer`, and gathers them; `progress` hears of each view as it is done.
pub fn reconstruct_views(
    reconstructor: &Reconstructor,
    (rig, rig_path): (&Rig, &Path),
    manifests: &[PathBuf],
    placer: &dyn ViewPlacer,
    threads: usize,
    progress: &mut dyn FnMut(Progress),
) -> Result<PlacedViews> {
    let mut out = PlacedViews::default();
    for (k, path) in manifests.iter().enumerate() {
        let manifest = CaptureManifest::load(path, &shared_root())?;
        let cams = reconstruct::match_cameras(&manifest, rig_path, rig)?;
        let placement = placer.place(&manifest)?;
        let mut count = 0;
        for (frames, &rig_index) in manifest.cameras.iter().zip(&cams) {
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
        out.views.push(ViewRecord {
            manifest: path.clone(),
            stage_steps: placement.stage_steps,
            points: count,
        });
        progress(Progress::Views {
            done: k + 1,
            of: manifests.len(),
        });
    }
    Ok(out)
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
pub fn measure(
    points: &[CloudPoint],
    truth: &TriangleMesh,
    seen: &TriangleMesh,
    measurable: &TriangleMesh,
) -> Measures {
    let points: Vec<Point3<f64>> = points
        .iter()
        .map(|p| Point3::new(p.position[0], p.position[1], p.position[2]).cast())
        .collect();
    let placed = trueness_with_coverage(&points, truth, Some(seen), &TruenessOptions::default());
    let coverage_of_measurable = coverage(&points, measurable, &TruenessOptions::default());
    let fitted = trueness_with_coverage(
        &points,
        truth,
        Some(seen),
        &TruenessOptions {
            best_fit: true,
            ..Default::default()
        },
    );
    Measures {
        placed,
        fitted,
        coverage_of_measurable,
    }
}
