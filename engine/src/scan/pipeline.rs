//! The whole scan pipeline after capture, as one call: every view reconstructed and placed by
//! the stage, registered together, fused into one mesh. The CLI's `fuse`, `scan` and `demo`,
//! the viewer and the server call [`run_pipeline`] and write its mesh with [`write_mesh`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Isometry3;

use super::{
    apply_corrections, fuse_placed, reconstruct_views, register_placed, Cancel, PlacedViews,
    Progress, ScanRegistrationOptions, ViewPlacer,
};
use crate::fuse::{FuseOptions, FuseProgress, SurfaceMesh};
use crate::io::{write_glb, write_surface_ply, ScanMetadata, VertexColours};
use crate::reconstruct::Reconstructor;
use crate::register::{GraphProgress, ViewsRegistration};
use crate::rig::Rig;
use crate::{Error, Result};

/// How the pipeline runs after reconstruction.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineOptions {
    /// Registration of the placed views; `None` fuses them where the stage put them.
    pub registration: Option<ScanRegistrationOptions>,
    /// Fusion and meshing.
    pub fuse: FuseOptions,
    /// Worker threads for frame loading.
    pub threads: usize,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        Self {
            registration: Some(ScanRegistrationOptions::default()),
            fuse: FuseOptions::default(),
            threads: 1,
        }
    }
}

/// What the pipeline is doing, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PipelineProgress<'a> {
    /// Reconstructing and placing views.
    Views(Progress<'a>),
    /// Registering them.
    Registration(GraphProgress),
    /// Fusing them.
    Fusion(FuseProgress),
}

/// Seconds each stage of the pipeline took.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PipelineSeconds {
    /// Reconstruction and placement.
    pub reconstruct: f64,
    /// Registration (0 without it).
    pub register: f64,
    /// Fusion and meshing.
    pub fuse: f64,
}

/// What the pipeline made.
#[derive(Debug)]
pub struct PipelineResult {
    /// Every view's points where registration put them (arch frame, mm).
    pub placed: PlacedViews,
    /// Per view, `T_arch_scanner` as the stage placed it, before registration.
    pub stage_placements: Vec<Isometry3<f64>>,
    /// The registration, when it ran.
    pub registration: Option<ViewsRegistration>,
    /// The fused mesh.
    pub surface: SurfaceMesh,
    /// Bytes the fusion volume held.
    pub volume_bytes: usize,
    /// Timing.
    pub seconds: PipelineSeconds,
}

/// Reconstructs the views of `manifests` (of the rig `rig`, read from `rig_path`) with
/// `reconstructor`, places them with `placer`, registers them and fuses them. `progress` hears
/// of every step; `cancel` stops the work between steps.
pub fn run_pipeline(
    reconstructor: &Reconstructor,
    (rig, rig_path): (&Rig, &Path),
    manifests: &[PathBuf],
    placer: &dyn ViewPlacer,
    options: &PipelineOptions,
    (progress, cancel): (&mut dyn FnMut(PipelineProgress<'_>), &Cancel),
) -> Result<PipelineResult> {
    if manifests.is_empty() {
        return Err(Error::Usage("no views to fuse".into()));
    }
    let t = Instant::now();
    let mut placed = reconstruct_views(
        reconstructor,
        (rig, rig_path),
        manifests,
        placer,
        options.threads,
        (&mut |p| progress(PipelineProgress::Views(p)), cancel),
    )?;
    let mut seconds = PipelineSeconds {
        reconstruct: t.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let stage_placements = placed.placements.clone();
    let t = Instant::now();
    let registration = match &options.registration {
        Some(r) if placed.views.len() > 1 => {
            let reg = register_placed(
                reconstructor.compute(),
                &placed,
                r,
                (&mut |p| progress(PipelineProgress::Registration(p)), cancel),
            )?;
            apply_corrections(&mut placed, &reg.poses);
            Some(reg)
        }
        _ => None,
    };
    seconds.register = t.elapsed().as_secs_f64();
    cancel.check()?;
    let t = Instant::now();
    let mut volume_bytes = 0;
    let surface = fuse_placed(
        reconstructor.compute(),
        rig,
        &placed,
        &options.fuse,
        (
            &mut |p| {
                if let FuseProgress::Allocated { bytes, .. } = p {
                    volume_bytes = bytes;
                }
                progress(PipelineProgress::Fusion(p))
            },
            cancel,
        ),
    )?;
    seconds.fuse = t.elapsed().as_secs_f64();
    Ok(PipelineResult {
        placed,
        stage_placements,
        registration,
        surface,
        volume_bytes,
        seconds,
    })
}

/// The capture manifests that `inputs` name, in order: each input is a `capture.json`, a view
/// folder holding one, or a scan folder whose `view_NNN/` folders hold one each.
pub fn view_manifests(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_file() {
            out.push(input.clone());
            continue;
        }
        let own = input.join("capture.json");
        if own.is_file() {
            out.push(own);
            continue;
        }
        let entries = std::fs::read_dir(input).map_err(|e| Error::io(input, e))?;
        let mut views: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with("view_"))
            .map(|e| e.path().join("capture.json"))
            .filter(|p| p.is_file())
            .collect();
        if views.is_empty() {
            return Err(Error::invalid(
                input,
                "capture.json",
                "neither a capture manifest, a view folder nor a scan folder of view_NNN/ views",
            ));
        }
        views.sort();
        out.extend(views);
    }
    Ok(out)
}

/// The mesh formats [`write_mesh`] writes, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Binary STL (dental CAD, milling).
    Stl,
    /// Binary PLY with normals and quality.
    Ply,
    /// GLB with normals, colours and metadata.
    Glb,
}

impl MeshFormat {
    /// The format `path`'s extension names (`.stl`, `.ply`, `.glb`), or a usage error.
    pub fn of(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        match ext.as_deref() {
            Some("stl") => Ok(Self::Stl),
            Some("ply") => Ok(Self::Ply),
            Some("glb") => Ok(Self::Glb),
            _ => Err(Error::Usage(format!(
                "{}: a mesh is written as .stl, .ply or .glb",
                path.display()
            ))),
        }
    }
}

/// Writes `surface` to `path` in the format its extension names, atomically; a GLB gets
/// `colours` and `metadata`.
pub fn write_mesh(
    path: &Path,
    surface: &SurfaceMesh,
    colours: &VertexColours,
    metadata: &ScanMetadata,
) -> Result<()> {
    match MeshFormat::of(path)? {
        MeshFormat::Stl => surface.mesh.write_stl(path),
        MeshFormat::Ply => write_surface_ply(
            path,
            surface,
            &format!(
                "arch3d fused mesh, {}, {} frame; quality per vertex",
                metadata.units, metadata.frame
            ),
        ),
        MeshFormat::Glb => write_glb(path, surface, colours, metadata),
    }
}
