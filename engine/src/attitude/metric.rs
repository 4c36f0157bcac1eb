//! BROAD's orientation error (Laidig et al., Data 6(7):72, 2021): the error quaternion
//! e = q_est · q_ref* in Earth coordinates; its total angle 2·acos|e_w|, its heading part
//! 2·atan(|e_z| / |e_w|) and its inclination part 2·acos √(e_w² + e_z²).

use nalgebra::UnitQuaternion;

/// RMS errors over the samples compared, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientationErrors {
    /// Total.
    pub total_deg: f64,
    /// About the vertical.
    pub heading_deg: f64,
    /// Of the vertical.
    pub inclination_deg: f64,
    /// Samples compared.
    pub samples: usize,
}

/// RMS errors of `estimates` against `references` (sensor to Earth) where `compare` is set and
/// the reference is known (`None` where the optical markers were lost).
pub fn errors(
    estimates: &[UnitQuaternion<f64>],
    references: &[Option<UnitQuaternion<f64>>],
    compare: &[bool],
) -> OrientationErrors {
    let (mut total, mut heading, mut inclination, mut n) = (0.0, 0.0, 0.0, 0usize);
    for ((q, r), c) in estimates.iter().zip(references).zip(compare) {
        let (Some(r), true) = (r, *c) else { continue };
        let e = q * r.inverse();
        let (w, z) = (e.w.abs(), e.k.abs());
        let t = 2.0 * w.min(1.0).acos();
        let h = 2.0 * (z / w.max(1e-300)).atan();
        let i = 2.0 * (w * w + z * z).sqrt().min(1.0).acos();
        total += t * t;
        heading += h * h;
        inclination += i * i;
        n += 1;
    }
    let rms = |s: f64| (s / n.max(1) as f64).sqrt().to_degrees();
    OrientationErrors {
        total_deg: rms(total),
        heading_deg: rms(heading),
        inclination_deg: rms(inclination),
        samples: n,
    }
}
