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
//! linear between them, c linear plus the leaked gravity's bend). Residuals: the distances of
//! matched pairs along the mean of their normals (Tukey weights; `Trajectory::place_pair`) —
//! only between samples at least `gap_s` apart whose laser planes cross and that the
//! trajectory already ties closely (`Reach`), each normal from the points about it as the
//! trajectory places them; the accelerometer,
//! `c'' = θ × g` at each knot (a rotation error leaks gravity into the dead reckoning); the
//! rotation's smoothness and, with the attitude prior, its closeness to the attitude; the start
//! (`c = 0`, and zero velocity where a rest ends). The solve grows with time, so that each new
//! stretch is predicted from a trajectory already held by what came before; each new
//! stretch's translation starts from its matches' centroids (Eq. 7); Levenberg–Marquardt
//! refines the last second, and at the end everything together.

mod matching;
mod segments;
mod solver;

use nalgebra::{UnitQuaternion, Vector3};

use matching::{limits, Grid, Reach};
pub use matching::{match_pairs, pair_rms_mm, update_normals};
pub use segments::{segments, Segments};
use solver::Solver;

use super::motion::GRAVITY_UP;
use crate::scan::Cancel;
use crate::Result;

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
    /// σ of a point's distance along the normal, mm: the least; where the pairs of a knot
    /// span spread wider (the trajectory not yet fitting there), their spread.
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
    /// Knots every 0.125 s; pairs at least 0.15 s apart (more than a knot; a hand rocking
    /// ±20° at 1 Hz turns the line by up to 18° in that time), a sample within
    /// 0.08 mm of its match along the surface (where two profiles cross, the nearest sample
    /// lies within half the 56 µm sample spacing; a 2 mm radius of curvature bends 1.6 µm
    /// over it), their laser planes at least 10° apart (a steadied hand wobbles by 3°);
    /// matched only within 0.5 s of IMU-only time (from a trajectory solved up to then, a
    /// 6 mm/s² residual moves 0.75 mm over it; 0.15–0.5 s back is where a rocked profile's
    /// crossings are: on the simulated minute this held the solve within 0.05 mm of a
    /// constant offset for 8 s, where 0.25–0.3 s lost it within 2 s), 30 matches tying two
    /// knot spans together for 0.05 s; grown 0.25 s at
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
            gap_s: 0.15,
            tangent_mm: 0.08,
            min_crossing_deg: 10.0,
            reach_s: 0.5,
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
        (c, exp_rotation(theta))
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

    /// Where the trajectory puts the samples of a pair, and the direction their distance is
    /// taken along: the mean of their normals (the symmetric objective, Rusinkiewicz 2019).
    /// Along one sample's normal the distance counts the surface's bend between them (κs²/2
    /// at a tangential offset s), which the solve takes for a displacement and slides to fit;
    /// along the mean the two cancel on any circular arc through both.
    pub fn place_pair(&self, a: &Sample, b: &Sample) -> [Vector3<f64>; 3] {
        let (xa, na) = self.place(a);
        let (xb, nb) = self.place(b);
        let n = (na + nb).try_normalize(1e-12).unwrap_or(nb);
        [xa, xb, n]
    }
}

/// `exp(θ)` as a unit quaternion. The corrections are fractions of a degree: below 0.1 rad
/// by the series of cos h and sin h / h (h = |θ|/2, to h⁸: the next term is under 1e-19),
/// sparing the sine and cosine every sample's placing computed (a twentieth of the solve).
fn exp_rotation(theta: Vector3<f64>) -> UnitQuaternion<f64> {
    let h2 = 0.25 * theta.norm_squared();
    if h2 > 0.0025 {
        return UnitQuaternion::from_scaled_axis(theta);
    }
    let cos = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)));
    let sinc = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)));
    let v = theta * (0.5 * sinc);
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(cos, v.x, v.y, v.z))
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
            let candidates = reach.candidates(&samples[..active], window_t);
            let grid_of = |trajectory: &Trajectory| {
                Grid::build_over(&samples[..active], trajectory, matching.0, &candidates)
            };
            if iteration == 0 {
                let fresh = grid_of(&solver.trajectory).pairs(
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
            let grid = grid_of(&solver.trajectory);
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
impl Trajectory {
    /// No corrections, at `knots` knots 0.125 s apart from t = 0.
    fn flat(knots: usize) -> Self {
        Self {
            t0_s: 0.0,
            knot_s: 0.125,
            position_mm: vec![Vector3::zeros(); knots],
            rotation: vec![Vector3::zeros(); knots],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series agrees with the sine and cosine to rounding up to where it hands over.
    #[test]
    fn the_rotation_series_is_the_exponential() {
        for (k, axis) in [Vector3::x(), Vector3::new(1.0, -2.0, 0.5).normalize()]
            .into_iter()
            .enumerate()
        {
            for angle in [0.0, 1e-9, 3e-3, 0.05, 0.0999, 0.1001, 0.5] {
                let theta = axis * angle * if k == 0 { 1.0 } else { -1.0 };
                let series = exp_rotation(theta);
                let exact = UnitQuaternion::from_scaled_axis(theta);
                assert!((series.coords - exact.coords).norm() < 1e-15, "{angle}");
            }
        }
    }

    /// Between knots the position follows the leaked gravity's parabola exactly: knots on
    /// `½ (θ × g) t²` with θ constant give it at every time in between.
    #[test]
    fn the_bend_carries_the_leaked_gravity() {
        let theta = Vector3::new(0.002, -0.001, 0.0);
        let acc = theta.cross(&GRAVITY_UP);
        let mut tr = Trajectory::flat(6);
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
}
