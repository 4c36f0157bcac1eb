//! kamino410's OpenCV Gray-code capture of a flat chessboard, made metric: its calibration was
//! made with Gray-code step 2 (one pattern pixel is 2 × 2 projector pixels; SOURCE.md), which the
//! repo's manifest declares (`"step": 2`), so the decoded coordinates are those of the
//! calibration. Columns and rows decoded, the two-view point triangulated, then inside the
//! chessboard's corner hull: the squares measured at the detected corners against the board's
//! 75 units, and the plane and quadric residuals against those of an OpenCV-rule integer decode
//! triangulated by OpenCV with the same calibration — 3.19 and 2.80 units, figures of SOURCE.md
//! that `scripts/check_kamino410.sh` recomputes (and reproduces: 3.190, 2.802). A smooth bend
//! of the board (principal curvature about −1.2e-4 per unit) remains in every decode; the
//! quadric residual is the decoder's own noise.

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
fn the_chessboard_is_metric_and_flatter_than_integer_decoding() {
    let manifest =
        CaptureManifest::load(&manifest("kamino410_capture0.capture.json"), &shared_root())
            .expect("manifest");
    let rig = load_rig(
        &shared("data/structured-light/kamino410-procam-capture0/calibration_result.xml"),
        SizeOverrides {
            camera: None,
            projector: Some(manifest.projector_size),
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
    let corner_pixels: Vec<(f64, f64)> = corners.iter().map(|p| (p.x, p.y)).collect();
    assert_eq!(corner_pixels.len(), 63, "the 9x7 inner corners");
    let hull = convex_hull(corner_pixels.clone());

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
    let (square, spread, edges) = squares_at_corners(&points, &corner_pixels, &rig);
    eprintln!(
        "kamino410: {} points inside the corner hull, plane RMS {rms:.3} units (integer decode 3.19), \
         quadric RMS {quadric:.3} units (integer decode 2.80), squares {square:.2} ± {spread:.2} units \
         over {edges} edges, median depth {:.0}",
        board.len(),
        quantile(&mut depth, 0.5),
    );
    assert!(board.len() >= 100_000, "{} points", board.len());
    // The goals against the integer decode of the same frames and calibration.
    assert!(rms <= 0.7 * INTEGER_PLANE_RMS, "plane RMS {rms}");
    assert!(
        quadric <= 0.4 * INTEGER_QUADRIC_RMS,
        "quadric RMS {quadric}"
    );
    assert!(edges >= 100, "{edges} of 110 edges measured");
    assert!(
        (square / 75.0 - 1.0).abs() <= 0.01,
        "squares {square} units"
    );
}

/// Plane-fit RMS inside the corner hull of the OpenCV-rule integer decode (SOURCE.md).
const INTEGER_PLANE_RMS: f64 = 3.19;
/// Quadric-fit RMS of the same (SOURCE.md).
const INTEGER_QUADRIC_RMS: f64 = 2.80;

/// The mean, spread and count of the distances between neighbouring corners of the 9 × 7 board,
/// each corner the point where its camera ray meets the plane fitted to the cloud's points
/// within 8 pixels of it (as `scripts/kamino410_metric.py` measures them).
fn squares_at_corners(
    points: &[arch3d_engine::ply::CloudPoint],
    corners: &[(f64, f64)],
    rig: &arch3d_engine::rig::Rig,
) -> (f64, f64, usize) {
    let cam = &rig.cameras[0].model;
    let at: Vec<Option<Vector3<f64>>> = corners
        .iter()
        .map(|&(u, v)| {
            let near: Vec<Vector3<f64>> = points
                .iter()
                .filter(|p| (f64::from(p.u) - u).abs() <= 8.5 && (f64::from(p.v) - v).abs() <= 8.5)
                .map(|p| Vector3::new(p.position[0], p.position[1], p.position[2]).cast())
                .collect();
            if near.len() < 20 {
                return None;
            }
            let centre = near.iter().sum::<Vector3<f64>>() / near.len() as f64;
            let (normal, _) = plane_fit(&near);
            let n = cam.undistort_pixel(nalgebra::Point2::new(u, v));
            let ray = Vector3::new(n.x, n.y, 1.0);
            Some(ray * (centre.dot(&normal) / ray.dot(&normal)))
        })
        .collect();
    let mut d = Vec::new();
    for r in 0..7 {
        for c in 0..9 {
            let k = r * 9 + c;
            for n in [(c + 1 < 9).then_some(k + 1), (r + 1 < 7).then_some(k + 9)] {
                if let (Some(n), Some(a)) = (n, at[k]) {
                    if let Some(b) = at[n] {
                        d.push((a - b).norm());
                    }
                }
            }
        }
    }
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len().max(1) as f64;
    (mean, var.sqrt(), d.len())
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
