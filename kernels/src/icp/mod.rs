//! ICP normal-equations kernel (`shaders/icp.wgsl`): for the source points matched by the
//! nearest-neighbour kernel, the 6×6 Gauss–Newton system of the increment (ω, v) — a rotation
//! about a centre, then a translation — with Tukey weights, summed per workgroup on the device
//! and in f64 on the host. [`IcpSession`] keeps source, target, normals and grid resident
//! (on the device or in the mirror) while the transform and the radius change. This file holds
//! the types and the session; `gpu.rs` the dispatch and `cpu.rs` the mirror.

use crate::context::Compute;
use crate::contract::icp as shader;
use crate::nn::{self, GridSpec, PointGrid, Rigid34};
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::normal_equations_cpu;
pub use gpu::IcpKernel;

/// What ICP minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Metric {
    /// Distance along the target's normal (Chen–Medioni); targets without a normal are skipped.
    PointToPlane,
    /// Euclidean distance (Besl–McKay).
    PointToPoint,
}

impl Metric {
    fn code(self) -> u32 {
        match self {
            Metric::PointToPlane => shader::METRIC_PLANE,
            Metric::PointToPoint => shader::METRIC_POINT,
        }
    }
}

/// One linearisation: where the source is, about which centre the rotation is taken, the
/// robust scale and the metric.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearisation {
    /// The source's current transform into the target frame.
    pub transform: Rigid34,
    /// The rotation centre c (mm): near the data's centroid, so that f32 sums stay accurate.
    pub centre: [f32; 3],
    /// Tukey's scale (mm): residuals beyond it weigh nothing.
    pub tukey_mm: f32,
    /// The metric.
    pub metric: Metric,
    /// Only every `stride`-th source point is matched (ICP's coarse levels need fewer).
    pub stride: u32,
}

/// The summed system: Σ w Jᵀ J, Σ w Jᵀ r and the residual statistics.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NormalEquations {
    /// Σ w Jᵀ J, symmetric (ω rows first, then v).
    pub jtj: [[f64; 6]; 6],
    /// Σ w Jᵀ r.
    pub jtr: [f64; 6],
    /// Σ w r² (mm²).
    pub weighted_sq: f64,
    /// Σ r² (mm²), unweighted.
    pub sq: f64,
    /// Σ w (per match, not per row).
    pub weight: f64,
    /// Matches used.
    pub matches: usize,
}

impl NormalEquations {
    /// Adds the `shader::SUMS` sums of one workgroup (or one point), in the shader's order.
    pub(crate) fn add_sums(&mut self, s: &[f32]) {
        let mut k = 0;
        for a in 0..6 {
            for b in a..6 {
                self.jtj[a][b] += f64::from(s[k]);
                k += 1;
            }
        }
        for a in 0..6 {
            self.jtr[a] += f64::from(s[21 + a]);
        }
        self.weighted_sq += f64::from(s[27]);
        self.sq += f64::from(s[28]);
        self.weight += f64::from(s[29]);
        self.matches += s[30] as usize;
    }

    /// Adds another part's sums (the CPU mirror's threads).
    pub(crate) fn add(&mut self, other: &NormalEquations) {
        for a in 0..6 {
            for b in 0..6 {
                self.jtj[a][b] += other.jtj[a][b];
            }
            self.jtr[a] += other.jtr[a];
        }
        self.weighted_sq += other.weighted_sq;
        self.sq += other.sq;
        self.weight += other.weight;
        self.matches += other.matches;
    }

    /// Mirrors the upper triangle into the lower one.
    pub(crate) fn symmetrise(&mut self) {
        for a in 0..6 {
            for b in 0..a {
                self.jtj[a][b] = self.jtj[b][a];
            }
        }
    }
}

/// Source, target, target normals and the target's grid, resident where the kernels run.
pub enum IcpSession<'a> {
    /// On the device.
    Gpu {
        /// The device.
        ctx: &'a crate::GpuContext,
        /// Grid, source (the queries) and matches.
        grid: nn::DeviceGrid,
        /// The reduction's pipeline and buffers.
        reduce: gpu::DeviceReduce,
    },
    /// On the CPU.
    Cpu {
        /// The source points.
        source: &'a [[f32; 4]],
        /// The target points.
        target: &'a [[f32; 4]],
        /// The target normals.
        normals: &'a [[f32; 4]],
        /// The target's grid.
        grid: PointGrid,
        /// Threads.
        threads: usize,
    },
}

impl<'a> IcpSession<'a> {
    /// Uploads (or keeps) `source`, `target` and `normals` (one per target; w > 0 where known)
    /// and builds the target's grid with cells of `cell` mm for matches within `radius` mm.
    pub fn new(
        compute: &'a Compute,
        (source, target, normals): (&'a [[f32; 4]], &'a [[f32; 4]], &'a [[f32; 4]]),
        cell: f32,
        radius: f32,
    ) -> Result<Self, Error> {
        if normals.len() != target.len() {
            return Err(Error::Input(format!(
                "{} normals for {} target points",
                normals.len(),
                target.len()
            )));
        }
        let spec = GridSpec::for_points_with_cell(target, radius, cell)?;
        Ok(match compute {
            Compute::Gpu(ctx) => {
                let grid = nn::NnKernel::new(ctx)?.build(ctx, target, spec, source)?;
                let reduce = IcpKernel::new(ctx)?.resident(ctx, &grid, normals)?;
                IcpSession::Gpu { ctx, grid, reduce }
            }
            Compute::Cpu { threads } => IcpSession::Cpu {
                source,
                target,
                normals,
                grid: PointGrid::build(target, spec),
                threads: *threads,
            },
        })
    }

    /// Matches within a new correspondence radius (mm) from now on, on a grid of `cell` mm
    /// (laid out again only when the cell changes).
    pub fn set_radius(&mut self, cell: f32, radius: f32) -> Result<(), Error> {
        let current = match self {
            IcpSession::Gpu { grid, .. } => grid.spec(),
            IcpSession::Cpu { grid, .. } => *grid.spec(),
        };
        let spec = GridSpec { cell, ..current }.with_radius(radius)?;
        match self {
            IcpSession::Gpu { ctx, grid, .. } => grid.relayout(ctx, spec),
            IcpSession::Cpu { target, grid, .. } => {
                if cell == current.cell {
                    grid.set_spec(spec);
                } else {
                    *grid = PointGrid::build(target, spec);
                }
                Ok(())
            }
        }
    }

    /// The normal equations at `at`, matching every source point to its nearest target within
    /// the current radius.
    pub fn normal_equations(&mut self, at: &Linearisation) -> Result<NormalEquations, Error> {
        match self {
            IcpSession::Gpu { ctx, grid, reduce } => reduce.normal_equations(ctx, grid, at),
            IcpSession::Cpu {
                source,
                target,
                normals,
                grid,
                threads,
            } => Ok(normal_equations_cpu(
                grid, source, target, normals, at, *threads,
            )),
        }
    }
}
