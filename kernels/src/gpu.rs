//! Small helpers shared by the host wrappers: buffers, bind group layouts and read-back.

use std::sync::Mutex;

use wgpu::util::DeviceExt;

use crate::context::GpuContext;
use crate::contract::{self, Binding, BindingKind};
use crate::Error;

/// Buffers the kernels have finished with, kept for reuse by size, usage and label: a scanner
/// reconstructs view after view of one size, so from the second view on each takes the last
/// one's buffers instead of allocating new ones (which the driver maps and wgpu zero-fills
/// before a kernel first writes them). Holds at most [`POOL_BYTES`].
#[derive(Default)]
pub(crate) struct BufferPool {
    free: Mutex<Vec<PoolEntry>>,
}

/// A free buffer and what it was made as.
struct PoolEntry {
    key: PoolKey,
    buffer: wgpu::Buffer,
}

/// Size in bytes, usage, label.
type PoolKey = (u64, wgpu::BufferUsages, &'static str);

/// The most bytes [`BufferPool`] keeps free (one view's buffers at about 10 megapixels and 12
/// frames); beyond it the oldest free buffers are released.
const POOL_BYTES: u64 = 1 << 30;

impl BufferPool {
    fn free(&self) -> std::sync::MutexGuard<'_, Vec<PoolEntry>> {
        self.free
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// A buffer from [`BufferPool`], handed back to it when dropped (its work submitted: later
/// submissions that reuse it are ordered after it on the queue).
pub struct Pooled<'a> {
    buffer: wgpu::Buffer,
    key: PoolKey,
    pool: &'a BufferPool,
    /// Whether the buffer goes back to the pool when dropped.
    keep: bool,
}

impl std::ops::Deref for Pooled<'_> {
    type Target = wgpu::Buffer;
    fn deref(&self) -> &wgpu::Buffer {
        &self.buffer
    }
}

impl Pooled<'_> {
    /// Drops the buffer without handing it back (one left in an unknown state).
    fn discard(mut self) {
        self.keep = false;
    }
}

impl Drop for Pooled<'_> {
    fn drop(&mut self) {
        if !self.keep {
            return;
        }
        // A `wgpu::Buffer` is a shared handle: the pool's clone keeps the buffer alive.
        let mut free = self.pool.free();
        free.push(PoolEntry {
            key: self.key,
            buffer: self.buffer.clone(),
        });
        let mut held: u64 = free.iter().map(|e| e.key.0).sum();
        while held > POOL_BYTES && !free.is_empty() {
            held -= free.remove(0).key.0;
        }
    }
}

/// A buffer of `bytes` bytes (rounded up to 4, at least 4) with `usage`, from the pool when it
/// holds one made the same way.
fn pooled<'a>(
    ctx: &'a GpuContext,
    bytes: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
) -> Pooled<'a> {
    let key = (bytes.div_ceil(4).max(1) * 4, usage, label);
    let reused = {
        let mut free = ctx.pool.free();
        free.iter()
            .position(|e| e.key == key)
            .map(|i| free.swap_remove(i).buffer)
    };
    let buffer = reused.unwrap_or_else(|| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: key.0,
            usage,
            mapped_at_creation: false,
        })
    });
    Pooled {
        buffer,
        key,
        pool: &ctx.pool,
        keep: true,
    }
}

/// A storage buffer of `bytes` bytes (rounded up to 4), readable and writable by kernels, from
/// the context's pool (its contents are what the last user left: every kernel writes what it
/// reads back).
pub fn storage<'a>(ctx: &'a GpuContext, bytes: u64, label: &'static str) -> Pooled<'a> {
    let usage =
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    pooled(ctx, bytes, usage, label)
}

/// A storage buffer initialised with `data`.
pub fn storage_init(ctx: &GpuContext, data: &[u8], label: &str) -> wgpu::Buffer {
    let padded;
    let contents = if data.len() % 4 == 0 && !data.is_empty() {
        data
    } else {
        padded = pad4(data);
        &padded
    };
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
        })
}

/// A uniform buffer holding one plain struct.
pub fn uniform<T: bytemuck::Pod>(ctx: &GpuContext, value: &T, label: &str) -> wgpu::Buffer {
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM,
        })
}

/// Writes `data` at byte `offset` of `buffer`, padding the tail to the 4-byte copy alignment.
pub fn write_padded(ctx: &GpuContext, buffer: &wgpu::Buffer, offset: u64, data: &[u8]) {
    if data.is_empty() {
        return;
    }
    if data.len() % 4 == 0 {
        ctx.queue.write_buffer(buffer, offset, data);
    } else {
        ctx.queue.write_buffer(buffer, offset, &pad4(data));
    }
}

fn pad4(data: &[u8]) -> Vec<u8> {
    let mut v = data.to_vec();
    v.resize(data.len().div_ceil(4).max(1) * 4, 0);
    v
}

/// A shader compiled for one device with the bind group layout of its bindings (group 0,
/// compute stage, as the shader declares them) and the pipeline layout of that one group: what
/// each of its entry points needs.
pub struct Program {
    module: wgpu::ShaderModule,
    /// The bind group layout of the shader's bindings.
    pub layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
}

impl Program {
    /// Compiles `source` and lays out its `bindings`.
    pub fn new(ctx: &GpuContext, label: &str, source: &str, bindings: &[Binding]) -> Self {
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        let entries: Vec<_> = bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match b.kind {
                        BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                        BindingKind::StorageRead => {
                            wgpu::BufferBindingType::Storage { read_only: true }
                        }
                        BindingKind::StorageReadWrite => {
                            wgpu::BufferBindingType::Storage { read_only: false }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(label),
                entries: &entries,
            });
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(label),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        Self {
            module,
            layout,
            pipeline_layout,
        }
    }

    /// The compute pipeline of entry point `entry`, whose workgroups are `workgroup_size`
    /// invocations along x (the shader's `WORKGROUP_SIZE`).
    pub fn pipeline(&self, ctx: &GpuContext, entry: &str, workgroup_size: u32) -> Pipeline {
        let pipeline = ctx
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&self.pipeline_layout),
                module: &self.module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            });
        Pipeline {
            pipeline,
            workgroup_size,
        }
    }
}

/// A bind group of `buffers`, the k-th bound at the shader's binding named `names[k].0` (the
/// host's table, checked against `shader` at compile time by `contract::assert_bindings`).
pub fn bind_group<const N: usize>(
    ctx: &GpuContext,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    shader: &[Binding],
    names: &[(&str, BindingKind); N],
    buffers: [&wgpu::Buffer; N],
) -> wgpu::BindGroup {
    let entries: Vec<_> = names
        .iter()
        .zip(buffers)
        .map(|((name, _), buffer)| wgpu::BindGroupEntry {
            binding: contract::binding(shader, name),
            resource: buffer.as_entire_binding(),
        })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// A compute pipeline and its workgroup size (a shared handle: clones are cheap).
#[derive(Clone)]
pub struct Pipeline {
    pipeline: wgpu::ComputePipeline,
    workgroup_size: u32,
}

/// Records one dispatch of `pipeline` over `items` invocations.
pub fn dispatch(
    ctx: &GpuContext,
    encoder: &mut wgpu::CommandEncoder,
    pipeline: &Pipeline,
    bind_group: &wgpu::BindGroup,
    items: u32,
) {
    let (x, y) = ctx.workgroups_for(items, pipeline.workgroup_size);
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor::default());
    pass.set_pipeline(&pipeline.pipeline);
    pass.set_bind_group(0, bind_group, &[]);
    pass.dispatch_workgroups(x, y, 1);
}

/// Copies the first `len` elements of `buffer` back to the host.
pub fn read_back<T: bytemuck::Pod>(
    ctx: &GpuContext,
    buffer: &wgpu::Buffer,
    len: usize,
) -> Result<Vec<T>, Error> {
    let bytes = (len * std::mem::size_of::<T>()) as u64;
    if bytes == 0 {
        return Ok(Vec::new());
    }
    let size = bytes.div_ceil(4) * 4;
    let usage = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
    let staging = pooled(ctx, size, usage, "read-back");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    ctx.queue.submit([encoder.finish()]);
    let read = || -> Result<Vec<T>, Error> {
        let slice = staging.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        wait(ctx)?;
        rx.recv()
            .map_err(|e| Error::Device(e.to_string()))?
            .map_err(|e| Error::Device(e.to_string()))?;
        let view = slice
            .get_mapped_range()
            .map_err(|e| Error::Device(e.to_string()))?;
        let out: Vec<T> = bytemuck::pod_collect_to_vec(&view[..bytes as usize]);
        drop(view);
        staging.unmap();
        Ok(out)
    };
    let out = read();
    if out.is_err() {
        // Perhaps still mapped or mapping: not for the pool.
        staging.discard();
    }
    out
}

/// Waits until the device has finished the work submitted so far.
pub fn wait(ctx: &GpuContext) -> Result<(), Error> {
    ctx.device
        .poll(wgpu::PollType::wait_indefinitely())
        .map(|_| ())
        .map_err(|e| Error::Device(e.to_string()))
}
