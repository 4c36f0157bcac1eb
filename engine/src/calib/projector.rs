//! Projector calibration as an inverse camera, the Moreno–Taubin way: at every chessboard
//! corner the camera sees, a homography fitted between camera pixels and their decoded
//! projector coordinates over a small window maps the corner into the projector. The
//! projector's corners then calibrate it like a camera, and the camera–projector pair is
//! refined jointly.

use arch3d_kernels::decode::AxisDecode;
use nalgebra::{Point2, Vector3};

use crate::calib::camera::{calibrate_camera, CameraCalibration, CameraOptions};
use crate::calib::corners::{Board, CornerSet, CornerView};
use crate::calib::stereo::{calibrate_stereo, StereoCalibration};
use crate::calib::zhang::homography;
use crate::error::{Error, Result};

/// Decoded projector columns and rows of one board pose, per camera pixel.
pub struct DecodedPose<'a> {
    /// Image width in pixels.
    pub width: usize,
    /// Projector columns.
    pub column: &'a AxisDecode,
    /// Projector rows.
    pub row: &'a AxisDecode,
}

/// The projector coordinates of each camera corner from a local homography over the decoded
/// pixels within `half` pixels of it; `None` where fewer than half the window decoded.
pub fn local_homography_corners(
    corners: &[Point2<f64>],
    decoded: &DecodedPose,
    half: usize,
) -> Vec<Option<Point2<f64>>> {
    let height = decoded.column.coord.len() / decoded.width.max(1);
    corners
        .iter()
        .map(|c| {
            let (cx, cy) = (c.x.round() as i64, c.y.round() as i64);
            let (mut src, mut dst) = (Vec::new(), Vec::new());
            for dy in -(half as i64)..=half as i64 {
                for dx in -(half as i64)..=half as i64 {
                    let (x, y) = (cx + dx, cy + dy);
                    if x < 0 || y < 0 || x >= decoded.width as i64 || y >= height as i64 {
                        continue;
                    }
                    let i = y as usize * decoded.width + x as usize;
                    if decoded.column.quality[i] > 0.0 && decoded.row.quality[i] > 0.0 {
                        src.push(Point2::new(x as f64, y as f64));
                        dst.push(Point2::new(
                            f64::from(decoded.column.coord[i]),
                            f64::from(decoded.row.coord[i]),
                        ));
                    }
                }
            }
            let window = (2 * half + 1).pow(2);
            if src.len() * 2 < window {
                return None;
            }
            let h = homography(&src, &dst)?;
            let p = h * Vector3::new(c.x, c.y, 1.0);
            (p.z.abs() > 1e-12).then(|| Point2::new(p.x / p.z, p.y / p.z))
        })
        .collect()
}

/// The result of [`calibrate_projector`].
pub struct ProjectorCalibration {
    /// The projector's corners per view (pose), in projector pixels.
    pub projector_corners: CornerSet,
    /// The projector calibrated alone.
    pub projector: CameraCalibration,
    /// Camera and projector refined jointly ("left" = camera, "right" = projector).
    pub pair: StereoCalibration,
    /// Views left out because a corner's window did not decode.
    pub dropped_views: Vec<String>,
}

/// Calibrates the projector from the camera's corners of each pose and that pose's decoded
/// Gray-code capture; `half` is the homography window's half size in camera pixels.
pub fn calibrate_projector(
    board: &Board,
    camera_corners: &CornerSet,
    decoded: &[DecodedPose],
    projector_size: (u32, u32),
    half: usize,
    options: &CameraOptions,
) -> Result<ProjectorCalibration> {
    if decoded.len() != camera_corners.views.len() {
        return Err(Error::Usage(format!(
            "{} decoded captures for {} camera views",
            decoded.len(),
            camera_corners.views.len()
        )));
    }
    let mut cam_views = Vec::new();
    let mut proj_views = Vec::new();
    let mut dropped_views = Vec::new();
    for (view, dec) in camera_corners.views.iter().zip(decoded) {
        let mapped: Option<Vec<Point2<f64>>> = local_homography_corners(&view.corners, dec, half)
            .into_iter()
            .collect();
        match mapped {
            Some(p) => {
                proj_views.push(CornerView {
                    name: view.name.clone(),
                    corners: p,
                });
                cam_views.push(view.clone());
            }
            None => dropped_views.push(view.name.clone()),
        }
    }
    let projector_corners = CornerSet {
        image_size: projector_size,
        views: proj_views,
    };
    let cameras = CornerSet {
        image_size: camera_corners.image_size,
        views: cam_views,
    };
    let projector = calibrate_camera(board, &projector_corners, options)?;
    let pair = calibrate_stereo(board, &cameras, &projector_corners, options, None)?;
    Ok(ProjectorCalibration {
        projector_corners,
        projector,
        pair,
        dropped_views,
    })
}
