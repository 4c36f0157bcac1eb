//! The attitude filter on real IMU logs (`../shared/data/imu/`, see each SOURCE.md): BROAD's
//! three trials against their optical reference, beside the Madgwick errors published with the
//! data and those of an independent Madgwick implementation (ahrs 0.4.0, in SOURCE.md), and
//! x-io's log through its magnet episode; and the heading's drift without the compass.

use std::path::PathBuf;

use arch3d_engine::attitude::{broad, errors, xio, AttitudeFilter, FilterParams};
use nalgebra::UnitQuaternion;

fn imu(path: &str) -> PathBuf {
    std::env::var_os("ARCH3D_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
        .join("data/imu")
        .join(path)
}

/// One set of parameters for every log (the defaults).
#[test]
fn broad_trials_against_the_published_madgwick_errors() {
    // (file, published C Madgwick total RMS, ahrs Madgwick total RMS), degrees.
    let mut results = Vec::new();
    for (file, published, ahrs) in [
        ("02_undisturbed_slow_rotation_B.mat", 1.497, 1.670),
        ("07_undisturbed_fast_rotation_B.mat", 4.996, 4.507),
        ("30_disturbed_stationary_magnet_C.mat", 5.566, 7.133),
    ] {
        let trial = broad::read_trial(&imu(&format!("broad-laidig/{file}"))).expect("trial");
        let run = |compass| {
            let states = AttitudeFilter::run(FilterParams::default(), &trial.log, compass);
            let q: Vec<UnitQuaternion<f64>> = states.iter().map(|s| s.orientation).collect();
            (errors(&q, &trial.reference, &trial.moving), states)
        };
        let (e, states) = run(true);
        let (gyro_only, _) = run(false);
        let disturbed = states.iter().filter(|s| s.field_disturbed).count();
        eprintln!(
            "{file}: total {:.3}° (published Madgwick {published}°, ahrs Madgwick {ahrs}°), heading {:.3}°, inclination {:.3}° over {} samples; compass left out for {disturbed} samples; without the compass: total {:.3}°, heading {:.3}°",
            e.total_deg, e.heading_deg, e.inclination_deg, e.samples, gyro_only.total_deg, gyro_only.heading_deg
        );
        assert!(e.samples > 25_000);
        results.push((e.total_deg, published, ahrs));
    }
    // Every trial below the published C Madgwick figures and the independent Madgwick run on
    // the same data (the task's bar; one parameter set for all three).
    for (ours, published, ahrs) in &results {
        assert!(ours < published && ours <= ahrs, "{results:?}");
    }
}

/// x-io's log: the magnet held near from about 100 to 115 s while the sensor rests. The
/// heading must stay within 5° of its value before the magnet and be there after it.
#[test]
fn xio_heading_rides_through_the_magnet() {
    let log = xio::read_log(&imu("xio-fusion-sensor-data/sensor_data.csv")).expect("log");
    let states = AttitudeFilter::run(FilterParams::default(), &log, true);
    let yaw = |k: usize| states[k].orientation.euler_angles().2.to_degrees();
    let window = |a: f64, b: f64| -> Vec<usize> {
        (0..log.samples.len())
            .filter(|&k| (a..b).contains(&log.samples[k].t_s))
            .collect()
    };
    let mean = |ks: &[usize]| ks.iter().map(|&k| yaw(k)).sum::<f64>() / ks.len() as f64;
    let before = mean(&window(95.0, 99.0));
    let during = window(100.0, 115.0);
    let worst = during
        .iter()
        .map(|&k| (yaw(k) - before + 540.0).rem_euclid(360.0) - 180.0)
        .fold(0.0f64, |m, d| m.max(d.abs()));
    let after = mean(&window(125.0, 135.0));
    let left_out = during
        .iter()
        .filter(|&&k| states[k].field_disturbed)
        .count();
    eprintln!(
        "x-io: yaw before the magnet {before:.2}°, at most {worst:.2}° from it while the magnet is near (compass left out for {left_out} of {} samples), {:.2}° after",
        during.len(),
        after
    );
    assert!(worst < 5.0, "{worst}");
    assert!((after - before).abs() < 5.0, "{before} {after}");
}

/// Bad logs are refused naming the file and the sample.
#[test]
fn bad_logs_are_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let header = "Time (s),Gx,Gy,Gz,Ax,Ay,Az,Mx,My,Mz\n";
    let row = |t: f64| format!("{t},0,0,0,0,0,1,20,0,-40\n");
    let cases = [
        (
            "backwards.csv",
            format!("{header}{}{}{}", row(0.0), row(0.01), row(0.005)),
            "not increasing",
        ),
        (
            "gap.csv",
            format!("{header}{}{}{}", row(0.0), row(0.01), row(1.0)),
            "samples are missing",
        ),
        (
            "short.csv",
            format!("{header}{}0.02,1,2\n", row(0.0)),
            "line 3",
        ),
    ];
    for (name, text, says) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("write");
        let e = xio::read_log(&path).expect_err(name).to_string();
        assert!(e.contains(name) && e.contains(says), "{e}");
    }
    let not_mat = dir.path().join("trial.mat");
    std::fs::write(&not_mat, b"MATLAB 5.0 MAT-file, truncated").expect("write");
    let e = broad::read_trial(&not_mat)
        .expect_err("truncated")
        .to_string();
    assert!(e.contains("trial.mat"), "{e}");
}
