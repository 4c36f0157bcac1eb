//! f32 arithmetic shared by the CPU mirrors: the small vector algebra of the shaders' `vec3`,
//! and scalar functions the mirrors need in a cheaper or exactly reproducible form than libm's.
//! Every function here computes what the shaders compute, operation for operation, in f32.

/// A 3-vector, as the shaders' `vec3<f32>`.
pub(crate) type V3 = [f32; 3];

/// `dot(a, b)`.
pub(crate) fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// `a + b`.
pub(crate) fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a - b`.
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `a * s`.
pub(crate) fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `cross(a, b)`.
pub(crate) fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The determinant of the matrix with columns `c0`, `c1`, `c2` as the triple product
/// c0 · (c1 × c2): the triangulation mirror's Cramer solve.
pub(crate) fn triple_product(c0: V3, c1: V3, c2: V3) -> f32 {
    dot(c0, cross(c1, c2))
}

/// The determinant of the 3 × 3 matrix with columns (or rows) `a`, `b`, `c`, by cofactors
/// along `a`: the decode mirror's Cramer solve (term for term as the shader's fit).
pub(crate) fn det3(a: V3, b: V3, c: V3) -> f32 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
}

/// atan2(y, x) in f32 within 3e-7 rad (the unit test's bound; libm's `atan2f` costs several
/// times as much, and every lit pixel of a phase axis takes one or two). The ratio of the
/// smaller to the larger magnitude lies in [0, 1]; above tan(π/8) it is reduced by
/// atan t = π/4 + atan((t − 1)/(t + 1)), and Cephes' `atanf` polynomial takes the rest.
/// Zeros and non-finite input go to libm.
pub(crate) fn atan2_f32(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (small, large) = if ay > ax { (ax, ay) } else { (ay, ax) };
    if !(large > 0.0 && large < f32::INFINITY) {
        return y.atan2(x);
    }
    let t = small / large;
    let (base, z) = if t > 0.414_213_57 {
        (FRAC_PI_4, (t - 1.0) / (t + 1.0))
    } else {
        (0.0, t)
    };
    let z2 = z * z;
    let poly = ((8.053_744_5e-2 * z2 - 1.387_768_6e-1) * z2 + 1.997_771_1e-1) * z2 - 3.333_295e-1;
    let a = base + (poly * z2 * z + z);
    let a = if ay > ax { FRAC_PI_2 - a } else { a };
    let a = if x < 0.0 { PI - a } else { a };
    if y < 0.0 {
        -a
    } else {
        a
    }
}

/// `x.floor()` without libm's call (x86-64 before SSE 4.1 has no rounding instruction):
/// exact, through the truncation of `as i32`, for |x| < 2^23, beyond which every f32 is whole.
pub(crate) fn floor_f32(x: f32) -> f32 {
    if !(x.abs() < 8_388_608.0) {
        return x.floor();
    }
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against f64 atan2 on 2^20 directions at three magnitudes, the axes, the diagonals and
    /// the reduction's edge at tan(π/8): within 3e-7 rad, i.e. 8e-7 projector pixels of a
    /// 16-pixel phase period (the GPU's atan2 and the mirror must agree within 1e-3 pixels).
    #[test]
    fn fast_atan2_is_within_its_bound() {
        let mut worst = 0.0f64;
        let mut check = |y: f32, x: f32| {
            let e = (f64::from(atan2_f32(y, x)) - f64::from(y).atan2(f64::from(x))).abs();
            worst = worst.max(e);
        };
        let n = 1 << 20;
        for i in 0..n {
            let theta = (i as f64 / n as f64 - 0.5) * std::f64::consts::TAU;
            for r in [1e-3f64, 1.0, 3e4] {
                check((r * theta.sin()) as f32, (r * theta.cos()) as f32);
            }
        }
        let edge = (std::f64::consts::PI / 8.0).tan() as f32;
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
        ] {
            check(y, x);
        }
        for d in [-1e-7f32, 0.0, 1e-7] {
            check(edge + d, 1.0);
            check(1.0, edge + d);
        }
        assert!(worst <= 3e-7, "atan2 error {worst:e} rad");
        eprintln!("fast atan2: max error {worst:e} rad");
    }

    /// The floor through truncation against libm's, at integers, halves, negatives and large
    /// magnitudes.
    #[test]
    fn floor_matches_libm() {
        for x in [
            -3.5f32,
            -3.0,
            -2.999_999_8,
            -0.5,
            -0.0,
            0.0,
            0.25,
            1.0,
            1.999_999_9,
            1e7,
            -1e7,
            3e9,
            -3e9,
            f32::INFINITY,
        ] {
            assert_eq!(floor_f32(x), x.floor(), "floor({x})");
        }
        assert!(floor_f32(f32::NAN).is_nan());
    }
}
