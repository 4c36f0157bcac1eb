//! Fusion: every view's range images integrated into one sparse TSDF volume (the `tsdf`
//! kernel, on the GPU or its mirror), weighted by decoding quality and incidence, and its zero
//! level meshed (surface nets), islands removed.

mod range;
mod surface;
mod volume;

use arch3d_kernels::tsdf::{self, VolumeSpec};
use arch3d_kernels::Compute;
use nalgebra::Isometry3;

use crate::ply::CloudPoint;
use crate::rig::Rig;
use crate::scan::Cancel;
use crate::{Error, Result};

pub use range::{fill_holes, range_images, refine_normals};
pub use surface::{extract_surface, remove_islands, SurfaceMesh};
pub use volume::{Volume, VOXEL_BYTES};

/// How views are fused and meshed (a scan record, `arch3d-scan/1`, keeps them).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuseOptions {
    /// Voxel side (µm).
    pub voxel_um: f64,
    /// Truncation distance in voxels (at least 2: see `extract_surface`).
    pub truncation_voxels: f64,
    /// A voxel stops gaining weight here (measurements of one view weigh up to 1 each).
    pub max_weight: f32,
    /// The least weight a voxel needs to count as seen when meshing.
    pub min_weight: f32,
    /// A range image's pixels that saw nothing take the nearest seen pixel's point within
    /// this many pixels ([`fill_holes`]).
    pub fill_radius_px: u32,
    /// Four pixels are interpolated only when their depths differ by at most this many pixel
    /// footprints (depth / focal length).
    pub max_depth_step_footprints: f64,
    /// The most bytes the volume may take.
    pub memory_budget_bytes: usize,
    /// Components with fewer than this share of the largest one's triangles are removed.
    pub island_share: f64,
}

impl Default for FuseOptions {
    /// 50 µm voxels (a tenth of a cusp's fine detail, a quarter of the scanner's point
    /// spacing), a truncation of 4 voxels (0.2 mm, several times the noise), weight up to 64,
    /// a voxel counted as seen from any weight at all (1e-3: decoding qualities run from 0.04
    /// to 0.2 on a simulated arch, and the average needs no threshold), holes filled 2 pixels
    /// out (a speckled image keeps few holes wider: at a third of the pixels refused, one
    /// pixel in 2·10⁵ has no seen pixel within 2), interpolation across depth steps of up to
    /// 12 footprints (a surface at 80° to the view steps 5.7 a pixel, 8 across the four
    /// pixels' diagonal), a 2 GiB budget, islands under 5 % of the arch removed.
    fn default() -> Self {
        Self {
            voxel_um: 50.0,
            truncation_voxels: 4.0,
            max_weight: 64.0,
            min_weight: 1e-3,
            fill_radius_px: 2,
            max_depth_step_footprints: 12.0,
            memory_budget_bytes: 2 << 30,
            island_share: 0.05,
        }
    }
}

/// One view to fuse: its points in the arch frame (each with the rig camera that saw it and
/// its pixel) and the view's `T_arch_scanner`.
#[derive(Debug, Clone, Copy)]
pub struct FusionView<'a> {
    /// Points, arch frame (mm).
    pub points: &'a [CloudPoint],
    /// The view's scanner pose in the arch frame.
    pub t_arch_scanner: Isometry3<f64>,
}

/// What [`fuse`] has done, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FuseProgress {
    /// The volume is allocated: `blocks` blocks, `bytes` bytes.
    Allocated {
        /// Blocks.
        blocks: usize,
        /// Bytes.
        bytes: usize,
    },
    /// Range images are integrated.
    Integrated {
        /// Range images.
        images: usize,
    },
    /// The mesh is extracted.
    Meshed {
        /// Triangles.
        triangles: usize,
    },
}

/// The volume's layout for `options`, its origin the arch frame's.
pub fn volume_spec(options: &FuseOptions) -> Result<VolumeSpec> {
    let voxel = (options.voxel_um / 1000.0) as f32;
    if !(options.voxel_um > 0.0 && options.voxel_um.is_finite()) {
        return Err(Error::Usage(format!(
            "voxel size {} µm must be positive",
            options.voxel_um
        )));
    }
    if !(options.truncation_voxels >= 2.0 && options.truncation_voxels <= 8.0) {
        return Err(Error::Usage(format!(
            "truncation {} voxels: between 2 (a cell's diagonal) and 8 (a block)",
            options.truncation_voxels
        )));
    }
    Ok(VolumeSpec {
        origin: [0.0; 3],
        voxel,
        truncation: voxel * options.truncation_voxels as f32,
        max_weight: options.max_weight,
        max_depth_step: options.max_depth_step_footprints as f32,
    })
}

/// Fuses `views` (of the cameras of `rig`) into a volume on `compute` and meshes it.
pub fn fuse(
    compute: &Compute,
    rig: &Rig,
    views: &[FusionView],
    options: &FuseOptions,
    (progress, cancel): (&mut dyn FnMut(FuseProgress), &Cancel),
) -> Result<SurfaceMesh> {
    let spec = volume_spec(options)?;
    let mut volume = Volume::allocate(
        spec,
        views
            .iter()
            .flat_map(|v| v.points.iter().map(|p| p.position)),
        options.memory_budget_bytes,
    )?;
    progress(FuseProgress::Allocated {
        blocks: volume.blocks.len(),
        bytes: volume.bytes(),
    });
    cancel.check()?;
    // One view's range images at a time (32 bytes a pixel: 84 MB for the modern rig's two
    // cameras), built, integrated and dropped before the next view's.
    let mut integrated = 0;
    for view in views {
        cancel.check()?;
        let images = range_images(
            rig,
            std::slice::from_ref(view),
            options.fill_radius_px,
            compute.host_threads(),
        )?;
        tsdf::integrate(compute, &spec, &volume.blocks, &images, &mut volume.voxels)?;
        integrated += images.len();
    }
    progress(FuseProgress::Integrated { images: integrated });
    cancel.check()?;
    let mut surface = extract_surface(&volume, options.min_weight);
    remove_islands(&mut surface, options.island_share);
    progress(FuseProgress::Meshed {
        triangles: surface.mesh.triangles.len(),
    });
    Ok(surface)
}
