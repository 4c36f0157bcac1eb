//! Nearest-neighbours kernel (`shaders/nn.wgsl`): target points hashed into grid cells by a
//! counting sort (count, prefix sum, scatter), then for each query — moved by a rigid
//! transform — the nearest target within a radius, searched shell by shell of cells around
//! the query's own until no closer target is possible. The table has a power-of-two size of
//! about twice the targets, so memory grows with the points, never with their extent. This
//! file holds the layout and the entry point; `gpu.rs` the dispatch and `cpu.rs` the mirror.

use crate::context::Compute;
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::{nearest_cpu, PointGrid};
pub use gpu::{DeviceGrid, NnKernel};

/// The grid's cell side over the radius it is built for: above 1 so that a radius that is a
/// whole number of cells never needs the shell beyond, even where f32 rounding moves a cell
/// boundary.
pub const CELL_OVER_RADIUS: f32 = 1.001;

/// The most shells a query searches: a radius up to 64 cells (a wider one wants a coarser
/// grid, or the search would visit over two million cells).
pub const MAX_SHELLS: u32 = 64;

/// A hashed grid's layout, shared by the device and the mirror.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridSpec {
    /// Grid origin (the valid targets' lower corner), mm.
    pub origin: [f32; 3],
    /// Cell side, mm.
    pub cell: f32,
    /// The search radius, mm.
    pub radius: f32,
    /// Shells of cells a query searches at most: ⌊radius / cell⌋ + 1, so that every target
    /// within the radius is in them.
    pub shells: u32,
    /// Buckets, a power of two.
    pub table_size: u32,
}

impl GridSpec {
    /// The layout for `points` (valid where w > 0) and a search `radius` in mm, with cells a
    /// little over the radius (one shell).
    pub fn for_points(points: &[[f32; 4]], radius: f32) -> Result<Self, Error> {
        Self::for_points_with_cell(points, radius, radius * CELL_OVER_RADIUS)
    }

    /// The layout for `points` with cells of `cell` mm and a search `radius` in mm (several
    /// shells where the radius spans several cells).
    pub fn for_points_with_cell(
        points: &[[f32; 4]],
        radius: f32,
        cell: f32,
    ) -> Result<Self, Error> {
        if !(cell > 0.0 && cell.is_finite()) {
            return Err(Error::Input(format!(
                "nearest-neighbour cell {cell} mm: must be positive and finite"
            )));
        }
        let mut origin = [f32::INFINITY; 3];
        let mut valid = 0usize;
        for p in points.iter().filter(|p| p[3] > 0.0) {
            if !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
                return Err(Error::Input(format!(
                    "target point {} is not finite",
                    valid
                )));
            }
            for k in 0..3 {
                origin[k] = origin[k].min(p[k]);
            }
            valid += 1;
        }
        if valid == 0 {
            return Err(Error::Input("no valid target points".into()));
        }
        if points.len() >= u32::MAX as usize / 2 {
            return Err(Error::TooLarge(format!("{} target points", points.len())));
        }
        Self {
            origin,
            cell,
            radius: cell,
            shells: 1,
            table_size: (2 * valid).next_power_of_two().max(64) as u32,
        }
        .with_radius(radius)
    }

    /// The same grid searched within another `radius` (mm): the cells stay, the shells follow.
    pub fn with_radius(self, radius: f32) -> Result<Self, Error> {
        if !(radius > 0.0 && radius.is_finite() && self.cell > 0.0 && self.cell.is_finite()) {
            return Err(Error::Input(format!(
                "nearest-neighbour radius {radius} mm: must be positive and finite"
            )));
        }
        let shells = (radius / self.cell).floor() + 1.0;
        if shells > MAX_SHELLS as f32 {
            return Err(Error::Input(format!(
                "nearest-neighbour radius {radius} mm is over {MAX_SHELLS} cells of {} mm",
                self.cell
            )));
        }
        Ok(Self {
            radius,
            shells: shells as u32,
            ..self
        })
    }

    /// The cell of `p`: floor((p − origin) / cell) per axis (saturating, as WGSL converts).
    pub fn cell_of(&self, p: [f32; 3]) -> [i32; 3] {
        let c = |k: usize| ((p[k] - self.origin[k]) / self.cell).floor() as i32;
        [c(0), c(1), c(2)]
    }

    /// The bucket of cell `c`.
    pub fn bucket(&self, c: [i32; 3]) -> u32 {
        use crate::contract::nn::{HASH_X, HASH_Y, HASH_Z};
        let h = (c[0] as u32).wrapping_mul(HASH_X)
            ^ (c[1] as u32).wrapping_mul(HASH_Y)
            ^ (c[2] as u32).wrapping_mul(HASH_Z);
        h & (self.table_size - 1)
    }
}

/// A rigid transform as three rows [r0 r1 r2 t] (mm), as the shaders take it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid34(pub [[f32; 4]; 3]);

impl Rigid34 {
    /// The identity.
    pub const IDENTITY: Self = Self([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]);

    /// `R p + t`, row by row as the shaders compute it.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let row = |r: &[f32; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
        [row(&self.0[0]), row(&self.0[1]), row(&self.0[2])]
    }
}

/// A query's nearest target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// The target's index.
    pub index: u32,
    /// Squared distance, mm².
    pub distance2: f32,
}

/// For every query (valid where w > 0), moved by `transform` into the targets' frame, the
/// nearest valid target within `radius` mm (ties to the lower index), on `compute`.
pub fn nearest(
    compute: &Compute,
    targets: &[[f32; 4]],
    queries: &[[f32; 4]],
    transform: &Rigid34,
    radius: f32,
) -> Result<Vec<Option<Match>>, Error> {
    let spec = GridSpec::for_points(targets, radius)?;
    match compute {
        Compute::Gpu(ctx) => {
            let kernel = NnKernel::new(ctx)?;
            let mut grid = kernel.build(ctx, targets, spec, queries)?;
            grid.nearest(ctx, transform, 1)
        }
        Compute::Cpu { threads } => Ok(nearest_cpu(
            &PointGrid::build(targets, spec),
            queries,
            transform,
            1,
            *threads,
        )),
    }
}
