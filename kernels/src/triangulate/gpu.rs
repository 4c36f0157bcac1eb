//! GPU dispatch of the triangulation kernel: tiles of pixels under the binding limit.

use super::{check_lengths, Decoded, DeviceDecoded, TriangulateSetup};
use crate::context::GpuContext;
use crate::contract::{self, host_fields, triangulate as shader, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order
/// [`TriangulateKernel::triangulate_on_device`] passes them.
pub(crate) const BINDS: [(&str, K); 6] = [
    ("tp", K::Uniform),
    ("col_coord", K::StorageRead),
    ("col_quality", K::StorageRead),
    ("row_coord", K::StorageRead),
    ("row_quality", K::StorageRead),
    ("points", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `TriParams`: both lenses, `T_proj_cam`, and the tile.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct TriParams {
    /// Camera fx fy cx cy.
    cam_k: [f32; 4],
    /// Camera k1 k2 p1 p2.
    cam_d: [f32; 4],
    /// Camera k3, then padding.
    cam_d2: [f32; 4],
    /// Projector fx fy cx cy.
    proj_k: [f32; 4],
    /// Projector k1 k2 p1 p2.
    proj_d: [f32; 4],
    /// Projector k3, then padding.
    proj_d2: [f32; 4],
    /// The rows of R_proj_cam, each with its component of t_proj_cam in w.
    rt0: [f32; 4],
    rt1: [f32; 4],
    rt2: [f32; 4],
    /// Image width, first pixel of the tile, its pixel count, 1 when rows are decoded.
    info: [u32; 4],
}
/// The host's `TriParams` field by field, checked against the shader's at compile time.
pub(crate) const TRIPARAMS_FIELDS: &[(&str, usize)] = host_fields!(
    TriParams,
    [cam_k, cam_d, cam_d2, proj_k, proj_d, proj_d2, rt0, rt1, rt2, info]
);
const _: () = contract::assert_struct(
    &shader::TRIPARAMS,
    std::mem::size_of::<TriParams>(),
    TRIPARAMS_FIELDS,
);

/// The shader's parameters for `count` pixels from `first_pixel`.
fn tri_params(setup: &TriangulateSetup, first_pixel: u32, count: u32, use_rows: bool) -> TriParams {
    let c = &setup.camera;
    let p = &setup.projector;
    let r = &setup.r_proj_cam;
    let t = &setup.t_proj_cam;
    TriParams {
        cam_k: [c.fx, c.fy, c.cx, c.cy],
        cam_d: [c.dist[0], c.dist[1], c.dist[2], c.dist[3]],
        cam_d2: [c.dist[4], 0.0, 0.0, 0.0],
        proj_k: [p.fx, p.fy, p.cx, p.cy],
        proj_d: [p.dist[0], p.dist[1], p.dist[2], p.dist[3]],
        proj_d2: [p.dist[4], 0.0, 0.0, 0.0],
        rt0: [r[0][0], r[0][1], r[0][2], t[0]],
        rt1: [r[1][0], r[1][1], r[1][2], t[1]],
        rt2: [r[2][0], r[2][1], r[2][2], t[2]],
        info: [setup.width, first_pixel, count, u32::from(use_rows)],
    }
}

/// The compiled triangulation pipeline for one device.
pub struct TriangulateKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: gpu::Pipeline,
}

impl TriangulateKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling triangulate.wgsl", || {
            let program = gpu::Program::new(ctx, "triangulate", shader::SOURCE, shader::BINDINGS);
            let pipeline = program.pipeline(ctx, "triangulate", shader::WORKGROUP_SIZE);
            Self {
                layout: program.layout,
                pipeline,
            }
        })
    }

    /// GPU version of [`super::triangulate_cpu`], in tiles of pixels under the binding limit.
    pub fn triangulate(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        decoded: &Decoded,
    ) -> Result<Vec<[f32; 4]>, Error> {
        check_lengths(setup, decoded)?;
        ctx.checked("triangulating on the GPU", || {
            self.triangulate_tiles(ctx, setup, decoded)
        })?
    }

    fn triangulate_tiles(
        &self,
        ctx: &GpuContext,
        setup: &TriangulateSetup,
        decoded: &Decoded,
    ) -> Result<Vec<[f32; 4]>, Error> {
        let n = decoded.col.len();
        let per_tile = ((ctx.max_binding_bytes() / 16) as usize)
            .min(u32::MAX as usize / 2)
            .max(1);
        let mut out = Vec::with_capacity(n);
        let mut start = 0usize;
        while start < n {
            let count = per_tile.min(n - start);
            let range = start..start + count;
            let upload = |v: &[f32], label| {
                gpu::storage_init(ctx, bytemuck::cast_slice(&v[range.clone()]), label)
            };
            let col = (
                upload(decoded.col, "columns"),
                upload(decoded.col_quality, "column quality"),
            );
            let row = decoded
                .row
                .map(|(r, q)| (upload(r, "rows"), upload(q, "row quality")));
            let inputs = DeviceDecoded {
                col: (&col.0, &col.1),
                row: row.as_ref().map(|(r, q)| (r, q)),
            };
            let points = self.triangulate_on_device(ctx, setup, inputs, start, count);
            out.extend(gpu::read_back::<[f32; 4]>(ctx, &points, count)?);
            start += count;
        }
        Ok(out)
    }

    /// Submits the triangulation of the `count` pixels from image pixel `first_pixel`, whose
    /// decoded axes are already on the device (one f32 per pixel, from `first_pixel`), and
    /// returns the buffer the points go to (`count` × (x, y, z, valid)). `count` × 16 bytes
    /// must fit the device's binding limit.
    pub fn triangulate_on_device<'c>(
        &self,
        ctx: &'c GpuContext,
        setup: &TriangulateSetup,
        decoded: DeviceDecoded,
        first_pixel: usize,
        count: usize,
    ) -> gpu::Pooled<'c> {
        let params = tri_params(
            setup,
            first_pixel as u32,
            count as u32,
            decoded.row.is_some(),
        );
        let ubuf = gpu::uniform(ctx, &params, "triangulate params");
        let points = gpu::storage(ctx, (count * 16) as u64, "points");
        // Without rows the row bindings repeat the columns (the kernel does not read them).
        let (row, row_quality) = decoded.row.unwrap_or(decoded.col);
        let buffers = [
            &ubuf,
            decoded.col.0,
            decoded.col.1,
            row,
            row_quality,
            &*points,
        ];
        let bind = gpu::bind_group(
            ctx,
            "triangulate",
            &self.layout,
            shader::BINDINGS,
            &BINDS,
            buffers,
        );
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(ctx, &mut encoder, &self.pipeline, &bind, count as u32);
        ctx.queue.submit([encoder.finish()]);
        points
    }
}
