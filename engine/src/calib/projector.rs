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

/// A chessboard the projector shows: `cols` × `rows` inner corners `square_px` projector pixels
/// apart, inner corner 0 at `origin_px`, on a white surround.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectedBoard {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side in projector pixels.
    pub square_px: f64,
    /// Projector pixel of inner corner 0.
    pub origin_px: Point2<f64>,
}

impl ProjectedBoard {
    /// Projector pixel of inner corner k (row-major).
    pub fn corner(&self, k: usize) -> Point2<f64> {
        let c = self.cols as usize;
        Point2::new(
            self.origin_px.x + (k % c) as f64 * self.square_px,
            self.origin_px.y + (k / c) as f64 * self.square_px,
        )
    }

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        self.cols as usize * self.rows as usize
    }

    /// The board as the detector looks for it.
    pub fn board(&self) -> Board {
        Board {
            cols: self.cols,
            rows: self.rows,
            square: self.square_px,
        }
    }

    /// Intensity in 0..=1 at projector pixel (x, y): black and white squares, the square left of
    /// and above corner 0 black, white outside the board.
    pub fn intensity(&self, x: f64, y: f64) -> f64 {
        let (i, j) = (
            ((x - self.origin_px.x) / self.square_px).floor(),
            ((y - self.origin_px.y) / self.square_px).floor(),
        );
        let inside = i >= -1.0
            && j >= -1.0
            && i <= f64::from(self.cols) - 1.0
            && j <= f64::from(self.rows) - 1.0;
        if inside && (i + j).rem_euclid(2.0) == 0.0 {
            0.0
        } else {
            1.0
        }
    }
}

/// One pose of the Arch3D projector calibration: the camera's corners of the printed board, and
/// of the projected board shown on white paper laid over it (the plane unchanged).
#[derive(Debug, Clone, PartialEq)]
pub struct Arch3dView {
    /// Camera pixels of the printed board's inner corners.
    pub printed: Vec<Point2<f64>>,
    /// Camera pixels of the projected board's inner corners.
    pub projected: Vec<Point2<f64>>,
}

/// The result of [`calibrate_projector_arch3d`].
pub struct Arch3dCalibration {
    /// The projector calibrated as an inverse camera.
    pub projector: CameraCalibration,
    /// `T_proj_cam`: camera coordinates into the projector frame.
    pub t_proj_cam: nalgebra::Isometry3<f64>,
    /// RMS reprojection error of every back-projected corner through `t_proj_cam`, pixels.
    pub rms_px: f64,
}

/// Calibrates the projector the Arch3D way: the printed board fixes each plane's pose in the
/// (calibrated) camera; the projected board's corners, back-projected onto that plane, are the
/// projector's 3D targets, and its pattern coordinates its image points.
pub fn calibrate_projector_arch3d(
    camera: &crate::camera::PinholeModel,
    printed: &Board,
    pattern: &ProjectedBoard,
    views: &[Arch3dView],
    projector_size: (u32, u32),
    options: &CameraOptions,
) -> Result<Arch3dCalibration> {
    use crate::calib::camera::{board_pose, calibrate_planar, refine_pose};
    let mut objects = Vec::new();
    let mut cam_points = Vec::new();
    let mut poses = Vec::new();
    for (i, v) in views.iter().enumerate() {
        if v.projected.len() != pattern.corner_count() {
            return Err(Error::Usage(format!(
                "view {i}: {} projected corners, the pattern has {}",
                v.projected.len(),
                pattern.corner_count()
            )));
        }
        let (t_cam_board, _) = board_pose(camera, printed, &v.printed)?;
        let normal = t_cam_board.rotation * Vector3::z();
        let d = normal.dot(&t_cam_board.translation.vector);
        let mut obj = Vec::with_capacity(v.projected.len());
        let mut xs = Vec::with_capacity(v.projected.len());
        for p in &v.projected {
            let n = camera.undistort_pixel(*p);
            let ray = Vector3::new(n.x, n.y, 1.0);
            let x = nalgebra::Point3::from(ray * (d / normal.dot(&ray)));
            let b = t_cam_board.inverse() * x;
            obj.push(nalgebra::Point3::new(b.x, b.y, 0.0));
            xs.push(x);
        }
        objects.push(obj);
        cam_points.push(xs);
        poses.push(t_cam_board);
    }
    let pattern_view = |i: usize| CornerView {
        name: format!("pose{i}"),
        corners: (0..pattern.corner_count())
            .map(|k| pattern.corner(k))
            .collect(),
    };
    let set = CornerSet {
        image_size: projector_size,
        views: (0..views.len()).map(pattern_view).collect(),
    };
    let projector = calibrate_planar(&objects, &set, options)?;
    // Per view T_proj_cam = T_proj_board · T_board_cam; start from the median, refine over all.
    let mut estimates: Vec<nalgebra::Isometry3<f64>> = projector
        .poses
        .iter()
        .zip(&poses)
        .map(|((_, pb), cb)| pb * cb.inverse())
        .collect();
    estimates.sort_by(|a, b| a.translation.vector.x.total_cmp(&b.translation.vector.x));
    let start = estimates[estimates.len() / 2];
    let all_points: Vec<nalgebra::Point3<f64>> = cam_points.concat();
    let all_pixels: Vec<Point2<f64>> = set.views.iter().flat_map(|v| v.corners.clone()).collect();
    let (t_proj_cam, rms_px) = refine_pose(&projector.model, &all_points, &all_pixels, &start)?;
    Ok(Arch3dCalibration {
        projector,
        t_proj_cam,
        rms_px,
    })
}
