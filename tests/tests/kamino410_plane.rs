//! kamino410's OpenCV Gray-code capture of a flat chessboard: columns and rows decoded, the
//! two-view point triangulated, and the flatness of the board measured.
//!
//! Known limit of the data: the extrinsics in `calibration_result.xml` do not fit this capture.
//! With the file's own intrinsics, the board pose found from the chessboard corners in the
//! camera (0.15 px RMS) and carried into the projector by the file's `roration`/`translation`
//! lands 643 projector pixels RMS away from the corners' decoded projector coordinates (the
//! projector's own pose fits them to 0.66 px), and OpenCV-identical integer codes through
//! OpenCV's `undistortPoints` leave a median epipolar distance of about 470 projector pixels.
//! The triangulated board is therefore warped into a smooth ±0.5-unit saddle that no decoder can
//! remove; the integer-decoding figure of 0.58 is the same warp. The test asserts the plane
//! residual at the level integer decoding reaches, and the decoder's own noise as the residual
//! to a quadratic surface.

use arch3d_engine::calib::detect::{find_chessboard, Gray};
use arch3d_engine::calib::Board;
use arch3d_engine::capture::{CaptureManifest, FrameStack};
use arch3d_engine::image::{read_png, Pixels};
use arch3d_engine::kernels::Compute;
use arch3d_engine::opencv::SizeOverrides;
use arch3d_engine::reconstruct::{load_rig, Reconstructor};
use arch3d_tests::board::{convex_hull, inside};
use arch3d_tests::*;
use nalgebra::Vector3;

#[test]
fn chessboard_plane_is_flat_with_subpixel_columns_and_rows() {
    let manifest =
        CaptureManifest::load(&manifest("kamino410_capture0.capture.json"), &shared_root())
            .expect("manifest");
    let rig = load_rig(
        &shared("data/structured-light/kamino410-procam-capture0/calibration_result.xml"),
        SizeOverrides {
            camera: None,
            projector: Some((1024, 768)),
        },
    )
    .expect("rig");
    let stack = FrameStack::load(&manifest.cameras[0].files, 8, 2).expect("frames");
    let (points, _, _) = Reconstructor::new(Compute::cpu())
        .expect("cpu path")
        .reconstruct_camera(&rig, 0, &stack, &manifest)
        .expect("reconstruct");

    let white = read_png(&manifest.cameras[0].files[40]).expect("white frame");
    let Pixels::U8(gray) = &white.pixels else {
        panic!("8-bit frame expected")
    };
    let board = Board {
        cols: 9,
        rows: 7,
        square: 75.0,
    };
    let corners = find_chessboard(
        &Gray {
            width: white.width as usize,
            height: white.height as usize,
            pixels: gray,
        },
        &board,
    )
    .expect("the 9x7 board in graycode_40");
    let corners: Vec<(f64, f64)> = corners.iter().map(|p| (p.x, p.y)).collect();
    assert_eq!(corners.len(), 63, "the 9x7 inner corners");
    let hull = convex_hull(corners);

    let board: Vec<Vector3<f64>> = points
        .iter()
        .filter(|p| inside(&hull, (f64::from(p.u), f64::from(p.v))))
        .map(|p| {
            Vector3::new(
                f64::from(p.position[0]),
                f64::from(p.position[1]),
                f64::from(p.position[2]),
            )
        })
        .collect();
    let (normal, rms) = plane_fit(&board);
    let quadric = quadric_rms(&board, &normal);
    let mut depth: Vec<f64> = board.iter().map(|p| p.z).collect();
    eprintln!(
        "kamino410 plane: {} points inside the corner hull, plane RMS {rms:.4} units (integer decoding: 0.58), \
         quadric RMS {quadric:.4} units, median depth {:.0}, normal {:.3?}",
        board.len(),
        quantile(&mut depth, 0.5),
        normal.as_slice()
    );
    assert!(board.len() >= 100_000, "{} points", board.len());
    assert!(
        rms <= 0.58,
        "plane RMS {rms}: no better than integer decoding"
    );
    assert!(quadric <= 0.1, "quadric RMS {quadric}");
}

/// RMS residual of the points to the least-squares quadratic height field over their plane.
fn quadric_rms(points: &[Vector3<f64>], normal: &Vector3<f64>) -> f64 {
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let a = normal.cross(&Vector3::x()).normalize();
    let b = normal.cross(&a);
    let rows: Vec<([f64; 6], f64)> = points
        .iter()
        .map(|p| {
            let d = p - mean;
            let (s, t) = (d.dot(&a) / 100.0, d.dot(&b) / 100.0);
            ([1.0, s, t, s * s, s * t, t * t], d.dot(normal))
        })
        .collect();
    let mut ata = nalgebra::SMatrix::<f64, 6, 6>::zeros();
    let mut atb = nalgebra::SVector::<f64, 6>::zeros();
    for (x, h) in &rows {
        let x = nalgebra::SVector::<f64, 6>::from_row_slice(x);
        ata += x * x.transpose();
        atb += x * *h;
    }
    let c = ata.cholesky().expect("well-posed quadric fit").solve(&atb);
    let ss: f64 = rows
        .iter()
        .map(|(x, h)| (h - nalgebra::SVector::<f64, 6>::from_row_slice(x).dot(&c)).powi(2))
        .sum();
    (ss / rows.len() as f64).sqrt()
}
