//! Robot–world hand–eye calibration on Tabb's dataset 1, against Tabb's own solution, and on
//! synthetic poses.

use arch3d_engine::calib::handeye::{calibrate, closed_form, read_camera_poses, read_robot_poses};
use arch3d_engine::calib::Board;
use arch3d_tests::{shared, Lcg};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// Tabb's board: 8x6 inner corners, 28.5 mm squares (SOURCE.md); her camera images are 640x480.
const BOARD: Board = Board {
    cols: 8,
    rows: 6,
    square: 28.5,
};

fn tabb_solution() -> (Isometry3<f64>, Isometry3<f64>) {
    let text = std::fs::read_to_string(shared(
        "data/calibration/tabb-rwhec-ds1/rwhe_AA_RPI_transformations.txt",
    ))
    .unwrap();
    let nums: Vec<f64> = text
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    // "X" then 16 numbers, "Z 0" (the 0 parses) then 16 numbers.
    let x = &nums[0..16];
    let z = &nums[17..33];
    let iso = |v: &[f64]| {
        let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
        arch3d_engine::rig::isometry_from(r, Vector3::new(v[3], v[7], v[11])).unwrap()
    };
    (iso(x), iso(z))
}

fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.rotation.inverse() * b.rotation).angle().to_degrees(),
        (a.translation.vector - b.translation.vector).norm(),
    )
}

#[test]
fn tabb_dataset_1_matches_her_solution() {
    let b = read_robot_poses(&shared("data/calibration/tabb-rwhec-ds1/robot_cali.txt")).unwrap();
    let (a, model) = read_camera_poses(
        &shared("data/calibration/tabb-rwhec-ds1/cali.txt"),
        (640, 480),
    )
    .unwrap();
    assert_eq!((a.len(), b.len()), (88, 88));
    let sol = calibrate(&a, &b, &model, &BOARD).unwrap();
    let (tx, tz) = tabb_solution();
    let (dx_deg, dx_mm) = difference(&sol.x, &tx);
    let (dz_deg, dz_mm) = difference(&sol.z, &tz);
    eprintln!("Tabb ds1: RMS {:.3} px; X {dx_deg:.3}° {dx_mm:.2} mm, Z {dz_deg:.3}° {dz_mm:.2} mm from Tabb's solution", sol.rms_px);
    assert!(
        dx_deg <= 0.3 && dz_deg <= 0.3,
        "rotations {dx_deg}°, {dz_deg}°"
    );
    assert!(
        dx_mm <= 35.0 && dz_mm <= 35.0,
        "translations {dx_mm} mm, {dz_mm} mm"
    );
}

fn random_pose(rng: &mut Lcg, spread_mm: f64) -> Isometry3<f64> {
    let axis = Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * 0.5;
    Isometry3::from_parts(
        Translation3::new(
            rng.gauss() * spread_mm,
            rng.gauss() * spread_mm,
            rng.gauss() * spread_mm,
        ),
        UnitQuaternion::from_scaled_axis(axis),
    )
}

/// Pose pairs from a true X and Z: B_i random, A_i = Z B_i X⁻¹ with the board in front of the
/// camera.
fn synthetic(
    n: usize,
    noise_deg: f64,
    noise_mm: f64,
) -> (
    Vec<Isometry3<f64>>,
    Vec<Isometry3<f64>>,
    Isometry3<f64>,
    Isometry3<f64>,
) {
    let mut rng = Lcg(11);
    let x = Isometry3::new(
        Vector3::new(-380.0, 45.0, -2200.0),
        Vector3::new(0.1, 1.5, -0.05),
    );
    let z = Isometry3::new(
        Vector3::new(9.0, 30.0, -3.0),
        Vector3::new(-0.013, 0.002, 0.073),
    );
    let (mut a, mut b) = (Vec::new(), Vec::new());
    while a.len() < n {
        let bi = random_pose(&mut rng, 300.0);
        let ai = z * bi * x.inverse();
        // Keep stations whose camera sees the whole board.
        let cam = arch3d_engine::camera::PinholeModel {
            width: 640,
            height: 480,
            fx: 1080.0,
            fy: 1080.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.0; 5],
        };
        let sees = (0..BOARD.corner_count()).all(|k| {
            cam.project(&(ai * BOARD.point(k)))
                .is_some_and(|p| p.x > 0.0 && p.y > 0.0 && p.x < 639.0 && p.y < 479.0)
        });
        if !sees {
            continue;
        }
        let jitter = Isometry3::from_parts(
            Translation3::new(
                noise_mm * rng.gauss(),
                noise_mm * rng.gauss(),
                noise_mm * rng.gauss(),
            ),
            UnitQuaternion::from_scaled_axis(
                Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * noise_deg.to_radians(),
            ),
        );
        a.push(jitter * ai);
        b.push(bi);
    }
    (a, b, x, z)
}

#[test]
fn closed_form_and_refinement_are_exact_on_noise_free_poses() {
    let (a, b, x, z) = synthetic(12, 0.0, 0.0);
    let (xs, zs) = closed_form(&a, &b).unwrap();
    let (dx, tx) = difference(&xs, &x);
    let (dz, tz) = difference(&zs, &z);
    assert!(
        dx < 1e-9 && dz < 1e-9 && tx < 1e-6 && tz < 1e-6,
        "{dx} {tx} {dz} {tz}"
    );
    let model = arch3d_engine::camera::PinholeModel {
        width: 640,
        height: 480,
        fx: 1080.0,
        fy: 1080.0,
        cx: 320.0,
        cy: 240.0,
        dist: [0.0; 5],
    };
    let sol = calibrate(&a, &b, &model, &BOARD).unwrap();
    assert!(sol.rms_px < 1e-9, "RMS {}", sol.rms_px);
    assert!(difference(&sol.x, &x).1 < 1e-6 && difference(&sol.z, &z).1 < 1e-6);
}

#[test]
fn too_few_stations_are_refused() {
    let (a, b, _, _) = synthetic(2, 0.0, 0.0);
    let err = closed_form(&a, &b).unwrap_err().to_string();
    assert!(err.contains("at least 3"), "{err}");
}

#[test]
fn noisy_poses_give_a_stated_error() {
    // 0.1° and 1 mm of noise on each camera pose of 30 stations (boards 1–2 m away): measured
    // X 0.28° / 10.0 mm and Z 0.19° / 7.5 mm off; asserted within 0.5° and 20 mm.
    let (a, b, x, z) = synthetic(30, 0.1, 1.0);
    let model = arch3d_engine::camera::PinholeModel {
        width: 640,
        height: 480,
        fx: 1080.0,
        fy: 1080.0,
        cx: 320.0,
        cy: 240.0,
        dist: [0.0; 5],
    };
    let sol = calibrate(&a, &b, &model, &BOARD).unwrap();
    let (dx, tx) = difference(&sol.x, &x);
    let (dz, tz) = difference(&sol.z, &z);
    eprintln!(
        "synthetic hand–eye, 0.1° / 1 mm noise: X {dx:.3}° {tx:.2} mm, Z {dz:.3}° {tz:.2} mm"
    );
    assert!(
        dx < 0.5 && dz < 0.5 && tx < 20.0 && tz < 20.0,
        "{dx} {tx} {dz} {tz}"
    );
}
