//! Slider-stage calibration (Arch3D §4.4, Figs. 15–16): a chessboard with identification marks
//! lies on the plate where the arch will be, the head is driven over it to a grid of stage
//! positions, and each camera's view of the board there (identified by its marks, since a view
//! holds only part of the board) says where the scanner was. One bundle adjustment over every
//! corner of every view then solves each axis's direction and mm per step, the axes' squareness
//! and pitch, and `T_head_scanner`, with the engine's Clarabel LM; the covariance gives each
//! parameter's standard deviation.
//!
//! The model is [`StageCalibration`]'s: `T_arch_scanner = T_arch_plate_stage · Trans(x ·
//! mm_per_step_x · axis_x + y · mm_per_step_y · axis_y) · Ry(tilt) · T_head_scanner`, with
//! `T_arch_stage` (where the stage's home sits on the plate) and `T_arch_board` (where the target
//! sits) given by the fixture. Axis directions are parameterised in the stage frame as
//! `axis_x = (cos p_x cos ψ, cos p_x sin ψ, sin p_x)` and `axis_y = (−cos p_y sin(ψ + σ), cos p_y
//! cos(ψ + σ), sin p_y)`: ψ the axes' yaw, σ their squareness error (the angle between the axes
//! less 90°, in the stage plane), p_x and p_y their pitches out of it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{
    DMatrix, DVector, Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

use crate::calib::camera::{refine_pose, ParameterRecord};
use crate::calib::detect::gray_u8;
use crate::calib::marked::{find_marked_board, MarkedBoard, MarkedBoardRecord};
use crate::calib::zhang;
use crate::device::Plate;
use crate::error::{Error, Result};
use crate::formats::{PoseRowMajor, Versioned};
use crate::rig::Rig;
use crate::solve::{levenberg_marquardt, LeastSquares, LmOptions, Loss};
use crate::stage::StageCalibration;

/// Fewest identified corners a view must hold to take part (a pose needs a spread of them).
pub const MIN_VIEW_CORNERS: usize = 20;

/// `arch3d-stage-target/1`: a stage-calibration capture — the marked board, where it and the
/// stage's home sit on the plate, and one image per camera at each stage position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageTargetFile {
    /// `arch3d-stage-target/1`.
    pub format: String,
    /// The marked board.
    pub board: MarkedBoardRecord,
    /// `T_arch_board`: the board on the plate (by the fixture), mm.
    #[serde(rename = "T_arch_board")]
    pub t_arch_board: PoseRowMajor,
    /// `T_arch_stage`: the stage's frame at steps (0, 0) on the plate (by the fixture), mm.
    #[serde(rename = "T_arch_stage")]
    pub t_arch_stage: PoseRowMajor,
    /// The plate's orientation during the captures.
    pub plate: Plate,
    /// The head's tilt during the captures, degrees.
    pub tilt_deg: f64,
    /// One entry per stage position.
    pub captures: Vec<StageTargetCapture>,
}

impl Versioned for StageTargetFile {
    const FORMAT: &'static str = "arch3d-stage-target/1";
}

/// The images taken at one stage position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageTargetCapture {
    /// The step counters the stage reported once stopped.
    pub stage_steps: [i64; 2],
    /// Camera name (as the rig names it) → image file, relative to the manifest's folder.
    pub images: BTreeMap<String, String>,
}

/// A stage target read from its manifest.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTarget {
    /// The board.
    pub board: MarkedBoard,
    /// `T_arch_board`.
    pub t_arch_board: Isometry3<f64>,
    /// `T_arch_stage`.
    pub t_arch_stage: Isometry3<f64>,
    /// The plate's orientation.
    pub plate: Plate,
    /// The head's tilt, radians.
    pub tilt_rad: f64,
}

/// The identified board corners of one camera at one stage position.
#[derive(Debug, Clone, PartialEq)]
pub struct StageObservation {
    /// The image they were found in.
    pub image: PathBuf,
    /// The camera's index in the rig.
    pub camera: usize,
    /// The stage position, motor steps.
    pub stage_steps: [i64; 2],
    /// Board corner index and pixel position.
    pub corners: Vec<(usize, Point2<f64>)>,
}

/// Reads a stage-target manifest and finds the board in every image (in parallel over
/// `threads`). An image where the marks cannot be identified, a camera the rig lacks or an
/// image of the wrong size is an error naming the file.
pub fn detect_stage_target(
    manifest: &Path,
    rig: &Rig,
    threads: usize,
) -> Result<(StageTarget, Vec<StageObservation>)> {
    let file: StageTargetFile = crate::formats::read(manifest)?;
    let field = |name: &str, m: String| Error::invalid(manifest, name, m);
    let board = MarkedBoard::from_record(&file.board).map_err(|m| field("board", m))?;
    let target = StageTarget {
        board,
        t_arch_board: file
            .t_arch_board
            .to_isometry()
            .map_err(|m| field("T_arch_board", m))?,
        t_arch_stage: file
            .t_arch_stage
            .to_isometry()
            .map_err(|m| field("T_arch_stage", m))?,
        plate: file.plate,
        tilt_rad: file.tilt_deg.to_radians(),
    };
    if !file.tilt_deg.is_finite() {
        return Err(field("tilt_deg", "must be a number".into()));
    }
    let dir = manifest.parent().unwrap_or(Path::new("."));
    let mut jobs = Vec::new();
    for (k, c) in file.captures.iter().enumerate() {
        for (name, image) in &c.images {
            let camera = rig
                .cameras
                .iter()
                .position(|d| &d.name == name)
                .ok_or_else(|| {
                    field(
                        &format!("captures[{k}].images.{name}"),
                        format!(
                            "the rig has no camera '{name}' (it has {})",
                            rig.cameras
                                .iter()
                                .map(|d| d.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    )
                })?;
            jobs.push((dir.join(image), camera, c.stage_steps));
        }
    }
    if jobs.is_empty() {
        return Err(field("captures", "no images".into()));
    }
    let detect = |(path, camera, steps): &(PathBuf, usize, [i64; 2])| -> Result<StageObservation> {
        let model = &rig.cameras[*camera].model;
        let size = crate::image::declared_size(path)?;
        if size != (model.width, model.height) {
            return Err(Error::invalid(
                path,
                "size",
                format!(
                    "{}x{}, but the rig's {} is {}x{}",
                    size.0, size.1, rig.cameras[*camera].name, model.width, model.height
                ),
            ));
        }
        let img = crate::image::read_image(path)?;
        let gray = gray_u8(&img, path)?;
        let found = find_marked_board(&gray, &target.board)
            .map_err(|why| Error::invalid(path, "board", why.to_string()))?;
        if found.corners.len() < MIN_VIEW_CORNERS {
            return Err(Error::invalid(
                path,
                "board",
                format!(
                    "{} corners identified, {MIN_VIEW_CORNERS} needed",
                    found.corners.len()
                ),
            ));
        }
        Ok(StageObservation {
            image: path.clone(),
            camera: *camera,
            stage_steps: *steps,
            corners: found.corners,
        })
    };
    let observations = arch3d_kernels::par::map(&jobs, threads, detect)
        .into_iter()
        .collect::<Result<Vec<_>>>()?;
    Ok((target, observations))
}

/// [`detect_stage_target`] over several manifests of the same target (the same board and
/// fixture), their observations together.
pub fn detect_stage_targets(
    manifests: &[PathBuf],
    rig: &Rig,
    threads: usize,
) -> Result<(StageTarget, Vec<StageObservation>)> {
    let mut all: Option<(StageTarget, Vec<StageObservation>)> = None;
    for path in manifests {
        let (target, observations) = detect_stage_target(path, rig, threads)?;
        match &mut all {
            None => all = Some((target, observations)),
            Some((first, seen)) => {
                if *first != target {
                    return Err(Error::invalid(
                        path,
                        "board",
                        format!(
                            "another target than {}'s (board, fixture poses, plate and tilt must agree)",
                            manifests[0].display()
                        ),
                    ));
                }
                seen.extend(observations);
            }
        }
    }
    all.ok_or_else(|| Error::Usage("no stage-target manifest given".into()))
}

/// A solved stage calibration and its report.
#[derive(Debug, Clone, PartialEq)]
pub struct StageFit {
    /// The calibration.
    pub calibration: StageCalibration,
    /// What the solve reached, parameter by parameter.
    pub report: StageCalibrationReport,
}

/// `arch3d-stage-calibration-report/1`: a stage calibration's fit and every parameter with its
/// standard deviation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageCalibrationReport {
    /// `arch3d-stage-calibration-report/1`.
    pub format: String,
    /// RMS reprojection error over every corner, pixels.
    pub rms_px: f64,
    /// Corners used.
    pub corners: usize,
    /// Solver iterations.
    pub iterations: usize,
    /// Per image: its RMS.
    pub views: Vec<StageViewRecord>,
    /// Every parameter (`yaw_deg`, `squareness_deg`, …) with its standard deviation.
    pub parameters: Vec<ParameterRecord>,
}

impl Versioned for StageCalibrationReport {
    const FORMAT: &'static str = "arch3d-stage-calibration-report/1";
}

/// One image of a stage calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageViewRecord {
    /// The image file.
    pub image: String,
    /// Stage position, motor steps.
    pub stage_steps: [i64; 2],
    /// Corners identified in it.
    pub corners: usize,
    /// Its RMS reprojection error, pixels.
    pub rms_px: f64,
}

/// Names, units and display scale of the twelve parameters, in solver order.
const PARAMETERS: [(&str, f64); 12] = [
    ("yaw_deg", 180.0 / std::f64::consts::PI),
    ("axis_x_pitch_deg", 180.0 / std::f64::consts::PI),
    ("squareness_deg", 180.0 / std::f64::consts::PI),
    ("axis_y_pitch_deg", 180.0 / std::f64::consts::PI),
    ("mm_per_step_x", 1e-3),
    ("mm_per_step_y", 1e-3),
    ("head_scanner_rx_deg", 180.0 / std::f64::consts::PI),
    ("head_scanner_ry_deg", 180.0 / std::f64::consts::PI),
    ("head_scanner_rz_deg", 180.0 / std::f64::consts::PI),
    ("head_scanner_tx_mm", 1.0),
    ("head_scanner_ty_mm", 1.0),
    ("head_scanner_tz_mm", 1.0),
];

/// The bundle: parameters [ψ, p_x, σ, p_y, k_x, k_y (mm per 1000 steps), r (rotation vector
/// applied before the start's `R_head_scanner`), t (mm)].
struct StageBundle<'a> {
    rig: &'a Rig,
    target: &'a StageTarget,
    observations: &'a [StageObservation],
    r_head_scanner_start: UnitQuaternion<f64>,
    rows: usize,
}

impl StageBundle<'_> {
    fn calibration(&self, x: &[f64]) -> StageCalibration {
        let (yaw, px, sq, py) = (x[0], x[1], x[2], x[3]);
        let axis_x = Vector3::new(px.cos() * yaw.cos(), px.cos() * yaw.sin(), px.sin());
        let axis_y = Vector3::new(
            -py.cos() * (yaw + sq).sin(),
            py.cos() * (yaw + sq).cos(),
            py.sin(),
        );
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(x[6], x[7], x[8]));
        StageCalibration {
            mm_per_step: [x[4] * 1e-3, x[5] * 1e-3],
            axis_x,
            axis_y,
            t_arch_stage: self.target.t_arch_stage,
            t_head_scanner: Isometry3::from_parts(
                Translation3::new(x[9], x[10], x[11]),
                r * self.r_head_scanner_start,
            ),
        }
    }

    fn residuals(&self, x: &[f64], out: &mut [f64]) {
        let cal = self.calibration(x);
        let t_board_arch = self.target.t_arch_board.inverse();
        let mut k = 0;
        for o in self.observations {
            let device = &self.rig.cameras[o.camera];
            let t_board_cam = t_board_arch
                * cal.t_arch_scanner(o.stage_steps, self.target.tilt_rad, self.target.plate)
                * device.t_scanner_device;
            let t_cam_board = t_board_cam.inverse();
            for (corner, pixel) in &o.corners {
                let p = t_cam_board * self.target.board.board().point(*corner);
                let q = device.model.project(&p).unwrap_or(Point2::new(1e6, 1e6));
                out[k] = q.x - pixel.x;
                out[k + 1] = q.y - pixel.y;
                k += 2;
            }
        }
    }
}

impl LeastSquares for StageBundle<'_> {
    fn parameter_count(&self) -> usize {
        PARAMETERS.len()
    }

    fn residual_count(&self) -> usize {
        self.rows
    }

    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        self.residuals(x, r);
        // Central differences: twelve parameters against thousands of corners cost little, and
        // the chain through the stage kinematics is long to write out by hand.
        let steps = [
            1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-7, 1e-5, 1e-5, 1e-5,
        ];
        let (mut plus, mut minus) = (vec![0.0; self.rows], vec![0.0; self.rows]);
        for (j, h) in steps.iter().enumerate() {
            let mut xp = x.to_vec();
            xp[j] += h;
            self.residuals(&xp, &mut plus);
            xp[j] -= 2.0 * h;
            self.residuals(&xp, &mut minus);
            for i in 0..self.rows {
                jac[(i, j)] = (plus[i] - minus[i]) / (2.0 * h);
            }
        }
    }

    fn residuals_per_observation(&self) -> usize {
        2
    }
}

/// Solves the stage calibration from the observations of `target` by cameras of `rig`.
pub fn calibrate_stage(
    rig: &Rig,
    target: &StageTarget,
    observations: &[StageObservation],
) -> Result<StageFit> {
    let start = closed_form_start(rig, target, observations)?;
    let rows = 2 * observations.iter().map(|o| o.corners.len()).sum::<usize>();
    let bundle = StageBundle {
        rig,
        target,
        observations,
        r_head_scanner_start: start.1,
        rows,
    };
    let mut lm = LmOptions::new(PARAMETERS.len());
    // Corners are good to a tenth of a pixel; a misidentified or smeared one is not averaged in.
    lm.loss = Loss::Huber { delta: 1.0 };
    let rep = levenberg_marquardt(&bundle, &start.0, &lm)?;
    let calibration = bundle.calibration(&rep.x);
    let mut views = Vec::new();
    let mut k = 0;
    for o in observations {
        let n = o.corners.len();
        let sum: f64 = rep.residuals[k..k + 2 * n].iter().map(|v| v * v).sum();
        views.push(StageViewRecord {
            image: o.image.display().to_string(),
            stage_steps: o.stage_steps,
            corners: n,
            rms_px: (sum / n as f64).sqrt(),
        });
        k += 2 * n;
    }
    let corners = rows / 2;
    // The solver's rotation is a correction to the start's; the report gives the whole of
    // R_head_scanner as a rotation vector (the σ is that of a small rotation about each axis).
    let mut values = rep.x.clone();
    let r = calibration.t_head_scanner.rotation.scaled_axis();
    values[6..9].copy_from_slice(r.as_slice());
    let parameters = PARAMETERS
        .iter()
        .enumerate()
        .map(|(i, (name, scale))| ParameterRecord {
            name: name.to_string(),
            value: values[i] * scale,
            std_dev: rep.std_dev[i] * scale,
        })
        .collect();
    Ok(StageFit {
        calibration,
        report: StageCalibrationReport {
            format: StageCalibrationReport::FORMAT.into(),
            rms_px: (rep.sum_squares / corners.max(1) as f64).sqrt(),
            corners,
            iterations: rep.iterations,
            views,
            parameters,
        },
    })
}

/// The start: each view's board pose by its homography and a pose refinement, the scanner's
/// rotation on the carriage averaged over the views, and the axes and the scanner's offset by
/// linear least squares on the scanner positions. Returns the solver's parameters and
/// `R_head_scanner`.
fn closed_form_start(
    rig: &Rig,
    target: &StageTarget,
    observations: &[StageObservation],
) -> Result<(Vec<f64>, UnitQuaternion<f64>)> {
    let board = target.board.board();
    let t_plate_stage = StageCalibration {
        mm_per_step: [1.0, 1.0],
        axis_x: Vector3::x(),
        axis_y: Vector3::y(),
        t_arch_stage: target.t_arch_stage,
        t_head_scanner: Isometry3::identity(),
    }
    .t_arch_plate_stage(target.plate);
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), target.tilt_rad);
    // Per view: Trans(A·s) · Ry(tilt) · T_head_scanner in the stage frame.
    let mut stage_scanner = Vec::new();
    for o in observations {
        let device = &rig.cameras[o.camera];
        let xy: Vec<Point2<f64>> = o
            .corners
            .iter()
            .map(|(k, _)| board.point(*k).xy())
            .collect();
        let normalised: Vec<Point2<f64>> = o
            .corners
            .iter()
            .map(|(_, p)| Point2::from(device.model.undistort_pixel(*p)))
            .collect();
        let h = zhang::homography(&xy, &normalised).ok_or_else(|| {
            Error::invalid(
                &o.image,
                "board",
                "no homography fits the identified corners",
            )
        })?;
        let (rot, t) = zhang::pose_from_homography(&nalgebra::Matrix3::identity(), &h);
        let guess = Isometry3::from_parts(t.into(), UnitQuaternion::from_rotation_matrix(&rot));
        let objects: Vec<Point3<f64>> = o.corners.iter().map(|(k, _)| board.point(*k)).collect();
        let pixels: Vec<Point2<f64>> = o.corners.iter().map(|(_, p)| *p).collect();
        let (t_cam_board, _) = refine_pose(&device.model, &objects, &pixels, &guess)?;
        let t_arch_scanner =
            target.t_arch_board * t_cam_board.inverse() * device.t_scanner_device.inverse();
        stage_scanner.push((o.stage_steps, t_plate_stage.inverse() * t_arch_scanner));
    }
    // R_head_scanner: the views' rotations (all alike but for noise) averaged as quaternions.
    let first = tilt.inverse() * stage_scanner[0].1.rotation;
    let mut sum = nalgebra::Vector4::zeros();
    for (_, m) in &stage_scanner {
        let q = tilt.inverse() * m.rotation;
        let sign = if q.coords.dot(&first.coords) < 0.0 {
            -1.0
        } else {
            1.0
        };
        sum += sign * q.coords;
    }
    let r_head_scanner = UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(sum));
    // t_i = A·s_i + Ry(tilt)·t_hs: nine unknowns, three equations per view.
    let n = stage_scanner.len();
    let mut a = DMatrix::zeros(3 * n, 9);
    let mut b = DVector::zeros(3 * n);
    for (i, (s, m)) in stage_scanner.iter().enumerate() {
        for d in 0..3 {
            a[(3 * i + d, d)] = s[0] as f64 * 1e-3;
            a[(3 * i + d, 3 + d)] = s[1] as f64 * 1e-3;
            a[(3 * i + d, 6 + d)] = 1.0;
            b[3 * i + d] = m.translation.vector[d];
        }
    }
    let svd = a.clone().svd(true, true);
    let spread = svd
        .singular_values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if !(spread > 1e-6) {
        return Err(Error::solve(
            "the stage positions do not move both axes: capture a grid of positions",
        ));
    }
    let sol = svd
        .solve(&b, 1e-12)
        .map_err(|m| Error::solve(format!("stage start: {m}")))?;
    let ax = Vector3::new(sol[0], sol[1], sol[2]);
    let ay = Vector3::new(sol[3], sol[4], sol[5]);
    let t_hs = tilt.inverse() * Vector3::new(sol[6], sol[7], sol[8]);
    let yaw = ax.y.atan2(ax.x);
    let along_y = (-ay.x).atan2(ay.y);
    let x0 = vec![
        yaw,
        (ax.z / ax.norm()).asin(),
        along_y - yaw,
        (ay.z / ay.norm()).asin(),
        ax.norm(),
        ay.norm(),
        0.0,
        0.0,
        0.0,
        t_hs.x,
        t_hs.y,
        t_hs.z,
    ];
    Ok((x0, r_head_scanner))
}
