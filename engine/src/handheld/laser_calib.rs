//! The laser plane from chessboard views with the line on the board (Tele-3D §IV.A): each
//! view's board pose from its corners, each line sample's camera ray met with that board's
//! plane, a plane fitted through all those points (total least squares), then refined with the
//! LM on the samples' distances in the image from where the plane's line on each board falls.
//! The result is the rig's plane and Eq. 6's `C_T_L`.
//!
//! Samples near a square's edge are left out: there the board's print changes under the stripe
//! and pulls its centre towards the white side. Samples on black squares are too faint for the
//! line kernel and never arrive.

use std::path::Path;

use nalgebra::{DMatrix, Isometry3, Point2, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::LaserPlane;
use crate::calib::camera::board_pose;
use crate::calib::Board;
use crate::camera::PinholeModel;
use crate::solve::{levenberg_marquardt, LmOptions, Loss, NumericProblem};
use crate::{Error, Result};

/// One station's observations.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserView {
    /// The view's name in errors and the report (its line image's path).
    pub name: String,
    /// The board's inner corners in the board image, [`Board::point`] order, pixels.
    pub corners: Vec<Point2<f64>>,
    /// The line's centres in the line image, pixels.
    pub line: Vec<Point2<f64>>,
}

/// Settings of [`calibrate_laser_plane`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserCalibOptions {
    /// Samples whose board point lies nearer a square's edge than this are left out, mm.
    pub edge_margin_mm: f64,
    /// A view with fewer samples on the board than this is refused (the line misses it).
    pub min_samples: usize,
}

impl Default for LaserCalibOptions {
    /// 0.15 mm from an edge (four σ of a 40 µm sheet, with room for the board pose's error);
    /// at least 20 samples a view.
    fn default() -> Self {
        Self {
            edge_margin_mm: 0.15,
            min_samples: 20,
        }
    }
}

/// One view in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserViewReport {
    /// The view.
    pub name: String,
    /// RMS reprojection error of the board's corners, pixels.
    pub board_rms_px: f64,
    /// Line samples found in the image.
    pub samples: usize,
    /// … of which on the board's print.
    pub on_board: usize,
    /// … of which away from the squares' edges, and used (none when too few are: the line
    /// ran along a row of edges, and the view is left out).
    pub used: usize,
    /// RMS image distance of the used samples from the fitted plane's line, pixels.
    pub rms_px: f64,
}

/// The calibrated plane.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserCalibration {
    /// The plane, camera frame.
    pub plane: LaserPlane,
    /// Eq. 6's `C_T_L` (laser frame whose XZ plane is the plane).
    pub c_t_l: Isometry3<f64>,
    /// RMS image distance of all used samples from the plane's lines, pixels.
    pub rms_px: f64,
    /// RMS distance of the samples' board points from the plane, mm.
    pub rms_mm: f64,
    /// Per view.
    pub views: Vec<LaserViewReport>,
}

/// A sample's board point in the camera frame, with its view's board normal (camera frame).
#[derive(Debug, Clone, Copy)]
struct Sample {
    point: Point3<f64>,
    board_normal: Vector3<f64>,
}

/// The distance from `x` (board frame, mm) to the nearest square edge of the printed squares,
/// or `None` outside them.
fn edge_distance(board: &Board, x: f64, y: f64) -> Option<f64> {
    let s = board.square;
    let inside = |v: f64, n: u32| v > -s && v < f64::from(n) * s;
    if !(inside(x, board.cols) && inside(y, board.rows)) {
        return None;
    }
    let to_edge = |v: f64| {
        let f = (v / s).rem_euclid(1.0);
        f.min(1.0 - f) * s
    };
    Some(to_edge(x).min(to_edge(y)))
}

/// The view's samples on its board's print (camera frame), and how many of those lie away
/// from the squares' edges (the first ones returned).
fn board_samples(
    model: &PinholeModel,
    t_cam_board: &Isometry3<f64>,
    board: &Board,
    line: &[Point2<f64>],
    margin_mm: f64,
) -> (Vec<Sample>, usize) {
    let t_board_cam = t_cam_board.inverse();
    let origin = t_board_cam * Point3::origin();
    let board_normal = t_cam_board.rotation * Vector3::z();
    let (mut clear, mut near_edge) = (Vec::new(), Vec::new());
    for pixel in line {
        let n = model.undistort_pixel(*pixel);
        let ray = t_board_cam.rotation * Vector3::new(n.x, n.y, 1.0);
        if ray.z.abs() < 1e-9 {
            continue;
        }
        let t = -origin.z / ray.z;
        if t <= 0.0 {
            continue;
        }
        let on_board = origin + ray * t;
        let Some(edge) = edge_distance(board, on_board.x, on_board.y) else {
            continue;
        };
        let sample = Sample {
            point: t_cam_board * on_board,
            board_normal,
        };
        if edge >= margin_mm {
            clear.push(sample);
        } else {
            near_edge.push(sample);
        }
    }
    let used = clear.len();
    clear.extend(near_edge);
    (clear, used)
}

/// The total-least-squares plane through `points` and the singular values of their spread.
fn fit_plane(points: &[Point3<f64>]) -> Option<(LaserPlane, Vector3<f64>)> {
    let centroid = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64;
    let mut m = DMatrix::<f64>::zeros(points.len(), 3);
    for (i, p) in points.iter().enumerate() {
        let d = p.coords - centroid;
        m.row_mut(i).copy_from(&d.transpose());
    }
    let svd = m.svd(false, true);
    let v_t = svd.v_t?;
    let mut order: Vec<usize> = (0..3).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let row = v_t.row(order[2]);
    let normal = Vector3::new(row[0], row[1], row[2]);
    let spread = Vector3::new(
        svd.singular_values[order[0]],
        svd.singular_values[order[1]],
        svd.singular_values[order[2]],
    );
    Some((
        LaserPlane::through(&Point3::from(centroid), &normal)?.canonical(),
        spread,
    ))
}

/// The LM problem: the plane as two tilts of a start normal and an offset.
struct PlaneProblem<'a> {
    samples: &'a [Sample],
    start: LaserPlane,
    basis: [Vector3<f64>; 2],
    focal_px: f64,
}

impl PlaneProblem<'_> {
    fn plane(&self, x: &[f64]) -> LaserPlane {
        let n = (self.start.n() + self.basis[0] * x[0] + self.basis[1] * x[1]).normalize();
        LaserPlane {
            normal: n.into(),
            offset_mm: x[2],
        }
    }

    /// A sample's image distance from the plane's line on its board: the distance within the
    /// board from the line (the plane distance over the sine of the planes' angle), seen at
    /// the sample's depth.
    fn residual(&self, plane: &LaserPlane, s: &Sample) -> f64 {
        let n = plane.n();
        let sine = (n - s.board_normal * n.dot(&s.board_normal))
            .norm()
            .max(1e-6);
        plane.distance(&s.point) / sine * self.focal_px / s.point.z
    }

    fn residuals(&self, x: &[f64], r: &mut [f64]) {
        let plane = self.plane(x);
        for (ri, s) in r.iter_mut().zip(self.samples) {
            *ri = self.residual(&plane, s);
        }
    }
}

/// Fits the laser plane to `views` of `board` seen by `model`. Refuses a view whose corners
/// give no pose or whose line does not cross the board, and a set of views whose lines all lie
/// along one line (the board never tilted or moved).
pub fn calibrate_laser_plane(
    model: &PinholeModel,
    board: &Board,
    views: &[LaserView],
    options: &LaserCalibOptions,
) -> Result<LaserCalibration> {
    let mut samples: Vec<Sample> = Vec::new();
    let mut per_view = Vec::with_capacity(views.len());
    let mut reports = Vec::with_capacity(views.len());
    for view in views {
        let (t_cam_board, board_rms_px) = board_pose(model, board, &view.corners)
            .map_err(|e| Error::invalid(Path::new(&view.name), "board pose", e.to_string()))?;
        let (on_print, clear) = board_samples(
            model,
            &t_cam_board,
            board,
            &view.line,
            options.edge_margin_mm,
        );
        if on_print.len() < options.min_samples {
            return Err(Error::invalid(Path::new(&view.name), "laser line", format!(
                "the line never crosses the board ({} of {} line samples on its print, at least {} needed): aim the line across the board or leave this view out",
                on_print.len(),
                view.line.len(),
                options.min_samples
            )));
        }
        let mut report = LaserViewReport {
            name: view.name.clone(),
            board_rms_px,
            samples: view.line.len(),
            on_board: on_print.len(),
            used: clear,
            rms_px: 0.0,
        };
        if clear < options.min_samples {
            // The line runs along a row of squares' edges: every sample is pulled by the print.
            report.used = 0;
            reports.push(report);
            per_view.push(samples.len()..samples.len());
            continue;
        }
        let on_board = &on_print[..clear];
        per_view.push(samples.len()..samples.len() + on_board.len());
        reports.push(report);
        samples.extend_from_slice(on_board);
    }
    let usable = reports.iter().filter(|r| r.used > 0).count();
    if usable < 2 {
        return Err(Error::solve(format!(
            "{usable} of {} views with the line clear of the squares' edges: the plane needs it on at least two boards at different tilts",
            views.len()
        )));
    }
    let points: Vec<Point3<f64>> = samples.iter().map(|s| s.point).collect();
    let (start, spread) =
        fit_plane(&points).ok_or_else(|| Error::solve("no plane fits the line's points"))?;
    // All points along one line (every board the same plane) leave the plane free to turn
    // about it: the second spread is then no larger than the noise across the plane.
    if spread.y < 10.0 * spread.z || spread.y < 1e-3 * spread.x {
        return Err(Error::solve(format!(
            "the line's points lie along one line (spread {:.3} / {:.3} / {:.3} mm): tilt and move the board between views",
            spread.x, spread.y, spread.z
        )));
    }
    let n = start.n();
    let e1 = n
        .cross(&Vector3::x())
        .try_normalize(1e-6)
        .unwrap_or_else(|| n.cross(&Vector3::y()).normalize());
    let e2 = n.cross(&e1);
    let problem = PlaneProblem {
        samples: &samples,
        start,
        basis: [e1, e2],
        focal_px: 0.5 * (model.fx + model.fy),
    };
    let mut lm = LmOptions::new(3);
    lm.loss = Loss::Huber { delta: 1.0 };
    let numeric = NumericProblem {
        parameters: 3,
        residuals: samples.len(),
        per_observation: 1,
        step: 1e-7,
        f: |x: &[f64], r: &mut [f64]| problem.residuals(x, r),
    };
    let rep = levenberg_marquardt(&numeric, &[0.0, 0.0, start.offset_mm], &lm)?;
    let plane = problem.plane(&rep.x);
    let rms = |range: std::ops::Range<usize>| {
        let r = &rep.residuals[range];
        (r.iter().map(|v| v * v).sum::<f64>() / r.len().max(1) as f64).sqrt()
    };
    for (report, range) in reports.iter_mut().zip(&per_view) {
        report.rms_px = rms(range.clone());
    }
    let rms_mm = (samples
        .iter()
        .map(|s| plane.distance(&s.point).powi(2))
        .sum::<f64>()
        / samples.len() as f64)
        .sqrt();
    Ok(LaserCalibration {
        plane,
        c_t_l: plane.c_t_l(),
        rms_px: rms(0..samples.len()),
        rms_mm,
        views: reports,
    })
}

/// `rig` with its handheld block's laser plane set to `plane`: the block kept otherwise, or
/// made with the sensor at `sensor_offset_mm` (from the scanner's drawing, camera frame) when
/// the rig has none. `rig_path` names the rig in errors.
pub fn rig_with_laser_plane(
    rig: &crate::rig::Rig,
    rig_path: &Path,
    plane: LaserPlane,
    sensor_offset_mm: Option<[f64; 3]>,
) -> Result<crate::rig::Rig> {
    let mut out = rig.clone();
    out.handheld = Some(match (&rig.handheld, sensor_offset_mm) {
        (Some(h), offset) => crate::rig::HandheldMount {
            laser_plane: plane,
            sensor_offset_mm: offset.unwrap_or(h.sensor_offset_mm),
            ..h.clone()
        },
        (None, Some(offset)) => crate::rig::HandheldMount {
            laser_plane: plane,
            r_sensor_camera: None,
            sensor_offset_mm: offset,
            magnetometer: None,
            accelerometer: None,
        },
        (None, None) => {
            return Err(Error::invalid(
                rig_path,
                "handheld",
                "no handheld block: give the IMU's place on the scanner (--sensor-offset-mm, camera frame, from its drawing)",
            ))
        }
    });
    Ok(out)
}

/// `arch3d-laser-calibration/1`: what `arch3d calibrate laser` found, for the record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaserCalibrationReport {
    /// `arch3d-laser-calibration/1`.
    pub format: String,
    /// The plane, camera frame.
    pub plane: LaserPlane,
    /// Eq. 6's `C_T_L`.
    #[serde(rename = "C_T_L")]
    pub c_t_l: crate::formats::PoseRowMajor,
    /// RMS image distance of the used samples from the plane's lines, pixels.
    pub rms_px: f64,
    /// RMS distance of their board points from the plane, mm.
    pub rms_mm: f64,
    /// Per view.
    pub views: Vec<LaserViewReport>,
}

impl crate::formats::Versioned for LaserCalibrationReport {
    const FORMAT: &'static str = "arch3d-laser-calibration/1";
}

impl LaserCalibration {
    /// The report.
    pub fn report(&self) -> LaserCalibrationReport {
        LaserCalibrationReport {
            format: <LaserCalibrationReport as crate::formats::Versioned>::FORMAT.into(),
            plane: self.plane,
            c_t_l: crate::formats::PoseRowMajor::of(&self.c_t_l),
            rms_px: self.rms_px,
            rms_mm: self.rms_mm,
            views: self.views.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edges_and_the_outside_of_the_print_are_told() {
        let board = Board {
            cols: 4,
            rows: 3,
            square: 2.0,
        };
        assert_eq!(edge_distance(&board, -2.5, 1.0), None);
        assert_eq!(edge_distance(&board, 8.5, 1.0), None);
        assert!((edge_distance(&board, 1.0, 1.0).unwrap() - 1.0).abs() < 1e-12);
        assert!((edge_distance(&board, 3.9, 1.0).unwrap() - 0.1).abs() < 1e-9);
        assert!((edge_distance(&board, -1.7, 5.0).unwrap() - 0.3).abs() < 1e-9);
    }

    #[test]
    fn a_plane_is_fitted_through_points_on_it() {
        let truth = LaserPlane::through(&Point3::new(0.0, 1.0, 20.0), &Vector3::new(0.0, 0.9, 0.4))
            .unwrap();
        let e1 = truth.n().cross(&Vector3::x()).normalize();
        let e2 = truth.n().cross(&e1);
        let foot = Point3::from(truth.n() * truth.offset_mm);
        let points: Vec<Point3<f64>> = (0..50)
            .map(|k| foot + e1 * (k % 7) as f64 + e2 * (k / 7) as f64)
            .collect();
        let (fit, spread) = fit_plane(&points).unwrap();
        let truth = truth.canonical();
        // acos near 1 resolves angles to about 1e-8 rad.
        assert!(fit.angle_to(&truth) < 1e-7 && (fit.offset_mm - truth.offset_mm).abs() < 1e-9);
        assert!(spread.z < 1e-9 && spread.y > 1.0);
    }
}
