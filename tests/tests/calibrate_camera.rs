//! The camera optimiser on OpenCV's own corners of OpenCV's sample images: OpenCV 5.1 and mrcal
//! reach exactly these figures on these corners with the 5-coefficient model.

use arch3d_engine::calib::{calibrate_camera, Board, CameraOptions, CornerSet};
use arch3d_tests::shared;

const BOARD: Board = Board {
    cols: 9,
    rows: 6,
    square: 25.0,
};

fn corners(side: &str) -> CornerSet {
    let path = shared(&format!(
        "data/calibration/opencv-samples-stereo/opencv-corners/corners_classic_subpix5_{side}.json"
    ));
    CornerSet::load(&path, &BOARD).expect("corners")
}

#[test]
fn left_camera_matches_opencv() {
    let set = corners("left");
    assert_eq!(set.views.len(), 13);
    let cal = calibrate_camera(&BOARD, &set, &CameraOptions::default()).expect("calibration");
    let m = &cal.model;
    eprintln!(
        "left: RMS {:.6} px, fx {:.4} fy {:.4} cx {:.4} cy {:.4}, dist {:?}, {} iterations",
        cal.rms_px, m.fx, m.fy, m.cx, m.cy, m.dist, cal.iterations
    );
    assert!((cal.rms_px - 0.195431).abs() <= 1e-4, "RMS {}", cal.rms_px);
    for (got, want) in [
        (m.fx, 532.8269),
        (m.fy, 532.9457),
        (m.cx, 342.4871),
        (m.cy, 233.8562),
    ] {
        assert!((got - want).abs() <= 0.01, "{got} vs {want}");
    }
    for (name, value, std) in &cal.parameters {
        assert!(std.is_finite() && *std > 0.0, "{name} = {value} ± {std}");
    }
}

#[test]
fn right_camera_matches_opencv() {
    let cal = calibrate_camera(&BOARD, &corners("right"), &CameraOptions::default())
        .expect("calibration");
    eprintln!(
        "right: RMS {:.6} px, fx {:.4} fy {:.4} cx {:.4} cy {:.4}",
        cal.rms_px, cal.model.fx, cal.model.fy, cal.model.cx, cal.model.cy
    );
    assert!((cal.rms_px - 0.207029).abs() <= 1e-4, "RMS {}", cal.rms_px);
}

/// Corners of `board` seen by `model` from the given board poses (rotation vector, translation).
fn synthetic(
    model: &arch3d_engine::camera::PinholeModel,
    poses: &[([f64; 3], [f64; 3])],
    noise_px: f64,
) -> CornerSet {
    use nalgebra::{Isometry3, Vector3};
    let mut rng = arch3d_tests::Lcg(5);
    let views = poses
        .iter()
        .enumerate()
        .map(|(i, (w, t))| {
            let pose = Isometry3::new(Vector3::from(*t), Vector3::from(*w));
            let corners = (0..BOARD.corner_count())
                .map(|k| {
                    let p = model.project(&(pose * BOARD.point(k))).expect("in front");
                    nalgebra::Point2::new(
                        p.x + noise_px * rng.gauss(),
                        p.y + noise_px * rng.gauss(),
                    )
                })
                .collect();
            arch3d_engine::calib::CornerView {
                name: format!("view{i:02}"),
                corners,
            }
        })
        .collect();
    CornerSet {
        image_size: (model.width, model.height),
        views,
    }
}

fn truth() -> arch3d_engine::camera::PinholeModel {
    arch3d_engine::camera::PinholeModel {
        width: 1280,
        height: 960,
        fx: 1100.0,
        fy: 1095.0,
        cx: 650.5,
        cy: 470.25,
        dist: [-0.2, 0.08, 5e-4, -3e-4, -0.01],
    }
}

fn varied_poses() -> Vec<([f64; 3], [f64; 3])> {
    (0..8)
        .map(|i| {
            let a = i as f64;
            (
                [
                    0.3 * (a * 0.9).sin(),
                    0.35 * (a * 1.3).cos(),
                    0.2 * (a * 0.5).sin(),
                ],
                [-100.0 + 10.0 * a, -60.0 + 5.0 * a, 450.0 + 20.0 * a],
            )
        })
        .collect()
}

#[test]
fn noise_free_synthetic_views_give_the_truth() {
    let m = truth();
    let cal = calibrate_camera(
        &BOARD,
        &synthetic(&m, &varied_poses(), 0.0),
        &CameraOptions::default(),
    )
    .expect("calibration");
    let g = &cal.model;
    eprintln!(
        "synthetic, no noise: RMS {:.2e} px, fx {:.6} fy {:.6} cx {:.6} cy {:.6}",
        cal.rms_px, g.fx, g.fy, g.cx, g.cy
    );
    assert!(cal.rms_px < 1e-6, "RMS {}", cal.rms_px);
    for (a, b) in [(g.fx, m.fx), (g.fy, m.fy), (g.cx, m.cx), (g.cy, m.cy)] {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    for (a, b) in g.dist.iter().zip(&m.dist) {
        assert!((a - b).abs() < 1e-7, "{a} vs {b}");
    }
}

#[test]
fn synthetic_views_with_noise_stay_within_their_standard_deviation() {
    // 0.2 px of corner noise, about what a good detector leaves: the focal length must land
    // within four of its own standard deviations of the truth.
    let m = truth();
    let cal = calibrate_camera(
        &BOARD,
        &synthetic(&m, &varied_poses(), 0.2),
        &CameraOptions::default(),
    )
    .expect("calibration");
    let (fx, sd) = (cal.parameters[0].1, cal.parameters[0].2);
    eprintln!(
        "synthetic, 0.2 px noise: RMS {:.4} px, fx {fx:.3} ± {sd:.3} (truth {})",
        cal.rms_px, m.fx
    );
    assert!((fx - m.fx).abs() <= 4.0 * sd, "fx {fx} ± {sd}");
    // Per corner ‖e‖ has two coordinates of σ = 0.2 px, less the share the fit absorbs:
    // 0.2·√2·√(1 − 57/864) = 0.273 px.
    assert!((cal.rms_px - 0.273).abs() < 0.02, "RMS {}", cal.rms_px);
}

#[test]
fn fewer_than_three_views_is_refused() {
    let mut set = corners("left");
    set.views.truncate(2);
    let err = calibrate_camera(&BOARD, &set, &CameraOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 3"), "{err}");
}

#[test]
fn parallel_views_are_refused_as_degenerate() {
    let poses: Vec<_> = (0..6)
        .map(|i| {
            (
                [0.1, -0.05, 0.02],
                [-80.0 + 15.0 * i as f64, -50.0, 500.0 + 30.0 * i as f64],
            )
        })
        .collect();
    let err = calibrate_camera(
        &BOARD,
        &synthetic(&truth(), &poses, 0.1),
        &CameraOptions::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("degenerate"), "{err}");
}

#[test]
fn corners_of_another_board_are_refused() {
    let other = Board {
        cols: 8,
        rows: 6,
        square: 25.0,
    };
    let path = shared(
        "data/calibration/opencv-samples-stereo/opencv-corners/corners_classic_subpix5_left.json",
    );
    let err = CornerSet::load(&path, &other).unwrap_err().to_string();
    assert!(
        err.contains("corners_classic_subpix5_left.json") && err.contains("pattern_inner_corners"),
        "{err}"
    );
}

#[test]
fn stereo_pair_from_opencv_corners_has_the_reference_baseline() {
    use arch3d_engine::calib::stereo::calibrate_stereo;
    let (left, right) = (corners("left"), corners("right"));
    let cal =
        calibrate_stereo(&BOARD, &left, &right, &CameraOptions::default(), None).expect("stereo");
    let baseline_squares = cal.t_right_left.translation.vector.norm() / BOARD.square;
    eprintln!(
        "stereo: RMS {:.4} px, baseline {baseline_squares:.4} squares (± {:.4}), T_right_left t = {:?}",
        cal.rms_px,
        cal.baseline_std / BOARD.square,
        cal.t_right_left.translation.vector.as_slice()
    );
    assert!(
        (baseline_squares - 3.3273).abs() <= 0.002 * 3.3273,
        "baseline {baseline_squares}"
    );
    assert!(cal.rms_px <= 0.22, "RMS {}", cal.rms_px);
    let fixed = calibrate_stereo(
        &BOARD,
        &left,
        &right,
        &CameraOptions::default(),
        Some((cal.left, cal.right)),
    )
    .expect("fixed intrinsics");
    assert!(
        (fixed.t_right_left.translation.vector - cal.t_right_left.translation.vector).norm()
            < 1e-6 * BOARD.square
    );
}
