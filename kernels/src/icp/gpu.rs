//! GPU dispatch of ICP's normal equations: the query of `nn.wgsl` and the reduction of
//! `icp.wgsl` in one submission per linearisation, one read-back of the workgroups' sums.

use super::{Linearisation, NormalEquations};
use crate::context::GpuContext;
use crate::contract::{self, host_fields, icp as shader, BindingKind as K};
use crate::nn::DeviceGrid;
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`DeviceReduce`] passes
/// them.
pub(crate) const BINDS: [(&str, K); 6] = [
    ("ip", K::Uniform),
    ("source_points", K::StorageRead),
    ("target_points", K::StorageRead),
    ("target_normals", K::StorageRead),
    ("matches", K::StorageRead),
    ("partial_sums", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `IcpParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct IcpParams {
    /// The source's transform, row by row with the translation in w.
    rot0: [f32; 4],
    rot1: [f32; 4],
    rot2: [f32; 4],
    /// Rotation centre (mm), Tukey's scale (mm).
    centre: [f32; 4],
    /// Source count, metric, unused ×2.
    info: [u32; 4],
}
/// The host's `IcpParams` field by field, checked against the shader's at compile time.
pub(crate) const ICPPARAMS_FIELDS: &[(&str, usize)] =
    host_fields!(IcpParams, [rot0, rot1, rot2, centre, info]);
const _: () = contract::assert_struct(
    &shader::ICPPARAMS,
    std::mem::size_of::<IcpParams>(),
    ICPPARAMS_FIELDS,
);

/// The compiled reduction for one device.
#[derive(Clone)]
pub struct IcpKernel {
    layout: wgpu::BindGroupLayout,
    pipeline: gpu::Pipeline,
}

/// The reduction's buffers, bound to one [`DeviceGrid`]'s source, targets and matches.
pub struct DeviceReduce {
    pipeline: gpu::Pipeline,
    uniform: wgpu::Buffer,
    partials: wgpu::Buffer,
    bind: wgpu::BindGroup,
    groups: usize,
}

impl IcpKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling icp.wgsl", || {
            let program = gpu::Program::new(ctx, "icp", shader::SOURCE, shader::BINDINGS);
            Self {
                pipeline: program.pipeline(ctx, "icp_reduce", shader::WORKGROUP_SIZE),
                layout: program.layout,
            }
        })
    }

    /// Uploads the target `normals` and binds the reduction to `grid`'s buffers.
    pub fn resident(
        &self,
        ctx: &GpuContext,
        grid: &DeviceGrid,
        normals: &[[f32; 4]],
    ) -> Result<DeviceReduce, Error> {
        ctx.checked("uploading ICP's target normals", || {
            let uniform = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("icp params"),
                size: std::mem::size_of::<IcpParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let normals = gpu::storage_init(ctx, bytemuck::cast_slice(normals), "target normals");
            let (x, y) = ctx.workgroups_for(grid.query_count() as u32, shader::WORKGROUP_SIZE);
            let groups = x as usize * y as usize;
            let partials = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("icp partial sums"),
                size: (groups * shader::SUMS_STRIDE as usize * 4) as u64,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let bind = gpu::bind_group(
                ctx,
                "icp",
                &self.layout,
                shader::BINDINGS,
                &BINDS,
                [
                    &uniform,
                    &grid.queries,
                    &grid.points,
                    &normals,
                    &grid.matches,
                    &partials,
                ],
            );
            DeviceReduce {
                pipeline: self.pipeline.clone(),
                uniform,
                partials,
                bind,
                groups,
            }
        })
    }
}

impl DeviceReduce {
    /// GPU version of [`super::normal_equations_cpu`]: matches `grid`'s source at `at` and sums
    /// the system.
    pub fn normal_equations(
        &self,
        ctx: &GpuContext,
        grid: &mut DeviceGrid,
        at: &Linearisation,
    ) -> Result<NormalEquations, Error> {
        ctx.checked("ICP normal equations on the GPU", || {
            let t = at.transform.0;
            let params = IcpParams {
                rot0: t[0],
                rot1: t[1],
                rot2: t[2],
                centre: [at.centre[0], at.centre[1], at.centre[2], at.tukey_mm],
                info: [grid.query_count() as u32, at.metric.code(), 0, 0],
            };
            ctx.queue
                .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&params));
            grid.submit_query(ctx, &at.transform, at.stride);
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            gpu::dispatch(
                ctx,
                &mut encoder,
                &self.pipeline,
                &self.bind,
                grid.query_count() as u32,
            );
            ctx.queue.submit([encoder.finish()]);
            let sums = gpu::read_back::<f32>(
                ctx,
                &self.partials,
                self.groups * shader::SUMS_STRIDE as usize,
            )?;
            let mut ne = NormalEquations::default();
            for g in sums.chunks_exact(shader::SUMS_STRIDE as usize) {
                ne.add_sums(&g[..shader::SUMS as usize]);
            }
            ne.symmetrise();
            Ok(ne)
        })?
    }
}
