//! Hybrid registration (Tele-3D §IV.B): consecutive profiles gathered into overlapping strips
//! (the pieces fusion takes), and the strips placed by the trajectory solve
//! ([`super::trajectory`]): symmetric point-to-plane ICP between every two moments of the scan
//! that saw the same surface, the rotation started from — and held towards — the attitude
//! sensor's, the translation left to the registration (each new stretch's from its matches'
//! centroids, Eq. 7, then refined with everything else), the accelerometer tying the moments
//! in between. A strip counts as registered where its points' matches pin a translation in
//! all three directions (the paper's condition that profiles overlap and cross) and its
//! stretch of the scan is tied to the one that holds most such strips
//! ([`super::trajectory::segments`]); others are counted and left out of fusion.

use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion, Vector3};

use super::motion::{ImuMotion, GRAVITY_UP};
use super::profile::Profile;
use super::trajectory::{
    segments, solve, Sample, SolveProgress, Start, Trajectory, TrajectoryOptions,
};
use crate::scan::Cancel;
use crate::Result;

/// How strips are made and registered.
#[derive(Debug, Clone, PartialEq)]
pub struct StripOptions {
    /// A strip's length, s.
    pub strip_s: f64,
    /// Strips begin this often, s (half the length: each overlaps the next by half).
    pub stride_s: f64,
    /// Every this many points of a strip's middle half is a sample of the trajectory solve.
    pub sample_every: usize,
    /// The trajectory solve.
    pub solve: TrajectoryOptions,
    /// Fewest matches for a strip to count as overlapping.
    pub min_matches: usize,
    /// The least eigenvalue of the matches' translation information over its largest (1:
    /// normals spread evenly in 3D; 0: all parallel, a plane that can slide).
    pub min_crossing: f64,
}

impl Default for StripOptions {
    /// Strips of 0.25 s (15 profiles at 60 frames/s) every 0.125 s; every 2nd point sampled
    /// (56 µm apart along a profile); strips registered with at least 150 matches whose
    /// translation information's weakest direction holds 5 % of its strongest; the solve's
    /// defaults ([`TrajectoryOptions::default`]).
    fn default() -> Self {
        Self {
            strip_s: 0.25,
            stride_s: 0.125,
            sample_every: 2,
            solve: TrajectoryOptions::default(),
            min_matches: 150,
            min_crossing: 0.05,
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
    /// Its own pairs fit, but nothing ties its stretch of the scan to the stretch that holds
    /// most registered strips but the IMU over longer than the solve's reach (the solve lost
    /// track between them and no later pass tied them together): it is not in their frame.
    Detached,
}

/// A strip's state: its rotation correction, position, velocity and accelerometer error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripState {
    /// Rotation applied about the strip's centroid after the attitude's.
    pub correction: UnitQuaternion<f64>,
    /// The placement's constant term: where the strip's centroid goes, less the centroid, at
    /// `t_ref` (world, mm).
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
    /// The laser plane's unit normal in the camera frame.
    pub laser_normal_camera: Vector3<f64>,
    /// The state.
    pub state: StripState,
    /// What registration made of it.
    pub status: StripStatus,
    /// RMS distance between its points as its state places them and as the trajectory does
    /// (what a rotation's change within the strip leaves), mm.
    pub rms_mm: f64,
}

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

/// The scanner's geometry the strips are built with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScannerGeometry {
    /// `R_T_C`'s rotation: camera to sensor.
    pub r_sensor_camera: UnitQuaternion<f64>,
    /// The sensor's centre in the camera frame, mm.
    pub sensor_offset_mm: Vector3<f64>,
    /// The laser plane's unit normal in the camera frame.
    pub laser_normal_camera: Vector3<f64>,
}

/// Builds the strips of `profiles`: each profile's points turned into Earth's axes by the
/// attitude (through `geometry.r_sensor_camera`) about the sensor and moved by the dead
/// reckoning from the strip's reference time.
pub fn build_strips(
    profiles: &[Profile],
    motion: &ImuMotion,
    geometry: &ScannerGeometry,
    options: &StripOptions,
) -> Vec<Strip> {
    let ScannerGeometry {
        r_sensor_camera,
        sensor_offset_mm,
        laser_normal_camera,
    } = geometry;
    let (Some(first), Some(last)) = (profiles.first(), profiles.last()) else {
        return Vec::new();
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
        strips.push(Strip {
            profiles: members,
            t_ref,
            local,
            tau,
            owner,
            centroid,
            camera_rotations,
            sensor_offset_mm: *sensor_offset_mm,
            laser_normal_camera: *laser_normal_camera,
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
    strips
}

/// What registration did, for a progress display.
pub type RegisterProgress = SolveProgress;

/// Registers `strips` in place (see the module's doc).
pub fn register_strips(
    strips: &mut [Strip],
    motion: &ImuMotion,
    options: &StripOptions,
    (progress, cancel): (&mut dyn FnMut(RegisterProgress), &Cancel),
) -> Result<()> {
    let Some((start, anchor, mut samples)) = samples_of(strips, motion, options) else {
        return Ok(());
    };
    let (trajectory, pairs) = solve(&mut samples, start, &options.solve, (progress, cancel))?;

    // Each strip's status from the pairs its samples are in.
    let mut info = vec![(0usize, Matrix3::<f64>::zeros()); strips.len()];
    for pair in &pairs {
        let (a, b) = (&samples[pair.from as usize], &samples[pair.to as usize]);
        let n = trajectory.place(b).1;
        for s in [a.strip, b.strip] {
            info[s as usize].0 += 1;
            info[s as usize].1 += n * n.transpose();
        }
    }
    for (k, s) in strips.iter_mut().enumerate() {
        if !in_motion(s, options, &start) {
            s.status = StripStatus::NoOverlap;
            continue;
        }
        let (matches, h) = info[k];
        let eig = SymmetricEigen::new(h).eigenvalues;
        let crossing = eig.min() / eig.max().max(1e-300);
        s.status = if k == anchor {
            StripStatus::Anchor
        } else if matches < options.min_matches {
            StripStatus::NoOverlap
        } else if crossing < options.min_crossing {
            StripStatus::NotCrossing
        } else {
            StripStatus::Registered
        };
        s.rms_mm = fit_state(s, k, motion, &trajectory, start.t_s);
    }
    // Only what the scan ties together is in one frame: the segment with the most registered
    // strips is the scan's (the anchor's own may be cut off from it: the first crossings come
    // a fraction of a second after the rest, later than the reach).
    let segment = segments(&samples, &pairs, &trajectory, &options.solve);
    let mut sizes = std::collections::HashMap::<usize, usize>::new();
    for s in strips
        .iter()
        .filter(|s| s.status == StripStatus::Registered)
    {
        *sizes.entry(segment.of(s.t_ref)).or_default() += 1;
    }
    let main = sizes
        .into_iter()
        .max_by_key(|&(segment, n)| (n, std::cmp::Reverse(segment)))
        .map(|(segment, _)| segment);
    for s in strips.iter_mut() {
        if s.status == StripStatus::Registered && Some(segment.of(s.t_ref)) != main {
            s.status = StripStatus::Detached;
        }
    }
    Ok(())
}

/// The trajectory's start, the anchor strip and the samples (sorted by time) of `strips`;
/// `None` when no strip follows the rest.
///
/// The scanner rests when a recording starts: the trajectory starts where the rest ends, at
/// zero velocity, and the anchor is the first strip after it (at rest a strip repeats one
/// profile, a curve: no surface).
pub fn samples_of(
    strips: &[Strip],
    motion: &ImuMotion,
    options: &StripOptions,
) -> Option<(Start, usize, Vec<Sample>)> {
    let first = strips.first()?;
    let start = Start {
        t_s: motion
            .rest
            .map_or(first.t_ref - 0.5 * options.strip_s, |r| r.end_s),
        rest_velocity_mm_s: motion.rest.map(|r| motion.velocity(r.end_s)),
    };
    let moving = |s: &Strip| in_motion(s, options, &start);
    let anchor = (0..strips.len()).find(|&k| moving(&strips[k]))?;
    let mut samples = Vec::new();
    for (k, s) in strips.iter().enumerate().filter(|(_, s)| moving(s)) {
        let middle =
            (0..s.local.len()).filter(|&i| f64::from(s.tau[i]).abs() <= 0.5 * options.stride_s);
        for i in middle.step_by(options.sample_every.max(1)) {
            samples.push(sample_of(s, k, i, motion, start.t_s));
        }
    }
    samples.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    Some((start, anchor, samples))
}

/// Whether strip `s` begins after the trajectory's `start` (the rest's end).
fn in_motion(s: &Strip, options: &StripOptions, start: &Start) -> bool {
    s.t_ref - 0.5 * options.strip_s >= start.t_s
}

/// Point `i` of strip `s` (index `k`) as the trajectory solve sees it, the dead reckoning from
/// `t0`.
fn sample_of(s: &Strip, k: usize, i: usize, motion: &ImuMotion, t0: f64) -> Sample {
    let t = s.t_ref + f64::from(s.tau[i]);
    let p = s.local[i];
    let local = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    // The strip's points are about the sensor at each profile, moved by the dead reckoning
    // from `t_ref`: that motion taken out.
    let arm_mm = local + s.centroid - motion.displacement(t, s.t_ref);
    let r_earth_camera = s.camera_rotations[s.owner[i] as usize];
    let camera = -(r_earth_camera * s.sensor_offset_mm);
    Sample {
        t_s: t,
        sensor_mm: motion.position_change(t, t0),
        arm_mm,
        normal: Vector3::zeros(),
        view: (camera - arm_mm).normalize(),
        laser_normal: r_earth_camera * s.laser_normal_camera,
        strip: k as u32,
    }
}

/// Sets strip `s`'s state to the trajectory's: its rotation at `t_ref`, and the position,
/// velocity and acceleration that put its points nearest to where the trajectory does (least
/// squares in 1, τ, τ²/2); returns the RMS of what the strip's state cannot follow (the
/// rotation's change within the strip), mm.
fn fit_state(s: &mut Strip, k: usize, motion: &ImuMotion, trajectory: &Trajectory, t0: f64) -> f64 {
    let correction = trajectory.at(s.t_ref).1;
    let mut m = Matrix3::<f64>::zeros();
    let mut rhs = nalgebra::Matrix3::<f64>::zeros();
    let mut rows = Vec::with_capacity(s.local.len());
    for i in 0..s.local.len() {
        let sample = sample_of(s, k, i, motion, t0);
        let (x, _) = trajectory.place(&sample);
        let p = s.local[i];
        let local = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let rest = x - correction * local - s.centroid;
        let tau = f64::from(s.tau[i]);
        let basis = Vector3::new(1.0, tau, 0.5 * tau * tau);
        m += basis * basis.transpose();
        rhs += basis * rest.transpose();
        rows.push((basis, rest));
    }
    let Some(solution) = m.try_inverse().map(|inv| inv * rhs) else {
        return f64::NAN;
    };
    let acc_total: Vector3<f64> = solution.row(2).transpose();
    s.state = StripState {
        correction,
        origin_mm: solution.row(0).transpose(),
        velocity_mm_s: solution.row(1).transpose(),
        acc_error_mm_s2: acc_total - correction.scaled_axis().cross(&GRAVITY_UP),
    };
    let sq: f64 = rows
        .iter()
        .map(|(basis, rest)| (solution.transpose() * basis - rest).norm_squared())
        .sum();
    (sq / rows.len().max(1) as f64).sqrt()
}
