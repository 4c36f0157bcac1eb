//! Hybrid registration (Tele-3D §IV.B): consecutive profiles gathered into overlapping strips,
//! each strip placed by ICP against the surface the strips before it built, with its rotation
//! started from — and held towards — the attitude sensor's, and its translation left to the
//! registration: from the centroids first (Eq. 7), then refined together with the rest.
//!
//! Within a strip each profile sits where the attitude and the accelerometer's short dead
//! reckoning put it; a strip's unknowns are a small rotation about its centroid, its position,
//! its velocity and the accelerometer's error (bias and leaked gravity, as a constant), 12 in
//! all, solved by Gauss–Newton on point-to-plane distances (Tukey weights) with priors: the
//! rotation towards the attitude, the velocity and the accelerometer's error towards those
//! carried from the strip before. A strip is registered only where its matches pin its
//! translation in all three directions (the paper's condition that profiles overlap and
//! cross); others are left out and counted. Then every strip is registered again against all
//! the others (later passes included), a few rounds.

use std::collections::HashMap;

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen, UnitQuaternion, Vector3};

use super::motion::ImuMotion;
use super::profile::Profile;
use crate::scan::Cancel;
use crate::Result;

type Mat12 = SMatrix<f64, 12, 12>;
type Vec12 = SVector<f64, 12>;

/// How strips are made and registered.
#[derive(Debug, Clone, PartialEq)]
pub struct StripOptions {
    /// A strip's length, s.
    pub strip_s: f64,
    /// Strips begin this often, s (half the length: each overlaps the next by half).
    pub stride_s: f64,
    /// Correspondence radii, coarse to fine, mm.
    pub schedule_mm: Vec<f64>,
    /// Gauss–Newton steps per radius.
    pub iterations: usize,
    /// σ of the attitude's rotation prior, degrees; `None` leaves the rotation free (the
    /// strips' rotations then come from the gyro alone).
    pub rotation_prior_deg: Option<f64>,
    /// σ of the velocity carried from the strip before, mm/s.
    pub velocity_sigma_mm_s: f64,
    /// σ of the accelerometer error carried from the strip before, mm/s².
    pub acc_error_sigma_mm_s2: f64,
    /// σ of a point's distance along the normal (the profiles' noise), mm.
    pub point_sigma_mm: f64,
    /// Fewest matches for a strip to count as overlapping.
    pub min_matches: usize,
    /// The least eigenvalue of the matches' translation information over its largest (1:
    /// normals spread evenly in 3D; 0: all parallel, a plane that can slide).
    pub min_crossing: f64,
    /// Rounds of registering every strip again against all the others.
    pub refine_rounds: usize,
}

impl Default for StripOptions {
    /// Strips of 0.25 s (15 profiles at 60 frames/s, 1–2 mm of sweep) every 0.125 s; radii 0.6,
    /// 0.25 and 0.1 mm (a hand's drift over a strip is well under 0.6 mm); 6 steps each; the
    /// attitude trusted to 0.3° (the filter's error on a hand's motion); velocity carried to
    /// 1.5 mm/s a strip (the dead reckoning's velocity change over 0.13 s of simulated hand
    /// motion is within 0.5–3 mm/s of the truth) and the accelerometer's error to 3 mm/s² (its
    /// bias is 0.75 mm/s² after `calibrate imu` and changes slowly; the attitude's tilt leaks
    /// through the rotation, which the state carries); points to 20 µm; at least 150
    /// matches whose translation information's weakest direction holds 5 % of its strongest;
    /// 3 rounds of refinement.
    fn default() -> Self {
        Self {
            strip_s: 0.25,
            stride_s: 0.125,
            schedule_mm: vec![0.6, 0.25, 0.1],
            iterations: 6,
            rotation_prior_deg: Some(0.3),
            velocity_sigma_mm_s: 1.5,
            acc_error_sigma_mm_s2: 3.0,
            point_sigma_mm: 0.02,
            min_matches: 150,
            min_crossing: 0.05,
            refine_rounds: 3,
        }
    }
}

/// Why a strip was or was not registered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StripStatus {
    /// The first strip: it sets the frame the others are registered in.
    Anchor,
    /// Registered.
    Registered,
    /// Too few matches: it does not overlap what was scanned before.
    NoOverlap,
    /// Its matches leave a direction free: its profiles do not cross the surface's.
    NotCrossing,
}

/// A strip's state: its rotation correction, position, velocity and accelerometer error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripState {
    /// Rotation applied about the strip's centroid after the attitude's.
    pub correction: UnitQuaternion<f64>,
    /// World position of the strip's origin (the sensor at `t_ref`), mm.
    pub origin_mm: Vector3<f64>,
    /// Velocity at `t_ref`, mm/s.
    pub velocity_mm_s: Vector3<f64>,
    /// The accelerometer's error over the strip (bias, leaked gravity), mm/s².
    pub acc_error_mm_s2: Vector3<f64>,
}

/// Profiles gathered for registration.
#[derive(Debug, Clone)]
pub struct Strip {
    /// The profiles' indices.
    pub profiles: Vec<usize>,
    /// Reference time (the middle), s.
    pub t_ref: f64,
    /// The points about their centroid in the strip's frame (Earth axes, mm), quality.
    pub local: Vec<[f32; 4]>,
    /// Each point's unit normal in the strip's frame (zero where unknown).
    pub normals: Vec<[f32; 3]>,
    /// Each point's time from `t_ref`, s.
    pub tau: Vec<f32>,
    /// Each point's profile (index into `profiles`).
    pub owner: Vec<u32>,
    /// The centroid in the strip's frame (relative to the origin), mm.
    pub centroid: Vector3<f64>,
    /// The camera's rotation (camera to Earth, by the attitude) at each profile.
    pub camera_rotations: Vec<UnitQuaternion<f64>>,
    /// The sensor's centre in the camera frame, mm.
    pub sensor_offset_mm: Vector3<f64>,
    /// The state.
    pub state: StripState,
    /// What registration made of it.
    pub status: StripStatus,
    /// RMS point-to-plane residual of its matches at the end, mm.
    pub rms_mm: f64,
}

/// Standard gravity, mm/s², up.
const GRAVITY_UP: Vector3<f64> = Vector3::new(0.0, 0.0, 9806.65);

impl StripState {
    /// The dead reckoning's acceleration error: the accelerometer's own, and the gravity an
    /// attitude off by `correction` leaks into it (R f − g with R off by ω leaves ω × g).
    pub fn acc_error_total(&self) -> Vector3<f64> {
        self.acc_error_mm_s2 + self.correction.scaled_axis().cross(&GRAVITY_UP)
    }
}

impl Strip {
    /// A point `i` in the world at the strip's state.
    pub fn world(&self, i: usize) -> Vector3<f64> {
        let p = self.local[i];
        self.place(
            &Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
            f64::from(self.tau[i]),
        )
    }

    /// Where the state puts a point `about_centroid` (strip frame, about the centroid) seen
    /// `tau` s from `t_ref`.
    fn place(&self, about_centroid: &Vector3<f64>, tau: f64) -> Vector3<f64> {
        let s = &self.state;
        s.correction * about_centroid
            + self.centroid
            + s.origin_mm
            + s.velocity_mm_s * tau
            + s.acc_error_total() * (0.5 * tau * tau)
    }

    /// Normal `i` in the world.
    pub fn world_normal(&self, i: usize) -> Vector3<f64> {
        self.state.correction * Vector3::from(self.normals[i].map(f64::from))
    }

    /// The camera's pose at profile `k` of the strip: rotation (camera to world) and centre
    /// (mm).
    pub fn camera_pose(
        &self,
        k: usize,
        motion: &ImuMotion,
        profiles: &[Profile],
    ) -> (UnitQuaternion<f64>, Vector3<f64>) {
        let t = profiles[self.profiles[k]].t_s;
        let tau = t - self.t_ref;
        let d =
            motion.displacement(t, self.t_ref) - self.camera_rotations[k] * self.sensor_offset_mm;
        (
            self.state.correction * self.camera_rotations[k],
            self.place(&(d - self.centroid), tau),
        )
    }
}

/// Builds the strips of `profiles`: each profile's points turned into Earth's axes by the
/// attitude (`r_sensor_camera` = `R_T_C`'s rotation) about the sensor (`sensor_offset_mm`, its
/// centre in the camera frame) and moved by the dead reckoning from the strip's reference
/// time; normals from each point's neighbours within the strip.
pub fn build_strips(
    profiles: &[Profile],
    motion: &ImuMotion,
    r_sensor_camera: &UnitQuaternion<f64>,
    sensor_offset_mm: &Vector3<f64>,
    options: &StripOptions,
    threads: usize,
) -> Result<Vec<Strip>> {
    let (Some(first), Some(last)) = (profiles.first(), profiles.last()) else {
        return Ok(Vec::new());
    };
    let mut strips = Vec::new();
    let mut start = first.t_s;
    while start < last.t_s {
        let end = start + options.strip_s;
        let members: Vec<usize> = (0..profiles.len())
            .filter(|&k| {
                profiles[k].t_s >= start && profiles[k].t_s < end && !profiles[k].points.is_empty()
            })
            .collect();
        start += options.stride_s;
        if members.len() < 3 {
            continue;
        }
        let t_ref = 0.5 * (profiles[members[0]].t_s + profiles[members[members.len() - 1]].t_s);
        let mut points = Vec::new();
        let mut tau = Vec::new();
        let mut owner = Vec::new();
        let mut views = Vec::new();
        let mut camera_rotations = Vec::new();
        for (m, &k) in members.iter().enumerate() {
            let p = &profiles[k];
            let r_tc = motion.orientation(p.t_s) * r_sensor_camera;
            camera_rotations.push(r_tc);
            let d = motion.displacement(p.t_s, t_ref);
            for x in &p.points {
                let xc = Vector3::new(f64::from(x[0]), f64::from(x[1]), f64::from(x[2]));
                // About the sensor, which the dead reckoning follows.
                let l = r_tc * (xc - sensor_offset_mm) + d;
                points.push([l.x as f32, l.y as f32, l.z as f32, x[3].max(1e-3)]);
                views.push(-(r_tc * xc).normalize());
                tau.push((p.t_s - t_ref) as f32);
                owner.push(m as u32);
            }
        }
        let n = points.len() as f64;
        let centroid = points
            .iter()
            .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
            .sum::<Vector3<f64>>()
            / n;
        let local: Vec<[f32; 4]> = points
            .iter()
            .map(|p| {
                [
                    (f64::from(p[0]) - centroid.x) as f32,
                    (f64::from(p[1]) - centroid.y) as f32,
                    (f64::from(p[2]) - centroid.z) as f32,
                    p[3],
                ]
            })
            .collect();
        let raw = crate::register::estimate_normals(&local, NORMAL_RADIUS_MM, None, threads)?;
        let normals = raw
            .iter()
            .zip(&views)
            .map(|(n, view)| {
                if n[3] <= 0.0 {
                    return [0.0; 3];
                }
                let v = Vector3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
                let v = if v.dot(view) < 0.0 { -v } else { v };
                [v.x as f32, v.y as f32, v.z as f32]
            })
            .collect();
        strips.push(Strip {
            profiles: members,
            t_ref,
            local,
            normals,
            tau,
            owner,
            centroid,
            camera_rotations,
            sensor_offset_mm: *sensor_offset_mm,
            state: StripState {
                correction: UnitQuaternion::identity(),
                origin_mm: Vector3::zeros(),
                velocity_mm_s: Vector3::zeros(),
                acc_error_mm_s2: Vector3::zeros(),
            },
            status: StripStatus::NoOverlap,
            rms_mm: f64::NAN,
        });
    }
    Ok(strips)
}

/// Neighbours of a point within a strip that fix its normal, mm (several profiles apart).
const NORMAL_RADIUS_MM: f32 = 0.35;

/// The registered surface so far: points and normals in a hash grid, with their strips.
struct Model {
    cell_mm: f64,
    cells: HashMap<[i32; 3], Vec<u32>>,
    points: Vec<Vector3<f64>>,
    normals: Vec<Vector3<f64>>,
    strip: Vec<u32>,
}

impl Model {
    fn new(cell_mm: f64) -> Self {
        Self {
            cell_mm,
            cells: HashMap::new(),
            points: Vec::new(),
            normals: Vec::new(),
            strip: Vec::new(),
        }
    }

    fn key(&self, p: &Vector3<f64>) -> [i32; 3] {
        [
            (p.x / self.cell_mm).floor() as i32,
            (p.y / self.cell_mm).floor() as i32,
            (p.z / self.cell_mm).floor() as i32,
        ]
    }

    fn insert(&mut self, strip_index: usize, strip: &Strip) {
        for i in 0..strip.local.len() {
            if strip.normals[i] == [0.0; 3] {
                continue;
            }
            let p = strip.world(i);
            let k = self.key(&p);
            self.cells
                .entry(k)
                .or_default()
                .push(self.points.len() as u32);
            self.points.push(p);
            self.normals.push(strip.world_normal(i));
            self.strip.push(strip_index as u32);
        }
    }

    /// The nearest point within `radius` (at most the cell size) whose normal agrees with
    /// `normal`, from a strip other than `exclude`.
    fn nearest(
        &self,
        p: &Vector3<f64>,
        normal: &Vector3<f64>,
        radius: f64,
        exclude: u32,
    ) -> Option<u32> {
        let c = self.key(p);
        let mut best: Option<(f64, u32)> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    for &j in list {
                        if self.strip[j as usize] == exclude {
                            continue;
                        }
                        let d2 = (self.points[j as usize] - p).norm_squared();
                        if d2 <= radius * radius
                            && best.is_none_or(|(b, _)| d2 < b)
                            && self.normals[j as usize].dot(normal) > 0.7
                        {
                            best = Some((d2, j));
                        }
                    }
                }
            }
        }
        best.map(|(_, j)| j)
    }
}

/// The priors on a strip's state: where it is expected, and how firmly.
#[derive(Debug, Clone, Copy)]
struct Prior {
    expected: StripState,
    rotation_info: f64,
    origin_info: f64,
    velocity_info: f64,
    acc_info: f64,
}

/// What one registration of a strip found.
struct Fit {
    state: StripState,
    matches: usize,
    crossing: f64,
    rms_mm: f64,
}

/// Registers `strip` against `model` from its current state under `prior`.
fn fit_strip(
    strip: &Strip,
    index: u32,
    model: &Model,
    prior: &Prior,
    options: &StripOptions,
) -> Fit {
    let mut s = strip.clone();
    let info_point = 1.0 / (options.point_sigma_mm * options.point_sigma_mm);
    let mut last = Fit {
        state: s.state,
        matches: 0,
        crossing: 0.0,
        rms_mm: f64::NAN,
    };
    for (level, &radius) in options.schedule_mm.iter().enumerate() {
        for iteration in 0..options.iterations {
            let mut h = Mat12::zeros();
            let mut g = Vec12::zeros();
            let mut h_translation = Matrix3::zeros();
            let (mut matches, mut sq) = (0usize, 0.0);
            // On the first step, the translation alone (Eq. 7: from the centroids of the
            // matches, each pair's offset taken along its normal).
            let mut shift_sum = Vector3::zeros();
            for i in 0..s.local.len() {
                if s.normals[i] == [0.0; 3] {
                    continue;
                }
                let x = s.world(i);
                let Some(j) = model.nearest(&x, &s.world_normal(i), radius, index) else {
                    continue;
                };
                let q = model.points[j as usize];
                let n = model.normals[j as usize];
                let r = n.dot(&(x - q));
                let u = r / radius;
                if u.abs() >= 1.0 {
                    continue;
                }
                let w = (1.0 - u * u).powi(2) * info_point;
                let tau = f64::from(s.tau[i]);
                let arm = s.state.correction
                    * Vector3::new(
                        f64::from(s.local[i][0]),
                        f64::from(s.local[i][1]),
                        f64::from(s.local[i][2]),
                    );
                let jr = arm.cross(&n) + GRAVITY_UP.cross(&n) * (0.5 * tau * tau);
                let row = Vec12::from_iterator(
                    jr.iter()
                        .copied()
                        .chain(n.iter().copied())
                        .chain(n.iter().map(|v| v * tau))
                        .chain(n.iter().map(|v| v * 0.5 * tau * tau)),
                );
                h += row * row.transpose() * w;
                g += row * (r * w);
                h_translation += n * n.transpose() * w;
                shift_sum += n * (n.dot(&(q - x)) * w);
                matches += 1;
                sq += r * r;
            }
            if matches < options.min_matches {
                return Fit { matches, ..last };
            }
            if level == 0 && iteration == 0 {
                // Eq. 7 with the attitude's rotation, B t_A = mean(B x) − R mean(A x), in the
                // point-to-plane sense: (Σ w n nᵀ) t = Σ w n nᵀ (q − x).
                if let Some(t) = h_translation.cholesky().map(|c| c.solve(&shift_sum)) {
                    s.state.origin_mm += t;
                }
                continue;
            }
            let eig = SymmetricEigen::new(h_translation).eigenvalues;
            let crossing = eig.min() / eig.max().max(1e-300);
            // Priors, linearised at the current state.
            let e = &prior.expected;
            let rot_err = (s.state.correction * e.correction.inverse()).scaled_axis();
            for k in 0..3 {
                h[(k, k)] += prior.rotation_info;
                g[k] += prior.rotation_info * rot_err[k];
                h[(3 + k, 3 + k)] += prior.origin_info;
                g[3 + k] += prior.origin_info * (s.state.origin_mm[k] - e.origin_mm[k]);
                h[(6 + k, 6 + k)] += prior.velocity_info;
                g[6 + k] += prior.velocity_info * (s.state.velocity_mm_s[k] - e.velocity_mm_s[k]);
                h[(9 + k, 9 + k)] += prior.acc_info;
                g[9 + k] += prior.acc_info * (s.state.acc_error_mm_s2[k] - e.acc_error_mm_s2[k]);
            }
            let Some(step) = h.cholesky().map(|c| -c.solve(&g)) else {
                return Fit { matches, ..last };
            };
            let omega = Vector3::new(step[0], step[1], step[2]);
            // The rotation turns the points about the centroid: the origin absorbs nothing.
            s.state.correction = UnitQuaternion::from_scaled_axis(omega) * s.state.correction;
            s.state.origin_mm += Vector3::new(step[3], step[4], step[5]);
            s.state.velocity_mm_s += Vector3::new(step[6], step[7], step[8]);
            s.state.acc_error_mm_s2 += Vector3::new(step[9], step[10], step[11]);
            last = Fit {
                state: s.state,
                matches,
                crossing,
                rms_mm: (sq / matches as f64).sqrt(),
            };
            if omega.norm() < 1e-6 && Vector3::new(step[3], step[4], step[5]).norm() < 1e-4 {
                break;
            }
        }
    }
    last
}

/// What registration did, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegisterProgress {
    /// Round (0: the first, sequential one).
    pub round: usize,
    /// Strips done in this round.
    pub done: usize,
    /// Strips.
    pub total: usize,
}

/// Registers `strips` in place (see the module's doc).
pub fn register_strips(
    strips: &mut [Strip],
    motion: &ImuMotion,
    options: &StripOptions,
    (progress, cancel): (&mut dyn FnMut(RegisterProgress), &Cancel),
) -> Result<()> {
    let total = strips.len();
    // The anchor: the first strip after the rest that is a surface by itself (at rest a strip
    // repeats one profile: a curve, whose noise can pass for a surface).
    let moving_from = motion.rest.map_or(f64::NEG_INFINITY, |r| r.end_s);
    let Some(anchor) = (0..total).find(|&k| {
        strips[k].t_ref - 0.5 * options.strip_s >= moving_from && is_surface(&strips[k], options)
    }) else {
        return Ok(());
    };
    let rotation_info = options
        .rotation_prior_deg
        .map_or(0.0, |d| 1.0 / d.to_radians().powi(2));
    let velocity_info = 1.0 / options.velocity_sigma_mm_s.powi(2);
    let acc_info = 1.0 / options.acc_error_sigma_mm_s2.powi(2);
    let cell = options.schedule_mm.iter().copied().fold(0.0, f64::max);
    let mut model = Model::new(cell);
    // The scanner rests when a recording starts: the anchor's velocity is dead-reckoned from
    // the rest's end, where it is zero (its error is then estimated strip by strip).
    let t_anchor = strips[anchor].t_ref;
    // (The anchor starts after the rest ends.)
    let rest_t = motion
        .rest
        .map_or(strips[0].t_ref.min(t_anchor), |rest| rest.end_s);
    strips[anchor].state.velocity_mm_s = motion.velocity_change(t_anchor, rest_t);
    strips[anchor].status = StripStatus::Anchor;
    model.insert(anchor, &strips[anchor]);
    let mut carried = strips[anchor].state;
    let mut carried_t = strips[anchor].t_ref;
    for k in anchor + 1..total {
        cancel.check()?;
        // Carry the last registered strip's state to this one's reference time.
        let dt = strips[k].t_ref - carried_t;
        let expected = StripState {
            correction: carried.correction,
            origin_mm: carried.origin_mm
                + carried.velocity_mm_s * dt
                + motion.displacement(strips[k].t_ref, carried_t)
                + carried.acc_error_total() * (0.5 * dt * dt),
            velocity_mm_s: carried.velocity_mm_s
                + motion.velocity_change(strips[k].t_ref, carried_t)
                + carried.acc_error_total() * dt,
            acc_error_mm_s2: carried.acc_error_mm_s2,
        };
        strips[k].state = expected;
        let steps = (dt / options.stride_s).max(1.0);
        let prior = Prior {
            expected,
            // Without the attitude, the rotation carried from the strip before is a weak
            // start only.
            rotation_info: if options.rotation_prior_deg.is_some() {
                rotation_info
            } else {
                0.0
            },
            origin_info: 0.0,
            velocity_info: velocity_info / steps,
            acc_info: acc_info / steps,
        };
        let fit = fit_strip(&strips[k], k as u32, &model, &prior, options);
        strips[k].status = classify(&fit, options);
        if strips[k].status == StripStatus::Registered {
            strips[k].state = fit.state;
            strips[k].rms_mm = fit.rms_mm;
            model.insert(k, &strips[k]);
            carried = fit.state;
            carried_t = strips[k].t_ref;
        }
        progress(RegisterProgress {
            round: 0,
            done: k + 1,
            total,
        });
    }
    for round in 1..=options.refine_rounds {
        let mut all = Model::new(cell);
        for (k, s) in strips.iter().enumerate() {
            if matches!(s.status, StripStatus::Registered | StripStatus::Anchor) {
                all.insert(k, s);
            }
        }
        let mut next = Vec::with_capacity(total);
        for k in 0..total {
            cancel.check()?;
            let s = &strips[k];
            if !matches!(s.status, StripStatus::Registered | StripStatus::Anchor) {
                next.push(None);
                continue;
            }
            // Against all the other strips: held only by the attitude (the anchor by its
            // place too, so that the whole does not wander).
            let prior = Prior {
                expected: s.state,
                rotation_info,
                origin_info: if s.status == StripStatus::Anchor {
                    1e6
                } else {
                    0.0
                },
                velocity_info: velocity_info * 1e-2,
                acc_info: acc_info * 1e-2,
            };
            let fit = fit_strip(s, k as u32, &all, &prior, options);
            next.push((classify(&fit, options) == StripStatus::Registered).then_some(fit));
            progress(RegisterProgress {
                round,
                done: k + 1,
                total,
            });
        }
        for (s, fit) in strips.iter_mut().zip(next) {
            if let Some(fit) = fit {
                s.state = fit.state;
                s.rms_mm = fit.rms_mm;
            }
        }
    }
    Ok(())
}

/// Whether a strip's own normals spread enough to pin a translation.
fn is_surface(strip: &Strip, options: &StripOptions) -> bool {
    let mut h = Matrix3::zeros();
    let mut count = 0usize;
    for n in strip.normals.iter().filter(|n| **n != [0.0; 3]) {
        let v = Vector3::from(n.map(f64::from));
        h += v * v.transpose();
        count += 1;
    }
    let eig = SymmetricEigen::new(h).eigenvalues;
    count >= 2 * options.min_matches && eig.min() / eig.max().max(1e-300) >= options.min_crossing
}

fn classify(fit: &Fit, options: &StripOptions) -> StripStatus {
    if fit.matches < options.min_matches {
        StripStatus::NoOverlap
    } else if fit.crossing < options.min_crossing {
        StripStatus::NotCrossing
    } else {
        StripStatus::Registered
    }
}
