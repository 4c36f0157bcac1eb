//! Projector calibration the Moreno–Taubin way on Gray-code captures rendered for a known
//! camera, projector and board poses, and on kamino410's real capture.

use arch3d_engine::calib::projector::{
    calibrate_projector, local_homography_corners, DecodedPose, Dropped, ProjectorCalibration,
};
use arch3d_engine::calib::{Board, CameraOptions, CornerSet, CornerView};
use arch3d_engine::camera::PinholeModel;
use arch3d_engine::capture::FrameStack;
use arch3d_engine::image::Pixels;
use arch3d_engine::kernels::decode::{decode_cpu, AxisDecode};
use arch3d_engine::patterns::{Axes, Codec, DecodeParams};
use arch3d_tests::Lcg;
use nalgebra::{Isometry3, Point2, Point3, Vector3};

const BOARD: Board = Board {
    cols: 9,
    rows: 6,
    square: 20.0,
};
const SIZE: (u32, u32) = (800, 600);

fn camera() -> PinholeModel {
    PinholeModel {
        width: SIZE.0,
        height: SIZE.1,
        fx: 900.0,
        fy: 902.0,
        cx: 401.5,
        cy: 297.0,
        dist: [-0.05, 0.02, 0.0, 0.0, 0.0],
    }
}

fn projector() -> PinholeModel {
    PinholeModel {
        width: SIZE.0,
        height: SIZE.1,
        fx: 1100.0,
        fy: 1098.0,
        cx: 402.0,
        cy: 305.0,
        dist: [-0.03, 0.0, 0.0, 0.0, 0.0],
    }
}

/// `T_proj_cam`: the projector 90 mm to the camera's right, turned 12° towards it.
fn t_proj_cam() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(90.0, 5.0, 0.0),
        Vector3::new(0.01, -12f64.to_radians(), 0.0),
    )
    .inverse()
}

fn poses() -> Vec<Isometry3<f64>> {
    (0..5)
        .map(|i| {
            let a = i as f64;
            Isometry3::new(
                Vector3::new(-75.0 + 4.0 * a, -40.0 + 3.0 * a, 340.0 + 12.0 * a),
                Vector3::new(
                    0.35 * (a * 1.1).sin(),
                    0.4 * (a * 0.7 + 0.5).cos(),
                    0.1 * a - 0.2,
                ),
            )
        })
        .collect()
}

/// The Gray-code frames the camera sees of white paper on the board plane at `pose`
/// (`T_cam_board`), 16-bit, with `noise` levels of Gaussian noise. Each camera pixel integrates
/// the pattern over its area (3×3 samples, the projector coordinates interpolated between the
/// pixel's corners), as a real sensor does; point sampling would alias the 1-pixel stripes.
fn render(codec: &Codec, pose: &Isometry3<f64>, noise: f64, seed: u64) -> FrameStack {
    let (cam, proj, tpc) = (camera(), projector(), t_proj_cam());
    let n = codec.frame_count(SIZE.0, SIZE.1);
    let frames: Vec<_> = (0..n)
        .map(|i| codec.frame(i, SIZE.0, SIZE.1).unwrap())
        .collect();
    let normal = pose.rotation * Vector3::z();
    let origin = pose.translation.vector;
    // Projector coordinates of every pixel corner (u ± 0.5, v ± 0.5).
    let (cw, ch) = (SIZE.0 as usize + 1, SIZE.1 as usize + 1);
    let corners: Vec<Option<Point2<f64>>> = (0..cw * ch)
        .map(|k| {
            let (x, y) = ((k % cw) as f64 - 0.5, (k / cw) as f64 - 0.5);
            let ray = cam.undistort_pixel(Point2::new(x, y));
            let d = Vector3::new(ray.x, ray.y, 1.0);
            let t = normal.dot(&origin) / normal.dot(&d);
            proj.project(&(tpc * Point3::from(d * t)))
        })
        .collect();
    let mut rng = Lcg(seed);
    let pixels = (SIZE.0 * SIZE.1) as usize;
    let mut samples = vec![0u16; pixels * n as usize];
    for v in 0..SIZE.1 as usize {
        for u in 0..SIZE.0 as usize {
            let quad = [
                corners[v * cw + u],
                corners[v * cw + u + 1],
                corners[(v + 1) * cw + u],
                corners[(v + 1) * cw + u + 1],
            ];
            let sub: Option<Vec<Point2<f64>>> =
                quad.iter().copied().collect::<Option<Vec<_>>>().map(|q| {
                    let mut pts = Vec::with_capacity(9);
                    for sy in [1.0 / 6.0, 0.5, 5.0 / 6.0] {
                        for sx in [1.0 / 6.0, 0.5, 5.0 / 6.0] {
                            let top = q[0].coords * (1.0 - sx) + q[1].coords * sx;
                            let bottom = q[2].coords * (1.0 - sx) + q[3].coords * sx;
                            pts.push(Point2::from(top * (1.0 - sy) + bottom * sy));
                        }
                    }
                    pts
                });
            for (f, frame) in frames.iter().enumerate() {
                // The projector lights only what its image covers.
                let lit = |p: &Point2<f64>| {
                    p.x > -0.5
                        && p.y > -0.5
                        && p.x < f64::from(SIZE.0) - 0.5
                        && p.y < f64::from(SIZE.1) - 0.5
                };
                let light = sub.as_ref().map_or(0.0, |pts| {
                    pts.iter()
                        .map(|p| {
                            if lit(p) {
                                frame.intensity(p.x, p.y)
                            } else {
                                0.0
                            }
                        })
                        .sum::<f64>()
                        / 9.0
                });
                let level = 15.0 + 200.0 * light + noise * rng.gauss();
                samples[f * pixels + v * SIZE.0 as usize + u] =
                    (level / 255.0 * 65535.0).clamp(0.0, 65535.0).round() as u16;
            }
        }
    }
    FrameStack {
        width: SIZE.0,
        height: SIZE.1,
        frames: n,
        bit_depth: 16,
        samples: Pixels::U16(samples),
    }
}

fn decode(stack: &FrameStack, codec: &Codec) -> Vec<AxisDecode> {
    let plans: Vec<_> = codec
        .plans(SIZE.0, SIZE.1, &DecodeParams::default())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    decode_cpu(&stack.view(), &plans, 2).unwrap()
}

/// Renders and decodes every pose, then blanks the decoding (quality 0) over a 31-pixel square
/// around each `(pose, corner)` of `blank`, as a specular highlight or a shadow would; returns
/// the camera corners, the decodings and the notices the calibration gave.
fn calibrate_blanked(
    noise: f64,
    blank: &[(usize, usize)],
) -> (arch3d_engine::Result<ProjectorCalibration>, Vec<Dropped>) {
    let codec = Codec::GrayInverse {
        axes: Axes::Both,
        step: 1,
    };
    let cam = camera();
    let mut views = Vec::new();
    let mut decoded = Vec::new();
    for (i, pose) in poses().iter().enumerate() {
        let corners: Vec<Point2<f64>> = (0..BOARD.corner_count())
            .map(|k| cam.project(&(pose * BOARD.point(k))).unwrap())
            .collect();
        let mut d = decode(&render(&codec, pose, noise, 3 + i as u64), &codec);
        for &(_, k) in blank.iter().filter(|(p, _)| *p == i) {
            let (cx, cy) = (corners[k].x.round() as i64, corners[k].y.round() as i64);
            for y in cy - 15..=cy + 15 {
                for x in cx - 15..=cx + 15 {
                    if x < 0 || y < 0 || x >= i64::from(SIZE.0) || y >= i64::from(SIZE.1) {
                        continue;
                    }
                    let idx = (y * i64::from(SIZE.0) + x) as usize;
                    for axis in d.iter_mut() {
                        axis.quality[idx] = 0.0;
                    }
                }
            }
        }
        views.push(CornerView {
            name: format!("pose{i}"),
            corners,
        });
        decoded.push(d);
    }
    let poses: Vec<DecodedPose> = decoded
        .iter()
        .map(|d| DecodedPose {
            width: SIZE.0 as usize,
            column: &d[0],
            row: &d[1],
        })
        .collect();
    let set = CornerSet {
        image_size: SIZE,
        views,
    };
    let mut notices = Vec::new();
    let cal = calibrate_projector(
        &BOARD,
        &set,
        &poses,
        SIZE,
        7,
        &CameraOptions::default(),
        &mut |d| notices.push(d.clone()),
    );
    (cal, notices)
}

/// The calibrated projector, its corners' RMS distance from the true projector corners and the
/// pair's RMS.
fn accuracy(cal: &ProjectorCalibration) -> (PinholeModel, f64, f64) {
    let truth = projector();
    let mut sq = 0.0;
    let mut n = 0.0;
    for view in &cal.projector_corners.views {
        let i: usize = view.name["pose".len()..].parse().unwrap();
        let pose = crate::poses()[i];
        // The corners kept are the board's minus those dropped from this pose, in order.
        let dropped: Vec<usize> = cal
            .dropped
            .iter()
            .filter_map(|d| match d {
                Dropped::Corners { view: v, corners } if *v == view.name => Some(corners.clone()),
                _ => None,
            })
            .flatten()
            .collect();
        let kept = (0..BOARD.corner_count()).filter(|k| !dropped.contains(k));
        for (c, k) in view.corners.iter().zip(kept) {
            let t = truth
                .project(&(t_proj_cam() * (pose * BOARD.point(k))))
                .unwrap();
            sq += (c - t).norm_squared();
            n += 1.0;
        }
    }
    (cal.pair.right.clone(), (sq / n).sqrt(), cal.pair.rms_px)
}

fn calibrate(noise: f64) -> (PinholeModel, f64, f64) {
    let (cal, notices) = calibrate_blanked(noise, &[]);
    assert!(notices.is_empty(), "dropped {notices:?}");
    let cal = cal.unwrap();
    assert_eq!(cal.poses_used, 5);
    accuracy(&cal)
}

/// A corner whose window does not decode costs that corner, not its pose (issue 18): the fit
/// keeps all five poses, says which corners it left out, and is as accurate as without the
/// loss.
#[test]
fn moreno_taubin_drops_the_corner_not_the_pose() {
    let (cal, notices) = calibrate_blanked(0.0, &[(1, 0), (3, 20), (3, 21)]);
    let cal = cal.expect("calibration");
    assert_eq!(cal.poses_used, 5, "{notices:?}");
    assert_eq!(
        notices,
        vec![
            Dropped::Corners {
                view: "pose1".into(),
                corners: vec![0]
            },
            Dropped::Corners {
                view: "pose3".into(),
                corners: vec![20, 21]
            },
        ]
    );
    let (p, corner_rms, _) = accuracy(&cal);
    let t = projector();
    for (a, b) in [(p.fx, t.fx), (p.fy, t.fy), (p.cx, t.cx), (p.cy, t.cy)] {
        assert!((a - b).abs() <= 1e-3 * b.abs(), "{a} vs {b}");
    }
    assert!(corner_rms <= 0.05, "{corner_rms}");
}

/// When too few corners are left the calibration fails, but each dropped corner and pose has
/// been told before the failure.
#[test]
fn moreno_taubin_says_what_it_dropped_before_failing() {
    // Poses 0, 1 and 2 keep 4 corners each (fewer than MIN_POSE_CORNERS): two poses are left.
    let blank: Vec<(usize, usize)> = (0..3)
        .flat_map(|p| (4..BOARD.corner_count()).map(move |k| (p, k)))
        .collect();
    let (cal, notices) = calibrate_blanked(0.0, &blank);
    let err = cal.err().expect("two poses cannot calibrate").to_string();
    assert!(err.contains("2 views"), "{err}");
    let poses_dropped: Vec<&Dropped> = notices
        .iter()
        .filter(|d| matches!(d, Dropped::Pose { .. }))
        .collect();
    assert_eq!(poses_dropped.len(), 3, "{notices:?}");
    assert!(poses_dropped
        .iter()
        .all(|d| matches!(d, Dropped::Pose { mapped: 4, .. })));
}

#[test]
fn moreno_taubin_recovers_the_projector_without_noise() {
    let (p, corner_rms, pair_rms) = calibrate(0.0);
    let t = projector();
    eprintln!(
        "Moreno–Taubin, no noise: projector fx {:.3} fy {:.3} cx {:.3} cy {:.3} (truth {} {} {} {}); corners {corner_rms:.4} px from the truth; pair RMS {pair_rms:.4} px",
        p.fx, p.fy, p.cx, p.cy, t.fx, t.fy, t.cx, t.cy
    );
    for (a, b) in [(p.fx, t.fx), (p.fy, t.fy), (p.cx, t.cx), (p.cy, t.cy)] {
        assert!((a - b).abs() <= 1e-3 * b.abs(), "{a} vs {b}");
    }
    assert!(
        corner_rms <= 0.05,
        "projector corners {corner_rms} px from the truth"
    );
}

#[test]
fn moreno_taubin_error_with_noise_is_as_stated() {
    let (p, corner_rms, _) = calibrate(8.0);
    let t = projector();
    let rel = (p.fx - t.fx).abs() / t.fx;
    eprintln!(
        "Moreno–Taubin, σ = 8 levels: fx off by {:.3} %, corners {corner_rms:.4} px from the truth",
        100.0 * rel
    );
    assert!(
        rel <= 5e-3 && corner_rms <= 0.1,
        "fx {} corners {corner_rms}",
        p.fx
    );
}

#[test]
fn kamino410_moreno_taubin_corners_fit_its_projector() {
    use arch3d_engine::calib::camera::board_pose;
    use arch3d_engine::calib::detect::find_chessboard;
    use arch3d_engine::calib::detect::Gray;
    use arch3d_engine::capture::CaptureManifest;
    use arch3d_engine::kernels::Compute;
    use arch3d_engine::opencv::SizeOverrides;
    use arch3d_engine::reconstruct::load_rig;
    use arch3d_tests::{manifest, shared, shared_root};
    // kamino410's board: 9x7 inner corners of 75 units, the calibration's length unit
    // (its README's `calibrate.py 768 1024 9 7 75 ...`).
    let board = Board {
        cols: 9,
        rows: 7,
        square: 75.0,
    };
    let m = CaptureManifest::load(&manifest("kamino410_capture0.capture.json"), &shared_root())
        .unwrap();
    let stack = FrameStack::load(&m.cameras[0].files, 8, 2).unwrap();
    let white = arch3d_engine::image::read_image(&m.cameras[0].files[40]).unwrap();
    let Pixels::U8(px) = &white.pixels else {
        panic!("8-bit")
    };
    let corners = find_chessboard(
        &Gray {
            width: 1280,
            height: 1024,
            pixels: px,
        },
        &board,
    )
    .expect("board in graycode_40");
    let (pw, ph) = m.projector_size;
    let plans: Vec<_> = m
        .codec
        .plans(pw, ph, &m.decode)
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let d = arch3d_engine::kernels::decode::decode(&Compute::cpu(), &stack.view(), &plans).unwrap();
    // kamino410's own window: half size ceil(width / 180).
    let mapped: Vec<Point2<f64>> = local_homography_corners(
        &corners,
        &DecodedPose {
            width: 1280,
            column: &d[0],
            row: &d[1],
        },
        8,
    )
    .into_iter()
    .collect::<Option<Vec<_>>>()
    .expect("every corner's window decodes");
    let rig = load_rig(
        &shared("data/structured-light/kamino410-procam-capture0/calibration_result.xml"),
        SizeOverrides {
            camera: None,
            projector: Some(m.projector_size),
        },
    )
    .unwrap();
    let proj = rig.projector.as_ref().unwrap().model;
    let (_, rms) = board_pose(&proj, &board, &mapped).unwrap();
    // Through the file's full chain (camera pose, then its roration/translation): with the
    // manifest's Gray-code step the decoded corners are the calibration's projector pixels
    // (read as they are, without the step, they land 643 px off; SOURCE.md).
    let (cam_pose, cam_rms) = board_pose(&rig.cameras[0].model, &board, &corners).unwrap();
    let chain: Vec<f64> = (0..board.corner_count())
        .filter_map(|k| {
            proj.project(&(rig.t_proj_cam(0).unwrap() * (cam_pose * board.point(k))))
                .map(|p| (p - mapped[k]).norm_squared())
        })
        .collect();
    eprintln!(
        "kamino410: Moreno–Taubin corners fit the file's projector at {rms:.3} px RMS (camera corners {cam_rms:.3} px); \
         through the file's camera–projector transform {} of {} corners land in front of the projector, {:.0} px RMS",
        chain.len(),
        board.corner_count(),
        (chain.iter().sum::<f64>() / chain.len().max(1) as f64).sqrt()
    );
    assert!(rms <= 1.0, "RMS {rms}");
    let chain_rms = (chain.iter().sum::<f64>() / chain.len().max(1) as f64).sqrt();
    // SOURCE.md measures 2.6 px with OpenCV's corners and poses; the board pose from 63
    // corners and the calibration's own 0.86 px RMS allow a few pixels, not hundreds.
    assert_eq!(chain.len(), board.corner_count());
    assert!(chain_rms <= 4.0, "chain RMS {chain_rms} px");
}

/// One 8-bit camera image of the plane at `pose`, each pixel the mean of 6×6 samples of
/// `shade(board-frame point, projector pixel)` (the projector pixel is `None` outside its
/// image): the sensor's integration over the pixel, so that corners come out unaliased. The
/// sample rays are interpolated between the exact rays of the pixel's corners.
fn render_plane(
    pose: &Isometry3<f64>,
    shade: &dyn Fn(Point3<f64>, Option<Point2<f64>>) -> f64,
) -> Vec<u8> {
    const S: usize = 6;
    let (cam, proj, tpc) = (camera(), projector(), t_proj_cam());
    let normal = pose.rotation * Vector3::z();
    let d = normal.dot(&pose.translation.vector);
    let inv = pose.inverse();
    let cw = SIZE.0 as usize + 1;
    let rays: Vec<Vector3<f64>> = (0..cw * (SIZE.1 as usize + 1))
        .map(|k| {
            let n = cam.undistort_pixel(Point2::new((k % cw) as f64 - 0.5, (k / cw) as f64 - 0.5));
            Vector3::new(n.x, n.y, 1.0)
        })
        .collect();
    let mut out = vec![0u8; (SIZE.0 * SIZE.1) as usize];
    for v in 0..SIZE.1 as usize {
        for u in 0..SIZE.0 as usize {
            let (r00, r01, r10, r11) = (
                rays[v * cw + u],
                rays[v * cw + u + 1],
                rays[(v + 1) * cw + u],
                rays[(v + 1) * cw + u + 1],
            );
            let mut acc = 0.0;
            for sy in 0..S {
                for sx in 0..S {
                    let (fx, fy) = ((sx as f64 + 0.5) / S as f64, (sy as f64 + 0.5) / S as f64);
                    let ray = (r00 * (1.0 - fx) + r01 * fx) * (1.0 - fy)
                        + (r10 * (1.0 - fx) + r11 * fx) * fy;
                    let x = Point3::from(ray * (d / normal.dot(&ray)));
                    let q = proj.project(&(tpc * x)).filter(|q| {
                        q.x > -0.5
                            && q.y > -0.5
                            && q.x < f64::from(SIZE.0) - 0.5
                            && q.y < f64::from(SIZE.1) - 0.5
                    });
                    acc += shade(inv * x, q);
                }
            }
            out[v * SIZE.0 as usize + u] = (15.0 + 200.0 * acc / (S * S) as f64).round() as u8;
        }
    }
    out
}

#[test]
fn arch3d_way_recovers_the_projector() {
    use arch3d_engine::calib::detect::{find_chessboard, Gray};
    use arch3d_engine::calib::projector::{Arch3dView, ProjectedBoard};
    let pattern = ProjectedBoard {
        cols: 11,
        rows: 7,
        square_px: 55.0,
        origin_px: Point2::new(125.0, 135.0),
    };
    let printed = |b: Point3<f64>, _: Option<Point2<f64>>| {
        let (i, j) = ((b.x / BOARD.square).floor(), (b.y / BOARD.square).floor());
        let inside = i >= -1.0
            && j >= -1.0
            && i <= f64::from(BOARD.cols) - 1.0
            && j <= f64::from(BOARD.rows) - 1.0;
        if inside && (i + j).rem_euclid(2.0) == 0.0 {
            0.0
        } else {
            1.0
        }
    };
    let projected =
        |_: Point3<f64>, q: Option<Point2<f64>>| q.map_or(0.0, |q| pattern.intensity(q.x, q.y));
    let images: Vec<(Vec<u8>, Vec<u8>)> = poses()
        .iter()
        .map(|pose| (render_plane(pose, &printed), render_plane(pose, &projected)))
        .collect();
    let detect = |px: &[u8], board: &Board| {
        find_chessboard(
            &Gray {
                width: SIZE.0 as usize,
                height: SIZE.1 as usize,
                pixels: px,
            },
            board,
        )
    };
    let noisy = |px: &[u8], sigma: f64, seed: u64| {
        let mut rng = Lcg(seed);
        px.iter()
            .map(|&v| {
                (f64::from(v) + sigma * rng.gauss())
                    .round()
                    .clamp(0.0, 255.0) as u8
            })
            .collect::<Vec<u8>>()
    };
    for sigma in [0.0, 2.0] {
        let views: Vec<Arch3dView> = images
            .iter()
            .enumerate()
            .map(|(i, (a, b))| Arch3dView {
                printed: detect(&noisy(a, sigma, 2 * i as u64), &BOARD).expect("printed board"),
                projected: detect(&noisy(b, sigma, 2 * i as u64 + 1), &pattern.board())
                    .expect("projected board"),
            })
            .collect();
        let (p, t, reproj, fit) = arch3d_calibrate(&pattern, &views);
        eprintln!(
            "Arch3D way, σ = {sigma} levels: projector fx {:.3} fy {:.3} cx {:.3} cy {:.3} (truth {} {} {} {}); true points reproject {reproj:.4} px; fit RMS {fit:.4} px",
            p.fx, p.fy, p.cx, p.cy, t.fx, t.fy, t.cx, t.cy
        );
        // Without noise, the bounds; with 2 levels of image noise, twice them.
        let (rel, px) = if sigma == 0.0 {
            (1e-3, 0.05)
        } else {
            (2e-3, 0.1)
        };
        for (a, b) in [(p.fx, t.fx), (p.fy, t.fy), (p.cx, t.cx), (p.cy, t.cy)] {
            assert!((a - b).abs() <= rel * b.abs(), "σ {sigma}: {a} vs {b}");
        }
        assert!(reproj <= px, "σ {sigma}: reprojection {reproj} px");
    }
}

/// Calibrates the projector from Arch3D views: (estimate, truth, RMS reprojection of the true
/// plane points of the projected corners through the estimate, fit RMS).
fn arch3d_calibrate(
    pattern: &arch3d_engine::calib::projector::ProjectedBoard,
    views: &[arch3d_engine::calib::projector::Arch3dView],
) -> (PinholeModel, PinholeModel, f64, f64) {
    use arch3d_engine::calib::projector::calibrate_projector_arch3d;
    let cal = calibrate_projector_arch3d(
        &camera(),
        &BOARD,
        pattern,
        views,
        SIZE,
        &CameraOptions::default(),
    )
    .expect("calibration");
    let (p, t) = (cal.projector.model, projector());
    let (tcp, tpc_est) = (t_proj_cam().inverse(), cal.t_proj_cam);
    let mut sq = 0.0;
    let mut n = 0.0;
    for pose in poses() {
        let normal = pose.rotation * Vector3::z();
        let d = normal.dot(&pose.translation.vector);
        for k in 0..pattern.corner_count() {
            let c = pattern.corner(k);
            let r = t.undistort_pixel(c);
            let dir = tcp.rotation * Vector3::new(r.x, r.y, 1.0);
            let o = tcp.translation.vector;
            let x = Point3::from(o + dir * ((d - normal.dot(&o)) / normal.dot(&dir)));
            sq += (p.project(&(tpc_est * x)).expect("in front") - c).norm_squared();
            n += 1.0;
        }
    }
    (p, t, (sq / n).sqrt(), cal.rms_px)
}
