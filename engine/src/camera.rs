//! OpenCV's pinhole camera with k1 k2 p1 p2 k3 distortion, pixel centres at integer coordinates,
//! so that OpenCV calibrations import unchanged. The projector uses the same model as an
//! inverse camera.

use nalgebra::{Matrix2, Matrix2x3, Point2, Point3, SMatrix, Vector2};
use serde::{Deserialize, Serialize};

/// Intrinsics and distortion of one camera or projector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeModel {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// OpenCV distortion k1 k2 p1 p2 k3.
    pub dist: [f64; 5],
}

/// Jacobian of a pixel with respect to the nine intrinsics fx fy cx cy k1 k2 p1 p2 k3.
pub type IntrinsicsJacobian = SMatrix<f64, 2, 9>;

impl PinholeModel {
    /// Names of the parameters in [`IntrinsicsJacobian`] order.
    pub const PARAMETER_NAMES: [&'static str; 9] =
        ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

    /// The nine parameters in [`Self::PARAMETER_NAMES`] order.
    pub fn parameters(&self) -> [f64; 9] {
        let [k1, k2, p1, p2, k3] = self.dist;
        [self.fx, self.fy, self.cx, self.cy, k1, k2, p1, p2, k3]
    }

    /// A model of `width` × `height` from nine parameters in [`Self::PARAMETER_NAMES`] order.
    pub fn from_parameters(width: u32, height: u32, p: &[f64]) -> Self {
        Self {
            width,
            height,
            fx: p[0],
            fy: p[1],
            cx: p[2],
            cy: p[3],
            dist: [p[4], p[5], p[6], p[7], p[8]],
        }
    }

    /// Applies the distortion to a normalised point `(x/z, y/z)`.
    pub fn distort(&self, n: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Self::distort`] with respect to the normalised point.
    pub fn distort_jacobian(&self, n: Vector2<f64>) -> Matrix2<f64> {
        let [k1, k2, p1, p2, k3] = self.dist;
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        let off = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y;
        Matrix2::new(
            radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x,
            off,
            off,
            radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x,
        )
    }

    /// Pixel of a distorted normalised point.
    pub fn to_pixel(&self, d: Vector2<f64>) -> Point2<f64> {
        Point2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Pixel of a point in this device's frame, or `None` behind it.
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        (p.z > 0.0).then(|| self.to_pixel(self.distort(Vector2::new(p.x / p.z, p.y / p.z))))
    }

    /// Jacobian of [`Self::project`] with respect to the point.
    pub fn project_jacobian_point(&self, p: &Point3<f64>) -> Matrix2x3<f64> {
        let iz = 1.0 / p.z;
        let n = Vector2::new(p.x * iz, p.y * iz);
        let dn_dp = Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz);
        let k = Matrix2::new(self.fx, 0.0, 0.0, self.fy);
        k * self.distort_jacobian(n) * dn_dp
    }

    /// Jacobian of [`Self::project`] with respect to fx fy cx cy k1 k2 p1 p2 k3.
    pub fn project_jacobian_intrinsics(&self, p: &Point3<f64>) -> IntrinsicsJacobian {
        let (x, y) = (p.x / p.z, p.y / p.z);
        let d = self.distort(Vector2::new(x, y));
        let r2 = x * x + y * y;
        let mut j = IntrinsicsJacobian::zeros();
        j[(0, 0)] = d.x;
        j[(1, 1)] = d.y;
        j[(0, 2)] = 1.0;
        j[(1, 3)] = 1.0;
        // d(distorted)/d(k1, k2, k3) = (x, y) * r2^n; tangential terms as written in distort().
        for (col, pow) in [(4, r2), (5, r2 * r2), (8, r2 * r2 * r2)] {
            j[(0, col)] = self.fx * x * pow;
            j[(1, col)] = self.fy * y * pow;
        }
        j[(0, 6)] = self.fx * 2.0 * x * y;
        j[(1, 6)] = self.fy * (r2 + 2.0 * y * y);
        j[(0, 7)] = self.fx * (r2 + 2.0 * x * x);
        j[(1, 7)] = self.fy * 2.0 * x * y;
        j
    }

    /// Normalised undistorted coordinates of a pixel (Newton on the distortion, to 1e-12).
    pub fn undistort_pixel(&self, pixel: Point2<f64>) -> Vector2<f64> {
        let goal = Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        let mut n = goal;
        for _ in 0..30 {
            let e = self.distort(n) - goal;
            if e.norm() < 1e-14 {
                break;
            }
            match self.distort_jacobian(n).try_inverse() {
                Some(inv) => n -= inv * e,
                None => break,
            }
        }
        n
    }

    /// Jacobian of [`Self::undistort_pixel`] with respect to the pixel.
    pub fn undistort_jacobian(&self, pixel: Point2<f64>) -> Matrix2<f64> {
        let n = self.undistort_pixel(pixel);
        let k_inv = Matrix2::new(1.0 / self.fx, 0.0, 0.0, 1.0 / self.fy);
        self.distort_jacobian(n)
            .try_inverse()
            .unwrap_or_else(Matrix2::zeros)
            * k_inv
    }

    /// The model in f32 for the kernels.
    pub fn to_lens_f32(&self) -> arch3d_kernels::triangulate::LensF32 {
        arch3d_kernels::triangulate::LensF32 {
            fx: self.fx as f32,
            fy: self.fy as f32,
            cx: self.cx as f32,
            cy: self.cy as f32,
            dist: self.dist.map(|d| d as f32),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> PinholeModel {
        PinholeModel {
            width: 1280,
            height: 1024,
            fx: 3452.4,
            fy: 3449.9,
            cx: 587.2,
            cy: 521.4,
            dist: [-0.222, -0.866, -7.3e-4, -1.7e-3, 3.125],
        }
    }

    #[test]
    fn undistort_inverts_distort_across_the_image() {
        let m = model();
        for &(u, v) in &[(0.0, 0.0), (1279.0, 1023.0), (640.0, 10.0), (587.2, 521.4)] {
            let n = m.undistort_pixel(Point2::new(u, v));
            let back = m.to_pixel(m.distort(n));
            assert!(
                (back.x - u).abs() < 1e-9 && (back.y - v).abs() < 1e-9,
                "{u},{v} -> {back}"
            );
        }
    }

    #[test]
    fn jacobians_match_central_differences() {
        let m = model();
        let p = Point3::new(120.0, -80.0, 2300.0);
        let jp = m.project_jacobian_point(&p);
        for k in 0..3 {
            let mut dp = nalgebra::Vector3::zeros();
            dp[k] = 1e-3;
            let num = (m.project(&(p + dp)).unwrap() - m.project(&(p - dp)).unwrap()) / 2e-3;
            assert!(
                (num - jp.column(k)).norm() < 1e-6 * (1.0 + num.norm()),
                "point column {k}"
            );
        }
        let ji = m.project_jacobian_intrinsics(&p);
        for k in 0..9 {
            let h = 1e-6;
            let mut a = m;
            let mut b = m;
            let bump = |mm: &mut PinholeModel, s: f64| match k {
                0 => mm.fx += s,
                1 => mm.fy += s,
                2 => mm.cx += s,
                3 => mm.cy += s,
                _ => mm.dist[k - 4] += s,
            };
            bump(&mut a, h);
            bump(&mut b, -h);
            let num = (a.project(&p).unwrap() - b.project(&p).unwrap()) / (2.0 * h);
            assert!(
                (num - ji.column(k)).norm() < 1e-4 * (1.0 + num.norm()),
                "intrinsic {k}: {num} vs {}",
                ji.column(k)
            );
        }
        let pix = Point2::new(900.0, 100.0);
        let ju = m.undistort_jacobian(pix);
        for k in 0..2 {
            let mut d = Vector2::zeros();
            d[k] = 1e-3;
            let num = (m.undistort_pixel(pix + d) - m.undistort_pixel(pix - d)) / 2e-3;
            assert!((num - ju.column(k)).norm() < 1e-9, "undistort column {k}");
        }
    }
}
