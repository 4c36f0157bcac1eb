//! Triangulation kernel (`shaders/triangulate.wgsl`): decoded pixels to 3D points in the camera
//! frame. This file holds the inputs and the entry point; `gpu.rs` the dispatch and `cpu.rs`
//! the mirror.
//!
//! Column only: the camera ray meets the projector column surface. With a distortion-free
//! projector that surface is the plane of Arch3D's Eq. 12; with distortion, Newton steps on the
//! depth along the ray, from that plane's point (at most six, until a step moves the depth by
//! less than 1e-6 of itself), reach the point whose distorted projection has exactly the
//! decoded column. Column and row: the
//! midpoint of the two rays, refined by three Gauss–Newton steps on the reprojection error in
//! both devices (in pixels).

use crate::context::Compute;
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::{camera_rays, distort_f32, triangulate_cpu, triangulate_span};
pub use gpu::TriangulateKernel;

/// A pinhole lens with OpenCV's k1 k2 p1 p2 k3 distortion, in f32 for the kernels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LensF32 {
    /// Focal length in pixels along x.
    pub fx: f32,
    /// Focal length in pixels along y.
    pub fy: f32,
    /// Principal point column.
    pub cx: f32,
    /// Principal point row.
    pub cy: f32,
    /// k1 k2 p1 p2 k3.
    pub dist: [f32; 5],
}

/// Everything the triangulation needs besides the decoded coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulateSetup {
    /// The camera.
    pub camera: LensF32,
    /// The projector (an inverse camera).
    pub projector: LensF32,
    /// Rotation of `T_proj_cam` (maps camera coordinates into the projector frame), row-major.
    pub r_proj_cam: [[f32; 3]; 3],
    /// Translation of `T_proj_cam`, in the rig's length unit.
    pub t_proj_cam: [f32; 3],
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// Per pixel: projector column and its quality, and optionally the row and its quality.
#[derive(Debug, Clone, Copy)]
pub struct Decoded<'a> {
    /// Projector column per camera pixel (NaN where invalid).
    pub col: &'a [f32],
    /// Quality of the column (0 where invalid).
    pub col_quality: &'a [f32],
    /// Projector row and its quality, when rows were decoded.
    pub row: Option<(&'a [f32], &'a [f32])>,
}

/// Decoded axes already on the device, as the decode kernel leaves them: per axis a coordinate
/// and a quality buffer of one f32 per pixel.
#[derive(Clone, Copy)]
pub struct DeviceDecoded<'a> {
    /// Projector columns and their quality.
    pub col: (&'a wgpu::Buffer, &'a wgpu::Buffer),
    /// Projector rows and their quality, when decoded (then the two-view point is used).
    pub row: Option<(&'a wgpu::Buffer, &'a wgpu::Buffer)>,
}

/// Triangulates every pixel; the result holds (x, y, z, 1) for a point and zeros for none.
pub fn triangulate(
    compute: &Compute,
    setup: &TriangulateSetup,
    decoded: &Decoded,
) -> Result<Vec<[f32; 4]>, Error> {
    check_lengths(setup, decoded)?;
    match compute {
        Compute::Gpu(ctx) => TriangulateKernel::new(ctx)?.triangulate(ctx, setup, decoded),
        Compute::Cpu { threads } => Ok(triangulate_cpu(setup, decoded, *threads)),
    }
}

/// An error unless every decoded array holds one value per pixel.
fn check_lengths(setup: &TriangulateSetup, d: &Decoded) -> Result<(), Error> {
    let n = setup.width as usize * setup.height as usize;
    let mut lens = vec![d.col.len(), d.col_quality.len()];
    if let Some((r, q)) = d.row {
        lens.extend([r.len(), q.len()]);
    }
    if lens.iter().any(|&l| l != n) {
        return Err(Error::Input(format!(
            "decoded arrays of lengths {lens:?} for {n} pixels"
        )));
    }
    Ok(())
}
