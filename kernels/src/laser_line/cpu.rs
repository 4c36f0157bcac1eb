//! The CPU mirror of `shaders/laser_line.wgsl`: the same steps in the same order in f32.

use super::{LineImage, LineLimits, ScanAxis};
use crate::par::for_each_part;

/// The CPU mirror of the `laser_line` entry point.
pub fn laser_line_cpu(image: &LineImage<'_>, limits: &LineLimits, threads: usize) -> Vec<[f32; 2]> {
    let (lines, _) = image.lines();
    let mut out = vec![[-1.0, 0.0]; lines as usize];
    for_each_part(&mut out, 64, threads, |start, part| {
        for (k, o) in part.iter_mut().enumerate() {
            *o = centre(image, limits, (start + k) as u32);
        }
    });
    out
}

/// See the shader's `laser_line`.
fn centre(image: &LineImage<'_>, limits: &LineLimits, i: u32) -> [f32; 2] {
    let w = image.width as usize;
    let (_, len) = image.lines();
    let sample = |k: u32| match image.axis {
        ScanAxis::Columns => image.pixels[k as usize * w + i as usize],
        ScanAxis::Rows => image.pixels[i as usize * w + k as usize],
    };
    let (mut best, mut peak) = (0u32, sample(0));
    let mut floor = peak;
    for k in 1..len {
        let v = sample(k);
        if v > peak {
            peak = v;
            best = k;
        }
        floor = floor.min(v);
    }
    let contrast = peak - floor;
    if !(contrast >= limits.min_contrast && peak < limits.saturation && best > 0 && best + 1 < len)
    {
        return [-1.0, 0.0];
    }
    let half = floor + 0.5 * contrast;
    let mut lo = best;
    while lo > 0 && sample(lo - 1) > half {
        lo -= 1;
    }
    let mut hi = best;
    while hi + 1 < len && sample(hi + 1) > half {
        hi += 1;
    }
    let width = (hi - lo + 1) as f32;
    let mut second = floor;
    for k in 0..len {
        if k + 1 < lo || k > hi + 1 {
            second = second.max(sample(k));
        }
    }
    let doubled = second - floor > limits.second_peak_share * contrast;
    if width > limits.max_width_px || doubled {
        return [-1.0, 0.0];
    }
    // Weighted least squares of ln(v - floor) = a + b d + c d², d = k - best.
    let (k0, k1) = (lo.max(1) - 1, (hi + 1).min(len - 1));
    let (mut s0, mut s1, mut s2, mut s3, mut s4) = (0f32, 0f32, 0f32, 0f32, 0f32);
    let (mut t0, mut t1, mut t2) = (0f32, 0f32, 0f32);
    for k in k0..=k1 {
        let v = (sample(k) - floor).max(1e-6);
        let wt = v * v;
        let d = (k as i32 - best as i32) as f32;
        let y = v.ln();
        s0 += wt;
        s1 += wt * d;
        s2 += wt * d * d;
        s3 += wt * d * d * d;
        s4 += wt * d * d * d * d;
        t0 += wt * y;
        t1 += wt * d * y;
        t2 += wt * d * d * y;
    }
    // Cramer's rule for b and c.
    let det = s0 * (s2 * s4 - s3 * s3) - s1 * (s1 * s4 - s3 * s2) + s2 * (s1 * s3 - s2 * s2);
    let db = s0 * (t1 * s4 - s3 * t2) - t0 * (s1 * s4 - s3 * s2) + s2 * (s1 * t2 - t1 * s2);
    let dc = s0 * (s2 * t2 - t1 * s3) - s1 * (s1 * t2 - t1 * s2) + t0 * (s1 * s3 - s2 * s2);
    let d = if det != 0.0 && dc * det < 0.0 {
        -0.5 * db / dc
    } else {
        0.0
    };
    [best as f32 + d.clamp(-1.0, 1.0), contrast]
}
