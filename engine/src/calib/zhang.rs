//! Zhang's closed-form start: a homography per view of the planar board, intrinsics from the
//! constraints they put on ω = K⁻ᵀK⁻¹, and each view's pose from K⁻¹H.

use nalgebra::{DMatrix, Matrix3, Point2, Rotation3, Vector3};

use crate::calib::corners::Board;
use crate::error::{Error, Result};

/// The homography mapping board (x, y) to pixels, by the normalised DLT.
pub fn homography(board_xy: &[Point2<f64>], pixels: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    let norm = |pts: &[Point2<f64>]| {
        let n = pts.len() as f64;
        let (mx, my) = (
            pts.iter().map(|p| p.x).sum::<f64>() / n,
            pts.iter().map(|p| p.y).sum::<f64>() / n,
        );
        let d = pts
            .iter()
            .map(|p| ((p.x - mx).powi(2) + (p.y - my).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let s = std::f64::consts::SQRT_2 / d.max(1e-12);
        Matrix3::new(s, 0.0, -s * mx, 0.0, s, -s * my, 0.0, 0.0, 1.0)
    };
    let (ta, tb) = (norm(board_xy), norm(pixels));
    let mut a = DMatrix::zeros(2 * board_xy.len(), 9);
    for (i, (p, q)) in board_xy.iter().zip(pixels).enumerate() {
        let p = ta * Vector3::new(p.x, p.y, 1.0);
        let q = tb * Vector3::new(q.x, q.y, 1.0);
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        let r1 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
        let r2 = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v];
        for k in 0..9 {
            a[(2 * i, k)] = r1[k];
            a[(2 * i + 1, k)] = r2[k];
        }
    }
    let h = crate::solve::null_vector(&a);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let hm = tb.try_inverse()? * hn * ta;
    (hm[(2, 2)].abs() > 1e-300).then(|| hm / hm[(2, 2)])
}

/// Intrinsics (fx, fy, cx, cy) and per-view poses (R, t: board → camera) from homographies.
pub fn closed_form(
    hs: &[Matrix3<f64>],
) -> Result<((f64, f64, f64, f64), Vec<(Rotation3<f64>, Vector3<f64>)>)> {
    if hs.len() < 3 {
        return Err(Error::solve(format!(
            "{} usable views: the closed form needs at least 3",
            hs.len()
        )));
    }
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut vm = DMatrix::zeros(2 * hs.len(), 6);
    for (k, h) in hs.iter().enumerate() {
        let (v12, v11, v22) = (v(h, 0, 1), v(h, 0, 0), v(h, 1, 1));
        for c in 0..6 {
            vm[(2 * k, c)] = v12[c];
            vm[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    let eig = (vm.transpose() * &vm).symmetric_eigen();
    let mut order: Vec<usize> = (0..6).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    // Two nearly equal smallest eigenvalues: the views do not pin ω down (parallel boards).
    let (e0, e1) = (
        eig.eigenvalues[order[0]].abs(),
        eig.eigenvalues[order[1]].abs(),
    );
    let degenerate = || {
        Error::solve(
            "the views are degenerate (all boards parallel?): the intrinsics are not determined",
        )
    };
    if e1 <= 1e3 * e0.max(1e-300) && hs.len() < 6 {
        return Err(degenerate());
    }
    let b = eig.eigenvectors.column(order[0]);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let den = b11 * b22 - b12 * b12;
    let v0 = (b12 * b13 - b11 * b23) / den;
    let lambda = b33 - (b13 * b13 + v0 * (b12 * b13 - b11 * b23)) / b11;
    let (fx2, fy2) = (lambda / b11, lambda * b11 / den);
    if !(fx2 > 0.0 && fy2 > 0.0 && den.abs() > 0.0) {
        return Err(degenerate());
    }
    let (fx, fy) = (fx2.sqrt(), fy2.sqrt());
    let gamma = -b12 * fx * fx * fy / lambda;
    let u0 = gamma * v0 / fy - b13 * fx * fx / lambda;
    let k = Matrix3::new(fx, 0.0, u0, 0.0, fy, v0, 0.0, 0.0, 1.0);
    let kinv = k.try_inverse().ok_or_else(degenerate)?;
    let poses = hs.iter().map(|h| pose_from_homography(&kinv, h)).collect();
    Ok(((fx, fy, u0, v0), poses))
}

/// Board (x, y) of every corner.
pub fn board_xy(board: &Board) -> Vec<Point2<f64>> {
    (0..board.corner_count())
        .map(|k| board.point(k).xy())
        .collect()
}

/// The pose (R, t: board → camera) of a board homography, given K⁻¹: the columns of K⁻¹H scaled
/// to unit length, turned to put the board in front, and made a rotation by SVD.
pub fn pose_from_homography(
    kinv: &Matrix3<f64>,
    h: &Matrix3<f64>,
) -> (Rotation3<f64>, Vector3<f64>) {
    let mut r1 = kinv * h.column(0);
    let s = 1.0 / r1.norm();
    r1 *= s;
    let mut r2 = kinv * h.column(1) * s;
    let mut t = kinv * h.column(2) * s;
    if t.z < 0.0 {
        r1 = -r1;
        r2 = -r2;
        t = -t;
    }
    let svd = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]).svd(true, true);
    let (u, vt) = (
        svd.u.unwrap_or_else(Matrix3::identity),
        svd.v_t.unwrap_or_else(Matrix3::identity),
    );
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        rot = -rot;
    }
    (Rotation3::from_matrix_unchecked(rot), t)
}
