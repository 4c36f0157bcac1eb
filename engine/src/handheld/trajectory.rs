//! The scan's trajectory solved as one: a position and a rotation correction to the IMU's
//! motion at knots every fraction of a second, held by every pair of points that different
//! moments of the scan saw on the same surface (the paper's crossing profiles) and, between
//! them, by the accelerometer.
//!
//! Why one solve and not strip after strip: the dead reckoning drifts by metres a minute (a
//! tilt error of 0.1° alone leaks 17 mm/s² of gravity), so the translation must come from the
//! surface (Tele-3D §II.B.1: "rely exclusively on 3D registration to deal with translations").
//! A strip matched against the strip before it shares half its profiles with it, which ties
//! nothing; the information is where a later pass crosses an earlier one, and it places both.
//!
//! Each point is `X = S(t) + c(t) + exp(θ(t)) · A`: `S` the dead-reckoned sensor position, `A`
//! the point from the sensor by the attitude, and `c`, `θ` the corrections at the knots (θ
//! linear between them, c linear plus the leaked gravity's bend). Residuals: point-to-plane
//! distances of matched pairs (Tukey weights) — only between samples at least `gap_s` apart
//! whose laser planes cross and that the trajectory already ties closely (`Reach`), each
//! normal from the points about it as the trajectory places them; the accelerometer,
//! `c'' = θ × g` at each knot (a rotation error leaks gravity into the dead reckoning); the
//! rotation's smoothness and, with the attitude prior, its closeness to the attitude; the start
//! (`c = 0`, and zero velocity where a rest ends). The solve grows with time, so that each new
//! stretch is predicted from a trajectory already held by what came before; each new
//! stretch's translation starts from its matches' centroids (Eq. 7); Levenberg–Marquardt
//! refines the last second, and at the end everything together.

use std::collections::HashMap;

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, UnitQuaternion, Vector3};

use crate::scan::Cancel;
use crate::Result;

/// Standard gravity, mm/s², up.
const GRAVITY_UP: Vector3<f64> = Vector3::new(0.0, 0.0, 9806.65);

/// A point as the trajectory solve sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// When it was seen, s.
    pub t_s: f64,
    /// The dead-reckoned sensor position then, from the trajectory's start (Earth axes, mm).
    pub sensor_mm: Vector3<f64>,
    /// The point from the sensor by the attitude (Earth axes, mm).
    pub arm_mm: Vector3<f64>,
    /// Its unit normal by the attitude (Earth axes; zero where its neighbours fix none): the
    /// solve sets it from the points about it at the trajectory it has reached.
    pub normal: Vector3<f64>,
    /// The unit direction from it towards the camera by the attitude (Earth axes).
    pub view: Vector3<f64>,
    /// The laser plane's unit normal when it was seen, by the attitude (Earth axes).
    pub laser_normal: Vector3<f64>,
    /// The strip it belongs to.
    pub strip: u32,
}

/// How the trajectory is solved.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryOptions {
    /// Knot spacing, s.
    pub knot_s: f64,
    /// Pairs are matched only between points at least this far apart in time, s (nearer ones
    /// the IMU already ties).
    pub gap_s: f64,
    /// The solve grows by this much time at once, s.
    pub grow_s: f64,
    /// The farthest a sample may lie from its match along the match's tangent plane, mm (the
    /// plane stands for the surface only near the match; a match further along it, on a
    /// parallel profile, pulls the profiles together by the surface's curvature).
    pub tangent_mm: f64,
    /// The least angle between the laser planes of two matched samples, degrees: profiles in
    /// parallel planes never cross (the nearest point of one on the other is off by the
    /// planes' distance, and matching them pulls the profiles together), so only profiles
    /// at an angle tie the trajectory (the paper's condition that profiles must cross).
    pub min_crossing_deg: f64,
    /// The longest IMU-only time between two samples that may be matched, s (see `Reach`).
    pub reach_s: f64,
    /// Matches between two knot spans that tie them together for the reach.
    pub min_link_pairs: usize,
    /// What such a tie counts for in the reach, s of IMU-only time (each carries some error:
    /// a chain of them is not free).
    pub link_s: f64,
    /// Correspondence radius while growing, mm.
    pub grow_radius_mm: f64,
    /// While growing, only the knots of the last this many seconds move (those before are
    /// held as they were solved: what is new cannot drag what the scan already tied), s.
    pub window_s: f64,
    /// Gauss–Newton steps per growth.
    pub grow_iterations: usize,
    /// Radii of the final solve over everything, coarse to fine, mm.
    pub schedule_mm: Vec<f64>,
    /// Steps per radius.
    pub iterations: usize,
    /// σ of the rotation correction, degrees (the attitude prior); `None`: free but for the
    /// start.
    pub rotation_prior_deg: Option<f64>,
    /// σ of the rotation correction's change from one knot to the next, degrees.
    pub rotation_step_deg: f64,
    /// σ of the accelerometer's residual at a knot (noise over a knot spacing, scale errors),
    /// mm/s².
    pub acc_sigma_mm_s2: f64,
    /// σ of the velocity at the rest's end (zero there), mm/s.
    pub rest_velocity_sigma_mm_s: f64,
    /// σ of a point's distance along the normal, mm.
    pub point_sigma_mm: f64,
    /// Fewest pairs for a new stretch's translation to start from its centroids (Eq. 7).
    pub min_pairs: usize,
    /// A sample's normal comes from the samples within this radius, mm,
    pub normal_radius_mm: f64,
    /// and within this time of it, s (one pass's patch, which the IMU holds in shape).
    pub normal_window_s: f64,
    /// Threads for the normals and the matching.
    pub threads: usize,
}

impl Default for TrajectoryOptions {
    /// Knots every 0.125 s; pairs at least 0.25 s apart (a strip's length), a sample within
    /// 0.08 mm of its match along the surface (where two profiles cross, the nearest sample
    /// lies within half the 56 µm sample spacing; a 2 mm radius of curvature bends 1.6 µm
    /// over it), their laser planes at least 10° apart (a steadied hand wobbles by 3°);
    /// matched only within 0.3 s of IMU-only time (a 20 mm/s² error, a 0.12° tilt's, moves
    /// 0.9 mm over it), 30 matches tying two knot spans together for 0.05 s; grown 0.25 s at
    /// a time with 0.5 mm radius, 5 steps, the last second free; then radii 0.6, 0.3 and
    /// 0.12 mm, up to 4 steps each; the attitude trusted to 0.3° (the filter's error on a
    /// hand's motion) and its error changing by 0.01° a knot (the simulator's filter error
    /// drifts by 0.15° over seconds); the accelerometer to 6 mm/s² a knot (its 160 µg/√Hz
    /// noise over 0.125 s is 4.4 mm/s²; the true trajectory's residuals are within ±4.5);
    /// zero velocity at the rest's end to 3 mm/s (the hand eases in before the rest test
    /// trips: 2.7 mm/s on the simulator's); points to 20 µm; Eq. 7 from 150 pairs; normals
    /// from within 0.6 mm and 0.125 s (three profiles 0.34 mm apart at a fast 20 mm/s
    /// sweep); 2 threads.
    fn default() -> Self {
        Self {
            knot_s: 0.125,
            gap_s: 0.25,
            tangent_mm: 0.08,
            min_crossing_deg: 10.0,
            reach_s: 0.3,
            min_link_pairs: 30,
            link_s: 0.05,
            grow_s: 0.25,
            grow_radius_mm: 0.5,
            grow_iterations: 5,
            window_s: 1.0,
            schedule_mm: vec![0.6, 0.3, 0.12],
            iterations: 4,
            rotation_prior_deg: Some(0.3),
            rotation_step_deg: 0.01,
            acc_sigma_mm_s2: 6.0,
            rest_velocity_sigma_mm_s: 3.0,
            point_sigma_mm: 0.02,
            min_pairs: 150,
            normal_radius_mm: 0.6,
            normal_window_s: 0.125,
            threads: 2,
        }
    }
}

/// Where the trajectory starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    /// The first knot's time, s.
    pub t_s: f64,
    /// The dead-reckoned velocity there when the scanner rests there (its true velocity is
    /// zero), mm/s.
    pub rest_velocity_mm_s: Option<Vector3<f64>>,
}

/// The corrections at the knots.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// The first knot's time, s.
    pub t0_s: f64,
    /// Knot spacing, s.
    pub knot_s: f64,
    /// Position corrections (Earth axes, mm).
    pub position_mm: Vec<Vector3<f64>>,
    /// Rotation corrections (scaled axis in Earth axes, rad), applied about the sensor.
    pub rotation: Vec<Vector3<f64>>,
}

impl Trajectory {
    /// The knot before `t` and the share of the way to the next.
    fn locate(&self, t: f64) -> (usize, f64) {
        let last = self.position_mm.len().saturating_sub(2);
        let u = ((t - self.t0_s) / self.knot_s).max(0.0);
        let k = (u.floor() as usize).min(last);
        (k, (u - k as f64).clamp(0.0, 1.0))
    }

    /// The position (mm) and rotation corrections at `t`: the rotation linear between knots,
    /// the position linear plus the leaked gravity's bend, `s(τ) θ × g` with `s = −τ(Δ − τ)/2`
    /// (zero at the knots, second derivative 1): the correction's curvature is the IMU's
    /// (`c'' = θ × g`), which at a tilt error of 0.2° bends it by 66 µm between knots 0.125 s
    /// apart.
    pub fn at(&self, t: f64) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let (k, f) = self.locate(t);
        let theta = self.rotation[k] * (1.0 - f) + self.rotation[k + 1] * f;
        let c = self.position_mm[k] * (1.0 - f)
            + self.position_mm[k + 1] * f
            + theta.cross(&GRAVITY_UP) * self.bend(f);
        (c, UnitQuaternion::from_scaled_axis(theta))
    }

    /// `s(τ)` at the share `f` of the way between knots.
    fn bend(&self, f: f64) -> f64 {
        let tau = f * self.knot_s;
        -0.5 * tau * (self.knot_s - tau)
    }

    /// Where the trajectory puts `sample`, and its normal.
    pub fn place(&self, sample: &Sample) -> (Vector3<f64>, Vector3<f64>) {
        let (c, r) = self.at(sample.t_s);
        (sample.sensor_mm + c + r * sample.arm_mm, r * sample.normal)
    }
}

/// Two samples on the same surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    /// The sample matched.
    pub from: u32,
    /// Its match (whose normal the distance is along).
    pub to: u32,
}

/// What the solve did, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SolveProgress {
    /// 0 while growing, then the final solve's radius (1-based).
    pub stage: usize,
    /// Knots solved (while growing) or steps done.
    pub done: usize,
    /// Knots (while growing) or steps.
    pub total: usize,
}

/// Which moments of the scan the trajectory already ties together closely enough to match
/// their samples: those within `reach_s` of IMU-only time of each other, counting a pair of
/// knot spans that enough matches link as `link_s`. (Dead reckoning alone drifts by
/// tens of mm over a pass, where any surface can pass for any other: matches are searched
/// only where the prediction is good to a fraction of the radius, and the reach grows as
/// matches tie the passes together — out from the turns, where a pass meets the next.)
struct Reach {
    reach_s: f64,
    t0_s: f64,
    knot_s: f64,
    spans: usize,
    /// Row-major: whether span `a` may match span `b`.
    allowed: Vec<bool>,
}

impl Reach {
    /// The reach of `pairs` among `samples` over `spans` knot spans.
    fn new(
        samples: &[Sample],
        pairs: &[Pair],
        (t0_s, knot_s, spans): (f64, f64, usize),
        options: &TrajectoryOptions,
    ) -> Self {
        let span = |t: f64| (((t - t0_s) / knot_s).max(0.0) as usize).min(spans - 1);
        let mut links: HashMap<(usize, usize), usize> = HashMap::new();
        for p in pairs {
            let (a, b) = (
                span(samples[p.from as usize].t_s),
                span(samples[p.to as usize].t_s),
            );
            *links.entry((a.min(b), a.max(b))).or_default() += 1;
        }
        let mut edges = vec![Vec::new(); spans];
        for (&(a, b), &count) in &links {
            if count >= options.min_link_pairs {
                edges[a].push(b);
                edges[b].push(a);
            }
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

/// The samples' places in a hash grid.
struct Grid {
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

    fn build(samples: &[Sample], trajectory: &Trajectory, cell_mm: f64) -> Self {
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
    fn pairs(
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
fn limits(radius_mm: f64, options: &TrajectoryOptions) -> (f64, f64, f64, f64) {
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

/// The normal equations of the corrections at the knots `from..to` (the others held).
struct Normal {
    /// The first parameter's index (6 a knot).
    first: usize,
    h: DMatrix<f64>,
    g: DVector<f64>,
    /// ½ Σ w r² of what was added.
    cost: f64,
}

impl Normal {
    fn new(from: usize, to: usize) -> Self {
        let n = 6 * to.saturating_sub(from);
        Self {
            first: 6 * from,
            h: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
            cost: 0.0,
        }
    }

    /// One that only sums the cost.
    fn cost_only() -> Self {
        Self::new(0, 0)
    }

    /// Adds a residual `r` (weight `w`) whose Jacobian is `blocks`: (parameter offset, row
    /// values); the blocks of held knots drop out.
    fn add<const N: usize>(&mut self, blocks: &[(usize, [f64; N])], r: f64, w: f64) {
        self.cost += 0.5 * w * r * r;
        let n = self.g.len();
        let free: Vec<(usize, &[f64; N])> = blocks
            .iter()
            .filter(|(a, _)| *a >= self.first && a + N <= self.first + n)
            .map(|(a, row)| (a - self.first, row))
            .collect();
        for &(a, ra) in &free {
            for (p, va) in ra.iter().enumerate() {
                self.g[a + p] += va * r * w;
                for &(b, rb) in &free {
                    for (q, vb) in rb.iter().enumerate() {
                        self.h[(a + p, b + q)] += va * vb * w;
                    }
                }
            }
        }
    }
}

/// The solve's state.
struct Solver<'a> {
    options: &'a TrajectoryOptions,
    start: Start,
    trajectory: Trajectory,
}

impl Solver<'_> {
    /// The knot index `t` needs solved (the one after it).
    fn knots_for(&self, t: f64) -> usize {
        let u = ((t - self.trajectory.t0_s) / self.trajectory.knot_s).max(0.0);
        (u.floor() as usize + 2).min(self.trajectory.position_mm.len())
    }

    /// One Gauss–Newton step over the first `knots` knots with `pairs` at `radius`; the
    /// largest position change, mm.
    fn step(
        &mut self,
        samples: &[Sample],
        pairs: &[Pair],
        (free_from, knots): (usize, usize),
        radius: f64,
    ) -> f64 {
        let o = self.options;
        let tr = &self.trajectory;
        let mut ne = Normal::new(free_from, knots);
        let info_point = 1.0 / o.point_sigma_mm.powi(2);
        let blocks_of = |s: &Sample, sign: f64, arm: Vector3<f64>, n: &Vector3<f64>| {
            let (k, f) = tr.locate(s.t_s);
            // n · (δθ × arm) and the bend's n · (s δθ × g).
            let jr = arm.cross(n) + GRAVITY_UP.cross(n) * tr.bend(f);
            let row = |w: f64| {
                let w = w * sign;
                [n.x * w, n.y * w, n.z * w, jr.x * w, jr.y * w, jr.z * w]
            };
            [(6 * k, row(1.0 - f)), (6 * (k + 1), row(f))]
        };
        for pair in pairs {
            let (a, b) = (&samples[pair.from as usize], &samples[pair.to as usize]);
            let (xa, _) = tr.place(a);
            let (xb, nb) = tr.place(b);
            let r = nb.dot(&(xa - xb));
            let u = r / radius;
            if u.abs() >= 1.0 {
                continue;
            }
            let (ra, rb) = (tr.at(a.t_s).1, tr.at(b.t_s).1);
            let ba = blocks_of(a, 1.0, ra * a.arm_mm, &nb);
            let bb = blocks_of(b, -1.0, rb * b.arm_mm, &nb);
            if [ba[0].0, ba[1].0, bb[0].0, bb[1].0]
                .iter()
                .any(|&p| p >= 6 * knots)
            {
                continue;
            }
            ne.add(
                &[ba[0], ba[1], bb[0], bb[1]],
                r,
                (1.0 - u * u).powi(2) * info_point,
            );
        }
        self.priors(&mut ne, knots);
        // Levenberg–Marquardt: a step is taken only where it lowers the cost (the matches
        // fixed), the damping raised until it does.
        let before = self.cost(samples, pairs, knots, radius);
        let mut damping = 1e-6;
        // The knots before `free_from` are held where they are.
        let n = ne.g.len();
        for _ in 0..6 {
            let mut h = ne.h.clone();
            for d in 0..n {
                h[(d, d)] *= 1.0 + damping;
            }
            let Some(chol) = h.cholesky() else {
                damping *= 10.0;
                continue;
            };
            let step = -chol.solve(&ne.g);
            let kept = self.trajectory.clone();
            let mut largest: f64 = 0.0;
            for k in free_from..knots {
                let o = 6 * (k - free_from);
                let dc = Vector3::new(step[o], step[o + 1], step[o + 2]);
                largest = largest.max(dc.norm());
                self.trajectory.position_mm[k] += dc;
                self.trajectory.rotation[k] += Vector3::new(step[o + 3], step[o + 4], step[o + 5]);
            }
            if self.cost(samples, pairs, knots, radius) <= before {
                return largest;
            }
            self.trajectory = kept;
            damping *= 10.0;
        }
        0.0
    }

    /// The cost at the trajectory: the pairs' Tukey losses (`ρ(r) = c²/6 (1 − (1 − u²)³)`,
    /// constant beyond the radius `c`), and the priors.
    fn cost(&self, samples: &[Sample], pairs: &[Pair], knots: usize, radius: f64) -> f64 {
        let tr = &self.trajectory;
        let info_point = 1.0 / self.options.point_sigma_mm.powi(2);
        let loss: f64 = pairs
            .iter()
            .map(|pair| {
                let (xa, _) = tr.place(&samples[pair.from as usize]);
                let (xb, nb) = tr.place(&samples[pair.to as usize]);
                let u2 = (nb.dot(&(xa - xb)) / radius).powi(2).min(1.0);
                info_point * radius * radius / 6.0 * (1.0 - (1.0 - u2).powi(3))
            })
            .sum();
        let mut priors = Normal::cost_only();
        self.priors(&mut priors, knots);
        loss + priors.cost
    }

    /// The accelerometer, the rotation's priors and the start.
    fn priors(&self, ne: &mut Normal, knots: usize) {
        let o = self.options;
        let tr = &self.trajectory;
        let (c, th) = (&tr.position_mm, &tr.rotation);
        let dt2 = tr.knot_s * tr.knot_s;
        let acc_info = 1.0 / o.acc_sigma_mm_s2.powi(2);
        let g_cross = GRAVITY_UP.cross_matrix();
        for k in 1..knots.saturating_sub(1) {
            // (c[k+1] − 2c[k] + c[k−1]) / Δ² − θ[k] × g
            let e = (c[k + 1] - 2.0 * c[k] + c[k - 1]) / dt2 - th[k].cross(&GRAVITY_UP);
            for axis in 0..3 {
                let unit = |w: f64| {
                    let mut row = [0.0; 6];
                    row[axis] = w / dt2;
                    row
                };
                let mut rot = [0.0; 6];
                for q in 0..3 {
                    // ∂(−θ × g)/∂θ = [g]×
                    rot[3 + q] = g_cross[(axis, q)];
                }
                ne.add(
                    &[
                        (6 * (k - 1), unit(1.0)),
                        (6 * k, unit(-2.0)),
                        (6 * (k + 1), unit(1.0)),
                        (6 * k, rot),
                    ],
                    e[axis],
                    acc_info,
                );
            }
        }
        let step_info = 1.0 / o.rotation_step_deg.to_radians().powi(2);
        for k in 1..knots {
            for axis in 0..3 {
                let unit = |w: f64| {
                    let mut row = [0.0; 6];
                    row[3 + axis] = w;
                    row
                };
                ne.add(
                    &[(6 * k, unit(1.0)), (6 * (k - 1), unit(-1.0))],
                    th[k][axis] - th[k - 1][axis],
                    step_info,
                );
            }
        }
        // The rotation: towards the attitude at every knot, or (without it) pinned at the
        // start only, which fixes the solve's frame.
        let (prior_knots, rotation_info) = match o.rotation_prior_deg {
            Some(d) => (knots, 1.0 / d.to_radians().powi(2)),
            None => (1, 1e12),
        };
        let pin = 1e12;
        for axis in 0..3 {
            let unit = |p: usize| {
                let mut row = [0.0; 6];
                row[p] = 1.0;
                row
            };
            for (k, theta) in th.iter().enumerate().take(prior_knots) {
                ne.add(&[(6 * k, unit(3 + axis))], theta[axis], rotation_info);
            }
            // The start: where the frame is.
            ne.add(&[(0, unit(axis))], c[0][axis], pin);
            if let (Some(v), true) = (self.start.rest_velocity_mm_s, knots > 1) {
                // (c[1] − c[0]) / Δ = −v: the scanner still at the rest's end.
                let info = 1.0 / o.rest_velocity_sigma_mm_s.powi(2);
                let e = (c[1][axis] - c[0][axis]) / tr.knot_s + v[axis];
                let mut r1 = [0.0; 6];
                r1[axis] = 1.0 / tr.knot_s;
                let mut r0 = [0.0; 6];
                r0[axis] = -1.0 / tr.knot_s;
                ne.add(&[(6, r1), (0, r0)], e, info);
            }
        }
    }

    /// Eq. 7 for a new stretch: the translation that brings its samples' centroid onto their
    /// matches' (point-to-plane: (Σ w n nᵀ) t = Σ w n nᵀ (q − x)), applied to its knots.
    fn shift_new(&mut self, samples: &[Sample], pairs: &[Pair], from_knot: usize, knots: usize) {
        let tr = &self.trajectory;
        let (mut h, mut b) = (Matrix3::zeros(), Vector3::zeros());
        for pair in pairs {
            let (x, _) = tr.place(&samples[pair.from as usize]);
            let (q, n) = tr.place(&samples[pair.to as usize]);
            h += n * n.transpose();
            b += n * n.dot(&(q - x));
        }
        let eig = SymmetricEigen::new(h).eigenvalues;
        // A plane's matches leave it free to slide (the strips' own crossing test's ratio).
        if pairs.len() < self.options.min_pairs || eig.min() < 0.05 * eig.max() {
            return;
        }
        if let Some(t) = h.cholesky().map(|c| c.solve(&b)) {
            for c in &mut self.trajectory.position_mm[from_knot..knots] {
                *c += t;
            }
        }
    }

    /// Extends the knots from `from` to `to` by the last ones' velocity and the leaked
    /// gravity of their rotation.
    fn extrapolate(&mut self, from: usize, to: usize) {
        let dt2 = self.trajectory.knot_s.powi(2);
        let (c, th) = (
            &mut self.trajectory.position_mm,
            &mut self.trajectory.rotation,
        );
        for k in from.max(2)..to {
            th[k] = th[k - 1];
            c[k] = 2.0 * c[k - 1] - c[k - 2] + th[k - 1].cross(&GRAVITY_UP) * dt2;
        }
    }
}

/// Solves the trajectory of `samples` (sorted by time, none before `start`), setting their
/// normals, and returns it with the pairs of the last step.
pub fn solve(
    samples: &mut [Sample],
    start: Start,
    options: &TrajectoryOptions,
    (progress, cancel): (&mut dyn FnMut(SolveProgress), &Cancel),
) -> Result<(Trajectory, Vec<Pair>)> {
    let t_last = samples.last().map_or(start.t_s, |s| s.t_s);
    let knots = ((t_last - start.t_s) / options.knot_s).ceil() as usize + 2;
    let mut solver = Solver {
        options,
        start,
        trajectory: Trajectory {
            t0_s: start.t_s,
            knot_s: options.knot_s,
            position_mm: vec![Vector3::zeros(); knots],
            rotation: vec![Vector3::zeros(); knots],
        },
    };
    let normals = (options.normal_radius_mm, options.normal_window_s);
    let threads = options.threads;
    let mut end = start.t_s;
    let mut solved_knots = 2;
    let mut pairs = Vec::new();
    // Grow: each stretch predicted from what is solved, its normals from that prediction,
    // its translation from its matches' centroids (Eq. 7), then everything so far refined.
    while end < t_last {
        cancel.check()?;
        let new_from = samples.partition_point(|s| s.t_s <= end);
        end += options.grow_s;
        let active = samples.partition_point(|s| s.t_s <= end);
        let active_knots = solver.knots_for(end);
        solver.extrapolate(solved_knots, active_knots);
        // The stretch before shares the new samples' neighbourhoods.
        let renew_from = samples.partition_point(|s| s.t_s <= end - 2.0 * options.grow_s);
        let matching = limits(options.grow_radius_mm, options);
        let free_from = solver.knots_for(end - options.window_s).saturating_sub(2);
        let window_t = start.t_s + free_from as f64 * options.knot_s;
        let window_from = samples.partition_point(|s| s.t_s < window_t);
        for iteration in 0..options.grow_iterations {
            update_normals(
                &mut samples[..active],
                &solver.trajectory,
                renew_from..active,
                normals,
                threads,
            );
            let reach = Reach::new(
                &samples[..active],
                &pairs,
                (start.t_s, options.knot_s, active_knots),
                options,
            );
            let grid = Grid::build(&samples[..active], &solver.trajectory, matching.0);
            if iteration == 0 {
                let fresh = grid.pairs(
                    &samples[..active],
                    new_from..active,
                    matching,
                    Some(&reach),
                    threads,
                );
                let first_new_knot = solver.knots_for(end - options.grow_s).saturating_sub(1);
                solver.shift_new(samples, &fresh, first_new_knot.max(1), active_knots);
            }
            // Matched afresh from the free stretch only; the held samples keep the matches
            // they had when they were last free (their knots no longer move).
            let grid = Grid::build(&samples[..active], &solver.trajectory, matching.0);
            pairs.retain(|p| (p.from as usize) < window_from);
            pairs.extend(grid.pairs(
                &samples[..active],
                window_from..active,
                matching,
                Some(&reach),
                threads,
            ));
            solver.step(samples, &pairs, (free_from, active_knots), matching.0);
        }
        solved_knots = active_knots;
        progress(SolveProgress {
            stage: 0,
            done: active_knots,
            total: knots,
        });
    }
    let pairs = refine(samples, &mut solver, pairs, (progress, cancel))?;
    Ok((solver.trajectory, pairs))
}

/// Refines `trajectory` over all of `samples`, coarse to fine, matching only where `pairs`
/// (found before) tie the scan together, and returns the pairs of the last step.
pub fn refine_from(
    samples: &mut [Sample],
    (trajectory, pairs): (Trajectory, Vec<Pair>),
    start: Start,
    options: &TrajectoryOptions,
    (progress, cancel): (&mut dyn FnMut(SolveProgress), &Cancel),
) -> Result<(Trajectory, Vec<Pair>)> {
    let mut solver = Solver {
        options,
        start,
        trajectory,
    };
    let pairs = refine(samples, &mut solver, pairs, (progress, cancel))?;
    Ok((solver.trajectory, pairs))
}

/// The final solve: all the samples and knots together, coarse to fine.
fn refine(
    samples: &mut [Sample],
    solver: &mut Solver,
    pairs: Vec<Pair>,
    (progress, cancel): (&mut dyn FnMut(SolveProgress), &Cancel),
) -> Result<Vec<Pair>> {
    let options = solver.options;
    let knots = solver.trajectory.position_mm.len();
    let normals = (options.normal_radius_mm, options.normal_window_s);
    let steps = options.schedule_mm.len() * options.iterations;
    let all = samples.len();
    let mut pairs = pairs;
    for (level, &radius) in options.schedule_mm.iter().enumerate() {
        for iteration in 0..options.iterations {
            cancel.check()?;
            update_normals(
                samples,
                &solver.trajectory,
                0..all,
                normals,
                options.threads,
            );
            let reach = Reach::new(
                samples,
                &pairs,
                (solver.trajectory.t0_s, solver.trajectory.knot_s, knots),
                options,
            );
            let grid = Grid::build(samples, &solver.trajectory, radius);
            pairs = grid.pairs(
                samples,
                0..all,
                limits(radius, options),
                Some(&reach),
                options.threads,
            );
            let moved = solver.step(samples, &pairs, (0, knots), radius);
            progress(SolveProgress {
                stage: level + 1,
                done: level * options.iterations + iteration + 1,
                total: steps,
            });
            if moved < 1e-4 {
                break;
            }
        }
    }
    Ok(pairs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(knots: usize) -> Trajectory {
        Trajectory {
            t0_s: 0.0,
            knot_s: 0.125,
            position_mm: vec![Vector3::zeros(); knots],
            rotation: vec![Vector3::zeros(); knots],
        }
    }

    /// Between knots the position follows the leaked gravity's parabola exactly: knots on
    /// `½ (θ × g) t²` with θ constant give it at every time in between.
    #[test]
    fn the_bend_carries_the_leaked_gravity() {
        let theta = Vector3::new(0.002, -0.001, 0.0);
        let acc = theta.cross(&GRAVITY_UP);
        let mut tr = flat(6);
        for k in 0..6 {
            let t = k as f64 * tr.knot_s;
            tr.position_mm[k] = acc * (0.5 * t * t);
            tr.rotation[k] = theta;
        }
        for i in 0..50 {
            let t = i as f64 * 0.0125;
            let (c, _) = tr.at(t);
            assert!((c - acc * (0.5 * t * t)).norm() < 1e-9, "{t}: {c:?}");
        }
    }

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
        let tr = flat(8);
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
