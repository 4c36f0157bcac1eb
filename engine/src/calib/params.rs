//! Parameter-vector helpers shared by the calibration problems: a pose as rotation vector +
//! translation, stepped by a left perturbation exp(δ)·T, and the cross-product matrix its
//! Jacobians use.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// [v]×, so that [v]× w = v × w.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The pose stored at `x[o..o + 6]` (rotation vector, then translation).
pub fn unpack_pose(x: &[f64], o: usize) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(x[o + 3], x[o + 4], x[o + 5]),
        Vector3::new(x[o], x[o + 1], x[o + 2]),
    )
}

/// A pose as six parameters (rotation vector, then translation).
pub fn pack_pose(t: &Isometry3<f64>) -> [f64; 6] {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// The pose at `x[o..]` after the left step exp(δ) with δ = `d[o..o + 6]`: a point p moves by
/// δω × p + δt to first order, which is what the Jacobians assume.
pub fn step_pose(x: &[f64], d: &[f64], o: usize) -> [f64; 6] {
    let t = unpack_pose(x, o);
    let dr = UnitQuaternion::from_scaled_axis(Vector3::new(d[o], d[o + 1], d[o + 2]));
    let tr = dr * t.translation.vector + Vector3::new(d[o + 3], d[o + 4], d[o + 5]);
    pack_pose(&Isometry3::from_parts(
        Translation3::from(tr),
        dr * t.rotation,
    ))
}
