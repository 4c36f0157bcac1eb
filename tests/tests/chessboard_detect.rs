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
