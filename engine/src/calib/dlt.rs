//! The direct linear transform for a 3D (non-coplanar) target, Arch3D's Eq. 1–5: the 3×4
//! projection matrix from point–pixel pairs, split into intrinsics and pose by an RQ
//! decomposition. It starts a calibration where no planar board is used.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::error::{Error, Result};

/// Intrinsics (fx, fy, cx, cy, skew) and pose `T_cam_target` from at least six non-coplanar
/// target points and their (undistorted) pixels.
pub fn dlt(
    points: &[Point3<f64>],
    pixels: &[Point2<f64>],
) -> Result<((f64, f64, f64, f64, f64), Isometry3<f64>)> {
    if points.len() != pixels.len() || points.len() < 6 {
        return Err(Error::solve(format!(
            "the DLT needs at least 6 point–pixel pairs, given {} and {}",
            points.len(),
            pixels.len()
        )));
    }
    // Normalise both sides (Hartley) for conditioning.
    let n = points.len() as f64;
    let c3 = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let s3 =
        3f64.sqrt() / (points.iter().map(|p| (p.coords - c3).norm()).sum::<f64>() / n).max(1e-12);
    let c2 = pixels
        .iter()
        .map(|p| p.coords)
        .sum::<nalgebra::Vector2<f64>>()
        / n;
    let s2 =
        2f64.sqrt() / (pixels.iter().map(|p| (p.coords - c2).norm()).sum::<f64>() / n).max(1e-12);
    let mut a = DMatrix::<f64>::zeros(2 * points.len(), 12);
    for (i, (p, q)) in points.iter().zip(pixels).enumerate() {
        let x = (p.coords - c3) * s3;
        let (u, v) = ((q.x - c2.x) * s2, (q.y - c2.y) * s2);
        let xh = [x.x, x.y, x.z, 1.0];
        for k in 0..4 {
            a[(2 * i, k)] = xh[k];
            a[(2 * i, 8 + k)] = -u * xh[k];
            a[(2 * i + 1, 4 + k)] = xh[k];
            a[(2 * i + 1, 8 + k)] = -v * xh[k];
        }
    }
    let eig = (a.transpose() * &a).symmetric_eigen();
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    if eig.eigenvalues[order[1]].abs() <= 1e-10 * eig.eigenvalues[order[11]].abs() {
        return Err(Error::solve(
            "the DLT is degenerate: the target points are coplanar or too few",
        ));
    }
    let h = eig.eigenvectors.column(order[0]);
    let pn = nalgebra::Matrix3x4::from_row_slice(h.as_slice());
    // Undo the normalisations: P = T2⁻¹ · Pn · T3.
    let t2inv = Matrix3::new(1.0 / s2, 0.0, c2.x, 0.0, 1.0 / s2, c2.y, 0.0, 0.0, 1.0);
    let mut t3 = nalgebra::Matrix4::<f64>::identity() * s3;
    t3[(3, 3)] = 1.0;
    t3[(0, 3)] = -s3 * c3.x;
    t3[(1, 3)] = -s3 * c3.y;
    t3[(2, 3)] = -s3 * c3.z;
    let p = t2inv * pn * t3;
    let m = p.fixed_view::<3, 3>(0, 0).into_owned();
    // RQ of M through QR of the row-reversed transpose.
    let flip = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (flip * m).transpose().qr();
    let mut k = flip * qr.r().transpose() * flip;
    let mut r = flip * qr.q().transpose();
    // Positive diagonal of K, and det R = +1 (the overall sign of P is free).
    let d = Matrix3::from_diagonal(&Vector3::new(
        k[(0, 0)].signum(),
        k[(1, 1)].signum(),
        k[(2, 2)].signum(),
    ));
    k *= d;
    r = d * r;
    let mut t = k
        .try_inverse()
        .ok_or_else(|| Error::solve("the DLT gave a singular camera"))?
        * p.column(3);
    if r.determinant() < 0.0 {
        r = -r;
        t = -t;
    }
    let scale = k[(2, 2)];
    k /= scale;
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Ok((
        (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)], k[(0, 1)]),
        Isometry3::from_parts(Translation3::from(t), rot),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::PinholeModel;

    #[test]
    fn recovers_a_camera_from_a_3d_target() {
        let m = PinholeModel {
            width: 640,
            height: 480,
            fx: 800.0,
            fy: 790.0,
            cx: 330.0,
            cy: 245.0,
            dist: [0.0; 5],
        };
        let pose = Isometry3::new(
            Vector3::new(10.0, -5.0, 400.0),
            Vector3::new(0.2, -0.3, 0.1),
        );
        // Two faces of a calibration cube, 100 mm.
        let mut pts = Vec::new();
        for i in 0..5 {
            for j in 0..5 {
                pts.push(Point3::new(i as f64 * 25.0, j as f64 * 25.0, 0.0));
                pts.push(Point3::new(0.0, i as f64 * 25.0, 10.0 + j as f64 * 25.0));
            }
        }
        let pix: Vec<_> = pts
            .iter()
            .map(|p| m.project(&(pose * p)).unwrap())
            .collect();
        let ((fx, fy, cx, cy, skew), est) = dlt(&pts, &pix).unwrap();
        assert!(
            (fx - 800.0).abs() < 1e-6
                && (fy - 790.0).abs() < 1e-6
                && (cx - 330.0).abs() < 1e-6
                && (cy - 245.0).abs() < 1e-6
                && skew.abs() < 1e-6,
            "{fx} {fy} {cx} {cy} {skew}"
        );
        assert!((est.translation.vector - pose.translation.vector).norm() < 1e-6);
        let flat: Vec<_> = pts.iter().map(|p| Point3::new(p.x, p.y, 0.0)).collect();
        assert!(dlt(&flat, &pix).is_err(), "a coplanar target is refused");
    }
}
