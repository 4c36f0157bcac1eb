//! The handheld scanner's calibration on its simulated session (plugins/sim/handheld/calib):
//! the laser plane from the chessboard stations against the true plane, clean and with noise;
//! and a session where the line misses the board refused.

use std::path::Path;

use arch3d_engine::handheld::calib_capture::HandheldCalibCapture;
use arch3d_engine::handheld::laser_calib::{calibrate_laser_plane, LaserCalibOptions};
use arch3d_engine::kernels::laser_line::LineLimits;
use arch3d_engine::kernels::Compute;
use arch3d_engine::rig::Rig;
use arch3d_plugins::sim::handheld::calib::{
    simulate_handheld_calib, CalibConfig, HandheldCalibTruth,
};

fn session(dir: &Path, seed: u64, noise: bool) -> (Rig, HandheldCalibCapture, HandheldCalibTruth) {
    let mut config = CalibConfig::new(seed);
    config.noise = noise;
    simulate_handheld_calib(&config, dir, 2, &|_, _| {}).expect("simulate");
    let rig = Rig::load(&dir.join("rig.json")).expect("rig");
    let capture = HandheldCalibCapture::open(dir).expect("capture");
    let truth =
        arch3d_engine::formats::read(&dir.join("truth/handheld_calib_truth.json")).expect("truth");
    (rig, capture, truth)
}

/// The bar on clean images: the normal within 0.02°, the offset within 0.02 mm. With
/// the simulator's noise (20 % speckle over 3 px grains, shot and read noise) each centre
/// moves by about 0.25 px and the plane by about 0.02° over these ~900 samples: asserted
/// within 0.04° and 0.02 mm (seed 1 is the worst of seeds 1–3: 0.023°, 0.023°, 0.010°).
#[test]
fn the_laser_plane_from_the_chessboard_stations() {
    for (noise, max_deg) in [(false, 0.02), (true, 0.04)] {
        let dir = tempfile::tempdir().expect("tempdir");
        let (rig, capture, truth) = session(dir.path(), 1, noise);
        let model = &rig.cameras[0].model;
        let views = capture
            .laser_views(&Compute::Cpu { threads: 2 }, model, &LineLimits::default())
            .expect("views");
        let cal =
            calibrate_laser_plane(model, &capture.board, &views, &LaserCalibOptions::default())
                .expect("calibrate");
        let want = truth.laser_plane.canonical();
        let angle = cal.plane.angle_to(&want).to_degrees();
        let offset = (cal.plane.offset_mm - want.offset_mm).abs();
        let used: usize = cal.views.iter().map(|v| v.used).sum();
        eprintln!(
            "noise {noise}: normal {angle:.4}° off, offset {:.4} mm off; {used} samples over {} views, {:.3} px RMS ({:.4} mm)",
            offset,
            cal.views.len(),
            cal.rms_px,
            cal.rms_mm,
        );
        assert!(angle < max_deg && offset < 0.02, "{angle} {offset}");
        // Eq. 6: the laser frame's XZ plane is the plane.
        assert!(
            arch3d_engine::handheld::LaserPlane::from_c_t_l(&cal.c_t_l).angle_to(&cal.plane) < 1e-7
        );
        // The line kernel's GPU dispatch gives the same plane: its centres agree with the CPU
        // mirror's within 1e-3 px (the kernel's own test), which moves the plane by far less
        // than 1e-4° and 1 µm.
        if let Some(gpu) = arch3d_tests::gpu_or_skip("laser plane on the GPU line kernel") {
            let views = capture
                .laser_views(&gpu, model, &LineLimits::default())
                .expect("views (gpu)");
            let on_gpu =
                calibrate_laser_plane(model, &capture.board, &views, &LaserCalibOptions::default())
                    .expect("calibrate (gpu)");
            let angle = on_gpu.plane.angle_to(&cal.plane).to_degrees();
            let offset = (on_gpu.plane.offset_mm - cal.plane.offset_mm).abs();
            eprintln!("noise {noise}: GPU line kernel's plane {angle:.2e}° and {offset:.2e} mm from the CPU's");
            assert!(angle < 1e-4 && offset < 1e-3, "{angle} {offset}");
        }
    }
}

/// A station whose line image shows the line only on the table, above the board: refused,
/// naming the image.
#[test]
fn a_line_that_misses_the_board_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (rig, capture, _) = session(dir.path(), 1, false);
    let model = &rig.cameras[0].model;
    let (w, h) = (model.width as usize, model.height as usize);
    let mut pixels = vec![3u8; w * h];
    for row in 0..12 {
        let d = (row as f64 - 6.0) / 1.6;
        for col in 0..w {
            pixels[row * w + col] += (180.0 * (-0.5 * d * d).exp()) as u8;
        }
    }
    let bad = &capture.images[4].1;
    arch3d_engine::image::write_png_u8(bad, model.width, model.height, &pixels).expect("write");
    let views = capture
        .laser_views(&Compute::Cpu { threads: 2 }, model, &LineLimits::default())
        .expect("views");
    let err = calibrate_laser_plane(model, &capture.board, &views, &LaserCalibOptions::default())
        .expect_err("refused")
        .to_string();
    assert!(
        err.contains("station_04/line.png") && err.contains("never crosses the board"),
        "{err}"
    );
}

#[test]
fn the_imu_from_the_session() {
    use arch3d_engine::handheld::imu_calib::calibrate_imu;
    use nalgebra::{Matrix3, UnitQuaternion, Vector3};
    let dir = tempfile::tempdir().expect("tempdir");
    let (rig, capture, truth) = session(dir.path(), 1, true);
    let cal = calibrate_imu(&capture, &rig.cameras[0].model, 2).expect("calibrate");
    let m = cal.magnetometer;
    let hard = Vector3::from(truth.hard_iron_ut);
    let soft = Matrix3::from_row_slice(&truth.soft_iron_row_major);
    let undone = m.calibration.matrix() * soft;
    let undone = undone / (undone.determinant().cbrt());
    let want: UnitQuaternion<f64> = truth.r_sensor_camera.to_isometry().expect("truth").rotation;
    let hard_off = (Vector3::from(m.calibration.hard_iron_ut) - hard).norm();
    let soft_off = (undone - Matrix3::identity()).norm();
    let r_off = cal.r_sensor_camera.angle_to(&want).to_degrees();
    eprintln!(
        "magnetometer: hard iron {hard_off:.3} µT off (truth {:.2} µT), soft iron undone to {soft_off:.5}, field {:.2} µT ± {:.3}, coverage {:.3}; R_T_C {r_off:.4}° off, stations {:.4}° RMS {:?}",
        hard.norm(),
        m.field_ut,
        m.residual_ut,
        m.coverage,
        cal.rms_deg,
        cal.station_residual_deg
    );
    // The fit over ~2,000 distinct readings of 0.15 µT noise: the centre to 0.1 µT (a heading
    // error of 0.3° at most on a 21 µT horizontal field) and the soft iron to 0.5 %.
    assert!(hard_off < 0.1 && soft_off < 0.005, "{hard_off} {soft_off}");
    // The accelerometer from the tumble's 24 rests and the stations': the bias to 0.2 mg (a
    // tilt of 0.01°) and the scale to 0.05 %.
    let a = cal.accelerometer.calibration;
    let bias_off = (Vector3::from(a.bias) - Vector3::from(truth.accelerometer.bias)).norm();
    let scale_off = (Vector3::from(a.scale) - Vector3::from(truth.accelerometer.scale)).norm();
    eprintln!(
        "accelerometer: {} rests, bias {:.3} mg off, scale {:.5} off; |g| {:.5} RMS off before, {:.6} after",
        cal.accelerometer.rests,
        1000.0 * bias_off,
        scale_off,
        cal.accelerometer.residual_before,
        cal.accelerometer.residual
    );
    assert!(
        bias_off < 2e-4 && scale_off < 5e-4,
        "{bias_off} {scale_off}"
    );
    // R_T_C through the chain: the boards' poses (0.05 px corners) and the corrected gravity
    // and field at each station; 0.09° here, asserted at 0.2°.
    assert!(r_off < 0.2 && cal.rms_deg < 0.1, "{r_off} {}", cal.rms_deg);
}
