//! The chessboard detector on OpenCV's 13 left sample images against OpenCV's own corners
//! (findChessboardCorners + cornerSubPix with a 5×5 half-window), then calibration from them.

use arch3d_engine::calib::detect::{find_chessboard, Gray};
use arch3d_engine::calib::{calibrate_camera, Board, CameraOptions, CornerSet, CornerView};
use arch3d_engine::image::{read_image, Pixels};
use arch3d_tests::{quantile, shared};

const BOARD: Board = Board {
    cols: 9,
    rows: 6,
    square: 25.0,
};

#[test]
fn detects_every_left_board_at_opencv_precision() {
    let reference = CornerSet::load(&shared("data/calibration/opencv-samples-stereo/opencv-corners/corners_classic_subpix5_left.json"), &BOARD).unwrap();
    let mut distances = Vec::new();
    let mut views = Vec::new();
    let mut missing = Vec::new();
    for view in &reference.views {
        let img = read_image(&shared(&format!(
            "data/calibration/opencv-samples-stereo/{}",
            view.name
        )))
        .unwrap();
        let Pixels::U8(px) = &img.pixels else {
            panic!("8-bit")
        };
        let gray = Gray {
            width: img.width as usize,
            height: img.height as usize,
            pixels: px,
        };
        match find_chessboard(&gray, &BOARD) {
            Some(corners) => {
                // A 9x6 board looks the same after a half turn and OpenCV picks between the two
                // orders by its search, so compare with whichever of them OpenCV gave.
                let straight: Vec<f64> = corners
                    .iter()
                    .zip(&view.corners)
                    .map(|(a, b)| (a - b).norm())
                    .collect();
                let turned: Vec<f64> = corners
                    .iter()
                    .rev()
                    .zip(&view.corners)
                    .map(|(a, b)| (a - b).norm())
                    .collect();
                let d = if straight.iter().sum::<f64>() <= turned.iter().sum::<f64>() {
                    straight
                } else {
                    turned
                };
                eprintln!(
                    "{}: median {:.4} px, max {:.4} px",
                    view.name,
                    quantile(&mut d.clone(), 0.5),
                    d.iter().copied().fold(0.0, f64::max)
                );
                distances.extend(d);
                views.push(CornerView {
                    name: view.name.clone(),
                    corners,
                });
            }
            None => missing.push(view.name.clone()),
        }
    }
    assert!(missing.is_empty(), "no board found in {missing:?}");
    let median = quantile(&mut distances, 0.5);
    let cal = calibrate_camera(
        &BOARD,
        &CornerSet {
            image_size: reference.image_size,
            views,
        },
        &CameraOptions::default(),
    )
    .unwrap();
    eprintln!("detector: median distance to OpenCV's corners {median:.4} px; calibration RMS {:.4} px, fx {:.3}", cal.rms_px, cal.model.fx);
    assert!(median <= 0.05, "median {median}");
    assert!(cal.rms_px <= 0.20, "RMS {}", cal.rms_px);
}

fn images(side: &str) -> Vec<std::path::PathBuf> {
    [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]
        .iter()
        .map(|i| {
            shared(&format!(
                "data/calibration/opencv-samples-stereo/{side}{i:02}.jpg"
            ))
        })
        .collect()
}

#[test]
fn stereo_from_the_13_image_pairs_has_the_reference_baseline() {
    use arch3d_engine::calib::detect::detect_in_files;
    use arch3d_engine::calib::stereo::calibrate_stereo;
    let (left, lm) = detect_in_files(&images("left"), &BOARD).unwrap();
    let (right, rm) = detect_in_files(&images("right"), &BOARD).unwrap();
    assert!(
        lm.is_empty() && rm.is_empty(),
        "boards missing in {lm:?} {rm:?}"
    );
    let cal = calibrate_stereo(&BOARD, &left, &right, &CameraOptions::default(), None).unwrap();
    let squares = cal.t_right_left.translation.vector.norm() / BOARD.square;
    eprintln!(
        "stereo from images: RMS {:.4} px, baseline {squares:.4} squares",
        cal.rms_px
    );
    assert!(
        (squares - 3.3273).abs() <= 0.002 * 3.3273,
        "baseline {squares}"
    );
    assert!(cal.rms_px <= 0.22, "RMS {}", cal.rms_px);
}

#[test]
fn a_board_size_that_matches_nothing_finds_no_board() {
    use arch3d_engine::calib::detect::detect_in_files;
    let other = Board {
        cols: 7,
        rows: 5,
        square: 25.0,
    };
    let (set, missing) = detect_in_files(&images("left")[..3], &other).unwrap();
    assert!(
        set.views.is_empty() && missing.len() == 3,
        "{} views found",
        set.views.len()
    );
    let err = calibrate_camera(&other, &set, &CameraOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 3"), "{err}");
}

#[test]
fn an_unreadable_image_is_named() {
    use arch3d_engine::calib::detect::detect_in_files;
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("left99.jpg");
    let bytes = std::fs::read(&images("left")[0]).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let err = detect_in_files(&[bad], &BOARD).unwrap_err().to_string();
    assert!(err.contains("left99.jpg") && err.contains("JPEG"), "{err}");
}
