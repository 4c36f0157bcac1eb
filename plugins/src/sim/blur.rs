//! Separable blurs of f32 images and the normal CDF they need, split over threads by rows.

/// Runs `f(first_row, rows_slice)` over bands of `width`-wide rows on `threads` threads.
pub fn par_rows<T: Send>(
    data: &mut [T],
    width: usize,
    threads: usize,
    f: impl Fn(usize, &mut [T]) + Sync,
) {
    let width = width.max(1);
    arch3d_engine::kernels::par::for_each_part(data, width, threads, |first, rows| {
        f(first / width, rows)
    });
}

/// The standard normal CDF (Abramowitz & Stegun 7.1.26 for erf, |error| < 1.5e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// Taps of a Gaussian of σ `sigma` px integrated over a pixel (box ∗ Gaussian) at integer
/// offsets −r..=r, normalised; `[1]` for σ = 0.
pub fn box_gaussian_taps(sigma: f64) -> Vec<f32> {
    if sigma <= 1e-3 {
        return vec![1.0];
    }
    let r = (3.0 * sigma + 1.0).ceil() as i64;
    let taps: Vec<f64> = (-r..=r)
        .map(|d| normal_cdf((d as f64 + 0.5) / sigma) - normal_cdf((d as f64 - 0.5) / sigma))
        .collect();
    let sum: f64 = taps.iter().sum();
    taps.iter().map(|t| (t / sum) as f32).collect()
}

/// Taps of a point-sampled Gaussian of σ `sigma` px, normalised; `[1]` for σ = 0.
pub fn gaussian_taps(sigma: f64) -> Vec<f32> {
    if sigma <= 1e-3 {
        return vec![1.0];
    }
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let taps: Vec<f64> = (-r..=r)
        .map(|d| (-(d * d) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = taps.iter().sum();
    taps.iter().map(|t| (t / sum) as f32).collect()
}

/// Convolves `image` (`width` × `height`) with `taps` along x, then along y, clamping at the
/// borders.
pub fn separable(
    image: &[f32],
    width: usize,
    height: usize,
    taps: &[f32],
    threads: usize,
) -> Vec<f32> {
    if taps.len() == 1 {
        return image.to_vec();
    }
    let r = (taps.len() / 2) as i64;
    let mut across = vec![0.0f32; image.len()];
    par_rows(&mut across, width, threads, |first, out| {
        for (k, row_out) in out.chunks_mut(width).enumerate() {
            let row = &image[(first + k) * width..(first + k + 1) * width];
            for (x, o) in row_out.iter_mut().enumerate() {
                let mut acc = 0.0;
                for (t, w) in taps.iter().enumerate() {
                    let xi = (x as i64 + t as i64 - r).clamp(0, width as i64 - 1) as usize;
                    acc += w * row[xi];
                }
                *o = acc;
            }
        }
    });
    let mut out = vec![0.0f32; image.len()];
    par_rows(&mut out, width, threads, |first, band| {
        for (k, row_out) in band.chunks_mut(width).enumerate() {
            let y = (first + k) as i64;
            row_out.fill(0.0);
            for (t, w) in taps.iter().enumerate() {
                let yi = (y + t as i64 - r).clamp(0, height as i64 - 1) as usize;
                let src = &across[yi * width..(yi + 1) * width];
                for (o, s) in row_out.iter_mut().zip(src) {
                    *o += w * s;
                }
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_are_normalised_and_blur_keeps_the_mean() {
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 2e-7);
        for s in [0.0, 0.4, 1.0, 3.0] {
            let t = box_gaussian_taps(s);
            assert!((t.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        }
        let img: Vec<f32> = (0..64 * 32).map(|i| ((i * 37) % 11) as f32).collect();
        let out = separable(&img, 64, 32, &gaussian_taps(1.5), 2);
        let interior = |v: &[f32]| -> f32 {
            (8..24)
                .flat_map(|y| (8..56).map(move |x| (x, y)))
                .map(|(x, y)| v[y * 64 + x])
                .sum()
        };
        // A blur moves no light: interior sums agree to a few per cent on this busy image.
        assert!((interior(&out) / interior(&img) - 1.0).abs() < 0.05);
    }
}
