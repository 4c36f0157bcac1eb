//! The GPU context and the one adapter policy of arch3d.
//!
//! Every kernel runs either on a [`GpuContext`] or on its CPU mirror; [`Compute`] is the choice,
//! made once from `--compute auto|gpu|cpu` (or the `ARCH3D_COMPUTE` environment variable).
//! Policy: never panic when no adapter exists; request only the limits the kernels need, capped
//! by what the adapter offers; request no optional feature (the kernels use none, so there is
//! always a path without subgroups).

use std::fmt;
use std::str::FromStr;

use crate::Error;

/// Environment variable that selects the compute mode when no flag is given.
pub const COMPUTE_ENV: &str = "ARCH3D_COMPUTE";

/// Which compute path the user asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ComputeMode {
    /// A hardware GPU when one exists, else the CPU mirror.
    #[default]
    Auto,
    /// Any GPU adapter, software rasterisers included; an error when none exists.
    Gpu,
    /// The CPU mirror, even when a GPU exists.
    Cpu,
}

impl FromStr for ComputeMode {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Self::Auto),
            "gpu" => Ok(Self::Gpu),
            "cpu" => Ok(Self::Cpu),
            other => Err(Error::BadComputeMode(other.to_string())),
        }
    }
}

impl fmt::Display for ComputeMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Auto => "auto",
            Self::Gpu => "gpu",
            Self::Cpu => "cpu",
        })
    }
}

impl ComputeMode {
    /// The mode from `ARCH3D_COMPUTE`, or `Auto` when it is unset.
    pub fn from_env() -> Result<Self, Error> {
        match std::env::var(COMPUTE_ENV) {
            Ok(v) => v.parse(),
            Err(_) => Ok(Self::Auto),
        }
    }
}

/// A device and queue with the limits the kernels may rely on.
pub struct GpuContext {
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, for reports.
    pub adapter_info: wgpu::AdapterInfo,
    /// The limits granted to `device` (negotiated in [`GpuContext::new`]).
    pub limits: wgpu::Limits,
    /// Buffers the kernels have finished with, for the next view's to reuse.
    pub(crate) pool: crate::gpu::BufferPool,
}

impl fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.describe())
            .finish()
    }
}

impl GpuContext {
    /// Opens the best adapter there is, or `Ok(None)` when none exists. A software adapter
    /// (device type CPU, such as Mesa's lavapipe) counts only when `allow_software` is set: it
    /// is a correctness target, slower than the CPU mirror.
    pub fn new(allow_software: bool) -> Result<Option<Self>, Error> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let options = wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        };
        let adapter = match pollster::block_on(instance.request_adapter(&options)) {
            Ok(adapter) => adapter,
            Err(err) => {
                tracing::info!("no GPU adapter: {err}");
                return Ok(None);
            }
        };
        if !allow_software && adapter.get_info().device_type == wgpu::DeviceType::Cpu {
            tracing::info!("skipping software adapter {}", adapter.get_info().name);
            return Ok(None);
        }
        let offered = adapter.limits();
        // Ask for the largest bindings the adapter allows: tiling adapts to what is granted.
        let mut wanted = wgpu::Limits::downlevel_defaults().using_alignment(offered.clone());
        wanted.max_storage_buffer_binding_size = offered.max_storage_buffer_binding_size;
        wanted.max_buffer_size = offered.max_buffer_size;
        wanted.max_storage_buffers_per_shader_stage =
            offered.max_storage_buffers_per_shader_stage.min(8);
        wanted.max_compute_workgroups_per_dimension = offered.max_compute_workgroups_per_dimension;
        let limits = wanted;
        let desc = wgpu::DeviceDescriptor {
            label: Some("arch3d"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Device(e.to_string()))?;
        Ok(Some(Self {
            device,
            queue,
            adapter_info: adapter.get_info(),
            limits,
            pool: crate::gpu::BufferPool::default(),
        }))
    }

    /// Runs `f` inside validation and out-of-memory error scopes, so that a wgpu error becomes an
    /// [`Error::Device`] instead of wgpu's default panic.
    pub fn checked<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T, Error> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let errors = [
            pollster::block_on(validation.pop()),
            pollster::block_on(oom.pop()),
        ];
        match errors.into_iter().flatten().next() {
            Some(e) => Err(Error::Device(format!("{what}: {e}"))),
            None => Ok(out),
        }
    }

    /// "name (backend)" of the adapter.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?})",
            self.adapter_info.name, self.adapter_info.backend
        )
    }

    /// The largest storage binding in bytes, as granted.
    pub fn max_binding_bytes(&self) -> u64 {
        u64::from(self.limits.max_storage_buffer_binding_size).min(self.limits.max_buffer_size)
    }

    /// Workgroup count for `items` invocations of a 1-D kernel of `workgroup_size`, as (x, y)
    /// within the per-dimension limit; the shader recovers the index as
    /// `id.x + id.y * nx * WORKGROUP_SIZE`.
    pub fn workgroups_for(&self, items: u32, workgroup_size: u32) -> (u32, u32) {
        let groups = items.div_ceil(workgroup_size.max(1)).max(1);
        let max = self.limits.max_compute_workgroups_per_dimension.max(1);
        if groups <= max {
            (groups, 1)
        } else {
            (max, groups.div_ceil(max))
        }
    }
}

/// Where the kernels run.
#[derive(Debug)]
pub enum Compute {
    /// On a GPU adapter.
    Gpu(GpuContext),
    /// On the CPU mirror, with this many threads.
    Cpu {
        /// Worker threads for the CPU mirror.
        threads: usize,
    },
}

impl Compute {
    /// Applies the policy: `Auto` takes a hardware GPU when one exists, `Gpu` takes any adapter
    /// (software ones included) and fails without one, `Cpu` never opens an adapter.
    pub fn select(mode: ComputeMode) -> Result<Self, Error> {
        match mode {
            ComputeMode::Cpu => Ok(Self::cpu()),
            ComputeMode::Gpu => GpuContext::new(true)?
                .map(Self::Gpu)
                .ok_or(Error::NoAdapter),
            ComputeMode::Auto => Ok(GpuContext::new(false)?
                .map(Self::Gpu)
                .unwrap_or_else(Self::cpu)),
        }
    }

    /// The CPU mirror with one thread per available core.
    pub fn cpu() -> Self {
        let threads = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        Self::Cpu { threads }
    }

    /// Threads for the host's own share of the work: the mirror's, or one per core beside a GPU.
    pub fn host_threads(&self) -> usize {
        match self {
            Self::Cpu { threads } => *threads,
            Self::Gpu(_) => std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }

    /// A short description for reports: the adapter, or "cpu (N threads)".
    pub fn describe(&self) -> String {
        match self {
            Self::Gpu(ctx) => format!("gpu: {}", ctx.describe()),
            Self::Cpu { threads } => format!("cpu ({threads} threads)"),
        }
    }
}
