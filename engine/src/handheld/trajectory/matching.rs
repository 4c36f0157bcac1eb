//! The trajectory solve's matching: which samples may be paired (`Reach`), the nearest
//! crossing sample in a hash grid of their places (`Grid`), and each sample's normal from the
//! points about it as the trajectory places them.

use std::collections::HashMap;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::{Pair, Sample, Trajectory, TrajectoryOptions};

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
        let span = |t: f64| (((t - t0_s) / knot_s).max(0.0) as usize).min(spans - 1);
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

    /// Whether samples seen at `ta` and `tb` may be matched: within the reach of each other
    /// by the IMU alone, or through spans that matches link.
    fn allows(&self, ta: f64, tb: f64) -> bool {
        let span = |t: f64| (((t - self.t0_s) / self.knot_s).max(0.0) as usize).min(self.spans - 1);
        (ta - tb).abs() <= self.reach_s || self.allowed[span(ta) * self.spans + span(tb)]
    }
}

/// The pairs of distinct knot spans (`span` of a time) that at least `min_pairs` of `pairs`
/// link, each once, the earlier span first.
pub(super) fn linked_spans(
    samples: &[Sample],
    pairs: &[Pair],
    span: impl Fn(f64) -> usize,
    min_pairs: usize,
) -> Vec<(usize, usize)> {
    let mut links: HashMap<(usize, usize), usize> = HashMap::new();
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

/// The samples' places in a hash grid.
pub(super) struct Grid {
    cell_mm: f64,
    cells: HashMap<[i32; 3], Vec<u32>>,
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

    /// Calls `each` with every sample in the 27 cells about `p`.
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

    pub(super) fn build(samples: &[Sample], trajectory: &Trajectory, cell_mm: f64) -> Self {
        let places: Vec<_> = samples.iter().map(|s| trajectory.place(s)).collect();
        let mut cells: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
        for (i, (p, _)) in places.iter().enumerate() {
            cells
                .entry(Self::key(cell_mm, p))
                .or_default()
                .push(i as u32);
        }
        Self {
            cell_mm,
            cells,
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
        let (p, n) = &self.places[i];
        let laser = samples[i].laser_normal;
        let mut best: Option<(f64, u32)> = None;
        self.for_each_near(p, |j| {
            let (q, m) = &self.places[j];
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

    /// Pairs of the samples `from` (a range) among the first `active` samples.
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

/// The RMS point-to-plane distance of `pairs`, mm.
pub fn pair_rms_mm(samples: &[Sample], trajectory: &Trajectory, pairs: &[Pair]) -> f64 {
    let sq: f64 = pairs
        .iter()
        .map(|p| {
            let (xa, _) = trajectory.place(&samples[p.from as usize]);
            let (xb, nb) = trajectory.place(&samples[p.to as usize]);
            nb.dot(&(xa - xb)).powi(2)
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
}
