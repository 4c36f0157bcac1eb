//! TSDF integration kernel (`shaders/tsdf.wgsl`): one camera's range image fused into a sparse
//! volume of 8×8×8-voxel blocks, every voxel updated in place (a gather: no atomics, so the
//! device and the mirror compute the same average). This file holds the input types and the
//! entry point; `gpu.rs` the dispatch (in chunks of blocks under the binding limit) and
//! `cpu.rs` the mirror.

use crate::context::Compute;
use crate::contract::tsdf as shader;
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::integrate_cpu;
pub use gpu::TsdfKernel;

/// Voxels along a block's edge.
pub const BLOCK_EDGE: u32 = shader::BLOCK_EDGE;
/// Voxels in a block.
pub const BLOCK_VOXELS: usize = shader::BLOCK_VOXELS as usize;
/// Least incidence cosine of a pixel whose tangent plane is carried beyond a full four of seen
/// pixels (into a hole, or filled into one by the host).
pub const EXTRAPOLATION_MIN_COSINE: f32 = shader::EXTRAPOLATION_MIN_COSINE;

/// One camera's range image and model, as the kernel takes them.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Per pixel, row by row: the point seen there, camera frame (mm), and the measurement's
    /// weight in the fourth place (0 where nothing was seen).
    pub points: Vec<[f32; 4]>,
    /// Per pixel: the point's unit surface normal, camera frame, towards the camera, and the
    /// cosine of its incidence (normal against the line of sight) in the fourth place.
    pub normals: Vec<[f32; 4]>,
    /// fx, fy, cx, cy (px).
    pub intrinsics: [f32; 4],
    /// k1, k2, p1, p2, k3.
    pub distortion: [f32; 5],
    /// `T_cam_volume`: volume coordinates into the camera frame, rows [r0 r1 r2 t] (mm).
    pub t_cam_volume: [[f32; 4]; 3],
}

impl RangeImage {
    /// An image of `width` × `height` pixels that saw nothing yet.
    pub fn empty(width: u32, height: u32) -> Self {
        let pixels = width as usize * height as usize;
        Self {
            width,
            height,
            points: vec![[0.0; 4]; pixels],
            normals: vec![[0.0; 4]; pixels],
            intrinsics: [0.0; 4],
            distortion: [0.0; 5],
            t_cam_volume: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
        }
    }

    /// Whether pixel `k` saw something.
    pub fn seen(&self, k: usize) -> bool {
        self.points[k][3] > 0.0
    }
}

/// The volume's layout and the fusion's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VolumeSpec {
    /// Volume origin (mm): voxel (0, 0, 0)'s centre.
    pub origin: [f32; 3],
    /// Voxel side (mm).
    pub voxel: f32,
    /// Truncation distance (mm).
    pub truncation: f32,
    /// The largest weight a voxel accumulates (older measurements then fade).
    pub max_weight: f32,
    /// The largest depth difference, in pixel footprints (depth / fx), between four pixels
    /// that are interpolated together; beyond it they straddle an edge and are not used.
    pub max_depth_step: f32,
}

/// Checks one range image against the volume.
fn check(image: &RangeImage, blocks: &[[i32; 4]], voxels: &[[f32; 2]]) -> Result<(), Error> {
    let pixels = image.width as usize * image.height as usize;
    if image.points.len() != pixels || image.normals.len() != pixels || pixels == 0 {
        return Err(Error::Input(format!(
            "range image {}x{} with {} points and {} normals",
            image.width,
            image.height,
            image.points.len(),
            image.normals.len()
        )));
    }
    if voxels.len() != blocks.len() * BLOCK_VOXELS {
        return Err(Error::Input(format!(
            "{} voxels for {} blocks",
            voxels.len(),
            blocks.len()
        )));
    }
    Ok(())
}

/// Fuses every range image of `images`, in order, into `voxels` ((tsdf, weight) per voxel,
/// block after block in the order of `blocks`, each block's voxels x fastest, then y, then z),
/// on `compute`.
pub fn integrate(
    compute: &Compute,
    spec: &VolumeSpec,
    blocks: &[[i32; 4]],
    images: &[RangeImage],
    voxels: &mut [[f32; 2]],
) -> Result<(), Error> {
    for image in images {
        check(image, blocks, voxels)?;
    }
    match compute {
        Compute::Gpu(ctx) => TsdfKernel::new(ctx)?.integrate(ctx, spec, blocks, images, voxels),
        Compute::Cpu { threads } => {
            for image in images {
                integrate_cpu(spec, blocks, image, voxels, *threads);
            }
            Ok(())
        }
    }
}
