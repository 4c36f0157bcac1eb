//! The two projector calibrations end to end, from the files a user has: Gray-code captures
//! of a chessboard (Moreno–Taubin local homographies, [`projector_from_captures`]), or camera
//! images of a printed and a projected chessboard (the Arch3D way,
//! [`projector_from_chessboards`]). Each gives the camera–projector rig and says which inputs
//! it left out and why.

use std::path::{Path, PathBuf};

use arch3d_kernels::Compute;

use super::detect::{detect_in_files, find_chessboard, Gray};
use super::projector::{
    calibrate_projector, calibrate_projector_arch3d, Arch3dCalibration, Arch3dView, DecodedPose,
    ProjectedBoard, ProjectorCalibration,
};
use super::{Board, CameraOptions, CornerSet, CornerView};
use crate::capture::{shared_root, CaptureManifest, FrameStack};
use crate::image::Pixels;
use crate::rig::{Isometry, Rig, RigDevice};
use crate::{Error, Result};

/// A Moreno–Taubin calibration from captures.
pub struct CapturesCalibration {
    /// The calibration.
    pub calibration: ProjectorCalibration,
    /// cam0 and the projector (`T_scanner_proj` from the joint refinement).
    pub rig: Rig,
    /// Captures left out before the fit, with why (corners and poses the fit left out are in
    /// `calibration.dropped`).
    pub skipped: Vec<(PathBuf, String)>,
}

/// Calibrates camera and projector from `captures` (one `arch3d-capture/1` manifest per board
/// pose, coding columns and rows, with a white frame to find `board` in), decoded on
/// `compute`; `window` is the half size of each corner's homography window in camera pixels
/// (default: image width / 180). Every capture, pose or corner left out is told to `notice` when
/// it is left out, before any fit, so that a user hears of it even when the fit then fails.
pub fn projector_from_captures(
    captures: &[PathBuf],
    board: &Board,
    window: Option<usize>,
    compute: &Compute,
    threads: usize,
    notice: &mut dyn FnMut(&str),
) -> Result<CapturesCalibration> {
    if captures.len() < 3 {
        return Err(Error::Usage(format!(
            "{} captures given: the Moreno–Taubin calibration needs at least 3 poses",
            captures.len()
        )));
    }
    let mut views = Vec::new();
    let mut decoded = Vec::new();
    let mut skipped = Vec::new();
    let mut size = None;
    let mut projector_size = None;
    for path in captures {
        let m = CaptureManifest::load(path, &shared_root())?;
        let (pw, ph) = m.projector_size;
        if *projector_size.get_or_insert((pw, ph)) != (pw, ph) {
            return Err(Error::invalid(
                path,
                "projector",
                "all captures must share one projector size",
            ));
        }
        let white = m.codec.white_frame(pw, ph).ok_or_else(|| {
            Error::invalid(path, "codec", "needs a white frame to find the board in")
        })?;
        let cam = m
            .cameras
            .first()
            .ok_or_else(|| Error::invalid(path, "cameras", "no camera"))?;
        let stack = FrameStack::load(&cam.files, m.bit_depth, threads)?;
        let Pixels::U8(px) = &stack.samples else {
            return Err(Error::invalid(
                path,
                "bit_depth",
                "projector calibration reads 8-bit captures",
            ));
        };
        let n = stack.width as usize * stack.height as usize;
        let gray = Gray {
            width: stack.width as usize,
            height: stack.height as usize,
            pixels: &px[white as usize * n..(white as usize + 1) * n],
        };
        let Some(corners) = find_chessboard(&gray, board) else {
            let why = "no board found in the white frame";
            notice(&format!("{}: left out: {why}", path.display()));
            skipped.push((path.clone(), why.to_string()));
            continue;
        };
        size.get_or_insert((stack.width, stack.height));
        let (_, plans) = crate::reconstruct::axes_and_plans(&m);
        let d = arch3d_kernels::decode::decode(compute, &stack.view(), &plans)?;
        if d.len() != 2 {
            return Err(Error::invalid(
                path,
                "codec",
                "needs both columns and rows (axes: both)",
            ));
        }
        views.push(CornerView {
            name: path.display().to_string(),
            corners,
        });
        decoded.push((stack.width as usize, d));
    }
    let (size, projector_size) = (size.unwrap_or((0, 0)), projector_size.unwrap_or((0, 0)));
    let poses: Vec<DecodedPose> = decoded
        .iter()
        .map(|(w, d)| DecodedPose {
            width: *w,
            column: &d[0],
            row: &d[1],
        })
        .collect();
    let half = window.unwrap_or((size.0 as usize).div_ceil(180).max(2));
    let calibration = calibrate_projector(
        board,
        &CornerSet {
            image_size: size,
            views,
        },
        &poses,
        projector_size,
        half,
        &CameraOptions::default(),
        &mut |d| notice(&d.to_string()),
    )?;
    let rig = Rig {
        cameras: vec![RigDevice {
            name: "cam0".into(),
            model: calibration.pair.left.clone(),
            t_scanner_device: Isometry::identity(),
        }],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: calibration.pair.right.clone(),
            t_scanner_device: calibration.pair.t_right_left.inverse(),
        }),
        length_unit: "mm".into(),
        handheld: None,
    };
    Ok(CapturesCalibration {
        calibration,
        rig,
        skipped,
    })
}

/// An Arch3D calibration from chessboard images.
pub struct ChessboardsCalibration {
    /// The calibration.
    pub calibration: Arch3dCalibration,
    /// The camera rig's first camera and the projector.
    pub rig: Rig,
    /// Poses used (both boards found).
    pub poses_used: usize,
    /// Images in which no board was found.
    pub missing: Vec<PathBuf>,
}

/// Calibrates the projector as an inverse camera from `printed` and `projected` (camera images
/// of the printed `printed_board` and of `pattern` projected onto paper over it, pose by pose)
/// with the first camera of the rig at `camera_rig`.
pub fn projector_from_chessboards(
    camera_rig: &Path,
    (printed, projected): (&[PathBuf], &[PathBuf]),
    printed_board: &Board,
    pattern: &ProjectedBoard,
    projector_size: (u32, u32),
) -> Result<ChessboardsCalibration> {
    if printed.len() != projected.len() || printed.len() < 3 {
        return Err(Error::Usage(format!(
            "--printed and --projected: {} and {} images; give one of each for at least 3 poses",
            printed.len(),
            projected.len()
        )));
    }
    let rig = Rig::load(camera_rig)?;
    let camera = rig
        .cameras
        .first()
        .ok_or_else(|| Error::invalid(camera_rig, "cameras", "no camera"))?
        .clone();
    let (printed_found, missing_p) = detect_in_files(printed, printed_board)?;
    let (projected_found, missing_q) = detect_in_files(projected, &pattern.board())?;
    let name = |f: &PathBuf| {
        f.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let views: Vec<Arch3dView> = printed
        .iter()
        .zip(projected)
        .filter_map(|(pf, qf)| {
            let p = printed_found.views.iter().find(|v| v.name == name(pf))?;
            let q = projected_found.views.iter().find(|v| v.name == name(qf))?;
            Some(Arch3dView {
                printed: p.corners.clone(),
                projected: q.corners.clone(),
            })
        })
        .collect();
    let calibration = calibrate_projector_arch3d(
        &camera.model,
        printed_board,
        pattern,
        &views,
        projector_size,
        &CameraOptions::default(),
    )?;
    let out = Rig {
        cameras: vec![camera.clone()],
        projector: Some(RigDevice {
            name: "proj".into(),
            model: calibration.projector.model.clone(),
            t_scanner_device: camera.t_scanner_device * calibration.t_proj_cam.inverse(),
        }),
        length_unit: rig.length_unit.clone(),
        handheld: rig.handheld,
    };
    Ok(ChessboardsCalibration {
        calibration,
        rig: out,
        poses_used: views.len(),
        missing: missing_p.into_iter().chain(missing_q).collect(),
    })
}
