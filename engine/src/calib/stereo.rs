//! Stereo calibration: two cameras and their relative pose `T_right_left`, refined jointly over
//! every pair of views of one board, with the intrinsics free or held fixed.

use nalgebra::{DMatrix, Isometry3, Point3, Translation3, Vector3};

use crate::calib::camera::{calibrate_planar, CameraCalibration, CameraOptions};
use crate::calib::corners::{Board, CornerSet};
use crate::calib::params::{pack_pose, skew, step_pose, unpack_pose};
use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::solve::{levenberg_marquardt, LeastSquares, LmOptions};

/// The result of [`calibrate_stereo`].
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCalibration {
    /// Left camera.
    pub left: PinholeModel,
    /// Right camera.
    pub right: PinholeModel,
    /// `T_right_left`: left-camera coordinates into the right camera's frame.
    pub t_right_left: Isometry3<f64>,
    /// RMS reprojection error over the corners of both cameras, sqrt(Σ‖e‖² / corners).
    pub rms_px: f64,
    /// Standard deviation of the baseline length, in the board's length unit.
    pub baseline_std: f64,
    /// Solver iterations.
    pub iterations: usize,
}

const INTR: usize = 9;

struct Pair<'a> {
    /// Per view, the board points both cameras' corners of that view see, in order.
    objects: &'a [Vec<Point3<f64>>],
    left: &'a CornerSet,
    right: &'a CornerSet,
}

fn model_of(x: &[f64], o: usize, size: (u32, u32)) -> PinholeModel {
    PinholeModel::from_parameters(size.0, size.1, &x[o..o + INTR])
}

/// Layout: left intrinsics, right intrinsics, T_right_left, then T_left_board per view.
impl LeastSquares for Pair<'_> {
    fn parameter_count(&self) -> usize {
        2 * INTR + 6 + 6 * self.left.views.len()
    }
    fn residual_count(&self) -> usize {
        4 * self.objects.iter().map(Vec::len).sum::<usize>()
    }
    fn residuals_per_observation(&self) -> usize {
        2
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        jac.fill(0.0);
        let (ml, mr) = (
            model_of(x, 0, self.left.image_size),
            model_of(x, INTR, self.right.image_size),
        );
        let rel = unpack_pose(x, 2 * INTR);
        let rrel = rel.rotation.to_rotation_matrix().into_inner();
        let mut row = 0;
        for v in 0..self.left.views.len() {
            let o = 2 * INTR + 6 + 6 * v;
            let pose = unpack_pose(x, o);
            for (k, p) in self.objects[v].iter().enumerate() {
                let pl = pose * p;
                let pr = rel * pl;
                for (side, (model, q, obs)) in [
                    (&ml, pl, self.left.views[v].corners[k]),
                    (&mr, pr, self.right.views[v].corners[k]),
                ]
                .into_iter()
                .enumerate()
                {
                    let Some(pix) = model.project(&q) else {
                        r[row] = 1e6;
                        r[row + 1] = 1e6;
                        row += 2;
                        continue;
                    };
                    r[row] = pix.x - obs.x;
                    r[row + 1] = pix.y - obs.y;
                    let ji = model.project_jacobian_intrinsics(&q);
                    let jp = model.project_jacobian_point(&q);
                    // Left perturbation of the view pose moves pl by δω × pl + δt; in the right
                    // camera that arrives rotated by R_rel.
                    let (dview_rot, dview_t) = if side == 0 {
                        (jp * (-skew(&pl.coords)), jp)
                    } else {
                        (jp * rrel * (-skew(&pl.coords)), jp * rrel)
                    };
                    for kk in 0..2 {
                        for c in 0..INTR {
                            jac[(row + kk, side * INTR + c)] = ji[(kk, c)];
                        }
                        for c in 0..3 {
                            jac[(row + kk, o + c)] = dview_rot[(kk, c)];
                            jac[(row + kk, o + 3 + c)] = dview_t[(kk, c)];
                        }
                        if side == 1 {
                            let drel_rot = jp * (-skew(&pr.coords));
                            for c in 0..3 {
                                jac[(row + kk, 2 * INTR + c)] = drel_rot[(kk, c)];
                                jac[(row + kk, 2 * INTR + 3 + c)] = jp[(kk, c)];
                            }
                        }
                    }
                    row += 2;
                }
            }
        }
    }
    fn retract(&self, x: &[f64], d: &[f64]) -> Vec<f64> {
        let mut out: Vec<f64> = x.iter().zip(d).map(|(a, b)| a + b).collect();
        for i in 0..1 + self.left.views.len() {
            let o = 2 * INTR + 6 * i;
            out[o..o + 6].copy_from_slice(&step_pose(x, d, o));
        }
        out
    }
}

/// A board of this kind looks the same after a half turn, so a detector may number a view's
/// corners from either end, and the two cameras need not agree. Per pair, keeps the right
/// view's numbering or turns it (and its pose) so that the relative pose agrees with the
/// consensus of all pairs.
fn align_half_turns(
    board: &Board,
    left: &[(String, Isometry3<f64>)],
    right: &mut [(String, Isometry3<f64>)],
    set: &CornerSet,
) -> CornerSet {
    let (w, h) = (
        f64::from(board.cols - 1) * board.square,
        f64::from(board.rows - 1) * board.square,
    );
    let half_turn = Isometry3::new(
        Vector3::new(w, h, 0.0),
        Vector3::new(0.0, 0.0, std::f64::consts::PI),
    );
    let rel = |i: usize, turned: bool| {
        let r = if turned {
            right[i].1 * half_turn
        } else {
            right[i].1
        };
        r * left[i].1.inverse()
    };
    let close = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
        (a.rotation.inverse() * b.rotation).angle() < 5f64.to_radians()
            && (a.translation.vector - b.translation.vector).norm()
                < 0.2 * a.translation.vector.norm().max(board.square)
    };
    let n = left.len();
    let candidates: Vec<(usize, bool)> = (0..n).flat_map(|i| [(i, false), (i, true)]).collect();
    let support = |c: &(usize, bool)| {
        let r = rel(c.0, c.1);
        (0..n)
            .filter(|&j| close(&r, &rel(j, false)) || close(&r, &rel(j, true)))
            .count()
    };
    let best = candidates
        .iter()
        .max_by_key(|c| support(c))
        .copied()
        .unwrap_or((0, false));
    let reference = rel(best.0, best.1);
    let turn: Vec<bool> = (0..n)
        .map(|i| {
            let d = |r: &Isometry3<f64>| {
                (r.translation.vector - reference.translation.vector).norm()
                    + board.square * (reference.rotation.inverse() * r.rotation).angle()
            };
            d(&rel(i, true)) < d(&rel(i, false))
        })
        .collect();
    let mut out = set.clone();
    for (i, t) in turn.into_iter().enumerate() {
        if t {
            right[i].1 *= half_turn;
            out.views[i].corners.reverse();
        }
    }
    out
}

/// The largest RMS reprojection error of a stereo pair that is not a wrong pairing: subpixel
/// chessboard corners of one rigid pair refine to below a pixel; views paired in the wrong
/// order leave tens of pixels.
pub const MAX_PAIR_RMS_PX: f64 = 3.0;

/// The shortest baseline, as a share of the board's diagonal, of a pair that is two viewpoints:
/// the same images on both sides give zero, and below a hundredth of the board's size the depth
/// error would be a hundred times the corners' own.
pub const MIN_BASELINE_BOARD_SHARE: f64 = 0.01;

/// An error unless a refined pair is plausibly two cameras seeing one board.
fn check_plausible(board: &Board, rms_px: f64, baseline: f64) -> Result<()> {
    if !(rms_px <= MAX_PAIR_RMS_PX) {
        return Err(Error::solve_reached(
            format!(
                "the views do not fit one rigid pair (RMS above {MAX_PAIR_RMS_PX} px): are the left and right images given in the same order?"
            ),
            format!("RMS {rms_px:.2} px, baseline {baseline:.1}"),
        ));
    }
    let diagonal =
        board.square * f64::from(board.cols.max(1) - 1).hypot(f64::from(board.rows.max(1) - 1));
    if !(baseline >= MIN_BASELINE_BOARD_SHARE * diagonal) {
        return Err(Error::solve_reached(
            "the two sides see the board from one viewpoint (the same images on both sides?)",
            format!("baseline {baseline:.3}, board diagonal {diagonal:.1}"),
        ));
    }
    Ok(())
}

/// Calibrates a stereo pair from corners of the same board views (view i of `left` pairs with
/// view i of `right`, every inner corner seen); `fixed` holds the intrinsics given instead of
/// estimating them. Refuses a result that is not two cameras seeing one board
/// ([`MAX_PAIR_RMS_PX`], [`MIN_BASELINE_BOARD_SHARE`]).
pub fn calibrate_stereo(
    board: &Board,
    left: &CornerSet,
    right: &CornerSet,
    options: &CameraOptions,
    fixed: Option<(PinholeModel, PinholeModel)>,
) -> Result<StereoCalibration> {
    check_pairs(left, right)?;
    let objects = vec![
        (0..board.corner_count())
            .map(|k| board.point(k))
            .collect::<Vec<_>>();
        left.views.len()
    ];
    let cl = calibrate_planar(&objects, left, options)?;
    let mut cr = calibrate_planar(&objects, right, options)?;
    let right = &align_half_turns(board, &cl.poses, &mut cr.poses, right);
    refine_pair(board, &objects, (left, right), (cl, cr), options, fixed)
}

/// Calibrates a stereo pair from views in which each side saw the same subset of the board's
/// corners, numbered alike on both sides (as when one side's corners are mapped from the
/// other's): per view, `objects` are the board points and `left`/`right` the pixels where
/// each camera saw them. Refuses an implausible result as [`calibrate_stereo`] does.
pub fn calibrate_stereo_planar(
    board: &Board,
    objects: &[Vec<Point3<f64>>],
    left: &CornerSet,
    right: &CornerSet,
    options: &CameraOptions,
) -> Result<StereoCalibration> {
    check_pairs(left, right)?;
    let cl = calibrate_planar(objects, left, options)?;
    let cr = calibrate_planar(objects, right, options)?;
    refine_pair(board, objects, (left, right), (cl, cr), options, None)
}

fn check_pairs(left: &CornerSet, right: &CornerSet) -> Result<()> {
    if left.views.len() != right.views.len() {
        return Err(Error::Usage(format!(
            "{} left views but {} right views: stereo needs pairs",
            left.views.len(),
            right.views.len()
        )));
    }
    Ok(())
}

/// Refines both cameras and `T_right_left` jointly from the single-camera calibrations.
fn refine_pair(
    board: &Board,
    objects: &[Vec<Point3<f64>>],
    (left, right): (&CornerSet, &CornerSet),
    (cl, cr): (CameraCalibration, CameraCalibration),
    options: &CameraOptions,
    fixed: Option<(PinholeModel, PinholeModel)>,
) -> Result<StereoCalibration> {
    let (ml, mr) = fixed.unwrap_or((cl.model.clone(), cr.model.clone()));
    // Start T_right_left from the per-view estimates: the one of median x translation.
    let rels: Vec<Isometry3<f64>> = cl
        .poses
        .iter()
        .zip(&cr.poses)
        .map(|((_, l), (_, r))| r * l.inverse())
        .collect();
    let mut by_t: Vec<usize> = (0..rels.len()).collect();
    by_t.sort_by(|&a, &b| {
        rels[a]
            .translation
            .vector
            .x
            .total_cmp(&rels[b].translation.vector.x)
    });
    let rel0 = rels[by_t[by_t.len() / 2]];
    let mut x0: Vec<f64> = ml.parameters().into_iter().chain(mr.parameters()).collect();
    x0.extend(pack_pose(&rel0));
    for (_, p) in &cl.poses {
        x0.extend(pack_pose(p));
    }
    let problem = Pair {
        objects,
        left,
        right,
    };
    let mut lm = LmOptions::new(problem.parameter_count());
    lm.loss = options.loss;
    if fixed.is_some() {
        for i in 0..2 * INTR {
            lm.bounds[i] = (x0[i], x0[i]);
        }
    } else {
        // The same coefficients as the single-camera fits: those fixed there stay fixed.
        for (side, cal) in [&cl, &cr].into_iter().enumerate() {
            for (i, (_, v, sd)) in cal.parameters.iter().enumerate() {
                if *sd == 0.0 {
                    lm.bounds[side * INTR + i] = (*v, *v);
                }
            }
        }
    }
    let rep = levenberg_marquardt(&problem, &x0, &lm)?;
    let n = (rep.residuals.len() / 2) as f64;
    let t = unpack_pose(&rep.x, 2 * INTR);
    let dir = t.translation.vector.normalize();
    let sd = &rep.std_dev[2 * INTR + 3..2 * INTR + 6];
    let baseline_std = (dir.x * dir.x * sd[0] * sd[0]
        + dir.y * dir.y * sd[1] * sd[1]
        + dir.z * dir.z * sd[2] * sd[2])
        .sqrt();
    let rms_px = (rep.sum_squares / n).sqrt();
    check_plausible(board, rms_px, t.translation.vector.norm())?;
    Ok(StereoCalibration {
        left: model_of(&rep.x, 0, left.image_size),
        right: model_of(&rep.x, INTR, right.image_size),
        t_right_left: Isometry3::from_parts(Translation3::from(t.translation.vector), t.rotation),
        rms_px,
        baseline_std,
        iterations: rep.iterations,
    })
}
