//! The Tele-3D handheld scanner on its simulator (plugins/sim/handheld): the attitude over a
//! 60 s hand motion (with the magnetometer, without it, through a disturbed field); the
//! profiles — line kernel and the laser plane (Eq. 1) — against the arch at the true poses;
//! the strips' shape from the attitude and the accelerometer's short dead reckoning; and bad
//! captures refused.

use std::path::Path;

use arch3d_engine::attitude::accelerometer::fit_accelerometer;
use arch3d_engine::attitude::magnetometer::fit_magnetometer;
use arch3d_engine::attitude::{AttitudeFilter, FilterParams, ImuLog};
use arch3d_engine::handheld::motion::ImuMotion;
use arch3d_engine::handheld::profile::extract_profiles;
use arch3d_engine::handheld::register::{build_strips, samples_of, ScannerGeometry, StripOptions};
use arch3d_engine::handheld::trajectory::{
    match_pairs, pair_rms_mm, update_normals, Trajectory, TrajectoryOptions,
};
use arch3d_engine::handheld::HandheldCapture;
use arch3d_engine::kernels::Compute;
use arch3d_engine::register::rigid_fit;
use arch3d_engine::report::{trueness, TruenessOptions};
use arch3d_engine::rig::Rig;
use arch3d_engine::scan::Cancel;
use arch3d_plugins::sim::arch::{generate, ArchParams, Jaw};
use arch3d_plugins::sim::handheld::calib::{record_calib_imu, CalibConfig, CalibMotion};
use arch3d_plugins::sim::handheld::imu::ImuErrors;
use arch3d_plugins::sim::handheld::motion::REST_S;
use arch3d_plugins::sim::handheld::{
    hand_motion, record_imu, simulate_handheld, HandheldConfig, HandheldTruth,
};
use nalgebra::{Point3, Vector3};

/// An IMU without errors (to measure what the motion alone does).
fn ideal() -> ImuErrors {
    ImuErrors {
        gyro_noise: 0.0,
        gyro_bias: 0.0,
        gyro_walk: 0.0,
        gyro_scale: 0.0,
        acc_noise: 0.0,
        acc_bias: 0.0,
        acc_scale: 0.0,
        mag_noise_ut: 0.0,
        hard_iron_ut: 0.0,
        soft_iron: 0.0,
        disturbance_ut: 0.0,
        disturbance_window: (0.5, 0.5),
    }
}

/// The log corrected by the magnetometer's and the accelerometer's calibrations fitted to the
/// same scanner's calibration session (the same seed draws the same sensor): what `arch3d
/// calibrate imu` puts in the rig and the pipeline applies.
fn calibrated(config: &HandheldConfig, log: &ImuLog) -> ImuLog {
    let mut session = CalibConfig::new(config.seed);
    session.imu = ImuErrors {
        disturbance_ut: 0.0,
        ..config.imu
    };
    let rec = record_calib_imu(&session, &CalibMotion::new(&session));
    let session_log = ImuLog {
        samples: rec.samples,
        gravity: 1.0,
    };
    let mag = fit_magnetometer(&session_log).expect("magnetometer fit");
    let acc = fit_accelerometer(&session_log).expect("accelerometer fit");
    acc.calibration.apply_log(&mag.calibration.apply_log(log))
}

/// RMS and worst orientation error over the motion (after the rest), degrees, and the
/// samples the compass was left out for inside and outside the disturbance; `smooth`: the
/// forward–backward smoother the reconstruction uses instead of the forward filter.
fn attitude_over(config: &HandheldConfig, compass: bool, smooth: bool) -> (f64, f64, usize, usize) {
    let arch = generate(&ArchParams::new(config.jaw, config.seed));
    let motion = hand_motion(&arch, config);
    let rec = record_imu(config, &motion);
    let log = calibrated(
        config,
        &ImuLog {
            samples: rec.samples.clone(),
            gravity: 1.0,
        },
    );
    let params = FilterParams::calibrated_magnetometer();
    let states = if smooth {
        AttitudeFilter::smooth(params, &log, compass)
    } else {
        AttitudeFilter::run(params, &log, compass)
    };
    let (mut sq, mut worst, mut n) = (0.0, 0.0f64, 0usize);
    let (mut inside, mut outside) = (0, 0);
    let [d0, d1] = rec.disturbance_s;
    for ((s, st), truth) in rec.samples.iter().zip(&states).zip(&rec.r_earth_sensor) {
        if st.field_disturbed {
            if (d0..=d1).contains(&s.t_s) {
                inside += 1;
            } else {
                outside += 1;
            }
        }
        if s.t_s < REST_S {
            continue;
        }
        let e = (st.orientation.inverse() * truth).angle().to_degrees();
        sq += e * e;
        worst = worst.max(e);
        n += 1;
    }
    ((sq / n as f64).sqrt(), worst, inside, outside)
}

#[test]
fn attitude_over_a_minute_of_hand_motion() {
    let config = HandheldConfig::new(Jaw::Lower, 60.0, 3);
    let (rms, worst, inside, outside) = attitude_over(&config, true, false);
    let (rms_gyro, worst_gyro, _, _) = attitude_over(&config, false, false);
    let (rms_smooth, worst_smooth, _, _) = attitude_over(&config, true, true);
    let mut perfect = config.clone();
    perfect.imu = ideal();
    let (rms_ideal, _, _, _) = attitude_over(&perfect, true, false);
    let (rms_ideal_smooth, _, _, _) = attitude_over(&perfect, true, true);
    let window = (config.imu.disturbance_window.1 - config.imu.disturbance_window.0) * 60.0;
    eprintln!(
        "60 s of hand motion, the default MEMS errors: {rms:.3}° RMS (worst {worst:.3}°) with the magnetometer calibrated; without it {rms_gyro:.3}° (worst {worst_gyro:.3}°); smoothed forward and backward {rms_smooth:.3}° (worst {worst_smooth:.3}°); an error-free IMU {rms_ideal:.3}°, smoothed {rms_ideal_smooth:.3}°; compass left out for {inside} samples within the {window:.1} s disturbance, {outside} outside it"
    );
    // The bar: 0.3° RMS with the magnetometer, the IMU calibrated as `calibrate imu`
    // does it, for the attitude the reconstruction uses: the smoother's (0.160° here). The
    // forward filter alone (what a live display would use) lags the rocking's accelerations
    // (0.292° here): stated, and held under 0.35°. Without the compass the heading drifts with
    // the gyro's 0.5 % scale error over the half-turns between passes (0.515° here, the gyro's
    // bias read from the rest at once; 0.805° when the filter learnt it a second into the
    // rest): stated, and held under 1°.
    assert!(rms_smooth < 0.3, "{rms_smooth}");
    assert!(rms < 0.35 && rms_gyro < 1.0, "{rms} {rms_gyro}");
    // The error-free IMU measures the filter's own error on a hand's accelerations (0.234°:
    // the gravity correction lagging the rocking's, ±20° at 1 Hz); the smoother cancels much
    // of it (0.132°).
    assert!(rms_ideal < 0.3, "{rms_ideal}");
    assert!(
        rms_ideal_smooth < 0.7 * rms_ideal,
        "{rms_ideal_smooth} {rms_ideal}"
    );
    // The disturbance is seen: most of its window is flagged (it ramps over a second).
    assert!(
        inside as f64 > 0.5 * (window - 2.0) * config.imu_hz,
        "{inside}"
    );
}

fn simulate(dir: &Path, seconds: f64, imu: ImuErrors) -> (Rig, HandheldCapture, HandheldTruth) {
    let mut config = HandheldConfig::new(Jaw::Lower, seconds, 1);
    config.imu = imu;
    let out = simulate_handheld(&config, dir, 2, &|_, _| {}).expect("simulate");
    assert_eq!(out.frames, out.frames_with_line);
    let rig = Rig::load(&dir.join("truth/rig.json")).expect("rig");
    let capture = HandheldCapture::open(dir).expect("capture");
    let truth =
        arch3d_engine::formats::read(&dir.join("truth/handheld_truth.json")).expect("truth");
    (rig, capture, truth)
}

/// The capture's profiles, on the CPU.
fn profiles_of(
    rig: &Rig,
    capture: &HandheldCapture,
) -> Vec<arch3d_engine::handheld::profile::Profile> {
    let mount = rig.handheld.as_ref().expect("handheld rig");
    extract_profiles(
        &Compute::Cpu { threads: 2 },
        capture,
        &rig.cameras[0].model,
        &mount.laser_plane,
        &Default::default(),
        (&|_, _| {}, &Cancel::new()),
    )
    .expect("profiles")
}

/// The scanner's geometry from its rig.
fn geometry_of(mount: &arch3d_engine::rig::HandheldMount) -> ScannerGeometry {
    ScannerGeometry {
        r_sensor_camera: mount.r_sensor_camera.expect("R_T_C"),
        sensor_offset_mm: Vector3::from(mount.sensor_offset_mm),
        laser_normal_camera: mount.laser_plane.n(),
    }
}

/// The trajectory solve's model at the truth (a minute's capture, 7.5 mm/s along the arch,
/// the default MEMS errors, the rig's calibrations applied as the pipeline does): the true
/// corrections to the IMU's motion at the knots satisfy its accelerometer residual
/// (`c'' = θ × g`) within the noise, and the pairs it matches there — normals from the points
/// about each as placed, only profiles that cross — lie on one another's planes to the
/// profiles' noise; the dead reckoning matches a fraction of them, far worse. (The strips'
/// own normals, from points whose sweep the dead reckoning had taken out, put these pairs
/// 170 µm apart.) The scan can be registered locally: every quarter second of the motion
/// has profiles crossing those within a second of it.
#[test]
fn the_trajectory_model_holds_at_the_truth() {
    let dir = tempfile::tempdir().expect("temp dir");
    let config = HandheldConfig::new(Jaw::Lower, 60.0, 1);
    let (rig, capture, _) = simulate(dir.path(), config.seconds, config.imu);
    let profiles = profiles_of(&rig, &capture);
    let mount = rig.handheld.expect("handheld rig");
    let log = mount
        .magnetometer
        .as_ref()
        .expect("magnetometer calibration")
        .apply_log(&capture.imu);
    let log = mount
        .accelerometer
        .as_ref()
        .expect("accelerometer calibration")
        .apply_log(&log);
    let motion = ImuMotion::new(&log, FilterParams::calibrated_magnetometer(), true);
    let geometry = geometry_of(&mount);
    let options = StripOptions::default();
    let strips = build_strips(&profiles, &motion, &geometry, &options);
    let (start, _, mut samples) = samples_of(&strips, &motion, &options).expect("samples");
    // The true corrections at the knots, from the simulated hand.
    let arch = generate(&ArchParams::new(config.jaw, config.seed));
    let hand = hand_motion(&arch, &config);
    let r_earth_world = arch3d_plugins::sim::handheld::r_earth_world();
    let sensor = |t: f64| {
        r_earth_world * (hand.t_world_camera(t) * Point3::from(geometry.sensor_offset_mm)).coords
    };
    let solve = TrajectoryOptions::default();
    // Knots up to the IMU's last sample (the dead reckoning stops there).
    let last = capture.imu.samples.last().expect("samples").t_s;
    let knots = ((last - start.t_s) / solve.knot_s).floor() as usize + 1;
    let mut truth = Trajectory {
        t0_s: start.t_s,
        knot_s: solve.knot_s,
        position_mm: Vec::with_capacity(knots),
        rotation: Vec::with_capacity(knots),
    };
    for k in 0..knots {
        let t = start.t_s + k as f64 * solve.knot_s;
        truth
            .position_mm
            .push(sensor(t) - sensor(start.t_s) - motion.position_change(t, start.t_s));
        let camera = r_earth_world * hand.t_world_camera(t).rotation;
        let by_imu = motion.orientation(t) * geometry.r_sensor_camera;
        truth
            .rotation
            .push((camera * by_imu.inverse()).scaled_axis());
    }
    let g = Vector3::new(0.0, 0.0, 9806.65);
    let worst_acc = (1..knots - 1)
        .map(|k| {
            let c = &truth.position_mm;
            ((c[k + 1] - 2.0 * c[k] + c[k - 1]) / solve.knot_s.powi(2)
                - truth.rotation[k].cross(&g))
            .amax()
        })
        .fold(0.0, f64::max);
    samples.retain(|s| s.t_s < last);
    let n = samples.len();
    let mut by_dead_reckoning = samples.clone();
    let zero = Trajectory {
        position_mm: vec![Vector3::zeros(); knots],
        rotation: vec![Vector3::zeros(); knots],
        ..truth.clone()
    };
    let normals = (solve.normal_radius_mm, solve.normal_window_s);
    update_normals(&mut samples, &truth, 0..n, normals, 2);
    update_normals(&mut by_dead_reckoning, &zero, 0..n, normals, 2);
    let at_truth = match_pairs(&samples, &truth, 0.12, &solve);
    let at_dr = match_pairs(&by_dead_reckoning, &zero, 0.12, &solve);
    let rms_truth = pair_rms_mm(&samples, &truth, &at_truth);
    let rms_dr = pair_rms_mm(&by_dead_reckoning, &zero, &at_dr);
    eprintln!(
        "{n} samples; at the truth: accelerometer residual within {worst_acc:.2} mm/s² a knot, {} pairs within 0.12 mm, {:.2} µm RMS; by dead reckoning: {} pairs, {:.2} µm RMS",
        at_truth.len(),
        1000.0 * rms_truth,
        at_dr.len(),
        1000.0 * rms_dr
    );
    // Local crossings: pairs within a second of each other, a quarter second at a time from
    // the start to the last second; and how well each second's pairs fix a translation (the
    // least eigenvalue of Σ n nᵀ over the largest: along the arch, few surfaces face the
    // sweep, so a pass's own crossings hold it least there).
    let quarters = ((last - 1.0 - start.t_s) / 0.25).floor() as usize;
    let mut local = vec![0usize; quarters];
    let mut info = vec![nalgebra::Matrix3::<f64>::zeros(); quarters / 4 + 1];
    for p in &at_truth {
        let (a, b) = (&samples[p.from as usize], &samples[p.to as usize]);
        let q = ((a.t_s - start.t_s) / 0.25) as usize;
        if (a.t_s - b.t_s).abs() < 1.0 && q < quarters {
            local[q] += 1;
            let (_, normal) = truth.place(b);
            info[q / 4] += normal * normal.transpose();
        }
    }
    let fewest = local.iter().copied().min().unwrap_or(0);
    let weakest = info
        .iter()
        .map(|m| {
            let e = nalgebra::SymmetricEigen::new(*m).eigenvalues;
            e.min() / e.max().max(1e-12)
        })
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "local crossings: at least {fewest} pairs in every quarter second; a second's pairs fix a translation at worst {weakest:.4} as well in their weakest direction as in their best"
    );
    // 3σ of the solve's 6 mm/s² a knot.
    assert!(worst_acc < 18.0, "{worst_acc} mm/s²");
    // Every quarter second's profiles cross others (15 pairs at the fewest here, a few
    // hundred at the median): the hand's pace and rocking leave no gap (rocked at 0.6 Hz on a
    // sweep reaching 20 mm/s, one quarter second in twelve had none).
    assert!(fewest >= 10, "{fewest} local pairs in a quarter second");
    // The profiles' few µm, their normals over 0.6 mm and the 0.12 mm radius: under 15 µm.
    assert!(
        rms_truth < 0.015 && at_truth.len() > n / 4,
        "{rms_truth} mm, {} pairs",
        at_truth.len()
    );
    assert!(
        at_dr.len() * 10 < at_truth.len(),
        "{} pairs by dead reckoning",
        at_dr.len()
    );
}

/// The dead reckoning the strips are registered with, from the rest the recording starts
/// with: the rest is found where the hand takes the scanner (the simulated hand eases in from
/// 0.5 s before the end of its rest), and from its end, where the velocity is zero, the
/// velocity follows the true sensor's through the first second of motion, the default MEMS
/// errors calibrated as `calibrate imu` does it.
#[test]
fn the_dead_reckoning_starts_from_the_rest() {
    let config = HandheldConfig::new(Jaw::Lower, 60.0, 1);
    let arch = generate(&ArchParams::new(config.jaw, config.seed));
    let hand = hand_motion(&arch, &config);
    let rec = record_imu(&config, &hand);
    let log = calibrated(
        &config,
        &ImuLog {
            samples: rec.samples,
            gravity: 1.0,
        },
    );
    let motion = ImuMotion::new(&log, FilterParams::calibrated_magnetometer(), true);
    let rest = motion.rest.expect("the recording starts at rest");
    let r_earth_world = arch3d_plugins::sim::handheld::r_earth_world();
    let (_, lever) = arch3d_plugins::sim::handheld::imu_mount();
    let true_velocity = |t: f64| {
        let h = 1e-5;
        r_earth_world
            * ((hand.t_world_camera(t + h) * lever) - (hand.t_world_camera(t - h) * lever))
            / (2.0 * h)
    };
    let (mut worst, mut worst_from_start, mut peak) = (0.0f64, 0.0f64, 0.0f64);
    let mut t = rest.end_s;
    while t <= REST_S + 1.0 {
        let v = motion.velocity_change(t, rest.end_s);
        let truth = true_velocity(t);
        worst = worst.max((v - truth).norm());
        // Beside it: from the first sample, as the anchor was before.
        worst_from_start = worst_from_start.max((motion.velocity_change(t, 0.0) - truth).norm());
        peak = peak.max(truth.norm());
        t += 0.01;
    }
    eprintln!(
        "rest until {:.3} s; the velocity from there to {:.1} s within {worst:.2} mm/s of the truth (the hand reaching {peak:.1} mm/s); from the first sample instead: {worst_from_start:.2} mm/s",
        rest.end_s,
        REST_S + 1.0
    );
    // The rest test (0.03 rad/s, 5 % of g) trips while the hand eases in: within 0.2 s of
    // its start.
    assert!(
        (REST_S - 0.5..REST_S - 0.3).contains(&rest.end_s),
        "{}",
        rest.end_s
    );
    // What is left is the tilt's error since the rest (hundredths of a degree, what the
    // smoothed attitude leaves of the lag on the rocking's accelerations: ~5 mm/s²) over
    // 1.4 s: held under 10 mm/s (4.94 with the hand rocked at 0.6 Hz, 6.51 at 1 Hz), and
    // better than from the first sample.
    assert!(worst < 10.0 && worst < worst_from_start, "{worst} mm/s");
}

/// The line kernel and Eq. 1 on the simulated frames: every profile at its frame's true pose
/// lies on the arch; and a strip's shape, from the attitude and the dead reckoning, matches
/// the true points up to the strip's own unknowns (a rigid motion, a velocity and an
/// acceleration).
#[test]
fn profiles_lie_on_the_arch_and_strips_keep_their_shape() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (rig, capture, truth) = simulate(dir.path(), 20.0, ideal());
    let profiles = profiles_of(&rig, &capture);
    let mount = rig.handheld.expect("handheld rig");
    let arch = generate(&ArchParams::new(Jaw::Lower, 1));
    let pose = |frame: usize| truth.t_world_camera[frame].to_isometry().expect("pose");
    let world: Vec<Point3<f64>> = profiles
        .iter()
        .step_by(10)
        .flat_map(|p| {
            let t = pose(p.frame);
            p.points
                .iter()
                .map(move |x| t * Point3::new(f64::from(x[0]), f64::from(x[1]), f64::from(x[2])))
        })
        .collect();
    let fit = trueness(&world, &arch.mesh, &TruenessOptions::default());
    let per_frame = world.len() as f64 / profiles.len().div_ceil(10) as f64;
    eprintln!(
        "profiles at their true poses: {:.2} µm RMS from the arch, 95 % within {:.2} µm, {} points ({per_frame:.0} a frame)",
        1000.0 * fit.rms_mm,
        1000.0 * fit.abs_percentiles_mm[2],
        fit.points
    );
    // The line kernel's 0.02 px on a 25 µm pixel footprint, magnified by the 22° triangulation
    // angle: a few µm.
    assert!(fit.rms_mm < 0.005 && per_frame > 300.0, "{fit:?}");

    let motion = ImuMotion::new(&capture.imu, FilterParams::default(), true);
    let strips = build_strips(
        &profiles,
        &motion,
        &geometry_of(&mount),
        &StripOptions::default(),
    );
    let mut shape_rms = Vec::new();
    for strip in strips.iter().filter(|s| s.t_ref > REST_S) {
        let local: Vec<Point3<f64>> = strip
            .local
            .iter()
            .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
            .collect();
        let truth_points: Vec<Point3<f64>> = strip
            .profiles
            .iter()
            .flat_map(|&k| {
                let t = pose(profiles[k].frame);
                profiles[k].points.iter().map(move |x| {
                    t * Point3::new(f64::from(x[0]), f64::from(x[1]), f64::from(x[2]))
                })
            })
            .collect();
        let tau: Vec<f64> = strip.tau.iter().map(|&t| f64::from(t)).collect();
        // Alternate: the rigid motion, then the velocity and acceleration by least squares.
        let (mut v, mut a) = (Vector3::zeros(), Vector3::zeros());
        let mut rigid = nalgebra::Isometry3::identity();
        for _ in 0..20 {
            let target: Vec<Point3<f64>> = truth_points
                .iter()
                .zip(&tau)
                .map(|(q, t)| q - v * *t - a * (0.5 * t * t))
                .collect();
            rigid = rigid_fit(&local, &target).expect("fit");
            let mut m = nalgebra::Matrix2::zeros();
            let mut rhs = nalgebra::Matrix2x3::zeros();
            for ((p, q), t) in local.iter().zip(&truth_points).zip(&tau) {
                let row = nalgebra::Vector2::new(*t, 0.5 * t * t);
                m += row * row.transpose();
                rhs += row * (q - rigid * p).transpose();
            }
            let sol = m.try_inverse().expect("invertible") * rhs;
            v = sol.row(0).transpose();
            a = sol.row(1).transpose();
        }
        let rms = (local
            .iter()
            .zip(&truth_points)
            .zip(&tau)
            .map(|((p, q), t)| (rigid * p + v * *t + a * (0.5 * t * t) - q).norm_squared())
            .sum::<f64>()
            / local.len() as f64)
            .sqrt();
        shape_rms.push(rms);
    }
    shape_rms.sort_by(f64::total_cmp);
    let at = |q: f64| 1000.0 * shape_rms[((shape_rms.len() - 1) as f64 * q) as usize];
    eprintln!(
        "{} strips: their shape within {:.2} µm RMS of the truth (median), {:.2} µm (90 %), {:.2} µm (worst)",
        shape_rms.len(),
        at(0.5),
        at(0.9),
        at(1.0)
    );
    // An error-free IMU: what remains is the attitude's wobble within 0.25 s, largest where
    // the hand turns fast between passes.
    assert!(
        shape_rms.len() > 100 && at(0.5) < 10.0 && at(0.9) < 30.0,
        "{shape_rms:?}"
    );
}

/// A capture whose frames or log are wrong is refused naming the file and the field; frames
/// without a line are counted, and a capture of dark frames refused.
#[test]
fn bad_captures_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (rig, capture, _) = simulate(dir.path(), 6.5, ImuErrors::default());
    let manifest_path = dir.path().join("handheld.json");
    let original = std::fs::read_to_string(&manifest_path).expect("manifest");
    let mut m = capture.manifest.clone();
    m.frames.swap(3, 4);
    std::fs::write(&manifest_path, serde_json::to_string(&m).expect("json")).expect("write");
    let e = HandheldCapture::open(dir.path())
        .expect_err("out of order")
        .to_string();
    assert!(
        e.contains("handheld.json") && e.contains("frames[4].t_s") && e.contains("increase"),
        "{e}"
    );
    let mut m = capture.manifest.clone();
    m.frames[7].file = "frames/missing.png".into();
    std::fs::write(&manifest_path, serde_json::to_string(&m).expect("json")).expect("write");
    let e = HandheldCapture::open(dir.path())
        .expect_err("missing")
        .to_string();
    assert!(
        e.contains("frames[7].file") && e.contains("missing.png"),
        "{e}"
    );
    std::fs::write(&manifest_path, &original).expect("restore");

    // An IMU log with a gap.
    let log_path = dir.path().join("imu.csv");
    let log = std::fs::read_to_string(&log_path).expect("log");
    let lines: Vec<&str> = log.lines().collect();
    let gapped: Vec<&str> = lines[..100].iter().chain(&lines[150..]).copied().collect();
    std::fs::write(&log_path, gapped.join("\n")).expect("write");
    let e = HandheldCapture::open(dir.path())
        .expect_err("gap")
        .to_string();
    assert!(e.contains("imu.csv") && e.contains("missing"), "{e}");
    std::fs::write(&log_path, &log).expect("restore");

    // One dark frame is counted; all dark is refused.
    let model = &rig.cameras[0].model;
    let dark = vec![3u8; (model.width * model.height) as usize];
    let frame = |k: usize| dir.path().join(&capture.manifest.frames[k].file);
    arch3d_engine::image::write_png_u8(&frame(5), model.width, model.height, &dark).expect("dark");
    let capture = HandheldCapture::open(dir.path()).expect("capture");
    let mount = rig.handheld.expect("handheld");
    let extract = |c: &HandheldCapture| {
        extract_profiles(
            &Compute::Cpu { threads: 2 },
            c,
            model,
            &mount.laser_plane,
            &Default::default(),
            (&|_, _| {}, &Cancel::new()),
        )
    };
    let profiles = extract(&capture).expect("profiles");
    let empty: Vec<usize> = profiles
        .iter()
        .filter(|p| p.points.is_empty())
        .map(|p| p.frame)
        .collect();
    assert_eq!(empty, vec![5]);
    for k in 0..capture.manifest.frames.len() {
        arch3d_engine::image::write_png_u8(&frame(k), model.width, model.height, &dark)
            .expect("dark");
    }
    let e = extract(&capture).expect_err("all dark").to_string();
    assert!(
        e.contains("frame_00000.png") && e.contains("no laser line"),
        "{e}"
    );
}
