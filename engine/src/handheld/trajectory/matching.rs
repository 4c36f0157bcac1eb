//! The trajectory solve's matching: which samples may be paired (`Reach`), the nearest
//! crossing sample in a hash grid of their places (`Grid`), and each sample's normal from the
//! points about it as the trajectory places them.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::{Pair, Sample, Trajectory, TrajectoryOptions};
use crate::cellhash::{CellMap, FastMap};

/// Which moments of the scan the trajectory already ties together closely enough to match
/// their samples: those within `reach_s` of IMU-only time of each other, counting a pair of
/// knot spans that enough matches link as `link_s`. (Dead reckoning alone drifts by
/// tens of mm over a pass, where any surface can pass for any other: matches are searched
/// only where the prediction is good to a fraction of the radius, and the reach grows as
/// matches tie the passes together — out from the turns, where a pass meets the next.)
pub(super) struct Reach {
    reach_s: f64,
    t0_s: f64,
    knot_s: f64,
    spans: usize,
    /// Row-major: whether span `a` may match span `b`.
    allowed: Vec<bool>,
}

impl Reach {
    /// The reach of `pairs` among `samples` over `spans` knot spans.
    pub(super) fn new(
        samples: &[Sample],
        pairs: &[Pair],
        (t0_s, knot_s, spans): (f64, f64, usize),
        options: &TrajectoryOptions,
    ) -> Self {
        let span = |t: f64| span_at(t, (t0_s, knot_s, spans));
        let mut edges = vec![Vec::new(); spans];
        for (a, b) in linked_spans(samples, pairs, span, options.min_link_pairs) {
            edges[a].push(b);
            edges[b].push(a);
        }
        // Shortest IMU-only time from each span (Dijkstra on spans in a row, links free).
        let mut allowed = vec![false; spans * spans];
        let mut dist = vec![f64::INFINITY; spans];
        for from in 0..spans {
            dist.iter_mut().for_each(|d| *d = f64::INFINITY);
            dist[from] = 0.0;
            let mut heap = std::collections::BinaryHeap::new();
            heap.push((std::cmp::Reverse(0u64), from));
            while let Some((std::cmp::Reverse(d_bits), k)) = heap.pop() {
                let d = f64::from_bits(d_bits);
                if d > dist[k] || d > options.reach_s {
                    continue;
                }
                allowed[from * spans + k] = true;
                let steps = [k.wrapping_sub(1), k + 1]
                    .into_iter()
                    .filter(|&n| n < spans)
                    .map(|n| (n, knot_s))
                    .chain(edges[k].iter().map(|&n| (n, options.link_s)));
                for (n, w) in steps {
                    let nd = d + w;
                    if nd < dist[n] && nd <= options.reach_s + 1e-9 {
                        dist[n] = nd;
                        heap.push((std::cmp::Reverse(nd.to_bits()), n));
                    }
                }
            }
        }
        Self {
            reach_s: options.reach_s,
            t0_s,
            knot_s,
            spans,
            allowed,
        }
    }

    /// The samples (index ranges into `samples`, sorted by time; ascending, disjoint) that
    /// those seen from `from_s` on may be matched with: the reach's time before `from_s` and
    /// after, and every span a later span's links reach. The growth matches only its window,
    /// so its grids need hold only these (the whole scan's took most of the solve's time).
    pub(super) fn candidates(
        &self,
        samples: &[Sample],
        from_s: f64,
    ) -> Vec<std::ops::Range<usize>> {
        let span_start = |k: usize| self.t0_s + k as f64 * self.knot_s;
        let mut kept = vec![false; self.spans];
        for a in self.span(from_s)..self.spans {
            let row = &self.allowed[a * self.spans..(a + 1) * self.spans];
            kept.iter_mut()
                .zip(row)
                .for_each(|(k, &allowed)| *k |= allowed);
        }
        let index_at = |t: f64| samples.partition_point(|s| s.t_s < t);
        let recent = index_at(from_s - self.reach_s);
        let mut ranges: Vec<std::ops::Range<usize>> = Vec::new();
        let mut k = 0;
        while k < self.spans {
            if !kept[k] {
                k += 1;
                continue;
            }
            let run = k;
            while k < self.spans && kept[k] {
                k += 1;
            }
            // The last span holds everything after it too (spans are clamped).
            let lo = if run == 0 {
                0
            } else {
                index_at(span_start(run))
            };
            let hi = if k == self.spans {
                samples.len()
            } else {
                index_at(span_start(k))
            };
            ranges.push(lo.min(recent)..hi.min(recent));
        }
        ranges.retain(|r| !r.is_empty());
        ranges.push(recent..samples.len());
        ranges
    }

    /// Whether samples seen at `ta` and `tb` may be matched: within the reach of each other
    /// by the IMU alone, or through spans that matches link.
    fn allows(&self, ta: f64, tb: f64) -> bool {
        (ta - tb).abs() <= self.reach_s || self.allowed[self.span(ta) * self.spans + self.span(tb)]
    }

    /// The knot span of the moment `t`.
    fn span(&self, t: f64) -> usize {
        span_at(t, (self.t0_s, self.knot_s, self.spans))
    }
}

/// The knot span of the moment `t` among `spans` spans of `knot_s` from `t0_s` (those before
/// and after in the first and the last).
fn span_at(t: f64, (t0_s, knot_s, spans): (f64, f64, usize)) -> usize {
    (((t - t0_s) / knot_s).max(0.0) as usize).min(spans - 1)
}

/// The pairs of distinct knot spans (`span` of a time) that at least `min_pairs` of `pairs`
/// link, each once, the earlier span first.
pub(super) fn linked_spans(
    samples: &[Sample],
    pairs: &[Pair],
    span: impl Fn(f64) -> usize,
    min_pairs: usize,
) -> Vec<(usize, usize)> {
    let mut links: FastMap<(usize, usize), usize> = FastMap::default();
    for p in pairs {
        let (a, b) = (
            span(samples[p.from as usize].t_s),
            span(samples[p.to as usize].t_s),
        );
        if a != b {
            *links.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    links
        .into_iter()
        .filter(|&(_, count)| count >= min_pairs)
        .map(|(link, _)| link)
        .collect()
}

/// Some samples' places in a hash grid.
pub(super) struct Grid {
    cell_mm: f64,
    /// Each cell's samples, by their position in `ids`.
    cells: CellMap<Vec<u32>>,
    /// The samples held, ascending.
    ids: Vec<u32>,
    /// Their places and normals as the trajectory puts them.
    places: Vec<(Vector3<f64>, Vector3<f64>)>,
}

impl Grid {
    fn key(cell_mm: f64, p: &Vector3<f64>) -> [i32; 3] {
        [
            (p.x / cell_mm).floor() as i32,
            (p.y / cell_mm).floor() as i32,
            (p.z / cell_mm).floor() as i32,
        ]
    }

    /// Calls `each` with the position (in `ids`) of every sample in the 27 cells about `p`.
    fn for_each_near(&self, p: &Vector3<f64>, mut each: impl FnMut(usize)) {
        let c = Self::key(self.cell_mm, p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                        list.iter().for_each(|&j| each(j as usize));
                    }
                }
            }
        }
    }

    /// The grid of all `samples`.
    pub(super) fn build(samples: &[Sample], trajectory: &Trajectory, cell_mm: f64) -> Self {
        Self::build_over(
            samples,
            trajectory,
            cell_mm,
            std::slice::from_ref(&(0..samples.len())),
        )
    }

    /// The grid of the `samples` in `ranges` (ascending, disjoint).
    pub(super) fn build_over(
        samples: &[Sample],
        trajectory: &Trajectory,
        cell_mm: f64,
        ranges: &[std::ops::Range<usize>],
    ) -> Self {
        let ids: Vec<u32> = ranges.iter().cloned().flatten().map(|i| i as u32).collect();
        let places: Vec<_> = ids
            .iter()
            .map(|&i| trajectory.place(&samples[i as usize]))
            .collect();
        let mut cells: CellMap<Vec<u32>> = CellMap::default();
        for (c, (p, _)) in places.iter().enumerate() {
            cells
                .entry(Self::key(cell_mm, p))
                .or_default()
                .push(c as u32);
        }
        Self {
            cell_mm,
            cells,
            ids,
            places,
        }
    }

    /// The nearest sample within `radius` (at most the cell size) of sample `i`, at least
    /// `gap_s` from it in time, whose normal agrees with its own and whose tangent plane it
    /// lies over within `tangent`.
    fn nearest(
        &self,
        samples: &[Sample],
        i: usize,
        (radius, gap_s, tangent, max_cos): (f64, f64, f64, f64),
        reach: Option<&Reach>,
    ) -> Option<u32> {
        let (p, n) = &self.places[self.ids.binary_search(&(i as u32)).ok()?];
        let laser = samples[i].laser_normal;
        let mut best: Option<(f64, u32)> = None;
        self.for_each_near(p, |c| {
            let (q, m) = &self.places[c];
            let j = self.ids[c] as usize;
            let other = &samples[j];
            if (other.t_s - samples[i].t_s).abs() < gap_s
                || other.laser_normal.dot(&laser).abs() > max_cos
                || reach.is_some_and(|r| !r.allows(samples[i].t_s, other.t_s))
            {
                return;
            }
            let d = p - q;
            let d2 = d.norm_squared();
            let along = m.dot(&d);
            if d2 <= radius * radius
                && best.is_none_or(|(b, _)| d2 < b)
                && m.dot(n) > 0.7
                && d2 - along * along <= tangent * tangent
            {
                best = Some((d2, j as u32));
            }
        });
        best.map(|(_, j)| j)
    }

    /// Pairs of the samples `from` (a range, held by the grid) with those the grid holds.
    pub(super) fn pairs(
        &self,
        samples: &[Sample],
        from: std::ops::Range<usize>,
        limits: (f64, f64, f64, f64),
        reach: Option<&Reach>,
        threads: usize,
    ) -> Vec<Pair> {
        let from: Vec<usize> = from.collect();
        arch3d_kernels::par::map(&from, threads, |&i| {
            self.nearest(samples, i, limits, reach).map(|j| Pair {
                from: i as u32,
                to: j,
            })
        })
        .into_iter()
        .flatten()
        .collect()
    }
}

/// The matching's limits at `radius_mm`: radius, time gap, tangent distance and the
/// cosine of the least crossing angle.
pub(super) fn limits(radius_mm: f64, options: &TrajectoryOptions) -> (f64, f64, f64, f64) {
    (
        radius_mm,
        options.gap_s,
        options.tangent_mm,
        options.min_crossing_deg.to_radians().cos(),
    )
}

/// The pairs of `samples` placed by `trajectory`: each sample's nearest within `radius_mm`
/// at least `options.gap_s` from it in time, its normal agreeing, over its tangent plane
/// within `options.tangent_mm`.
pub fn match_pairs(
    samples: &[Sample],
    trajectory: &Trajectory,
    radius_mm: f64,
    options: &TrajectoryOptions,
) -> Vec<Pair> {
    Grid::build(samples, trajectory, radius_mm).pairs(
        samples,
        0..samples.len(),
        limits(radius_mm, options),
        None,
        options.threads,
    )
}

/// Sets the normals of `samples[range]` from the samples about each that `trajectory` places
/// within `radius_mm` and `window_s` of it in time: the direction of least spread, turned
/// towards the camera; zero where fewer than six neighbours lie there or they lie along one
/// profile (their middle spread under a twentieth of the largest: a line, whose noise across
/// it would pass for a normal).
pub fn update_normals(
    samples: &mut [Sample],
    trajectory: &Trajectory,
    range: std::ops::Range<usize>,
    (radius_mm, window_s): (f64, f64),
    threads: usize,
) {
    if range.is_empty() {
        return;
    }
    let lo = samples.partition_point(|s| s.t_s < samples[range.start].t_s - window_s);
    let hi = samples.partition_point(|s| s.t_s <= samples[range.end - 1].t_s + window_s);
    let grid = Grid::build(&samples[lo..hi], trajectory, radius_mm);
    let near = &samples[lo..hi];
    let indices: Vec<usize> = range.clone().collect();
    let normals = arch3d_kernels::par::map(&indices, threads, |&i| {
        let centre = grid.places[i - lo].0;
        let t = samples[i].t_s;
        let (mut count, mut sum, mut outer) = (0usize, Vector3::zeros(), Matrix3::zeros());
        grid.for_each_near(&centre, |j| {
            let d = grid.places[j].0 - centre;
            if d.norm_squared() <= radius_mm * radius_mm && (near[j].t_s - t).abs() <= window_s {
                count += 1;
                sum += d;
                outer += d * d.transpose();
            }
        });
        if count < 6 {
            return Vector3::zeros();
        }
        let mean = sum / count as f64;
        let eig = SymmetricEigen::new(outer / count as f64 - mean * mean.transpose());
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        if eig.eigenvalues[order[1]] < 0.05 * eig.eigenvalues[order[2]] {
            return Vector3::zeros();
        }
        let rotation = trajectory.at(t).1;
        let n = eig.eigenvectors.column(order[0]).into_owned();
        let n = if n.dot(&(rotation * samples[i].view)) < 0.0 {
            -n
        } else {
            n
        };
        // Kept in the attitude's axes, as the sample's other vectors.
        rotation.inverse() * n
    });
    for (i, n) in indices.into_iter().zip(normals) {
        samples[i].normal = n;
    }
}

/// The RMS distance of `pairs` along their mean normals (`Trajectory::place_pair`), mm.
pub fn pair_rms_mm(samples: &[Sample], trajectory: &Trajectory, pairs: &[Pair]) -> f64 {
    let sq: f64 = pairs
        .iter()
        .map(|p| {
            let [xa, xb, n] =
                trajectory.place_pair(&samples[p.from as usize], &samples[p.to as usize]);
            n.dot(&(xa - xb)).powi(2)
        })
        .sum();
    (sq / pairs.len().max(1) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::handheld::trajectory::TrajectoryOptions;

    fn sample(t_s: f64, laser_deg: f64) -> Sample {
        let a = laser_deg.to_radians();
        Sample {
            t_s,
            sensor_mm: Vector3::zeros(),
            arm_mm: Vector3::new(0.0, 0.0, -20.0),
            normal: Vector3::z(),
            view: Vector3::z(),
            laser_normal: Vector3::new(0.0, a.cos(), a.sin()),
            strip: 0,
        }
    }

    /// Two samples at one place match only where their laser planes cross (not parallel)
    /// and the IMU alone ties their times (within the reach, no matches linking them).
    #[test]
    fn only_crossing_profiles_within_reach_match() {
        let options = TrajectoryOptions::default();
        let tr = Trajectory::flat(8);
        let pairs = |a: Sample, b: Sample| {
            let samples = [a, b];
            let reach = Reach::new(&samples, &[], (0.0, tr.knot_s, 7), &options);
            Grid::build(&samples, &tr, 0.5).pairs(
                &samples,
                0..2,
                limits(0.5, &options),
                Some(&reach),
                1,
            )
        };
        assert_eq!(pairs(sample(0.1, 0.0), sample(0.38, 20.0)).len(), 2);
        assert!(pairs(sample(0.1, 0.0), sample(0.38, 3.0)).is_empty());
        assert!(pairs(sample(0.1, 0.0), sample(0.8, 20.0)).is_empty());
    }

    /// A grid of the window's candidates finds the pairs the whole scan's grid finds: one
    /// place seen every 0.05 s for 3 s with the laser turning 7° a sample, a link tying the
    /// first span to the last; the window from 2.2 s matches within the reach and across the
    /// link, and its candidates leave out the 0.5–1.6 s between (the span 0.5 s before the
    /// window's first, from 1.625 s, is within the reach).
    #[test]
    fn the_windows_candidates_hold_all_its_matches() {
        let options = TrajectoryOptions::default();
        let tr = Trajectory::flat(26);
        let mut samples: Vec<Sample> = (0..60)
            .map(|k| sample(0.05 * k as f64, 7.0 * k as f64))
            .collect();
        samples.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        // 30 matches between the first span (0..0.125 s) and the last (2.875.. s).
        let link: Vec<Pair> = (0..30).map(|_| Pair { from: 59, to: 0 }).collect();
        let reach = Reach::new(&samples, &link, (0.0, tr.knot_s, 25), &options);
        let window = samples.partition_point(|s| s.t_s < 2.2);
        let candidates = reach.candidates(&samples, 2.2);
        let held: Vec<usize> = candidates.iter().cloned().flatten().collect();
        assert!(held.contains(&0) && !held.iter().any(|&i| (0.5..1.6).contains(&samples[i].t_s)));
        let limits = limits(0.5, &options);
        let all =
            Grid::build(&samples, &tr, 0.5).pairs(&samples, window..60, limits, Some(&reach), 1);
        let some = Grid::build_over(&samples, &tr, 0.5, &candidates).pairs(
            &samples,
            window..60,
            limits,
            Some(&reach),
            1,
        );
        assert!(all.iter().any(|p| p.to < 3), "{all:?}");
        assert_eq!(all, some);
    }
}
