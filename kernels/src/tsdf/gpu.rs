//! GPU dispatch of the TSDF kernel: the volume in chunks of whole blocks under the binding
//! limit, each chunk uploaded once, every range image integrated into it, and read back.

use super::{RangeImage, VolumeSpec, BLOCK_VOXELS};
use crate::context::GpuContext;
use crate::contract::{self, host_fields, tsdf as shader, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`TsdfKernel`] passes them.
pub(crate) const BINDS: [(&str, K); 5] = [
    ("tp", K::Uniform),
    ("block_coords", K::StorageRead),
    ("pixel_point", K::StorageRead),
    ("pixel_normal", K::StorageRead),
    ("voxels", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `TsdfParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct TsdfParams {
    /// `T_cam_volume`, row by row with the translation in w.
    cam_r0: [f32; 4],
    cam_r1: [f32; 4],
    cam_r2: [f32; 4],
    /// fx, fy, cx, cy.
    intrinsics: [f32; 4],
    /// k1, k2, p1, p2.
    dist: [f32; 4],
    /// Volume origin, voxel side.
    grid: [f32; 4],
    /// Truncation, largest weight, k3, largest depth step.
    limits: [f32; 4],
    /// Image width, height, voxels in this dispatch, unused.
    sizes: [u32; 4],
}
/// The host's `TsdfParams` field by field, checked against the shader's at compile time.
pub(crate) const TSDFPARAMS_FIELDS: &[(&str, usize)] = host_fields!(
    TsdfParams,
    [cam_r0, cam_r1, cam_r2, intrinsics, dist, grid, limits, sizes]
);
const _: () = contract::assert_struct(
    &shader::TSDFPARAMS,
    std::mem::size_of::<TsdfParams>(),
    TSDFPARAMS_FIELDS,
);

/// The compiled integration for one device.
pub struct TsdfKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: gpu::Pipeline,
}

impl TsdfKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling tsdf.wgsl", || {
            let program = gpu::Program::new(ctx, "tsdf", shader::SOURCE, shader::BINDINGS);
            Self {
                pipeline: program.pipeline(ctx, "integrate", shader::WORKGROUP_SIZE),
                layout: program.layout,
            }
        })
    }

    /// GPU version of [`super::integrate_cpu`] over every image.
    pub fn integrate(
        &self,
        ctx: &GpuContext,
        spec: &VolumeSpec,
        blocks: &[[i32; 4]],
        images: &[RangeImage],
        voxels: &mut [[f32; 2]],
    ) -> Result<(), Error> {
        let limit = ctx.max_binding_bytes() as usize;
        let largest_image = images
            .iter()
            .map(|i| 16 * i.points.len())
            .max()
            .unwrap_or(0);
        if largest_image > limit {
            return Err(Error::TooLarge(format!(
                "a range image of {largest_image} bytes, over the device's {limit}-byte binding"
            )));
        }
        let chunk_blocks = (limit / (8 * BLOCK_VOXELS)).max(1);
        ctx.checked("TSDF integration on the GPU", || {
            let uploaded: Vec<[wgpu::Buffer; 2]> = images
                .iter()
                .map(|im| {
                    [
                        gpu::storage_init(ctx, bytemuck::cast_slice(&im.points), "pixel points"),
                        gpu::storage_init(ctx, bytemuck::cast_slice(&im.normals), "pixel normals"),
                    ]
                })
                .collect();
            for (b0, chunk) in blocks.chunks(chunk_blocks).enumerate() {
                let first = b0 * chunk_blocks * BLOCK_VOXELS;
                let count = chunk.len() * BLOCK_VOXELS;
                let part = &mut voxels[first..first + count];
                let coords = gpu::storage_init(ctx, bytemuck::cast_slice(chunk), "block coords");
                let vox = gpu::storage_init(ctx, bytemuck::cast_slice(part), "voxels");
                let mut encoder = ctx.device.create_command_encoder(&Default::default());
                // One uniform per image, all dispatches in one submission.
                let mut uniforms = Vec::with_capacity(images.len());
                for (im, [points, normals]) in images.iter().zip(&uploaded) {
                    let t = im.t_cam_volume;
                    let d = im.distortion;
                    let params = TsdfParams {
                        cam_r0: t[0],
                        cam_r1: t[1],
                        cam_r2: t[2],
                        intrinsics: im.intrinsics,
                        dist: [d[0], d[1], d[2], d[3]],
                        grid: [spec.origin[0], spec.origin[1], spec.origin[2], spec.voxel],
                        limits: [spec.truncation, spec.max_weight, d[4], spec.max_depth_step],
                        sizes: [im.width, im.height, count as u32, 0],
                    };
                    uniforms.push(gpu::uniform(ctx, &params, "tsdf params"));
                    let u = uniforms.last().expect("just pushed");
                    let bind = gpu::bind_group(
                        ctx,
                        "tsdf",
                        &self.layout,
                        shader::BINDINGS,
                        &BINDS,
                        [u, &coords, points, normals, &vox],
                    );
                    gpu::dispatch(ctx, &mut encoder, &self.pipeline, &bind, count as u32);
                }
                ctx.queue.submit([encoder.finish()]);
                part.copy_from_slice(&gpu::read_back::<[f32; 2]>(ctx, &vox, count)?);
            }
            Ok(())
        })?
    }
}
