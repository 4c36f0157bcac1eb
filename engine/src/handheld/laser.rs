//! The laser plane in the camera frame (Tele-3D Eq. 1, `a x + b y + c z + d = 0`, stored as a
//! unit normal `n` and an offset so that `n · X = offset_mm`), the triangulation of a camera ray
//! against it, and its relation to the laser's own frame `{L}` (Eq. 6: the plane is L's XZ
//! plane, so `n = R_CL ŷ` and the offset is `n · t_CL`).

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A laser plane in the frame of the camera that sees its line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LaserPlane {
    /// Unit normal, camera frame.
    pub normal: [f64; 3],
    /// Signed distance of the plane from the camera centre along the normal, mm.
    pub offset_mm: f64,
}

impl LaserPlane {
    /// The plane through `point` (camera frame, mm) with `normal` (any length but zero).
    pub fn through(point: &Point3<f64>, normal: &Vector3<f64>) -> Option<Self> {
        let n = normal.try_normalize(1e-12)?;
        Some(Self {
            normal: n.into(),
            offset_mm: n.dot(&point.coords),
        })
    }

    /// The unit normal.
    pub fn n(&self) -> Vector3<f64> {
        Vector3::from(self.normal)
    }

    /// Signed distance of `p` (camera frame, mm) from the plane.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        self.n().dot(&p.coords) - self.offset_mm
    }

    /// Eq. 1: where the camera ray along `ray` (from the camera centre, any length) meets the
    /// plane, or `None` when it runs parallel to it or meets it behind the camera.
    pub fn intersect_ray(&self, ray: &Vector3<f64>) -> Option<Point3<f64>> {
        let along = self.n().dot(ray);
        if along.abs() < 1e-12 {
            return None;
        }
        let lambda = self.offset_mm / along;
        (lambda > 0.0).then(|| Point3::from(ray * lambda))
    }

    /// The plane expressed in another frame: `t_other_camera` maps camera coordinates there.
    pub fn transformed(&self, t_other_camera: &Isometry3<f64>) -> Self {
        let n = t_other_camera.rotation * self.n();
        Self {
            normal: n.into(),
            offset_mm: self.offset_mm + n.dot(&t_other_camera.translation.vector),
        }
    }

    /// Eq. 6's `C_T_L` for this plane: a laser frame whose XZ plane is the plane, its origin
    /// the foot of the perpendicular from the camera centre, its X axis as near the camera's
    /// X as the plane allows. Only the plane is observable: any rotation about L's Y and any
    /// shift within the plane describe the same laser.
    pub fn c_t_l(&self) -> Isometry3<f64> {
        let y = self.n();
        let x = (Vector3::x() - y * y.x)
            .try_normalize(1e-9)
            .unwrap_or_else(|| (Vector3::z() - y * y.z).normalize());
        let z = x.cross(&y);
        let r = Rotation3::from_basis_unchecked(&[x, y, z]);
        Isometry3::from_parts(
            Translation3::from(y * self.offset_mm),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// The plane of a laser frame (Eq. 6: L's XZ plane, `a = c = d = 0, b = 1` there).
    pub fn from_c_t_l(c_t_l: &Isometry3<f64>) -> Self {
        let n = c_t_l.rotation * Vector3::y();
        Self {
            normal: n.into(),
            offset_mm: n.dot(&c_t_l.translation.vector),
        }
    }

    /// The same plane with its normal turned away from the camera centre (offset ≥ 0): a
    /// plane's normal has two signs, and fits and truths are compared in this form.
    pub fn canonical(&self) -> Self {
        if self.offset_mm < 0.0 {
            Self {
                normal: (-self.n()).into(),
                offset_mm: -self.offset_mm,
            }
        } else {
            *self
        }
    }

    /// Angle between two planes' normals, radians.
    pub fn angle_to(&self, other: &LaserPlane) -> f64 {
        self.n().dot(&other.n()).clamp(-1.0, 1.0).acos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane() -> LaserPlane {
        LaserPlane::through(&Point3::new(0.0, -8.0, 0.0), &Vector3::new(0.0, -20.0, 8.0))
            .expect("plane")
    }

    #[test]
    fn a_ray_meets_the_plane_on_it() {
        let p = plane();
        let x = p.intersect_ray(&Vector3::new(0.1, 0.05, 1.0)).expect("hit");
        assert!(p.distance(&x).abs() < 1e-12 && x.z > 0.0);
        // The ray along the optical axis meets the plane where the laser crosses it, 20 mm.
        let on_axis = p.intersect_ray(&Vector3::z()).expect("hit");
        assert!((on_axis.z - 20.0).abs() < 1e-9, "{on_axis}");
    }

    #[test]
    fn the_laser_frame_round_trips_and_its_xz_plane_is_the_plane() {
        let p = plane();
        let t = p.c_t_l();
        let back = LaserPlane::from_c_t_l(&t);
        assert!(p.angle_to(&back) < 1e-12 && (p.offset_mm - back.offset_mm).abs() < 1e-12);
        // Eq. 6: points of L's XZ plane land on the plane in the camera frame.
        for (x, z) in [(0.0, 0.0), (3.0, -2.0), (-5.0, 7.0)] {
            let c = t * Point3::new(x, 0.0, z);
            assert!(p.distance(&c).abs() < 1e-12);
        }
    }

    #[test]
    fn a_plane_moves_with_its_frame() {
        let p = plane();
        let t = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        let q = p.transformed(&t);
        let x = p.intersect_ray(&Vector3::new(0.2, -0.1, 1.0)).expect("hit");
        assert!(q.distance(&(t * x)).abs() < 1e-12);
    }
}
