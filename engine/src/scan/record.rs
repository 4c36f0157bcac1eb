//! A scan folder's record, `scan.json` (`arch3d-scan/1`): what its mesh was fused from — the
//! rig, the reconstruction filters, the fusion options, and every view with the pose its points
//! were fused at (after registration, when it ran). With it a front end shows one view's points
//! where they lie in the mesh ([`view_points`]) and fuses the scan again without some views
//! ([`refuse`]) without registering again: taking a view out leaves the others' poses right.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use super::{reconstruct_views, run_pipeline, Cancel, PlacedViews, Placement, ViewPlacer};
use super::{PipelineOptions, PipelineProgress, PipelineResult};
use crate::capture::{CaptureManifest, Filters};
use crate::formats::{self, PoseJson, Versioned};
use crate::fuse::FuseOptions;
use crate::kernels::Compute;
use crate::ply::CloudPoint;
use crate::reconstruct::Reconstructor;
use crate::rig::Rig;
use crate::{Error, Result};

/// The record's file name in a scan folder.
pub const SCAN_RECORD_FILE: &str = "scan.json";

/// `scan.json`. Paths inside the record's folder are written relative to it and read back
/// resolved against it, so a scan folder can be moved or opened from anywhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanRecord {
    /// `arch3d-scan/1`.
    pub format: String,
    /// The rig file.
    pub rig: PathBuf,
    /// The filters the views were reconstructed with.
    pub filters: Filters,
    /// How they were fused.
    pub fuse: FuseOptions,
    /// The views fused, in order.
    pub views: Vec<FusedView>,
}

/// One view of a [`ScanRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FusedView {
    /// Its capture manifest.
    pub manifest: PathBuf,
    /// Points it reconstructed to.
    pub points: usize,
    /// `T_arch_scanner` its points were fused at (mm).
    #[serde(rename = "T_arch_scanner")]
    pub t_arch_scanner: PoseJson,
}

impl Versioned for ScanRecord {
    const FORMAT: &'static str = "arch3d-scan/1";
}

impl ScanRecord {
    /// The record of `placed` (where the pipeline fused its views), reconstructed by
    /// `reconstructor` with the rig at `rig_path` and fused with `fuse`.
    pub fn of(
        rig_path: &Path,
        reconstructor: &Reconstructor,
        fuse: &FuseOptions,
        placed: &PlacedViews,
    ) -> Self {
        Self {
            format: Self::FORMAT.into(),
            rig: rig_path.to_path_buf(),
            filters: reconstructor.filters(),
            fuse: fuse.clone(),
            views: placed
                .views
                .iter()
                .zip(&placed.placements)
                .map(|(v, t)| FusedView {
                    manifest: v.manifest.clone(),
                    points: v.points,
                    t_arch_scanner: PoseJson::of(t),
                })
                .collect(),
        }
    }

    /// Writes the record into folder `dir` as [`SCAN_RECORD_FILE`], atomically.
    pub fn write(&self, dir: &Path) -> Result<PathBuf> {
        let path = dir.join(SCAN_RECORD_FILE);
        let mut out = self.clone();
        out.rig = relative_to(dir, &self.rig);
        for v in &mut out.views {
            v.manifest = relative_to(dir, &v.manifest);
        }
        formats::write(&path, &out)?;
        Ok(path)
    }

    /// Reads folder `dir`'s record, its paths resolved against `dir` and every pose checked.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(SCAN_RECORD_FILE);
        let mut record: Self = formats::read(&path)?;
        record.rig = dir.join(&record.rig);
        for (k, v) in record.views.iter_mut().enumerate() {
            v.manifest = dir.join(&v.manifest);
            v.t_arch_scanner
                .to_isometry()
                .map_err(|e| Error::invalid(&path, format!("views[{k}].T_arch_scanner"), e))?;
        }
        Ok(record)
    }

    /// This record with only the views `keep` (indices; those out of range are skipped): the
    /// record of a scan [`refuse`]d from them.
    pub fn keeping(&self, keep: &[usize]) -> Self {
        Self {
            views: keep
                .iter()
                .filter_map(|&k| self.views.get(k).cloned())
                .collect(),
            ..self.clone()
        }
    }

    /// The views' manifests, in order.
    pub fn manifests(&self) -> Vec<PathBuf> {
        self.views.iter().map(|v| v.manifest.clone()).collect()
    }
}

/// `path` relative to `dir` when it lies inside it, else as an absolute path.
fn relative_to(dir: &Path, path: &Path) -> PathBuf {
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    match absolute(path).strip_prefix(absolute(dir)) {
        Ok(rel) => rel.to_path_buf(),
        Err(_) => absolute(path),
    }
}

/// Places each view at the pose its record fused it at.
struct RecordedPoses(HashMap<PathBuf, Isometry3<f64>>);

impl RecordedPoses {
    fn of(record: &ScanRecord) -> Self {
        Self(
            record
                .views
                .iter()
                .filter_map(|v| Some((v.manifest.clone(), v.t_arch_scanner.to_isometry().ok()?)))
                .collect(),
        )
    }
}

impl ViewPlacer for RecordedPoses {
    fn place(&self, manifest: &CaptureManifest) -> Result<Placement> {
        let t_arch_scanner = *self.0.get(&manifest.path).ok_or_else(|| {
            Error::invalid(
                &manifest.path,
                "manifest",
                "not a view of this scan's record",
            )
        })?;
        Ok(Placement {
            t_arch_scanner,
            stage_steps: manifest
                .view_pose
                .as_ref()
                .and_then(|p| p.stage_steps.clone()),
        })
    }
}

/// The reconstructor and rig a record's views are reconstructed with.
fn reconstruction(record: &ScanRecord, compute: Compute) -> Result<(Reconstructor, Rig)> {
    let rig = Rig::load(&record.rig)?;
    Ok((
        Reconstructor::new(compute)?.with_filters(&record.filters),
        rig,
    ))
}

/// View `view` of `record` reconstructed again on `compute` and placed where it was fused
/// (arch frame, mm): the points a display highlights for that view.
pub fn view_points(
    record: &ScanRecord,
    view: usize,
    compute: Compute,
    threads: usize,
) -> Result<Vec<CloudPoint>> {
    let manifest = record
        .views
        .get(view)
        .map(|v| v.manifest.clone())
        .ok_or_else(|| {
            Error::Usage(format!(
                "view {view}: the scan has {} views",
                record.views.len()
            ))
        })?;
    let (reconstructor, rig) = reconstruction(record, compute)?;
    let placed = reconstruct_views(
        &reconstructor,
        (&rig, &record.rig),
        &[manifest],
        &RecordedPoses::of(record),
        threads,
        (&mut |_| {}, &Cancel::new()),
    )?;
    Ok(placed.points)
}

/// The scan of `record` fused again from the views `keep` (indices into its views) at the
/// poses it fused them at, without registering again; `progress` and `cancel` as for
/// [`run_pipeline`].
pub fn refuse(
    record: &ScanRecord,
    keep: &[usize],
    (compute, threads): (Compute, usize),
    (progress, cancel): (&mut dyn FnMut(PipelineProgress<'_>), &Cancel),
) -> Result<PipelineResult> {
    let mut manifests = Vec::with_capacity(keep.len());
    for &k in keep {
        let v = record.views.get(k).ok_or_else(|| {
            Error::Usage(format!(
                "view {k}: the scan has {} views",
                record.views.len()
            ))
        })?;
        manifests.push(v.manifest.clone());
    }
    if manifests.is_empty() {
        return Err(Error::Usage("no views left to fuse".into()));
    }
    let (reconstructor, rig) = reconstruction(record, compute)?;
    run_pipeline(
        &reconstructor,
        (&rig, &record.rig),
        &manifests,
        &RecordedPoses::of(record),
        &PipelineOptions {
            registration: None,
            fuse: record.fuse.clone(),
            threads,
        },
        (progress, cancel),
    )
}
