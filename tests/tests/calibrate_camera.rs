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
