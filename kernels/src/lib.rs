//! arch3d's compute kernels: every `shaders/NAME.wgsl` has a module `NAME/` here — `mod.rs` the
//! entry point, its plain input and output structs and their checks; `gpu.rs` the dispatch;
//! `cpu.rs` or `cpu/` the mirror of the same semantics — and a contract (`contract::NAME`,
//! read from the WGSL by `build.rs`) that the host is checked against at compile time. Kernels take and return plain `bytemuck`
//! structs and slices; they know nothing of the engine's types.

#![warn(missing_docs)]

pub mod context;
pub mod contract;
pub mod decode;
mod gpu;
pub mod icp;
pub mod laser_line;
mod math;
pub mod nn;
pub mod normals;
pub mod par;
pub mod triangulate;
pub mod tsdf;
pub mod view;

pub use context::{Compute, ComputeMode, GpuContext};
pub use gpu::Pooled;

/// What can go wrong in a kernel.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// `--compute` or `ARCH3D_COMPUTE` holds something other than auto, gpu or cpu.
    #[error("unknown compute mode '{0}' (expected auto, gpu or cpu)")]
    BadComputeMode(String),
    /// `--compute gpu` was asked for and no adapter exists.
    #[error("no GPU adapter found (use --compute cpu or auto)")]
    NoAdapter,
    /// The device failed or could not be opened.
    #[error("GPU device error: {0}")]
    Device(String),
    /// The inputs do not fit together.
    #[error("invalid kernel input: {0}")]
    Input(String),
    /// The data cannot be tiled under the device's limits.
    #[error("data too large for the device: {0}")]
    TooLarge(String),
}
