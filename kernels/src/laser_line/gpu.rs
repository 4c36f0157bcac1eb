//! GPU dispatch of the laser-line kernel: one invocation per scan line, the image in one
//! binding (refused when it is over the device's binding limit).

use super::{LineImage, LineLimits, ScanAxis};
use crate::context::GpuContext;
use crate::contract::{self, host_fields, laser_line as shader, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`LaserLineKernel`] passes
/// them.
pub(crate) const BINDS: [(&str, K); 3] = [
    ("lp", K::Uniform),
    ("image", K::StorageRead),
    ("centres", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `LineParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct LineParams {
    /// Width, height, scan axis (0 columns, 1 rows), scan lines.
    size: [u32; 4],
    /// Least contrast, saturation, widest half-maximum run, second-peak share.
    limits: [f32; 4],
}
/// The host's `LineParams` field by field, checked against the shader's at compile time.
pub(crate) const LINEPARAMS_FIELDS: &[(&str, usize)] = host_fields!(LineParams, [size, limits]);
const _: () = contract::assert_struct(
    &shader::LINEPARAMS,
    std::mem::size_of::<LineParams>(),
    LINEPARAMS_FIELDS,
);

/// The compiled laser-line pipeline for one device.
pub struct LaserLineKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: gpu::Pipeline,
}

impl LaserLineKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling laser_line.wgsl", || {
            let program = gpu::Program::new(ctx, "laser_line", shader::SOURCE, shader::BINDINGS);
            let pipeline = program.pipeline(ctx, "laser_line", shader::WORKGROUP_SIZE);
            Self {
                layout: program.layout,
                pipeline,
            }
        })
    }

    /// GPU version of [`super::laser_line_cpu`].
    pub fn run(
        &self,
        ctx: &GpuContext,
        image: &LineImage<'_>,
        limits: &LineLimits,
    ) -> Result<Vec<[f32; 2]>, Error> {
        let bytes = 4 * image.pixels.len() as u64;
        if bytes > ctx.max_binding_bytes() {
            return Err(Error::TooLarge(format!(
                "a {}x{} image is {bytes} bytes, over the device's binding limit",
                image.width, image.height
            )));
        }
        ctx.checked("laser lines on the GPU", || {
            let (lines, _) = image.lines();
            let params = LineParams {
                size: [
                    image.width,
                    image.height,
                    match image.axis {
                        ScanAxis::Columns => 0,
                        ScanAxis::Rows => 1,
                    },
                    lines,
                ],
                limits: [
                    limits.min_contrast,
                    limits.saturation,
                    limits.max_width_px,
                    limits.second_peak_share,
                ],
            };
            let ubuf = gpu::uniform(ctx, &params, "line params");
            let ibuf = gpu::storage_init(ctx, bytemuck::cast_slice(image.pixels), "line image");
            let obuf = gpu::storage(ctx, 8 * u64::from(lines), "line centres");
            let bind = gpu::bind_group(
                ctx,
                "laser_line",
                &self.layout,
                shader::BINDINGS,
                &BINDS,
                [&ubuf, &ibuf, &*obuf],
            );
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            gpu::dispatch(ctx, &mut encoder, &self.pipeline, &bind, lines);
            ctx.queue.submit([encoder.finish()]);
            gpu::read_back::<[f32; 2]>(ctx, &obuf, lines as usize)
        })?
    }
}
