//! What is open: each file a layer (a view, when several clouds of one scan are opened), read by
//! the engine's [`Model::open`], and a reference mesh whose signed distance to every point the
//! engine's trueness index gives.

use std::path::{Path, PathBuf};

use arch3d_engine::io::Model;
use arch3d_engine::mesh::TriangleMesh;
use arch3d_engine::report::trueness::Reference;
use arch3d_engine::scan::DemoReport;
use nalgebra::Point3;

/// One opened file.
pub struct Layer {
    /// Its model.
    pub model: Model,
    /// Signed distance of each point to the reference, mm (NaN where there is none near).
    pub deviation_mm: Option<Vec<f32>>,
    /// Shown.
    pub visible: bool,
    /// A view of a scan still running, shown as it came (replaced by the scan when it ends).
    pub live: bool,
}

/// One view of an opened scan folder.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewEntry {
    /// Its capture manifest.
    pub manifest: PathBuf,
    /// Points it reconstructed to (from the scan's report).
    pub points: Option<usize>,
    /// Mean residual of the kept registration pairs it is in, mm.
    pub residual_mm: Option<f64>,
    /// Largest overlap of those pairs (share of the source matched).
    pub overlap: Option<f64>,
}

impl ViewEntry {
    /// The view of `manifest`, without figures.
    pub fn bare(manifest: PathBuf) -> Self {
        Self {
            manifest,
            points: None,
            residual_mm: None,
            overlap: None,
        }
    }
}

/// Everything open.
#[derive(Default)]
pub struct Scene {
    /// The files, in the order opened.
    pub layers: Vec<Layer>,
    /// The reference mesh's file, when one is set.
    pub reference: Option<PathBuf>,
    /// The views of the last scan folder opened (its `view_NNN/capture.json`).
    pub views: Vec<ViewEntry>,
}

impl Scene {
    /// Opens `path` as a new layer (its deviation measured when a reference is set).
    pub fn open(
        &mut self,
        path: &Path,
        reference: Option<&TriangleMesh>,
    ) -> arch3d_engine::Result<()> {
        self.add(Model::open(path)?, reference, false);
        Ok(())
    }

    /// Adds `model` as a new layer (`live`: a running scan's view).
    pub fn add(&mut self, model: Model, reference: Option<&TriangleMesh>, live: bool) {
        let deviation_mm = reference.map(|r| deviations(&model, &Reference::new(r)));
        self.layers.push(Layer {
            model,
            deviation_mm,
            visible: true,
            live,
        });
    }

    /// Reads the reference mesh at `path` and measures every layer against it.
    pub fn set_reference(&mut self, path: &Path) -> arch3d_engine::Result<TriangleMesh> {
        let mesh = TriangleMesh::load(path)?;
        if mesh.triangles.is_empty() {
            return Err(arch3d_engine::Error::invalid(
                path,
                "triangles",
                "none: a reference must be a surface",
            ));
        }
        let index = Reference::new(&mesh);
        for layer in &mut self.layers {
            layer.deviation_mm = Some(deviations(&layer.model, &index));
        }
        self.reference = Some(path.to_path_buf());
        Ok(mesh)
    }

    /// Bounding box of the visible layers, if any.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut out: Option<([f32; 3], [f32; 3])> = None;
        for l in self.layers.iter().filter(|l| l.visible) {
            let (lo, hi) = l.model.bounds();
            out = Some(match out {
                None => (lo, hi),
                Some((a, b)) => (
                    [a[0].min(lo[0]), a[1].min(lo[1]), a[2].min(lo[2])],
                    [b[0].max(hi[0]), b[1].max(hi[1]), b[2].max(hi[2])],
                ),
            });
        }
        out
    }

    /// Points (vertices) of all layers.
    pub fn points(&self) -> usize {
        self.layers.iter().map(|l| l.model.positions.len()).sum()
    }

    /// Triangles of all layers.
    pub fn triangles(&self) -> usize {
        self.layers.iter().map(|l| l.model.triangles.len()).sum()
    }

    /// Bytes the layers hold on the host.
    pub fn memory_bytes(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.model.memory_bytes() + l.deviation_mm.as_ref().map_or(0, |d| 4 * d.len()))
            .sum()
    }

    /// The deviations of all visible layers, for the histogram.
    pub fn visible_deviations(&self) -> Vec<f32> {
        self.layers
            .iter()
            .filter(|l| l.visible)
            .filter_map(|l| l.deviation_mm.as_deref())
            .flatten()
            .copied()
            .collect()
    }
}

/// The views of scan folder `dir` with their figures, from its `report.json` (`arch3d demo`'s:
/// points and registration per view); `None` when it has no report.
pub fn reported_views(dir: &Path) -> arch3d_engine::Result<Option<Vec<ViewEntry>>> {
    let report = dir.join("report.json");
    if !report.is_file() {
        return Ok(None);
    }
    let r: DemoReport = arch3d_engine::formats::read(&report)?;
    let per_view = r.registration.per_view(r.views.len());
    Ok(Some(
        r.views
            .iter()
            .zip(per_view)
            .map(|(v, reg)| ViewEntry {
                manifest: v.manifest.clone(),
                points: Some(v.points),
                residual_mm: reg.map(|r| r.0),
                overlap: reg.map(|r| r.1),
            })
            .collect(),
    ))
}

/// Every `NAME/capture.json` in scan folder `dir`, by name, without figures.
pub fn listed_views(dir: &Path) -> Vec<ViewEntry> {
    let mut manifests: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path().join("capture.json"))
        .filter(|m| m.is_file())
        .collect();
    manifests.sort();
    manifests.into_iter().map(ViewEntry::bare).collect()
}

/// Signed distance of every point of `model` to `reference` (the engine's trueness measure).
fn deviations(model: &Model, index: &Reference) -> Vec<f32> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    arch3d_kernels::par::map(&model.positions, threads, |p| {
        let q = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        index.closest(&q).map_or(f32::NAN, |(d, _, _)| d as f32)
    })
}
