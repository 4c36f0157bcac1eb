//! CPU mirror of `shaders/nn.wgsl`: the same hashed grid (cells, buckets, counting sort) and the
//! same 27-cell query with the same tie rule, so the two agree neighbour for neighbour.

use super::{GridSpec, Match, Rigid34};

/// A hashed grid over target points, built as the device builds it.
pub struct PointGrid<'a> {
    spec: GridSpec,
    points: &'a [[f32; 4]],
    /// Per bucket, where its indices start in `sorted` (table size + 1 entries).
    start: Vec<u32>,
    /// Target indices, bucket by bucket.
    sorted: Vec<u32>,
}

impl<'a> PointGrid<'a> {
    /// Counts every valid target (w > 0) into its bucket, prefix-sums the counts and scatters
    /// the indices in target order.
    pub fn build(points: &'a [[f32; 4]], spec: GridSpec) -> Self {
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
        Self {
            spec,
            points,
            start,
            sorted,
        }
    }

    /// The grid's layout.
    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// Calls `f(index, squared distance)` for every target in the 27 cells around `p` (each
    /// bucket once; a target may be up to two cells from `p`, farther than the radius).
    pub fn for_each_candidate(&self, p: [f32; 3], mut f: impl FnMut(u32, f32)) {
        let c = self.spec.cell_of(p);
        let mut seen = [u32::MAX; 27];
        let mut n = 0;
        for dz in -1i32..=1 {
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let b = self.spec.bucket([
                        c[0].wrapping_add(dx),
                        c[1].wrapping_add(dy),
                        c[2].wrapping_add(dz),
                    ]);
                    if seen[..n].contains(&b) {
                        continue;
                    }
                    seen[n] = b;
                    n += 1;
                    let b = b as usize;
                    for &t in &self.sorted[self.start[b] as usize..self.start[b + 1] as usize] {
                        let g = self.points[t as usize];
                        let d = [g[0] - p[0], g[1] - p[1], g[2] - p[2]];
                        f(t, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                    }
                }
            }
        }
    }

    /// The nearest target to `p` within the grid's radius (ties to the lower index).
    pub fn nearest(&self, p: [f32; 3]) -> Option<Match> {
        let mut best: Option<Match> = None;
        let limit = self.spec.radius * self.spec.radius;
        self.for_each_candidate(p, |t, d2| {
            let better = match best {
                None => d2 <= limit,
                Some(b) => d2 < b.distance2 || (d2 == b.distance2 && t < b.index),
            };
            if better {
                best = Some(Match {
                    index: t,
                    distance2: d2,
                });
            }
        });
        best
    }
}

/// [`super::nearest`] on the CPU: each valid query moved by `transform`, matched in `grid`.
pub fn nearest_cpu(
    grid: &PointGrid,
    queries: &[[f32; 4]],
    transform: &Rigid34,
    threads: usize,
) -> Vec<Option<Match>> {
    crate::par::map(queries, threads, |q| {
        (q[3] > 0.0).then(|| grid.nearest(transform.apply([q[0], q[1], q[2]])))?
    })
}
