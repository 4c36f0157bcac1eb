//! GPU dispatch of the nearest-neighbours kernel: the grid built on the device in one
//! submission (clear, count, scan, clear, scatter), then queries moved by a transform that
//! changes between calls (ICP's iterations) while the targets, the grid and the queries stay.

use super::{GridSpec, Match, Rigid34};
use crate::context::GpuContext;
use crate::contract::{self, host_fields, nn as shader, BindingKind as K};
use crate::{gpu, Error};

/// The buffers the host binds, by the shader's names, in the order [`DeviceGrid`] passes them.
pub(crate) const BINDS: [(&str, K); 7] = [
    ("gp", K::Uniform),
    ("grid_points", K::StorageRead),
    ("cell_counts", K::StorageReadWrite),
    ("cell_start", K::StorageReadWrite),
    ("sorted_index", K::StorageReadWrite),
    ("queries", K::StorageRead),
    ("nearest", K::StorageReadWrite),
];
const _: () = contract::assert_bindings(shader::BINDINGS, &BINDS);

/// The shader's `GridParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct GridParams {
    /// Grid origin (mm), cell side (mm).
    origin_cell: [f32; 4],
    /// Target count, table size, query count, scan chunk.
    sizes: [u32; 4],
    /// The queries' transform, row by row with the translation in w.
    rot0: [f32; 4],
    rot1: [f32; 4],
    rot2: [f32; 4],
    /// Radius², unused ×3.
    limits: [f32; 4],
    /// Shells, query stride, unused ×2.
    search: [u32; 4],
}
/// The host's `GridParams` field by field, checked against the shader's at compile time.
pub(crate) const GRIDPARAMS_FIELDS: &[(&str, usize)] = host_fields!(
    GridParams,
    [origin_cell, sizes, rot0, rot1, rot2, limits, search]
);
const _: () = contract::assert_struct(
    &shader::GRIDPARAMS,
    std::mem::size_of::<GridParams>(),
    GRIDPARAMS_FIELDS,
);

/// The compiled nearest-neighbour pipelines for one device (shared handles: clones are cheap).
#[derive(Clone)]
pub struct NnKernel {
    layout: wgpu::BindGroupLayout,
    clear: gpu::Pipeline,
    count: gpu::Pipeline,
    scan: gpu::Pipeline,
    scatter: gpu::Pipeline,
    query: gpu::Pipeline,
}

/// Targets, their grid and the queries, resident on the device.
pub struct DeviceGrid {
    kernel: NnKernel,
    spec: GridSpec,
    params: GridParams,
    uniform: wgpu::Buffer,
    /// The targets (vec4, w > 0 valid).
    pub points: wgpu::Buffer,
    /// The queries as given (before the transform).
    pub queries: wgpu::Buffer,
    /// Per query (index or `NO_MATCH`, squared distance's bits), after [`Self::submit_query`].
    pub matches: wgpu::Buffer,
    bind: wgpu::BindGroup,
    query_count: usize,
}

fn zeroed(ctx: &GpuContext, bytes: u64, label: &str) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.div_ceil(4).max(1) * 4,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

impl NnKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling nn.wgsl", || {
            let program = gpu::Program::new(ctx, "nn", shader::SOURCE, shader::BINDINGS);
            let pipe = |entry| program.pipeline(ctx, entry, shader::WORKGROUP_SIZE);
            Self {
                clear: pipe("grid_clear"),
                count: pipe("grid_count"),
                scan: pipe("grid_scan"),
                scatter: pipe("grid_scatter"),
                query: pipe("nn_query"),
                layout: program.layout,
            }
        })
    }

    /// Uploads `targets` and `queries` and builds the grid of `spec` over the targets on the
    /// device.
    pub fn build(
        &self,
        ctx: &GpuContext,
        targets: &[[f32; 4]],
        spec: GridSpec,
        queries: &[[f32; 4]],
    ) -> Result<DeviceGrid, Error> {
        let limit = ctx.max_binding_bytes();
        for (what, bytes) in [
            ("targets", 16 * targets.len() as u64),
            ("queries", 16 * queries.len() as u64),
        ] {
            if bytes > limit {
                return Err(Error::TooLarge(format!(
                    "{bytes} bytes of {what}, more than the device's {limit}-byte binding"
                )));
            }
        }
        ctx.checked("building the nearest-neighbour grid", || {
            let table = spec.table_size;
            let params = GridParams {
                origin_cell: [spec.origin[0], spec.origin[1], spec.origin[2], spec.cell],
                sizes: [
                    targets.len() as u32,
                    table,
                    queries.len() as u32,
                    table.div_ceil(shader::WORKGROUP_SIZE),
                ],
                rot0: Rigid34::IDENTITY.0[0],
                rot1: Rigid34::IDENTITY.0[1],
                rot2: Rigid34::IDENTITY.0[2],
                limits: [spec.radius * spec.radius, 0.0, 0.0, 0.0],
                search: [spec.shells, 1, 0, 0],
            };
            let uniform = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("grid params"),
                size: std::mem::size_of::<GridParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue
                .write_buffer(&uniform, 0, bytemuck::bytes_of(&params));
            let points = gpu::storage_init(ctx, bytemuck::cast_slice(targets), "grid points");
            let counts = zeroed(ctx, 4 * (u64::from(table) + 1), "cell counts");
            let start = zeroed(ctx, 4 * (u64::from(table) + 1), "cell start");
            let sorted = zeroed(ctx, 4 * targets.len() as u64, "sorted index");
            let queries_buf = gpu::storage_init(ctx, bytemuck::cast_slice(queries), "queries");
            let matches = zeroed(ctx, 8 * queries.len() as u64, "matches");
            let bind = gpu::bind_group(
                ctx,
                "nn",
                &self.layout,
                shader::BINDINGS,
                &BINDS,
                [
                    &uniform,
                    &points,
                    &counts,
                    &start,
                    &sorted,
                    &queries_buf,
                    &matches,
                ],
            );
            let grid = DeviceGrid {
                kernel: self.clone(),
                spec,
                params,
                uniform,
                points,
                queries: queries_buf,
                matches,
                bind,
                query_count: queries.len(),
            };
            grid.sort(ctx);
            grid
        })
    }
}

impl DeviceGrid {
    /// Submits the counting sort of the targets into the grid of the current parameters.
    fn sort(&self, ctx: &GpuContext) {
        let (n, table) = (self.params.sizes[0], self.params.sizes[1]);
        let k = &self.kernel;
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(ctx, &mut encoder, &k.clear, &self.bind, table + 1);
        gpu::dispatch(ctx, &mut encoder, &k.count, &self.bind, n);
        gpu::dispatch(ctx, &mut encoder, &k.scan, &self.bind, 1);
        gpu::dispatch(ctx, &mut encoder, &k.clear, &self.bind, table + 1);
        gpu::dispatch(ctx, &mut encoder, &k.scatter, &self.bind, n);
        ctx.queue.submit([encoder.finish()]);
    }

    /// Lays the grid out anew over the same targets (ICP's next level), reusing every buffer
    /// and sorting again only when the cells changed; `spec` must have the table size the grid was built with
    /// ([`GridSpec::for_points`] gives it for the same targets).
    pub fn relayout(&mut self, ctx: &GpuContext, spec: GridSpec) -> Result<(), Error> {
        if spec.table_size != self.spec.table_size {
            return Err(Error::Input(format!(
                "grid of {} buckets laid out with {}",
                self.spec.table_size, spec.table_size
            )));
        }
        let resort = spec.cell != self.spec.cell || spec.origin != self.spec.origin;
        self.spec = spec;
        self.params.origin_cell = [spec.origin[0], spec.origin[1], spec.origin[2], spec.cell];
        self.params.limits[0] = spec.radius * spec.radius;
        self.params.search[0] = spec.shells;
        ctx.checked("laying out the nearest-neighbour grid", || {
            ctx.queue
                .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&self.params));
            if resort {
                self.sort(ctx);
            }
        })
    }

    /// Submits the query of every `stride`-th query point moved by `transform`; its results
    /// land in [`Self::matches`], for a later kernel or [`Self::nearest`] to read.
    pub fn submit_query(&mut self, ctx: &GpuContext, transform: &Rigid34, stride: u32) {
        self.params.rot0 = transform.0[0];
        self.params.rot1 = transform.0[1];
        self.params.rot2 = transform.0[2];
        self.params.search[1] = stride.max(1);
        ctx.queue
            .write_buffer(&self.uniform, 0, bytemuck::bytes_of(&self.params));
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        gpu::dispatch(
            ctx,
            &mut encoder,
            &self.kernel.query,
            &self.bind,
            self.query_count as u32,
        );
        ctx.queue.submit([encoder.finish()]);
    }

    /// GPU version of [`super::nearest_cpu`].
    pub fn nearest(
        &mut self,
        ctx: &GpuContext,
        transform: &Rigid34,
        stride: u32,
    ) -> Result<Vec<Option<Match>>, Error> {
        ctx.checked("nearest neighbours on the GPU", || {
            self.submit_query(ctx, transform, stride);
            let raw = gpu::read_back::<[u32; 2]>(ctx, &self.matches, self.query_count)?;
            Ok(raw
                .into_iter()
                .map(|[index, bits]| {
                    (index != shader::NO_MATCH).then(|| Match {
                        index,
                        distance2: f32::from_bits(bits),
                    })
                })
                .collect())
        })?
    }

    /// The grid's layout.
    pub fn spec(&self) -> GridSpec {
        self.spec
    }

    /// How many queries the grid answers.
    pub fn query_count(&self) -> usize {
        self.query_count
    }
}
