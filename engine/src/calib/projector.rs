//! Projector calibration as an inverse camera, the Moreno–Taubin way: at every chessboard
//! corner the camera sees, a homography fitted between camera pixels and their decoded
//! projector coordinates over a small window maps the corner into the projector. The
//! projector's corners then calibrate it like a camera, and the camera–projector pair is
//! refined jointly.

use arch3d_kernels::decode::AxisDecode;
use nalgebra::{Point2, Vector3};

use crate::calib::camera::{calibrate_planar, CameraCalibration, CameraOptions};
use crate::calib::corners::{Board, CornerSet, CornerView};
use crate::calib::stereo::{calibrate_stereo_planar, StereoCalibration};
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

/// What [`calibrate_projector`] left out of one pose, and why.
#[derive(Debug, Clone, PartialEq)]
pub enum Dropped {
    /// Corners (row-major board indices) whose window did not decode.
    Corners {
        /// The pose.
        view: String,
        /// The corners left out.
        corners: Vec<usize>,
    },
    /// A pose left with fewer than [`MIN_POSE_CORNERS`] mapped corners.
    Pose {
        /// The pose.
        view: String,
        /// Corners that did map.
        mapped: usize,
    },
}

impl std::fmt::Display for Dropped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dropped::Corners { view, corners } => write!(
                f,
                "{view}: left out {} ({corners:?}): fewer than half of each window decoded",
                crate::words::count(corners.len(), "corner")
            ),
            Dropped::Pose { view, mapped } => write!(
                f,
                "{view}: left out the pose: only {} mapped into the projector (at least {MIN_POSE_CORNERS} needed)",
                crate::words::count(*mapped, "corner")
            ),
        }
    }
}

/// The fewest corners that keep a pose: its homography needs 4, and with fewer than 8 one bad
/// corner would bend the pose without a trace in the residuals.
pub const MIN_POSE_CORNERS: usize = 8;

/// The result of [`calibrate_projector`].
pub struct ProjectorCalibration {
    /// The projector's corners per view (pose), in projector pixels, of the corners kept.
    pub projector_corners: CornerSet,
    /// The projector calibrated alone.
    pub projector: CameraCalibration,
    /// Camera and projector refined jointly ("left" = camera, "right" = projector).
    pub pair: StereoCalibration,
    /// Poses the joint refinement used.
    pub poses_used: usize,
    /// Corners and poses left out, each also reported to `notice` as it was dropped.
    pub dropped: Vec<Dropped>,
}

/// Calibrates the projector from the camera's corners of each pose and that pose's decoded
/// Gray-code capture; `half` is the homography window's half size in camera pixels. A corner
/// whose window did not decode is left out of its pose (a pose keeps the rest unless fewer than
/// [`MIN_POSE_CORNERS`] remain); each is told to `notice` before any fit, so a user learns what
/// was dropped even when too little is left to calibrate.
pub fn calibrate_projector(
    board: &Board,
    camera_corners: &CornerSet,
    decoded: &[DecodedPose],
    projector_size: (u32, u32),
    half: usize,
    options: &CameraOptions,
    notice: &mut dyn FnMut(&Dropped),
) -> Result<ProjectorCalibration> {
    if decoded.len() != camera_corners.views.len() {
        return Err(Error::Usage(format!(
            "{} decoded captures for {} camera views",
            decoded.len(),
            camera_corners.views.len()
        )));
    }
    let mut objects = Vec::new();
    let mut cam_views = Vec::new();
    let mut proj_views = Vec::new();
    let mut dropped = Vec::new();
    let mut drop = |d: Dropped| {
        notice(&d);
        dropped.push(d);
    };
    for (view, dec) in camera_corners.views.iter().zip(decoded) {
        let mapped = local_homography_corners(&view.corners, dec, half);
        let kept: Vec<usize> = (0..mapped.len()).filter(|&k| mapped[k].is_some()).collect();
        if kept.len() < mapped.len() {
            drop(Dropped::Corners {
                view: view.name.clone(),
                corners: (0..mapped.len()).filter(|&k| mapped[k].is_none()).collect(),
            });
        }
        if kept.len() < MIN_POSE_CORNERS {
            drop(Dropped::Pose {
                view: view.name.clone(),
                mapped: kept.len(),
            });
            continue;
        }
        objects.push(kept.iter().map(|&k| board.point(k)).collect::<Vec<_>>());
        cam_views.push(CornerView {
            name: view.name.clone(),
            corners: kept.iter().map(|&k| view.corners[k]).collect(),
        });
        proj_views.push(CornerView {
            name: view.name.clone(),
            corners: kept.iter().filter_map(|&k| mapped[k]).collect(),
        });
    }
    let projector_corners = CornerSet {
        image_size: projector_size,
        views: proj_views,
    };
    let cameras = CornerSet {
        image_size: camera_corners.image_size,
        views: cam_views,
    };
    let projector = calibrate_planar(&objects, &projector_corners, options)?;
    let pair = calibrate_stereo_planar(board, &objects, &cameras, &projector_corners, options)?;
    Ok(ProjectorCalibration {
        poses_used: projector_corners.views.len(),
        projector_corners,
        projector,
        pair,
        dropped,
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
    use crate::calib::camera::{board_pose, refine_pose};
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
