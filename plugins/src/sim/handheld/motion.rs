//! The hand's motion: the scanner held still, then swept along the arch in passes (occlusal,
//! then back tilted buccally and rolled so that its profiles cross the first pass's, then
//! lingually, then occlusally rolled the other way), rocked about the optical axis all along
//! (so that each profile crosses those just before it), with a hand's slow wander and its
//! physiological tremor (8–12 Hz). Poses are analytic in time, so the IMU reads their exact
//! derivatives.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::sim::arch::Arch;
use crate::sim::rng::Rng;

/// Seconds the scanner is held still before the first pass (the attitude filter reads the
/// gyro's bias there).
pub const REST_S: f64 = 2.0;

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// The tremor and wander amplitudes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandNoise {
    /// Tremor amplitude per axis, mm (8–12 Hz).
    pub tremor_mm: f64,
    /// Rotational tremor amplitude per axis, degrees.
    pub tremor_deg: f64,
    /// Slow wander of the working distance and sideways, mm (0.2–0.6 Hz).
    pub wander_mm: f64,
    /// Slow wobble of the attitude, degrees.
    pub wobble_deg: f64,
    /// The scanner rocked about its optical axis while it sweeps, degrees either way, so that
    /// each profile crosses those a fraction of a second before it (the paper's condition:
    /// profiles must overlap and cross; parallel profiles never do).
    pub rock_deg: f64,
    /// How often it rocks, Hz.
    pub rock_hz: f64,
}

impl Default for HandNoise {
    /// A steadied hand (wrist on the patient's chin): 20 µm and 0.01° of tremor, 0.8 mm and
    /// 3° of wander; rocked ±20° at 1 Hz: profiles a quarter of a second apart then cross at
    /// 20° or more even where the rocking turns, within 0.7 s·v of the line's middle (5.6 mm
    /// at an 8 mm/s sweep, inside the 16 mm line); the gyro turns at up to 126°/s.
    fn default() -> Self {
        Self {
            tremor_mm: 0.02,
            tremor_deg: 0.01,
            wander_mm: 0.8,
            wobble_deg: 3.0,
            rock_deg: 20.0,
            rock_hz: 1.0,
        }
    }
}

/// One sinusoid per axis.
#[derive(Debug, Clone, Copy)]
struct Wave {
    amplitude: [f64; 3],
    hz: [f64; 3],
    phase: [f64; 3],
}

impl Wave {
    fn new(rng: &mut Rng, amplitude: f64, hz: (f64, f64)) -> Self {
        let mut w = Wave {
            amplitude: [0.0; 3],
            hz: [0.0; 3],
            phase: [0.0; 3],
        };
        for k in 0..3 {
            w.amplitude[k] = amplitude * rng.range(0.6, 1.0);
            w.hz[k] = rng.range(hz.0, hz.1);
            w.phase[k] = rng.range(0.0, std::f64::consts::TAU);
        }
        w
    }
    fn at(&self, t: f64) -> Vector3<f64> {
        Vector3::from_fn(|k, _| {
            self.amplitude[k] * (std::f64::consts::TAU * self.hz[k] * t + self.phase[k]).sin()
        })
    }
}

/// One pass along the arch: its direction and how the scanner leans.
#[derive(Debug, Clone, Copy)]
struct Pass {
    /// +1 from the patient's right molars to the left ones, -1 back.
    direction: f64,
    /// Lean towards the buccal side (negative: lingual), degrees.
    tilt_deg: f64,
    /// Roll about the optical axis, degrees (turns the line across the arch).
    roll_deg: f64,
}

const PASSES: [Pass; 4] = [
    Pass {
        direction: 1.0,
        tilt_deg: 0.0,
        roll_deg: 0.0,
    },
    Pass {
        direction: -1.0,
        tilt_deg: 25.0,
        roll_deg: 25.0,
    },
    Pass {
        direction: 1.0,
        tilt_deg: -25.0,
        roll_deg: -20.0,
    },
    Pass {
        direction: -1.0,
        tilt_deg: 0.0,
        roll_deg: -35.0,
    },
];

/// The hand's motion over one arch.
#[derive(Debug, Clone)]
pub struct HandMotion {
    /// The path's control points: tooth crowns' centres at cusp level, right molars to left.
    path: Vec<Point3<f64>>,
    seconds: f64,
    working_distance_mm: f64,
    tremor: Wave,
    tremor_rot: Wave,
    wander: Wave,
    wobble: Wave,
    rock: (f64, f64),
}

impl HandMotion {
    /// The motion over `arch` lasting `seconds` (the rest included), the camera
    /// `working_distance_mm` above the crowns.
    pub fn new(
        arch: &Arch,
        seconds: f64,
        working_distance_mm: f64,
        noise: &HandNoise,
        seed: u64,
    ) -> Self {
        let mut teeth: Vec<_> = arch.teeth.iter().collect();
        // Right side (quadrants 4 and 1) from the back, then the left side to the back.
        let key = |fdi: u32| {
            let (q, p) = (fdi / 10, fdi % 10);
            if q == 4 || q == 1 {
                -(p as i32)
            } else {
                p as i32
            }
        };
        teeth.sort_by_key(|t| key(t.fdi));
        let raw: Vec<Point3<f64>> = teeth
            .iter()
            .map(|t| Point3::new(t.centre_mm[0], t.centre_mm[1], t.centre_mm[2]))
            .collect();
        // Smoothed (a [1 2 1] filter, ends kept) so that the heading turns gently.
        let mut smoothed = raw.clone();
        for _ in 0..3 {
            let prev = smoothed.clone();
            for k in 1..smoothed.len().saturating_sub(1) {
                smoothed[k] = Point3::from(
                    (prev[k - 1].coords + 2.0 * prev[k].coords + prev[k + 1].coords) / 4.0,
                );
            }
        }
        let path = evenly_spaced(&smoothed, CONTROL_SPACING_MM);
        let mut rng = Rng::stream(seed, &[0x4A4D]);
        Self {
            path,
            seconds,
            working_distance_mm,
            tremor: Wave::new(&mut rng, noise.tremor_mm, (8.0, 12.0)),
            tremor_rot: Wave::new(&mut rng, noise.tremor_deg.to_radians(), (8.0, 12.0)),
            wander: Wave::new(&mut rng, noise.wander_mm, (0.2, 0.6)),
            wobble: Wave::new(&mut rng, noise.wobble_deg.to_radians(), (0.15, 0.4)),
            rock: (noise.rock_deg.to_radians(), noise.rock_hz),
        }
    }

    /// Length of the path, mm.
    pub fn path_length_mm(&self) -> f64 {
        let steps = 2000;
        (0..steps)
            .map(|k| {
                let a = self.along(k as f64 / steps as f64).0;
                let b = self.along((k + 1) as f64 / steps as f64).0;
                (b - a).norm()
            })
            .sum()
    }

    /// The path's point and unit tangent at `f` (0..1 from the right molars to the left): a
    /// uniform cubic B-spline over the crowns' centres (ends clamped), twice differentiable,
    /// so that the camera's heading turns smoothly and the gyro sees all of it.
    fn along(&self, f: f64) -> (Point3<f64>, Vector3<f64>) {
        let p = &self.path;
        let at = |i: isize| p[i.clamp(0, p.len() as isize - 1) as usize].coords;
        let segments = p.len() as f64 + 1.0;
        let u_all = f.clamp(0.0, 1.0) * segments;
        let i = (u_all.floor() as isize).min(segments as isize - 1);
        let u = u_all - i as f64;
        let (c0, c1, c2, c3) = (at(i - 2), at(i - 1), at(i), at(i + 1));
        let point = (c0 * (1.0 - u).powi(3)
            + c1 * (3.0 * u.powi(3) - 6.0 * u * u + 4.0)
            + c2 * (-3.0 * u.powi(3) + 3.0 * u * u + 3.0 * u + 1.0)
            + c3 * u.powi(3))
            / 6.0;
        // The derivative as the quadratic B-spline of the control points' differences: at the
        // clamped ends the differences are exactly zero and it shrinks as u² without losing
        // its direction (the cubic's own form cancels there to rounding noise, which turned
        // the camera's heading at random in the first and last milliseconds of a pass).
        let d = ((c1 - c0) * (1.0 - u).powi(2)
            + (c2 - c1) * (-2.0 * u * u + 2.0 * u + 1.0)
            + (c3 - c2) * (u * u))
            / 2.0;
        let tangent = d
            .try_normalize(1e-300)
            .unwrap_or_else(|| (at(i + 1) - at(i - 2)).normalize());
        (Point3::from(point), tangent)
    }

    /// The pass at time `t` and where along it (0..1): a steady pace, eased in and out over
    /// each pass's first and last tenth so that the hand slows to turn.
    fn pass_at(&self, t: f64) -> (usize, f64) {
        let moving = (self.seconds - REST_S).max(1e-9);
        let u = ((t - REST_S) / moving).clamp(0.0, 1.0) * PASSES.len() as f64;
        let k = (u.floor() as usize).min(PASSES.len() - 1);
        (k, eased_progress(u - k as f64, EASE_SHARE))
    }

    /// `T_world_camera` at time `t` (s): the camera's axes and centre in the arch frame, its
    /// optical axis (+z) down onto the crowns, its x axis across the arch (the laser line
    /// runs along x).
    pub fn t_world_camera(&self, t: f64) -> Isometry3<f64> {
        let (k, f) = self.pass_at(t);
        let pass = PASSES[k];
        let blend = |a: f64, b: f64, x: f64| a + (b - a) * x;
        // Lean and roll ease from one pass's to the next's over each pass's first tenth.
        let prev = PASSES[k.saturating_sub(1)];
        let ease = if k == 0 { 1.0 } else { smoothstep(0.0, 0.1, f) };
        let tilt = blend(prev.tilt_deg, pass.tilt_deg, ease).to_radians();
        let roll = blend(prev.roll_deg, pass.roll_deg, ease).to_radians();
        let (centre, tangent) = self.along(if pass.direction > 0.0 { f } else { 1.0 - f });
        let up = Vector3::z();
        // Buccal: away from the arch's centre, horizontally.
        let across = tangent.cross(&up).normalize();
        let buccal = if across.dot(&(centre.coords - self.centroid())) >= 0.0 {
            across
        } else {
            -across
        };
        // The camera looks down, leaning towards the buccal side by `tilt`.
        let look = (-up * tilt.cos() - buccal * tilt.sin()).normalize();
        let x0 = buccal.cross(&look).cross(&look).normalize() * -1.0;
        let y0 = look.cross(&x0);
        let base = Rotation3::from_basis_unchecked(&[x0, y0, look]);
        // Still on its rest at first, then in the hand (eased in, so the motion stays smooth).
        let calm = smoothstep(REST_S - 0.5, REST_S + 0.5, t);
        let rock = self.rock.0 * (std::f64::consts::TAU * self.rock.1 * (t - REST_S)).sin();
        let rolled = base * Rotation3::from_axis_angle(&Vector3::z_axis(), roll + rock * calm);
        let wobble = (self.wobble.at(t) + self.tremor_rot.at(t)) * calm;
        let attitude = UnitQuaternion::from_rotation_matrix(&rolled)
            * UnitQuaternion::from_scaled_axis(wobble);
        let position = centre - look * self.working_distance_mm
            + (self
                .wander
                .at(t)
                .component_mul(&Vector3::new(1.0, 1.0, 0.6))
                + self.tremor.at(t))
                * calm;
        Isometry3::from_parts(Translation3::from(position.coords), attitude)
    }

    /// The camera's mean angular rate and a carried point's acceleration at `t`: see
    /// [`derivatives_of`].
    pub fn derivatives(
        &self,
        t: f64,
        dt: f64,
        h: f64,
        lever_mm: &Point3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        derivatives_of(&|t| self.t_world_camera(t), t, dt, h, lever_mm)
    }

    fn centroid(&self) -> Vector3<f64> {
        self.path.iter().map(|p| p.coords).sum::<Vector3<f64>>() / self.path.len() as f64
    }
}

/// The path's control points every this many mm: a uniform B-spline over evenly spaced points
/// moves at a nearly even pace (over the crowns' centres it ran twice as fast past the molars,
/// 10 mm apart, as past the incisors, 5.5 mm apart).
const CONTROL_SPACING_MM: f64 = 3.0;

/// The share of a pass at each end over which the hand speeds up and slows down.
const EASE_SHARE: f64 = 0.1;

/// `points` resampled along their polyline every `spacing_mm` or a little less (ends kept).
fn evenly_spaced(points: &[Point3<f64>], spacing_mm: f64) -> Vec<Point3<f64>> {
    let mut at_mm = vec![0.0];
    for w in points.windows(2) {
        at_mm.push(at_mm[at_mm.len() - 1] + (w[1] - w[0]).norm());
    }
    let total_mm = at_mm[at_mm.len() - 1];
    if points.len() < 2 || total_mm <= 0.0 {
        return points.to_vec();
    }
    let n = (total_mm / spacing_mm).ceil().max(1.0) as usize;
    let mut segment = 0;
    (0..=n)
        .map(|k| {
            let s = total_mm * k as f64 / n as f64;
            while segment + 2 < at_mm.len() && at_mm[segment + 1] < s {
                segment += 1;
            }
            let span = (at_mm[segment + 1] - at_mm[segment]).max(1e-12);
            let f = ((s - at_mm[segment]) / span).clamp(0.0, 1.0);
            points[segment] + (points[segment + 1] - points[segment]) * f
        })
        .collect()
}

/// How far along a pass (0..1) the hand is at the share `f` of its time: the speed rises as a
/// smoothstep over the first `ease` of the time, stays level, and falls likewise at the end
/// (the position twice differentiable; the level pace `1 / (1 − ease)` of the mean, where a
/// smoothstep over the whole pass peaks at 1.5 times it).
fn eased_progress(f: f64, ease: f64) -> f64 {
    let ramp = |x: f64| {
        let u = (x / ease).clamp(0.0, 1.0);
        ease * (u.powi(3) - u.powi(4) / 2.0)
    };
    let f = f.clamp(0.0, 1.0);
    let covered = if f <= ease {
        ramp(f)
    } else if f >= 1.0 - ease {
        (1.0 - ease) - ramp(1.0 - f)
    } else {
        ease / 2.0 + (f - ease)
    };
    covered / (1.0 - ease)
}

/// The camera's mean angular rate in its own axes over the `dt` s before `t` (rad/s: a MEMS
/// gyro's output is its rate filtered over the sample), and the acceleration in the world frame
/// (mm/s²) of the point `lever_mm` (camera frame) rigidly carried with it at `t`, by central
/// differences over `h` s, of the motion `t_world_camera`.
pub fn derivatives_of(
    t_world_camera: &dyn Fn(f64) -> Isometry3<f64>,
    t: f64,
    dt: f64,
    h: f64,
    lever_mm: &Point3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let (a, b, c) = (
        t_world_camera(t - h),
        t_world_camera(t),
        t_world_camera(t + h),
    );
    let before = t_world_camera(t - dt);
    let omega_camera = (before.rotation.inverse() * b.rotation).scaled_axis() / dt;
    let acc =
        ((c * lever_mm).coords - 2.0 * (b * lever_mm).coords + (a * lever_mm).coords) / (h * h);
    (omega_camera, acc)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::arch::{generate, ArchParams, Jaw};

    /// The hand's acceleration stays a hand's through every turn between passes, where the
    /// path's tangent is at its clamped ends: a carried point sampled every 0.1 ms over 20 ms
    /// about each turn never accelerates past 2 m/s² (the sweep's own peak is a few hundred
    /// mm/s²; before the tangent was taken from the differences, rounding turned the heading
    /// at random there: 129 m/s² in one IMU sample 2.5 ms after the rest).
    #[test]
    fn the_motion_is_smooth_through_the_turns() {
        let arch = generate(&ArchParams::new(Jaw::Lower, 1));
        let seconds = 20.0;
        let motion = HandMotion::new(&arch, seconds, 20.0, &HandNoise::default(), 1);
        let lever = Point3::new(0.0, 30.0, -10.0);
        let turn_s = (seconds - REST_S) / PASSES.len() as f64;
        let mut worst: f64 = 0.0;
        for pass in 0..PASSES.len() {
            let turn = REST_S + turn_s * pass as f64;
            for k in -100..=100 {
                let t = turn + 1e-4 * k as f64;
                let (_, acc) = motion.derivatives(t, 5e-3, 1e-4, &lever);
                worst = worst.max(acc.norm());
            }
        }
        assert!(worst < 2000.0, "{worst} mm/s² at a turn");
    }

    /// Without the hand's noise, the laser line's middle sweeps the crowns at a steady pace
    /// through the middle of each pass: within 10 % of the level pace `L / (T_pass (1 − ease))`,
    /// `L` the path's length (the camera itself, leaning 25° buccally or lingually, swings
    /// wider or tighter round the incisors).
    #[test]
    fn the_hand_keeps_a_steady_pace() {
        let arch = generate(&ArchParams::new(Jaw::Lower, 1));
        let seconds = 60.0;
        let still = HandNoise {
            tremor_mm: 0.0,
            tremor_deg: 0.0,
            wander_mm: 0.0,
            wobble_deg: 0.0,
            rock_deg: 0.0,
            rock_hz: 1.0,
        };
        let motion = HandMotion::new(&arch, seconds, 20.0, &still, 1);
        let pass_s = (seconds - REST_S) / PASSES.len() as f64;
        let level_mm_s = motion.path_length_mm() / (pass_s * (1.0 - EASE_SHARE));
        // Where the optical axis meets the crowns: the laser line's middle.
        let footprint = Point3::new(0.0, 0.0, 20.0);
        let (mut slowest, mut fastest) = (f64::INFINITY, 0.0f64);
        for pass in 0..PASSES.len() {
            for k in 0..=100 {
                let t = REST_S + pass_s * (pass as f64 + 0.15 + 0.7 * k as f64 / 100.0);
                let a = motion.t_world_camera(t - 1e-3) * footprint;
                let b = motion.t_world_camera(t + 1e-3) * footprint;
                let speed = (b - a).norm() / 2e-3;
                slowest = slowest.min(speed);
                fastest = fastest.max(speed);
            }
        }
        eprintln!("level {level_mm_s:.2} mm/s, {slowest:.2}..{fastest:.2} mm/s");
        assert!(
            slowest > 0.9 * level_mm_s && fastest < 1.1 * level_mm_s,
            "{slowest:.2}..{fastest:.2} mm/s against a level {level_mm_s:.2}"
        );
    }

    /// The eased progress runs from 0 to 1 and its rate is continuous where the ramps meet
    /// the level stretch.
    #[test]
    fn the_progress_eases_in_and_out() {
        let ease = EASE_SHARE;
        assert_eq!(eased_progress(0.0, ease), 0.0);
        assert!((eased_progress(1.0, ease) - 1.0).abs() < 1e-12);
        assert!((eased_progress(0.5, ease) - 0.5).abs() < 1e-12);
        let rate =
            |f: f64| (eased_progress(f + 1e-7, ease) - eased_progress(f - 1e-7, ease)) / 2e-7;
        for f in [ease, 1.0 - ease] {
            assert!(
                (rate(f) - 1.0 / (1.0 - ease)).abs() < 1e-5,
                "rate {} at {f}",
                rate(f)
            );
        }
        assert!(rate(1e-6) < 1e-6);
    }
}
