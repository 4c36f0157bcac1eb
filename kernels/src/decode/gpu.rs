//! GPU dispatch of the decode kernel: row tiles of the frame stack under the binding limit,
//! each tile's plans decoded by the shader's three passes.

use super::{resize_outputs, AxisDecode, AxisKind, AxisPlan, FrameView, Samples};
use crate::context::GpuContext;
use crate::contract::{self, decode as shader, host_fields, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`DecodeKernel`] passes
/// them.
pub(crate) const BINDS: [(&str, K); 7] = [
    ("geo", K::Uniform),
    ("plan", K::Uniform),
    ("frames", K::StorageRead),
    ("codes", K::StorageReadWrite),
    ("coord", K::StorageReadWrite),
    ("quality", K::StorageReadWrite),
    ("crossing", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct Geometry {
    width: u32,
    tile_rows: u32,
    out_row0: u32,
    out_rows: u32,
    frame_stride: u32,
    sample_bits: u32,
    level_scale: f32,
    _pad: u32,
}
/// The host's `Geometry` field by field, checked against the shader's at compile time.
pub(crate) const GEOMETRY_FIELDS: &[(&str, usize)] = host_fields!(
    Geometry,
    [
        width,
        tile_rows,
        out_row0,
        out_rows,
        frame_stride,
        sample_bits,
        level_scale,
        _pad
    ]
);
const _: () = contract::assert_struct(
    &shader::GEOMETRY,
    std::mem::size_of::<Geometry>(),
    GEOMETRY_FIELDS,
);
/// The host's `AxisPlan` field by field, checked against the shader's at compile time.
pub(crate) const PLAN_FIELDS: &[(&str, usize)] = host_fields!(
    AxisPlan,
    [
        kind,
        white,
        black,
        gray_first,
        gray_bits,
        gray_inverse,
        phase_first,
        phase_steps,
        cue_first,
        cue_steps,
        scan_axis,
        search_radius,
        stripe_width,
        stripe_count,
        phase_period,
        cue_period,
        extent,
        shadow_threshold,
        min_modulation,
        fit_lines,
        min_modulation_ratio,
        max_stripe_offset,
        coord_scale,
        pad
    ]
);
const _: () = contract::assert_struct(&shader::PLAN, std::mem::size_of::<AxisPlan>(), PLAN_FIELDS);

/// The compiled decode pipelines for one device.
pub struct DecodeKernel {
    layout: wgpu::BindGroupLayout,
    classify: gpu::Pipeline,
    crossings: gpu::Pipeline,
    refine: gpu::Pipeline,
}

impl DecodeKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling decode.wgsl", || Self::build(ctx))
    }

    fn build(ctx: &GpuContext) -> Self {
        let program = gpu::Program::new(ctx, "decode", shader::SOURCE, shader::BINDINGS);
        Self {
            classify: program.pipeline(ctx, "classify", shader::WORKGROUP_SIZE),
            crossings: program.pipeline(ctx, "crossings", shader::WORKGROUP_SIZE),
            refine: program.pipeline(ctx, "refine", shader::WORKGROUP_SIZE),
            layout: program.layout,
        }
    }

    /// Decodes every plan, in row tiles that fit the device's binding limit.
    pub fn run(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
    ) -> Result<Vec<AxisDecode>, Error> {
        self.run_with_budget(ctx, view, plans, ctx.max_binding_bytes())
    }

    /// As [`DecodeKernel::run`], with tiles sized for a binding of at most `budget_bytes`
    /// (tests use a small budget to exercise the tiling).
    pub fn run_with_budget(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        budget_bytes: u64,
    ) -> Result<Vec<AxisDecode>, Error> {
        let mut results = Vec::new();
        resize_outputs(&mut results, plans.len(), view.pixels());
        ctx.checked("decoding on the GPU", || {
            self.for_each_tile(ctx, view, plans, budget_bytes, 4, |tile| {
                tile.read_back_into(ctx, view.width as usize, &mut results)
            })
        })??;
        Ok(results)
    }

    /// Decodes every plan in row tiles and hands each tile, its decode submitted but still on
    /// the device, to `on_tile` (which may read it back, or run further kernels on it). Tiles
    /// hold as many rows as fit `budget_bytes` per binding: the frames with the plans' halo
    /// rows, and `out_bytes_per_pixel` per output pixel for what `on_tile` makes of a tile (4
    /// for a coordinate; 16 for a point).
    pub fn for_each_tile(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        budget_bytes: u64,
        out_bytes_per_pixel: u64,
        mut on_tile: impl FnMut(&DeviceTile<'_>) -> Result<(), Error>,
    ) -> Result<(), Error> {
        view.check(plans)?;
        let width = view.width as usize;
        let height = view.height as usize;
        let (bytes_per_sample, sample_bits) = match view.samples {
            Samples::U8(_) => (1usize, 8u32),
            Samples::U16(_) => (2, 16),
        };
        let halo = plans.iter().map(AxisPlan::halo_rows).max().unwrap_or(0) as usize;
        // Samples per frame in the tile, rounded so every frame starts on a 4-byte boundary.
        let row_bytes = (width * bytes_per_sample * view.frames as usize) as u64;
        let max_tile_rows = (budget_bytes / row_bytes.max(1)).saturating_sub(1) as usize;
        let out_row_bytes = (width as u64 * out_bytes_per_pixel.max(4)).max(1);
        let out_rows_per_tile = max_tile_rows
            .saturating_sub(2 * halo)
            .min((budget_bytes / out_row_bytes) as usize)
            .min(height);
        if out_rows_per_tile == 0 {
            return Err(Error::TooLarge(format!(
                "one row of {} frames of width {width} with a halo of {halo} rows exceeds the \
                 {budget_bytes}-byte binding limit",
                view.frames
            )));
        }
        let mut row = 0usize;
        while row < height {
            let out_rows = out_rows_per_tile.min(height - row);
            let tile_row0 = row.saturating_sub(halo);
            let tile_end = (row + out_rows + halo).min(height);
            let tile = self.run_tile(
                ctx,
                view,
                plans,
                (tile_row0, tile_end - tile_row0),
                (row, out_rows),
                sample_bits,
            );
            on_tile(&tile)?;
            row += out_rows;
        }
        Ok(())
    }

    /// Submits the decode of every plan over the image rows `tile_row0..+tile_rows`, for the
    /// output rows `first_out_row..+out_rows` within them.
    fn run_tile<'c>(
        &self,
        ctx: &'c GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        (tile_row0, tile_rows): (usize, usize),
        (first_out_row, out_rows): (usize, usize),
        sample_bits: u32,
    ) -> DeviceTile<'c> {
        let width = view.width as usize;
        let tile_pixels = width * tile_rows;
        let samples_per_word = (32 / sample_bits) as usize;
        let frame_stride = tile_pixels.div_ceil(samples_per_word) * samples_per_word;
        let bytes_per_sample = (sample_bits / 8) as usize;
        let frames_buf = gpu::storage(
            ctx,
            (frame_stride * bytes_per_sample * view.frames as usize) as u64,
            "frames",
        );
        let start = tile_row0 * width;
        for f in 0..view.frames as usize {
            let range = f * view.pixels() + start..f * view.pixels() + start + tile_pixels;
            let bytes: &[u8] = match view.samples {
                Samples::U8(s) => &s[range],
                Samples::U16(s) => bytemuck::cast_slice(&s[range]),
            };
            gpu::write_padded(
                ctx,
                &frames_buf,
                (f * frame_stride * bytes_per_sample) as u64,
                bytes,
            );
        }
        let geometry = Geometry {
            width: view.width,
            tile_rows: tile_rows as u32,
            out_row0: (first_out_row - tile_row0) as u32,
            out_rows: out_rows as u32,
            frame_stride: frame_stride as u32,
            sample_bits,
            level_scale: view.level_scale,
            _pad: 0,
        };
        let geo_buf = gpu::uniform(ctx, &geometry, "geometry");
        let codes = gpu::storage(ctx, (tile_pixels * 4) as u64, "codes");
        let crossing = gpu::storage(ctx, (tile_pixels * 8) as u64, "crossing");
        let out_pixels = out_rows * width;
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let mut axes = Vec::with_capacity(plans.len());
        for plan in plans {
            let coord = gpu::storage(ctx, (out_pixels * 4) as u64, "coord");
            let quality = gpu::storage(ctx, (out_pixels * 4) as u64, "quality");
            let plan_buf = gpu::uniform(ctx, plan, "plan");
            let buffers = [
                &geo_buf,
                &plan_buf,
                &*frames_buf,
                &*codes,
                &*coord,
                &*quality,
                &*crossing,
            ];
            let bind = gpu::bind_group(
                ctx,
                "decode",
                &self.layout,
                shader::BINDINGS,
                &BINDS,
                buffers,
            );
            // The plans share the codes and crossings scratch: their passes run in order.
            gpu::dispatch(ctx, &mut encoder, &self.classify, &bind, tile_pixels as u32);
            if plan.kind == AxisKind::Gray as u32 {
                gpu::dispatch(
                    ctx,
                    &mut encoder,
                    &self.crossings,
                    &bind,
                    tile_pixels as u32,
                );
                gpu::dispatch(ctx, &mut encoder, &self.refine, &bind, out_pixels as u32);
            }
            axes.push((coord, quality));
        }
        ctx.queue.submit([encoder.finish()]);
        DeviceTile {
            first_row: first_out_row,
            rows: out_rows,
            axes,
        }
    }
}

/// One row tile decoded on the device ([`DecodeKernel::for_each_tile`]): `rows` output rows
/// from image row `first_row`, and per plan its coordinate and quality buffers (`rows` × width
/// f32 each, row-major).
pub struct DeviceTile<'c> {
    /// First image row of the tile's output.
    pub first_row: usize,
    /// Output rows.
    pub rows: usize,
    /// Per plan, in plan order: coordinates and qualities.
    pub axes: Vec<(gpu::Pooled<'c>, gpu::Pooled<'c>)>,
}

impl DeviceTile<'_> {
    /// Reads the tile's decoded axes back into their rows of `out`, one whole-image output
    /// per plan (`width` pixels a row).
    pub fn read_back_into(
        &self,
        ctx: &GpuContext,
        width: usize,
        out: &mut [AxisDecode],
    ) -> Result<(), Error> {
        let (at, n) = (self.first_row * width, self.rows * width);
        for ((coord, quality), axis) in self.axes.iter().zip(out.iter_mut()) {
            axis.coord[at..at + n].copy_from_slice(&gpu::read_back::<f32>(ctx, coord, n)?);
            axis.quality[at..at + n].copy_from_slice(&gpu::read_back::<f32>(ctx, quality, n)?);
        }
        Ok(())
    }
}
