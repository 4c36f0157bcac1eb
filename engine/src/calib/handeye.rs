//! Robot–world hand–eye calibration, `A_i X = Z B_i`: A_i = `T_cam_world` (board pose seen by
//! the camera), B_i = `T_gripper_base` (robot pose), X = `T_world_base`, Z = `T_cam_gripper`.
//! Tele-3D's W_T_C = W_T_T · T_T_R · R_T_C is the same relation with the tracker in the robot's
//! place.
//!
//! A closed-form start (rotations from the null space of the Kronecker system, then translations
//! by linear least squares) is refined over all poses by [`levenberg_marquardt`] on the
//! reprojection error of the board corners: the corners the camera saw, A_i p, against the ones
//! the robot chain predicts, Z B_i X⁻¹ p.

use std::path::Path;

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::calib::corners::Board;
use crate::calib::params::{pack_pose, skew, step_pose, unpack_pose};
use crate::camera::PinholeModel;
use crate::error::{Error, Result};
use crate::solve::{levenberg_marquardt, LeastSquares, LmOptions};

/// A solved hand–eye problem.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEye {
    /// `T_world_base`.
    pub x: Isometry3<f64>,
    /// `T_cam_gripper`.
    pub z: Isometry3<f64>,
    /// RMS reprojection error of the board corners through the robot chain, pixels.
    pub rms_px: f64,
    /// Solver iterations.
    pub iterations: usize,
}

fn isometry(r: Matrix3<f64>, t: Vector3<f64>) -> Isometry3<f64> {
    let rot = Rotation3::from_matrix(&r);
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Orthonormalises a near-rotation (SVD), with determinant +1.
fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (
        svd.u.unwrap_or_else(Matrix3::identity),
        svd.v_t.unwrap_or_else(Matrix3::identity),
    );
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    r
}

/// The rotations of the closed-form start, `R_A R_X = R_Z R_B`, from the rotations of pose
/// pairs (A_i, B_i): `(R_X, R_Z)`. Alone it is the rotation-only hand–eye of a sensor that
/// measures orientation (Tele-3D's attitude sensor).
pub fn closed_form_rotations(
    a: &[UnitQuaternion<f64>],
    b: &[UnitQuaternion<f64>],
) -> Result<(Matrix3<f64>, Matrix3<f64>)> {
    if a.len() != b.len() || a.len() < 3 {
        return Err(Error::solve(format!(
            "hand–eye needs at least 3 pose pairs, given {} and {}",
            a.len(),
            b.len()
        )));
    }
    // R_A R_X = R_Z R_B  ⇔  (I ⊗ R_A) vec(R_X) − (R_Bᵀ ⊗ I) vec(R_Z) = 0 (column-major vec).
    let n = a.len();
    let mut k = DMatrix::<f64>::zeros(9 * n, 18);
    for i in 0..n {
        let ra = a[i].to_rotation_matrix().into_inner();
        let rb = b[i].to_rotation_matrix().into_inner();
        for bc in 0..3 {
            for br in 0..3 {
                for r in 0..3 {
                    for c in 0..3 {
                        // (I ⊗ R_A): block (bc, bc) is R_A.
                        if br == bc {
                            k[(9 * i + 3 * br + r, 3 * bc + c)] += ra[(r, c)];
                        }
                        // (R_Bᵀ ⊗ I): block (br, bc) is R_B[bc, br] · I.
                        if r == c {
                            k[(9 * i + 3 * br + r, 9 + 3 * bc + c)] -= rb[(bc, br)];
                        }
                    }
                }
            }
        }
    }
    let v = crate::solve::null_vector(&k);
    let mx = Matrix3::from_column_slice(&v.as_slice()[0..9]);
    let mz = Matrix3::from_column_slice(&v.as_slice()[9..18]);
    // The null vector has an arbitrary scale and sign: fix them so that R_X is a rotation.
    let s = mx.determinant().signum() / mx.determinant().abs().cbrt();
    Ok((nearest_rotation(&(mx * s)), nearest_rotation(&(mz * s))))
}

/// The closed-form start from pose pairs (A_i, B_i).
pub fn closed_form(
    a: &[Isometry3<f64>],
    b: &[Isometry3<f64>],
) -> Result<(Isometry3<f64>, Isometry3<f64>)> {
    let rotations = |poses: &[Isometry3<f64>]| poses.iter().map(|p| p.rotation).collect::<Vec<_>>();
    let (rx, rz) = closed_form_rotations(&rotations(a), &rotations(b))?;
    let n = a.len();
    // R_A t_X − t_Z = R_Z t_B − t_A.
    let mut m = DMatrix::<f64>::zeros(3 * n, 6);
    let mut rhs = nalgebra::DVector::zeros(3 * n);
    for i in 0..n {
        let ra = a[i].rotation.to_rotation_matrix().into_inner();
        let r = rz * b[i].translation.vector - a[i].translation.vector;
        for row in 0..3 {
            for c in 0..3 {
                m[(3 * i + row, c)] = ra[(row, c)];
            }
            m[(3 * i + row, 3 + row)] = -1.0;
            rhs[3 * i + row] = r[row];
        }
    }
    let t = m
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .map_err(|e| Error::solve(format!("hand–eye translations: {e}")))?;
    Ok((
        isometry(rx, Vector3::new(t[0], t[1], t[2])),
        isometry(rz, Vector3::new(t[3], t[4], t[5])),
    ))
}

/// Parameters: W = X⁻¹ = `T_base_world` then Z, each as rotation vector + translation, with left
/// perturbations exp(δ)·T.
struct Chain<'a> {
    a: &'a [Isometry3<f64>],
    b: &'a [Isometry3<f64>],
    model: &'a PinholeModel,
    board: Vec<Point3<f64>>,
}

impl LeastSquares for Chain<'_> {
    fn parameter_count(&self) -> usize {
        12
    }
    fn residual_count(&self) -> usize {
        2 * self.a.len() * self.board.len()
    }
    fn residuals_per_observation(&self) -> usize {
        2
    }
    fn evaluate(&self, x: &[f64], r: &mut [f64], jac: &mut DMatrix<f64>) {
        let (w, z) = (unpack_pose(x, 0), unpack_pose(x, 6));
        let mut row = 0;
        for (a, b) in self.a.iter().zip(self.b) {
            let zb = z * b;
            for p in &self.board {
                let s = w * p;
                let q = zb * s;
                let (seen, predicted) = (self.model.project(&(a * p)), self.model.project(&q));
                let (Some(seen), Some(predicted)) = (seen, predicted) else {
                    r[row] = 1e6;
                    r[row + 1] = 1e6;
                    row += 2;
                    continue;
                };
                r[row] = predicted.x - seen.x;
                r[row + 1] = predicted.y - seen.y;
                let jp = self.model.project_jacobian_point(&q);
                let rzb = zb.rotation.to_rotation_matrix().into_inner();
                let dw_rot = jp * rzb * (-skew(&s.coords));
                let dw_t = jp * rzb;
                let dz_rot = jp * (-skew(&q.coords));
                for kk in 0..2 {
                    for c in 0..3 {
                        jac[(row + kk, c)] = dw_rot[(kk, c)];
                        jac[(row + kk, 3 + c)] = dw_t[(kk, c)];
                        jac[(row + kk, 6 + c)] = dz_rot[(kk, c)];
                        jac[(row + kk, 9 + c)] = jp[(kk, c)];
                    }
                }
                row += 2;
            }
        }
    }
    fn retract(&self, x: &[f64], d: &[f64]) -> Vec<f64> {
        [step_pose(x, d, 0), step_pose(x, d, 6)].concat()
    }
}

/// Solves `A_i X = Z B_i`: closed form, then the reprojection refinement with the camera `model`
/// and the `board` the camera saw.
pub fn calibrate(
    a: &[Isometry3<f64>],
    b: &[Isometry3<f64>],
    model: &PinholeModel,
    board: &Board,
) -> Result<HandEye> {
    let (x0, z0) = closed_form(a, b)?;
    let chain = Chain {
        a,
        b,
        model,
        board: (0..board.corner_count()).map(|k| board.point(k)).collect(),
    };
    let start = [pack_pose(&x0.inverse()), pack_pose(&z0)].concat();
    let rep = levenberg_marquardt(&chain, &start, &LmOptions::new(12))?;
    let n = (rep.residuals.len() / 2) as f64;
    Ok(HandEye {
        x: unpack_pose(&rep.x, 0).inverse(),
        z: unpack_pose(&rep.x, 6),
        rms_px: (rep.sum_squares / n).sqrt(),
        iterations: rep.iterations,
    })
}

/// A rotation printed with about six digits: orthonormal to 1e-4, then projected onto SO(3).
fn text_rotation(path: &Path, field: &str, r: Matrix3<f64>) -> Result<Matrix3<f64>> {
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if !(err < 1e-4) || !(r.determinant() > 0.0) {
        return Err(Error::invalid(
            path,
            field,
            format!("not a rotation (|RᵀR − I| = {err:.2e})"),
        ));
    }
    Ok(nearest_rotation(&r))
}

fn numbers(path: &Path) -> Result<Vec<String>> {
    let text =
        crate::fsutil::read_to_string_limited(path, crate::fsutil::limits::DESCRIPTION_BYTES)?;
    Ok(text.split_whitespace().map(str::to_string).collect())
}

fn parse(path: &Path, field: &str, tok: Option<&String>) -> Result<f64> {
    let tok = tok.ok_or_else(|| Error::invalid(path, field, "file ends early"))?;
    tok.parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| Error::invalid(path, field, format!("not a number: '{tok}'")))
}

/// Reads Tabb's robot poses: a count, then that many 4×4 row-major matrices (`T_gripper_base`).
pub fn read_robot_poses(path: &Path) -> Result<Vec<Isometry3<f64>>> {
    let toks = numbers(path)?;
    let count = parse(path, "count", toks.first())? as usize;
    (0..count)
        .map(|i| {
            let v: Vec<f64> = (0..16)
                .map(|k| parse(path, &format!("pose {i}"), toks.get(1 + 16 * i + k)))
                .collect::<Result<_>>()?;
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            text_rotation(path, &format!("pose {i}"), r)
                .map(|r| isometry(r, Vector3::new(v[3], v[7], v[11])))
        })
        .collect()
}

/// Reads Tabb's camera poses: a count, then per image a name, K (3×3), R (3×3), t and 8
/// distortion terms; returns `T_cam_world` per image and the camera model of the first line.
pub fn read_camera_poses(
    path: &Path,
    image_size: (u32, u32),
) -> Result<(Vec<Isometry3<f64>>, PinholeModel)> {
    let toks = numbers(path)?;
    let count = parse(path, "count", toks.first())? as usize;
    let per = 1 + 9 + 9 + 3 + 8;
    let mut poses = Vec::with_capacity(count);
    let mut model = None;
    for i in 0..count {
        let base = 1 + per * i;
        let name = toks.get(base).cloned().unwrap_or_default();
        let f = |k: usize| parse(path, &format!("{name} value {k}"), toks.get(base + 1 + k));
        let v: Vec<f64> = (0..per - 1).map(f).collect::<Result<_>>()?;
        let r = Matrix3::new(v[9], v[10], v[11], v[12], v[13], v[14], v[15], v[16], v[17]);
        poses.push(isometry(
            text_rotation(path, &format!("{name} R"), r)?,
            Vector3::new(v[18], v[19], v[20]),
        ));
        model.get_or_insert(PinholeModel {
            width: image_size.0,
            height: image_size.1,
            fx: v[0],
            fy: v[4],
            cx: v[2],
            cy: v[5],
            dist: [v[21], v[22], v[23], v[24], v[25]],
        });
    }
    let model = model.ok_or_else(|| Error::invalid(path, "count", "no camera poses"))?;
    Ok((poses, model))
}

/// `arch3d-handeye/1`: a hand–eye solution as `arch3d calibrate handeye` writes it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HandEyeFile {
    /// `arch3d-handeye/1`.
    pub format: String,
    /// The equation solved and what A and B are.
    pub model: String,
    /// X: the robot base in the world (board) frame.
    #[serde(rename = "T_world_base")]
    pub t_world_base: crate::formats::PoseJson,
    /// Z: the gripper in the camera frame.
    #[serde(rename = "T_cam_gripper")]
    pub t_cam_gripper: crate::formats::PoseJson,
    /// Robot stations used.
    pub stations: usize,
    /// Corner RMS through the chain, pixels.
    pub rms_px: f64,
    /// Solver iterations.
    pub iterations: usize,
}

impl crate::formats::Versioned for HandEyeFile {
    const FORMAT: &'static str = "arch3d-handeye/1";
}

impl HandEye {
    /// The solution as its file, for `stations` robot stations.
    pub fn to_file(&self, stations: usize) -> HandEyeFile {
        HandEyeFile {
            format: <HandEyeFile as crate::formats::Versioned>::FORMAT.into(),
            model: "A_i X = Z B_i; A_i = T_cam_world, B_i = T_gripper_base".into(),
            t_world_base: crate::formats::PoseJson::of(&self.x),
            t_cam_gripper: crate::formats::PoseJson::of(&self.z),
            stations,
            rms_px: self.rms_px,
            iterations: self.iterations,
        }
    }
}
