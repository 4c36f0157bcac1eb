//! Normals kernel (`shaders/normals.wgsl`): the normal of each point of a range image from
//! [`crate::triangulate`], the cross product of its central differences (one-sided at holes
//! and at steps longer than `max_step_footprints` pixel footprints), oriented towards the
//! camera. This file holds the entry point; `gpu.rs` the dispatch and `cpu.rs` the mirror.

use crate::context::Compute;
use crate::triangulate::TriangulateSetup;
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::{normal_at, normals_cpu};
pub use gpu::NormalsKernel;

/// Normals of a range image of points from [`crate::triangulate::triangulate`]: (nx, ny, nz, 1), or zeros.
pub fn normals(
    compute: &Compute,
    setup: &TriangulateSetup,
    points: &[[f32; 4]],
    max_step_footprints: f32,
) -> Result<Vec<[f32; 4]>, Error> {
    if points.len() != setup.width as usize * setup.height as usize {
        return Err(Error::Input(format!(
            "{} points for a {}x{} range image",
            points.len(),
            setup.width,
            setup.height
        )));
    }
    match compute {
        Compute::Gpu(ctx) => {
            NormalsKernel::new(ctx)?.normals(ctx, setup, points, max_step_footprints)
        }
        Compute::Cpu { threads } => Ok(normals_cpu(setup, points, max_step_footprints, *threads)),
    }
}
