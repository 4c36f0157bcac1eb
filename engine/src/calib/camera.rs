//! Calibration of one camera from chessboard corners: Zhang's closed form, then bundle refinement
//! of intrinsics, distortion and every view's pose by [`levenberg_marquardt`], with analytic
//! Jacobians from the camera model.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use serde::{Deserialize, Serialize};

use crate::calib::corners::{Board, CornerSet, CornerView, CornersFile};
use crate::calib::params::skew;
use crate::calib::zhang;
use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::formats::Versioned;
use crate::solve::{levenberg_marquardt, LeastSquares, LmOptions, Loss};

/// Which distortion coefficients are estimated (the others stay zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistortionModel {
    /// No distortion.
    None,
    /// k1 only (as SLStudio).
    K1,
    /// k1 k2.
    K1K2,
    /// k1 k2 p1 p2.
    K1K2P1P2,
    /// k1 k2 p1 p2 k3 (OpenCV's default).
    Full,
}

impl DistortionModel {
    /// Free flags for k1 k2 p1 p2 k3.
    fn free(self) -> [bool; 5] {
        match self {
            Self::None => [false; 5],
            Self::K1 => [true, false, false, false, false],
            Self::K1K2 => [true, true, false, false, false],
            Self::K1K2P1P2 => [true, true, true, true, false],
            Self::Full => [true; 5],
        }
    }
}

/// What to estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraOptions {
    /// Distortion coefficients to estimate.
    pub distortion: DistortionModel,
    /// Hold the principal point at the image centre.
    pub fix_principal_point: bool,
    /// Hold fy / fx at this ratio.
    pub fix_aspect_ratio: Option<f64>,
    /// Loss on each corner's reprojection error (Huber for bad corners).
    pub loss: Loss,
}

impl Default for CameraOptions {
    fn default() -> Self {
        Self {
            distortion: DistortionModel::Full,
            fix_principal_point: false,
            fix_aspect_ratio: None,
            loss: Loss::Squared,
        }
    }
}

/// The result of [`calibrate_camera`].
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    /// Intrinsics and distortion.
    pub model: PinholeModel,
    /// Per view, `T_cam_board` (board coordinates into the camera frame).
    pub poses: Vec<(String, Isometry3<f64>)>,
    /// RMS reprojection error over all corners, sqrt(Σ‖e‖² / corners) as OpenCV reports it.
    pub rms_px: f64,
    /// Per view RMS reprojection error.
    pub view_rms_px: Vec<(String, f64)>,
    /// Every intrinsic parameter: name, value, standard deviation.
    pub parameters: Vec<(String, f64, f64)>,
    /// The ten largest corner errors: view, corner index, error in pixels.
    pub worst_corners: Vec<(String, usize, f64)>,
    /// Solver iterations.
    pub iterations: usize,
}

const INTRINSICS: usize = 9;
const PER_VIEW: usize = 6;

struct Bundle<'a> {
    /// Per view, the board points its corners see (planar, z = 0, in the view's board frame).
    objects: Vec<Vec<Point3<f64>>>,
    views: &'a [CornerView],
    size: (u32, u32),
    aspect: Option<f64>,
}

impl Bundle<'_> {
    fn model(&self, x: &[f64]) -> PinholeModel {
        let mut m = PinholeModel::from_parameters(self.size.0, self.size.1, &x[..INTRINSICS]);
        if let Some(a) = self.aspect {
            m.fy = a * m.fx;
        }
        m
    }

    fn pose(x: &[f64], v: usize) -> (Rotation3<f64>, Vector3<f64>) {
        let o = INTRINSICS + PER_VIEW * v;
        (
            Rotation3::new(Vector3::new(x[o], x[o + 1], x[o + 2])),
            Vector3::new(x[o + 3], x[o + 4], x[o + 5]),
        )
    }
}

impl LeastSquares for Bundle<'_> {
    fn parameter_count(&self) -> usize {
        INTRINSICS + PER_VIEW * self.views.len()
    }

    fn residual_count(&self) -> usize {
        2 * self.objects.iter().map(Vec::len).sum::<usize>()
    }

    fn residuals_per_observation(&self) -> usize {
        2
    }

    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        let model = self.model(x);
        jac.fill(0.0);
        let mut row = 0;
        for (v, view) in self.views.iter().enumerate() {
            let (rot, t) = Self::pose(x, v);
            let col = INTRINSICS + PER_VIEW * v;
            for (p, obs) in self.objects[v].iter().zip(&view.corners) {
                let rp = rot * p.coords;
                let pc = Point3::from(rp + t);
                match model.project(&pc) {
                    Some(q) => {
                        r[row] = q.x - obs.x;
                        r[row + 1] = q.y - obs.y;
                    }
                    None => {
                        // Behind the camera: a residual no step keeps.
                        r[row] = 1e6;
                        r[row + 1] = 1e6;
                        row += 2;
                        continue;
                    }
                }
                let ji = model.project_jacobian_intrinsics(&pc);
                let jp = model.project_jacobian_point(&pc);
                let jw = jp * (-skew(&rp));
                for k in 0..2 {
                    for c in 0..INTRINSICS {
                        jac[(row + k, c)] = ji[(k, c)];
                    }
                    if let Some(a) = self.aspect {
                        jac[(row + k, 0)] += a * ji[(k, 1)];
                        jac[(row + k, 1)] = 0.0;
                    }
                    for c in 0..3 {
                        jac[(row + k, col + c)] = jw[(k, c)];
                        jac[(row + k, col + 3 + c)] = jp[(k, c)];
                    }
                }
                row += 2;
            }
        }
    }

    fn retract(&self, x: &[f64], delta: &[f64]) -> Vec<f64> {
        let mut out: Vec<f64> = x.iter().zip(delta).map(|(a, b)| a + b).collect();
        for v in 0..self.views.len() {
            let o = INTRINSICS + PER_VIEW * v;
            let w = Rotation3::new(Vector3::new(delta[o], delta[o + 1], delta[o + 2]))
                * Self::pose(x, v).0;
            let axis = w.scaled_axis();
            out[o..o + 3].copy_from_slice(axis.as_slice());
        }
        out
    }
}

/// Calibrates one camera from its corner views of `board`.
pub fn calibrate_camera(
    board: &Board,
    set: &CornerSet,
    options: &CameraOptions,
) -> Result<CameraCalibration> {
    let points: Vec<Point3<f64>> = (0..board.corner_count()).map(|k| board.point(k)).collect();
    calibrate_planar(&vec![points; set.views.len()], set, options)
}

/// Calibrates one camera from views of planar targets: per view, the target points (z = 0 in
/// that view's target frame) and the pixels where the camera saw them. A printed board gives
/// the same points in every view; a projected board back-projected onto the printed one gives
/// other points in each.
pub fn calibrate_planar(
    objects: &[Vec<Point3<f64>>],
    set: &CornerSet,
    options: &CameraOptions,
) -> Result<CameraCalibration> {
    if set.views.len() < 3 {
        return Err(Error::solve(format!(
            "{} with a board: calibration needs at least 3 (is the board given as inner corners, one fewer than its squares each way?)",
            crate::words::count(set.views.len(), "view")
        )));
    }
    // A view whose corners collapsed to a point (a wrong corner file) would be fitted exactly
    // and pull the distortion anywhere.
    for v in &set.views {
        let spread = v
            .corners
            .iter()
            .map(|p| (p - v.corners[0]).norm())
            .fold(0.0, f64::max);
        if !(spread >= MIN_VIEW_SPREAD_PX) {
            return Err(Error::invalid(
                &v.name,
                "corners",
                format!("span {spread:.2e} px: the corners collapsed to a point"),
            ));
        }
    }
    if objects.len() != set.views.len()
        || objects
            .iter()
            .zip(&set.views)
            .any(|(o, v)| o.len() != v.corners.len())
    {
        return Err(Error::Usage(
            "every view needs one target point per corner".into(),
        ));
    }
    let hs = set
        .views
        .iter()
        .zip(objects)
        .map(|(v, o)| {
            let xy: Vec<Point2<f64>> = o.iter().map(|p| p.xy()).collect();
            zhang::homography(&xy, &v.corners)
                .ok_or_else(|| Error::solve(format!("{}: no homography fits its corners", v.name)))
        })
        .collect::<Result<Vec<_>>>()?;
    let ((fx, fy, mut cx, mut cy), poses) = zhang::closed_form(&hs)?;
    let (w, h) = set.image_size;
    if options.fix_principal_point {
        cx = (f64::from(w) - 1.0) / 2.0;
        cy = (f64::from(h) - 1.0) / 2.0;
    }
    let fy = options.fix_aspect_ratio.map_or(fy, |a| a * fx);
    let mut x0 = vec![fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, 0.0];
    for (rot, t) in &poses {
        x0.extend(rot.scaled_axis().iter());
        x0.extend(t.iter());
    }
    let problem = Bundle {
        objects: objects.to_vec(),
        views: &set.views,
        size: set.image_size,
        aspect: options.fix_aspect_ratio,
    };
    let mut lm = LmOptions::new(problem.parameter_count());
    lm.loss = options.loss;
    let fixed = |o: &mut LmOptions, i: usize, v: f64| o.bounds[i] = (v, v);
    if options.fix_aspect_ratio.is_some() {
        fixed(&mut lm, 1, fy);
    }
    if options.fix_principal_point {
        fixed(&mut lm, 2, cx);
        fixed(&mut lm, 3, cy);
    }
    for (k, free) in options.distortion.free().into_iter().enumerate() {
        if !free {
            fixed(&mut lm, 4 + k, 0.0);
        }
    }
    // Focal lengths stay positive and move by at most half their value in one step.
    lm.bounds[0].0 = 1e-6;
    lm.step_bound[0] = 0.5 * fx;
    lm.step_bound[1] = 0.5 * fy;
    let rep = levenberg_marquardt(&problem, &x0, &lm)?;
    let model = problem.model(&rep.x);
    if !model.fx.is_finite() || !model.fy.is_finite() {
        return Err(Error::solve_reached(
            "calibration diverged: the focal lengths are not finite",
            format!(
                "{} iterations, sum of squares {:e}",
                rep.iterations, rep.sum_squares
            ),
        ));
    }
    // A focal length known to no better than 10 % means the views do not determine it.
    if !(rep.std_dev[0] < 0.1 * model.fx) {
        return Err(Error::solve(format!(
            "the views are degenerate: fx = {:.1} ± {:.1} px is not determined (boards all parallel?)",
            model.fx, rep.std_dev[0]
        )));
    }
    let errors: Vec<f64> = rep
        .residuals
        .chunks(2)
        .map(|e| (e[0] * e[0] + e[1] * e[1]).sqrt())
        .collect();
    let rms = |e: &[f64]| (e.iter().map(|v| v * v).sum::<f64>() / e.len().max(1) as f64).sqrt();
    // Per view, the slice of corner errors it owns (views may have different corner counts).
    let mut start = 0;
    let mut view_rms_px = Vec::new();
    let mut worst: Vec<(String, usize, f64)> = Vec::new();
    for v in &set.views {
        let e = &errors[start..start + v.corners.len()];
        view_rms_px.push((v.name.clone(), rms(e)));
        worst.extend(e.iter().enumerate().map(|(k, e)| (v.name.clone(), k, *e)));
        start += v.corners.len();
    }
    worst.sort_by(|a, b| b.2.total_cmp(&a.2));
    worst.truncate(10);
    let mut std = rep.std_dev.clone();
    if let Some(a) = options.fix_aspect_ratio {
        std[1] = a * std[0];
    }
    let values = model.parameters();
    let parameters = PinholeModel::PARAMETER_NAMES
        .iter()
        .enumerate()
        .map(|(i, n)| (n.to_string(), values[i], std[i]))
        .collect();
    let poses = (0..set.views.len())
        .map(|v| {
            let (r, t) = Bundle::pose(&rep.x, v);
            (
                set.views[v].name.clone(),
                Isometry3::from_parts(
                    Translation3::from(t),
                    UnitQuaternion::from_rotation_matrix(&r),
                ),
            )
        })
        .collect();
    Ok(CameraCalibration {
        model,
        poses,
        rms_px: rms(&errors),
        view_rms_px,
        parameters,
        worst_corners: worst,
        iterations: rep.iterations,
    })
}

impl CameraCalibration {
    /// The report (`arch3d-calibration-report/1`): `rms_px`, per-view RMS, every parameter
    /// with its standard deviation, the worst corners, and the corners used.
    pub fn report(&self, board: &Board, set: &CornerSet) -> CalibrationReport {
        CalibrationReport {
            format: <CalibrationReport as Versioned>::FORMAT.into(),
            kind: "camera".into(),
            board: BoardRecord {
                cols: board.cols,
                rows: board.rows,
                square: board.square,
            },
            image_size: [set.image_size.0, set.image_size.1],
            rms_px: self.rms_px,
            iterations: self.iterations,
            views: self
                .view_rms_px
                .iter()
                .map(|(name, rms_px)| ViewRms {
                    name: name.clone(),
                    rms_px: *rms_px,
                })
                .collect(),
            parameters: self
                .parameters
                .iter()
                .map(|(name, value, std_dev)| ParameterRecord {
                    name: name.clone(),
                    value: *value,
                    std_dev: *std_dev,
                })
                .collect(),
            worst_corners: self
                .worst_corners
                .iter()
                .map(|(view, corner, error_px)| WorstCorner {
                    view: view.clone(),
                    corner: *corner,
                    error_px: *error_px,
                })
                .collect(),
            corners: set.to_file(board),
        }
    }
}

/// The least distance, in pixels, between a view's first corner and its farthest: a board spans
/// tens of pixels at the least.
const MIN_VIEW_SPREAD_PX: f64 = 2.0;

/// `arch3d-calibration-report/1`: what a camera calibration reached, parameter by parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// `arch3d-calibration-report/1`.
    pub format: String,
    /// What was calibrated (`camera`).
    pub kind: String,
    /// The board.
    pub board: BoardRecord,
    /// Image width and height, pixels.
    pub image_size: [u32; 2],
    /// RMS reprojection error over every corner, pixels.
    pub rms_px: f64,
    /// Solver iterations.
    pub iterations: usize,
    /// Per view, its RMS.
    pub views: Vec<ViewRms>,
    /// Every parameter with its standard deviation.
    pub parameters: Vec<ParameterRecord>,
    /// The corners with the largest errors.
    pub worst_corners: Vec<WorstCorner>,
    /// The corners used, in the chessboard-corners layout.
    pub corners: CornersFile,
}

impl Versioned for CalibrationReport {
    const FORMAT: &'static str = "arch3d-calibration-report/1";
}

/// A chessboard in a [`CalibrationReport`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BoardRecord {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Square side, mm.
    pub square: f64,
}

/// One view's RMS reprojection error, pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ViewRms {
    pub name: String,
    pub rms_px: f64,
}

/// One calibrated parameter (fx, fy, cx, cy, k1 …) with its standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ParameterRecord {
    pub name: String,
    pub value: f64,
    pub std_dev: f64,
}

/// One of the worst corners: its view, its index, its error in pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct WorstCorner {
    pub view: String,
    pub corner: usize,
    pub error_px: f64,
}

/// The pose `T_cam_board` of one view for a known camera (intrinsics held fixed), and the RMS
/// reprojection error: homography start, then the same bundle refinement over the pose alone.
pub fn board_pose(
    model: &PinholeModel,
    board: &Board,
    corners: &[Point2<f64>],
) -> Result<(Isometry3<f64>, f64)> {
    if corners.len() != board.corner_count() {
        return Err(Error::Usage(format!(
            "{} corners for a board of {}",
            corners.len(),
            board.corner_count()
        )));
    }
    // Undistorted normalised corners make the board→image map a homography with K = I.
    let normalised: Vec<Point2<f64>> = corners
        .iter()
        .map(|c| Point2::from(model.undistort_pixel(*c)))
        .collect();
    let h = zhang::homography(&zhang::board_xy(board), &normalised)
        .ok_or_else(|| Error::solve("no homography fits the corners"))?;
    let (rot, t) = zhang::pose_from_homography(&Matrix3::identity(), &h);
    let start = Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    let points: Vec<Point3<f64>> = (0..board.corner_count()).map(|k| board.point(k)).collect();
    refine_pose(model, &points, corners, &start)
}

/// Refines a pose `T_cam_object` from `start` so that `objects` (any shape) project onto
/// `pixels` through `model` (held fixed); returns the pose and the RMS reprojection error.
pub fn refine_pose(
    model: &PinholeModel,
    objects: &[Point3<f64>],
    pixels: &[Point2<f64>],
    start: &Isometry3<f64>,
) -> Result<(Isometry3<f64>, f64)> {
    if objects.len() != pixels.len() || objects.len() < 3 {
        return Err(Error::solve(format!(
            "{} points for {} pixels: a pose needs at least 3 pairs",
            objects.len(),
            pixels.len()
        )));
    }
    let views = [CornerView {
        name: "view".into(),
        corners: pixels.to_vec(),
    }];
    let problem = Bundle {
        objects: vec![objects.to_vec()],
        views: &views,
        size: (model.width, model.height),
        aspect: None,
    };
    let mut x0 = model.parameters().to_vec();
    x0.extend(start.rotation.scaled_axis().iter());
    x0.extend(start.translation.vector.iter());
    let mut lm = LmOptions::new(problem.parameter_count());
    for i in 0..INTRINSICS {
        lm.bounds[i] = (x0[i], x0[i]);
    }
    let rep = levenberg_marquardt(&problem, &x0, &lm)?;
    let (r, t) = Bundle::pose(&rep.x, 0);
    let pose = Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    Ok((pose, (rep.sum_squares / pixels.len() as f64).sqrt()))
}
