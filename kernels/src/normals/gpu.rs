//! GPU dispatch of the normals kernel: row tiles of the range image with one row of halo.

use super::super::triangulate::TriangulateSetup;
use crate::context::GpuContext;
use crate::contract::{self, host_fields, normals as shader, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`NormalsKernel`] passes
/// them.
pub(crate) const BINDS: [(&str, K); 3] = [
    ("np", K::Uniform),
    ("range_points", K::StorageRead),
    ("normals_out", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `NormalParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct NormalParams {
    /// Image width, tile rows, first output row in the tile, output rows.
    info: [u32; 4],
    /// Largest neighbour step in camera-pixel footprints, mean camera focal length; padding.
    limits: [f32; 4],
}
/// The host's `NormalParams` field by field, checked against the shader's at compile time.
pub(crate) const NORMALPARAMS_FIELDS: &[(&str, usize)] = host_fields!(NormalParams, [info, limits]);
const _: () = contract::assert_struct(
    &shader::NORMALPARAMS,
    std::mem::size_of::<NormalParams>(),
    NORMALPARAMS_FIELDS,
);

/// The compiled normals pipeline for one device.
pub struct NormalsKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: gpu::Pipeline,
}

impl NormalsKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling normals.wgsl", || {
            let program = gpu::Program::new(ctx, "normals", shader::SOURCE, shader::BINDINGS);
            let pipeline = program.pipeline(ctx, "normals", shader::WORKGROUP_SIZE);
            Self {
                layout: program.layout,
                pipeline,
            }
        })
    }

    /// GPU version of [`super::normals_cpu`], in row tiles with one row of halo.
    pub fn normals(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        points: &[[f32; 4]],
        max_step_footprints: f32,
    ) -> Result<Vec<[f32; 4]>, Error> {
        ctx.checked("normals on the GPU", || {
            self.normal_tiles(ctx, setup, points, max_step_footprints)
        })?
    }

    fn normal_tiles(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        points: &[[f32; 4]],
        max_step_footprints: f32,
    ) -> Result<Vec<[f32; 4]>, Error> {
        let w = setup.width as usize;
        let h = setup.height as usize;
        let max_rows = (ctx.max_binding_bytes() as usize / (16 * w.max(1)))
            .saturating_sub(2)
            .max(1);
        let mut out = Vec::with_capacity(points.len());
        let mut row = 0usize;
        while row < h {
            let rows = max_rows.min(h - row);
            let t0 = row.saturating_sub(1);
            let t1 = (row + rows + 1).min(h);
            let ibuf = gpu::storage_init(
                ctx,
                bytemuck::cast_slice(&points[t0 * w..t1 * w]),
                "range points",
            );
            let tile = (t1 - t0, row - t0, rows);
            let obuf = self.normals_of(ctx, setup, &ibuf, tile, max_step_footprints);
            out.extend(gpu::read_back::<[f32; 4]>(ctx, &obuf, rows * w)?);
            row += rows;
        }
        Ok(out)
    }

    /// Submits the normals of the whole range image `points`, already on the device (one
    /// binding), and returns the buffer they go to (one (nx, ny, nz, valid) per pixel).
    pub fn normals_on_device<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        points: &wgpu::Buffer,
        max_step_footprints: f32,
    ) -> gpu::Pooled<'c> {
        let h = setup.height as usize;
        self.normals_of(ctx, setup, points, (h, 0, h), max_step_footprints)
    }

    /// Submits the normals of `out_rows` rows from row `first_out_row` of a range-image tile of
    /// `tile_rows` rows in `points`, and returns the buffer they go to.
    fn normals_of<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        points: &wgpu::Buffer,
        (tile_rows, first_out_row, out_rows): (usize, usize, usize),
        max_step_footprints: f32,
    ) -> gpu::Pooled<'c> {
        let w = setup.width as usize;
        let params = NormalParams {
            info: [
                setup.width,
                tile_rows as u32,
                first_out_row as u32,
                out_rows as u32,
            ],
            limits: [
                max_step_footprints,
                0.5 * (setup.camera.fx + setup.camera.fy),
                0.0,
                0.0,
            ],
        };
        let ubuf = gpu::uniform(ctx, &params, "normal params");
        let obuf = gpu::storage(ctx, (out_rows * w * 16) as u64, "normals");
        let bind = gpu::bind_group(
            ctx,
            "normals",
            &self.layout,
            shader::BINDINGS,
            &BINDS,
            [&ubuf, points, &*obuf],
        );
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(
            ctx,
            &mut encoder,
            &self.pipeline,
            &bind,
            (out_rows * w) as u32,
        );
        ctx.queue.submit([encoder.finish()]);
        obuf
    }
}
