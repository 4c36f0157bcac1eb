//! `arch3d calibrate camera|stereo|handeye|projector|stage|laser|imu`.

mod handheld;
mod projector;
mod stage;

use std::path::{Path, PathBuf};

use arch3d_engine::opencv::{self};
use arch3d_engine::{formats, fsutil, Error, Result};
use clap::{Args, Subcommand, ValueEnum};

use crate::cmd::{board_arg, parse_size};

#[derive(Subcommand, Debug)]
pub(crate) enum CalibrateCommand {
    /// One camera from chessboard corners.
    Camera(CalibrateCameraArgs),
    /// Robot–world hand–eye, A_i X = Z B_i, from robot and camera poses (Tabb's text layout).
    Handeye(CalibrateHandEyeArgs),
    /// Two cameras and their relative pose from corners of the same board views.
    Stereo(CalibrateStereoArgs),
    /// Camera and projector from Gray-code captures of a chessboard in several poses
    /// (Moreno–Taubin local homographies).
    #[command(subcommand)]
    Projector(projector::ProjectorCommand),
    /// The slider stage (axes, mm per step, squareness, pitch, T_head_scanner) from views of
    /// the chessboard with identification marks at a grid of stage positions.
    Stage(stage::CalibrateStageArgs),
    /// The handheld scanner's laser plane (Eq. 1, Eq. 6's C_T_L) from the chessboard stations
    /// of a calibration session (arch3d-handheld-calib/1).
    Laser(handheld::CalibrateLaserArgs),
    /// The handheld scanner's attitude sensor from the same session: the magnetometer's hard
    /// and soft iron, and R_T_C by Eq. 5's rotation-only hand–eye.
    Imu(handheld::CalibrateImuArgs),
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum DistortionArg {
    None,
    K1,
    K1k2,
    K1k2p1p2,
    Full,
}

#[derive(Args, Debug)]
pub(crate) struct CalibrateCameraArgs {
    /// Chessboard images (PNG or JPEG); the board is detected in each.
    #[arg(long, num_args = 1.., required_unless_present = "corners", conflicts_with = "corners")]
    images: Vec<PathBuf>,
    /// Detected corners in the opencv-corners JSON layout, instead of images.
    #[arg(long)]
    corners: Option<PathBuf>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Distortion coefficients to estimate.
    #[arg(long, value_enum, default_value = "full")]
    distortion: DistortionArg,
    /// Hold the principal point at the image centre.
    #[arg(long)]
    fix_principal_point: bool,
    /// Hold fy/fx at this ratio.
    #[arg(long)]
    fix_aspect: Option<f64>,
    /// Huber loss on corner errors beyond this many pixels (robust to bad corners).
    #[arg(long)]
    huber: Option<f64>,
    /// Name of the camera in the rig.
    #[arg(long, default_value = "cam0")]
    camera: String,
    /// Output rig (arch3d-rig/1, camera only).
    #[arg(short, long)]
    output: PathBuf,
    /// Optional JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Also export the camera as OpenCV FileStorage YAML.
    #[arg(long)]
    opencv_yaml: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub(crate) struct CalibrateStereoArgs {
    /// Left camera's chessboard images; image i pairs with the right camera's image i.
    #[arg(long, num_args = 1.., required_unless_present = "left_corners", conflicts_with = "left_corners")]
    left: Vec<PathBuf>,
    /// Right camera's chessboard images.
    #[arg(long, num_args = 1.., required_unless_present = "right_corners", conflicts_with = "right_corners")]
    right: Vec<PathBuf>,
    /// Left camera's corners (opencv-corners JSON) instead of images.
    #[arg(long)]
    left_corners: Option<PathBuf>,
    /// Right camera's corners.
    #[arg(long)]
    right_corners: Option<PathBuf>,
    /// Inner corners of the board, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Hold both cameras' intrinsics at those of this two-camera rig.
    #[arg(long)]
    fix_intrinsics: Option<PathBuf>,
    /// Output rig (arch3d-rig/1: cam0 = left, cam1 = right).
    #[arg(short, long)]
    output: PathBuf,
}

#[derive(Args, Debug)]
pub(crate) struct CalibrateHandEyeArgs {
    /// Robot poses T_gripper_base: a count, then 4x4 row-major matrices.
    #[arg(long)]
    robot: PathBuf,
    /// Camera poses T_cam_world per image with the camera's K and distortion (Tabb's cali.txt).
    #[arg(long)]
    camera: PathBuf,
    /// Inner corners of the board the camera saw, COLSxROWS.
    #[arg(long, value_parser = parse_size)]
    board: (u32, u32),
    /// Square side in millimetres.
    #[arg(long)]
    square: f64,
    /// Camera image size WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_size)]
    image_size: (u32, u32),
    /// Output (arch3d-handeye/1 JSON).
    #[arg(short, long)]
    output: PathBuf,
}

fn calibrate_camera(a: CalibrateCameraArgs) -> Result<()> {
    use arch3d_engine::calib::{self, CameraOptions, DistortionModel};
    let board = board_arg(a.board, a.square)?;
    if let Some(h) = a.huber.filter(|h| !(*h > 0.0)) {
        return Err(Error::Usage(format!("--huber must be positive, found {h}")));
    }
    // All outputs or none: a bad --report or --opencv-yaml path must not leave the rig behind.
    fsutil::check_writable(
        std::iter::once(a.output.as_path())
            .chain(a.report.as_deref())
            .chain(a.opencv_yaml.as_deref()),
    )?;

    let set = corner_set(a.corners.as_deref(), &a.images, &board)?;
    let options = CameraOptions {
        distortion: match a.distortion {
            DistortionArg::None => DistortionModel::None,
            DistortionArg::K1 => DistortionModel::K1,
            DistortionArg::K1k2 => DistortionModel::K1K2,
            DistortionArg::K1k2p1p2 => DistortionModel::K1K2P1P2,
            DistortionArg::Full => DistortionModel::Full,
        },
        fix_principal_point: a.fix_principal_point,
        fix_aspect_ratio: a.fix_aspect,
        loss: a
            .huber
            .map_or(arch3d_engine::solve::Loss::Squared, |delta| {
                arch3d_engine::solve::Loss::Huber { delta }
            }),
    };
    let cal = calib::calibrate_camera(&board, &set, &options)?;
    let rig = arch3d_engine::rig::Rig {
        cameras: vec![arch3d_engine::rig::RigDevice {
            name: a.camera.clone(),
            model: cal.model,
            t_scanner_device: arch3d_engine::rig::Isometry::identity(),
        }],
        projector: None,
        length_unit: "mm".into(),
        handheld: None,
    };
    rig.save(&a.output)?;
    if let Some(r) = &a.report {
        formats::write(r, &cal.report(&board, &set))?;
    }
    if let Some(y) = &a.opencv_yaml {
        let text = opencv::camera_yaml(&cal.model, Some(cal.rms_px));
        fsutil::write_atomic(y, |w| w.write_all(text.as_bytes()))?;
    }
    let m = &cal.model;
    println!(
        "{}, RMS {:.6} px: fx {:.4} fy {:.4} cx {:.4} cy {:.4} dist {:?} -> {}",
        arch3d_engine::words::count(set.views.len(), "view"),
        cal.rms_px,
        m.fx,
        m.fy,
        m.cx,
        m.cy,
        m.dist,
        a.output.display()
    );
    Ok(())
}

fn calibrate_stereo(a: CalibrateStereoArgs) -> Result<()> {
    use arch3d_engine::calib::{stereo, CameraOptions};
    use arch3d_engine::rig::{Isometry, Rig, RigDevice};
    let board = board_arg(a.board, a.square)?;
    let (left, right) = stereo_corner_sets(&a, &board)?;
    let fixed = match &a.fix_intrinsics {
        None => None,
        Some(p) => {
            let rig = Rig::load(p)?;
            match rig.cameras.as_slice() {
                [l, r, ..] => Some((l.model, r.model)),
                _ => {
                    return Err(Error::invalid(
                        p,
                        "cameras",
                        "a stereo rig needs two cameras",
                    ))
                }
            }
        }
    };
    let cal = stereo::calibrate_stereo(&board, &left, &right, &CameraOptions::default(), fixed)?;
    let rig = Rig {
        cameras: vec![
            RigDevice {
                name: "cam0".into(),
                model: cal.left,
                t_scanner_device: Isometry::identity(),
            },
            RigDevice {
                name: "cam1".into(),
                model: cal.right,
                t_scanner_device: cal.t_right_left.inverse(),
            },
        ],
        projector: None,
        length_unit: "mm".into(),
        handheld: None,
    };
    rig.save(&a.output)?;
    println!(
        "{} pairs, RMS {:.4} px, baseline {:.4} mm (± {:.4}) = {:.4} squares -> {}",
        left.views.len(),
        cal.rms_px,
        cal.t_right_left.translation.vector.norm(),
        cal.baseline_std,
        cal.t_right_left.translation.vector.norm() / a.square,
        a.output.display()
    );
    Ok(())
}

fn calibrate_handeye(a: CalibrateHandEyeArgs) -> Result<()> {
    use arch3d_engine::calib::handeye;
    let board = board_arg(a.board, a.square)?;
    let b = handeye::read_robot_poses(&a.robot)?;
    let (cams, model) = handeye::read_camera_poses(&a.camera, a.image_size)?;
    if b.len() != cams.len() {
        return Err(Error::Usage(format!(
            "{} robot poses in {} but {} camera poses in {}",
            b.len(),
            a.robot.display(),
            cams.len(),
            a.camera.display()
        )));
    }
    let sol = handeye::calibrate(&cams, &b, &model, &board)?;
    formats::write(&a.output, &sol.to_file(b.len()))?;
    println!(
        "{} stations, corner RMS through the chain {:.3} px -> {}",
        b.len(),
        sol.rms_px,
        a.output.display()
    );
    Ok(())
}

/// Corners from a corners file, or detected in images (listing those without a board).
fn corner_set(
    corners: Option<&Path>,
    images: &[PathBuf],
    board: &arch3d_engine::calib::Board,
) -> Result<arch3d_engine::calib::CornerSet> {
    if let Some(c) = corners {
        return arch3d_engine::calib::CornerSet::load(c, board);
    }
    let (set, missing) = arch3d_engine::calib::detect::detect_in_files(images, board)?;
    for f in &missing {
        println!("no board found in {}", f.display());
    }
    println!(
        "board found in {} of {} images",
        set.views.len(),
        images.len()
    );
    Ok(set)
}

/// The two cameras' corner sets: from corner files, or detected in image pairs, keeping the
/// pairs where both cameras found the board.
fn stereo_corner_sets(
    a: &CalibrateStereoArgs,
    board: &arch3d_engine::calib::Board,
) -> Result<(
    arch3d_engine::calib::CornerSet,
    arch3d_engine::calib::CornerSet,
)> {
    use arch3d_engine::calib::{detect, CornerSet};
    if a.left_corners.is_some() || a.right_corners.is_some() {
        let (Some(l), Some(r)) = (&a.left_corners, &a.right_corners) else {
            return Err(Error::Usage(
                "give both --left-corners and --right-corners".into(),
            ));
        };
        return Ok((CornerSet::load(l, board)?, CornerSet::load(r, board)?));
    }
    if a.left.len() != a.right.len() {
        return Err(Error::Usage(format!(
            "{} left images but {} right images",
            a.left.len(),
            a.right.len()
        )));
    }
    let (l, missing_l) = detect::detect_in_files(&a.left, board)?;
    let (r, missing_r) = detect::detect_in_files(&a.right, board)?;
    for f in missing_l.iter().chain(&missing_r) {
        println!("no board found in {}", f.display());
    }
    let view = |set: &CornerSet, f: &PathBuf| {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        set.views.iter().find(|v| v.name == name).cloned()
    };
    let (lv, rv): (Vec<_>, Vec<_>) = a
        .left
        .iter()
        .zip(&a.right)
        .filter_map(|(lf, rf)| Some((view(&l, lf)?, view(&r, rf)?)))
        .unzip();
    println!(
        "board found by both cameras in {} of {} pairs",
        lv.len(),
        a.left.len()
    );
    Ok((
        CornerSet {
            image_size: l.image_size,
            views: lv,
        },
        CornerSet {
            image_size: r.image_size,
            views: rv,
        },
    ))
}

/// Runs one calibration.
pub(crate) fn run(command: CalibrateCommand) -> Result<()> {
    match command {
        CalibrateCommand::Camera(a) => calibrate_camera(a),
        CalibrateCommand::Handeye(a) => calibrate_handeye(a),
        CalibrateCommand::Stereo(a) => calibrate_stereo(a),
        CalibrateCommand::Projector(c) => projector::run(c),
        CalibrateCommand::Stage(a) => stage::calibrate(a),
        CalibrateCommand::Laser(a) => handheld::calibrate_laser(a),
        CalibrateCommand::Imu(a) => handheld::calibrate_imu_cmd(a),
    }
}
