//! CPU mirror of `shaders/nn.wgsl`: the same hashed grid (cells, buckets, counting sort) and the
//! same 27-cell query with the same tie rule, so the two agree neighbour for neighbour.

use super::{GridSpec, Match, Rigid34};
use crate::contract::nn::REACH_MARGIN;

/// A hashed grid over target points, built as the device builds it.
pub struct PointGrid {
    spec: GridSpec,
    /// Per bucket, where its indices start in `sorted` (table size + 1 entries).
    start: Vec<u32>,
    /// Target indices, bucket by bucket.
    sorted: Vec<u32>,
    /// The targets' coordinates in the same order (read in sequence, not by index).
    sorted_xyz: Vec<[f32; 3]>,
}

impl PointGrid {
    /// Counts every valid target (w > 0) into its bucket, prefix-sums the counts and scatters
    /// the indices in target order.
    pub fn build(points: &[[f32; 4]], spec: GridSpec) -> Self {
        let table = spec.table_size as usize;
        let mut start = vec![0u32; table + 1];
        for p in points.iter().filter(|p| p[3] > 0.0) {
            start[spec.bucket(spec.cell_of([p[0], p[1], p[2]])) as usize + 1] += 1;
        }
        for k in 0..table {
            start[k + 1] += start[k];
        }
        let mut fill = start.clone();
        let mut sorted = vec![0u32; start[table] as usize];
        for (i, p) in points.iter().enumerate().filter(|(_, p)| p[3] > 0.0) {
            let b = spec.bucket(spec.cell_of([p[0], p[1], p[2]])) as usize;
            sorted[fill[b] as usize] = i as u32;
            fill[b] += 1;
        }
        let sorted_xyz = sorted
            .iter()
            .map(|&i| {
                let p = points[i as usize];
                [p[0], p[1], p[2]]
            })
            .collect();
        Self {
            spec,
            start,
            sorted,
            sorted_xyz,
        }
    }

    /// The grid's layout.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Searches with `spec` from now on: the same cells (and origin and table) at another
    /// radius. A different cell needs a new grid ([`Self::build`]).
    pub fn set_spec(&mut self, spec: GridSpec) {
        debug_assert_eq!(
            (spec.cell, spec.origin, spec.table_size),
            (self.spec.cell, self.spec.origin, self.spec.table_size)
        );
        self.spec = spec;
    }

    /// Calls `f(index, squared distance)` once for every target in the cells within the
    /// grid's shells of `p`'s cell: every target within the radius, and some beyond it.
    pub fn for_each_candidate(&self, p: [f32; 3], mut f: impl FnMut(u32, f32)) {
        let c = self.spec.cell_of(p);
        let k = self.spec.shells as i32;
        let mut buckets = Vec::with_capacity((2 * k as usize + 1).pow(3));
        for dz in -k..=k {
            for dy in -k..=k {
                for dx in -k..=k {
                    buckets.push(self.spec.bucket(offset(c, [dx, dy, dz])));
                }
            }
        }
        // Cells that share a bucket: each bucket's targets once.
        buckets.sort_unstable();
        buckets.dedup();
        for b in buckets {
            self.bucket_targets(b, p, &mut f);
        }
    }

    fn bucket_targets(&self, b: u32, p: [f32; 3], f: &mut impl FnMut(u32, f32)) {
        let range = self.start[b as usize] as usize..self.start[b as usize + 1] as usize;
        for (&t, g) in self.sorted[range.clone()]
            .iter()
            .zip(&self.sorted_xyz[range])
        {
            let d = [g[0] - p[0], g[1] - p[1], g[2] - p[2]];
            f(t, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        }
    }

    /// The nearest target to `p` within the grid's radius (ties to the lower index), searched
    /// shell by shell as the shader searches.
    pub fn nearest(&self, p: [f32; 3]) -> Option<Match> {
        let mut best: Option<Match> = None;
        let limit = self.spec.radius * self.spec.radius;
        let c = self.spec.cell_of(p);
        for k in 0..=self.spec.shells as i32 {
            for dz in -k..=k {
                for dy in -k..=k {
                    let face = dz.abs() == k || dy.abs() == k;
                    let mut dx = -k;
                    loop {
                        let b = self.spec.bucket(offset(c, [dx, dy, dz]));
                        self.bucket_targets(b, p, &mut |t, d2| consider(&mut best, limit, t, d2));
                        dx += if face || k == 0 { 1 } else { 2 * k };
                        if dx > k {
                            break;
                        }
                    }
                }
            }
            let reach = k as f32 * self.spec.cell * (1.0 - REACH_MARGIN);
            if best.is_some_and(|b| b.distance2 < reach * reach) {
                break;
            }
        }
        best
    }
}

/// Keeps target `t` at squared distance `d2` as `best` when it is within `limit` (the squared
/// radius) and nearer, or as near and of a lower index: the shader's rule.
fn consider(best: &mut Option<Match>, limit: f32, t: u32, d2: f32) {
    let better = match *best {
        None => d2 <= limit,
        Some(b) => d2 < b.distance2 || (d2 == b.distance2 && t < b.index),
    };
    if better {
        *best = Some(Match {
            index: t,
            distance2: d2,
        });
    }
}

/// Cell `c` moved by `d` (wrapping, as WGSL's i32 adds).
fn offset(c: [i32; 3], d: [i32; 3]) -> [i32; 3] {
    [
        c[0].wrapping_add(d[0]),
        c[1].wrapping_add(d[1]),
        c[2].wrapping_add(d[2]),
    ]
}

/// [`super::nearest`] on the CPU: each valid query whose index is a multiple of `stride`,
/// moved by `transform`, matched in `grid`; `None` for the others.
pub fn nearest_cpu(
    grid: &PointGrid,
    queries: &[[f32; 4]],
    transform: &Rigid34,
    stride: usize,
    threads: usize,
) -> Vec<Option<Match>> {
    let indexed: Vec<(usize, &[f32; 4])> = queries.iter().enumerate().collect();
    crate::par::map(&indexed, threads, |&(i, q)| {
        (q[3] > 0.0 && i % stride.max(1) == 0)
            .then(|| grid.nearest(transform.apply([q[0], q[1], q[2]])))?
    })
}
