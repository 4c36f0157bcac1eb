//! The trajectory solve's normal equations: the pairs' residuals (symmetric point-to-plane) and
//! the priors (accelerometer, rotation, start), Levenberg–Marquardt steps over the free knots,
//! and the growth's prediction of new knots and their Eq. 7 start.

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};

use super::{Pair, Sample, Start, Trajectory, TrajectoryOptions};
use crate::handheld::motion::GRAVITY_UP;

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

/// Fewest pairs in a knot span for their own spread to set their σ (fewer: the larger of
/// theirs and all pairs').
const MIN_SPAN_PAIRS: usize = 20;

/// The solve's state.
pub(super) struct Solver<'a> {
    pub(super) options: &'a TrajectoryOptions,
    pub(super) start: Start,
    pub(super) trajectory: Trajectory,
}

impl Solver<'_> {
    /// The knot index `t` needs solved (the one after it).
    pub(super) fn knots_for(&self, t: f64) -> usize {
        let u = ((t - self.trajectory.t0_s) / self.trajectory.knot_s).max(0.0);
        (u.floor() as usize + 2).min(self.trajectory.position_mm.len())
    }

    /// One Gauss–Newton step over the first `knots` knots with `pairs` at `radius`; the
    /// largest position change, mm.
    pub(super) fn step(
        &mut self,
        samples: &[Sample],
        pairs: &[Pair],
        (free_from, knots): (usize, usize),
        radius: f64,
    ) -> f64 {
        let info = self.pair_information(samples, pairs);
        let ne = self.normal_equations(samples, (pairs, &info), (free_from, knots), radius);
        // Levenberg–Marquardt: a step is taken only where it lowers the cost (the matches
        // fixed), the damping raised until it does.
        let before = self.cost(samples, (pairs, &info), knots, radius);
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
            if self.cost(samples, (pairs, &info), knots, radius) <= before {
                return largest;
            }
            self.trajectory = kept;
            damping *= 10.0;
        }
        0.0
    }

    /// The normal equations of the free knots `free_from..knots` at the trajectory: `pairs`
    /// (with their information `info`) within `radius`, and the priors.
    fn normal_equations(
        &self,
        samples: &[Sample],
        (pairs, info): (&[Pair], &[f64]),
        (free_from, knots): (usize, usize),
        radius: f64,
    ) -> Normal {
        let tr = &self.trajectory;
        let mut ne = Normal::new(free_from, knots);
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
        for (pair, &info_point) in pairs.iter().zip(info) {
            let (a, b) = (&samples[pair.from as usize], &samples[pair.to as usize]);
            let [xa, xb, n] = tr.place_pair(a, b);
            let r = n.dot(&(xa - xb));
            let u = r / radius;
            if u.abs() >= 1.0 {
                continue;
            }
            let (ra, rb) = (tr.at(a.t_s).1, tr.at(b.t_s).1);
            let ba = blocks_of(a, 1.0, ra * a.arm_mm, &n);
            let bb = blocks_of(b, -1.0, rb * b.arm_mm, &n);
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
        ne
    }

    /// The cost at the trajectory: the pairs' Tukey losses (`ρ(r) = c²/6 (1 − (1 − u²)³)`,
    /// constant beyond the radius `c`), and the priors.
    fn cost(
        &self,
        samples: &[Sample],
        (pairs, info): (&[Pair], &[f64]),
        knots: usize,
        radius: f64,
    ) -> f64 {
        let tr = &self.trajectory;
        let loss: f64 = pairs
            .iter()
            .zip(info)
            .map(|(pair, &info_point)| {
                let [xa, xb, n] =
                    tr.place_pair(&samples[pair.from as usize], &samples[pair.to as usize]);
                let u2 = (n.dot(&(xa - xb)) / radius).powi(2).min(1.0);
                info_point * radius * radius / 6.0 * (1.0 - (1.0 - u2).powi(3))
            })
            .sum();
        let mut priors = Normal::cost_only();
        self.priors(&mut priors, knots);
        loss + priors.cost
    }

    /// Each pair's information, 1/σ²: σ the point's (`point_sigma_mm`) or, where larger,
    /// the spread of the residuals of the pairs whose later sample lies in the same knot span
    /// (1.4826 × their median absolute residual): where the trajectory does not yet fit, its
    /// matches are as uncertain as they are spread, and a few of them must not outweigh the
    /// accelerometer (at 20 µm each, six pairs 0.4 mm off moved knots by 1.8 mm).
    fn pair_information(&self, samples: &[Sample], pairs: &[Pair]) -> Vec<f64> {
        let tr = &self.trajectory;
        // Each pair's span and |residual|, found once.
        let measured: Vec<(usize, f64)> = pairs
            .iter()
            .map(|p| {
                let (a, b) = (&samples[p.from as usize], &samples[p.to as usize]);
                let [xa, xb, n] = tr.place_pair(a, b);
                (tr.locate(a.t_s.max(b.t_s)).0, n.dot(&(xa - xb)).abs())
            })
            .collect();
        let median = |v: &mut [f64]| {
            let m = v.len() / 2;
            v.select_nth_unstable_by(m, f64::total_cmp);
            v[m]
        };
        let mut all: Vec<f64> = measured.iter().map(|&(_, r)| r).collect();
        let overall = if all.is_empty() {
            0.0
        } else {
            median(&mut all)
        };
        let mut by_span = vec![Vec::new(); tr.position_mm.len()];
        for &(k, r) in &measured {
            by_span[k].push(r);
        }
        let scales: Vec<f64> = by_span
            .iter_mut()
            .map(|v| match v.len() {
                0 => 0.0,
                n if n >= MIN_SPAN_PAIRS => median(v),
                _ => overall.max(median(v)),
            })
            .collect();
        measured
            .iter()
            .map(|&(k, _)| {
                let sigma = (1.4826 * scales[k]).max(self.options.point_sigma_mm);
                1.0 / (sigma * sigma)
            })
            .collect()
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
    pub(super) fn shift_new(
        &mut self,
        samples: &[Sample],
        pairs: &[Pair],
        from_knot: usize,
        knots: usize,
    ) {
        let tr = &self.trajectory;
        let (mut h, mut b) = (Matrix3::zeros(), Vector3::zeros());
        for pair in pairs {
            let [x, q, n] = tr.place_pair(&samples[pair.from as usize], &samples[pair.to as usize]);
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
    pub(super) fn extrapolate(&mut self, from: usize, to: usize) {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample 20 mm below a still sensor, `dz_mm` off the plane z = −20, at `t_s`.
    fn sample(t_s: f64, dz_mm: f64) -> Sample {
        Sample {
            t_s,
            sensor_mm: Vector3::zeros(),
            arm_mm: Vector3::new(0.0, 0.0, -20.0 + dz_mm),
            normal: Vector3::z(),
            view: Vector3::z(),
            laser_normal: Vector3::y(),
            strip: 0,
        }
    }

    /// Pairs in a span where the trajectory fits are weighed as points (σ 20 µm); in a span
    /// where they lie 0.3 mm off, as their spread (1.4826 × 0.3 mm), so that they cannot
    /// outweigh the accelerometer; a span with too few pairs of its own takes the larger of
    /// its spread and everyone's.
    #[test]
    fn spread_pairs_weigh_as_their_spread() {
        let options = TrajectoryOptions::default();
        let solver = Solver {
            options: &options,
            start: Start {
                t_s: 0.0,
                rest_velocity_mm_s: None,
            },
            trajectory: Trajectory::flat(8),
        };
        // Span 1 (0.125..0.25 s) fits to 1 µm (20 pairs), span 3 (0.375..0.5 s) is 0.3 mm
        // off (40 pairs), span 5 has three pairs 1 µm off.
        let mut samples = Vec::new();
        let mut pairs = Vec::new();
        for (t, dz, count) in [(0.2, 0.001, 20), (0.45, 0.3, 40), (0.7, 0.001, 3)] {
            for _ in 0..count {
                samples.push(sample(0.0, 0.0));
                samples.push(sample(t, dz));
                let n = samples.len() as u32;
                pairs.push(Pair {
                    from: n - 1,
                    to: n - 2,
                });
            }
        }
        let info = solver.pair_information(&samples, &pairs);
        let sigma = |i: usize| 1.0 / info[i].sqrt();
        assert!((sigma(0) - 0.02).abs() < 1e-12, "{}", sigma(0));
        assert!((sigma(20) - 1.4826 * 0.3).abs() < 1e-9, "{}", sigma(20));
        // Everyone's median is 0.3 mm (40 of the 63 pairs): the few take it.
        assert!((sigma(60) - 1.4826 * 0.3).abs() < 1e-9, "{}", sigma(60));
    }
}
