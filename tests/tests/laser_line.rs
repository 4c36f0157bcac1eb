//! The laser-line kernel on rendered stripes: a curved Gaussian stripe integrated over each
//! pixel, with background and noise, and bands of columns that must be refused (saturated,
//! doubled by a reflection, too wide, no stripe). Subpixel error against the rendered centre,
//! and the GPU (lavapipe in CI) against the CPU mirror.

use arch3d_engine::kernels::laser_line::{laser_line, LineImage, LineLimits, ScanAxis};
use arch3d_engine::kernels::Compute;
use arch3d_tests::*;

const W: u32 = 640;
const H: u32 = 480;

/// The stripe's true centre row in column `x`.
fn centre(x: u32) -> f64 {
    let x = f64::from(x);
    240.0 + 0.05 * (x - 320.0) + 8.0 * (x / 37.0).sin()
}

/// A stripe of peak `amplitude` and width `sigma` about `centre`, integrated over pixel `y`
/// (16 samples: pixel centres at integer coordinates).
fn stripe(y: u32, centre: f64, amplitude: f64, sigma: f64) -> f64 {
    (0..16)
        .map(|s| {
            let at = f64::from(y) + (f64::from(s) + 0.5) / 16.0 - 0.5;
            amplitude * (-(at - centre).powi(2) / (2.0 * sigma * sigma)).exp()
        })
        .sum::<f64>()
        / 16.0
}

/// Which columns are made to fail, and how.
fn band(x: u32) -> Option<&'static str> {
    match x {
        100..=109 => Some("saturated"),
        200..=209 => Some("doubled"),
        300..=309 => Some("too wide"),
        400..=409 => Some("no stripe"),
        _ => None,
    }
}

/// The rendered image (row-major, 0..1) with noise of σ = `noise`.
fn render(noise: f64, seed: u64) -> Vec<f32> {
    let mut rng = Lcg(seed);
    let mut gauss = move || {
        // Box–Muller.
        let (u, v) = (rng.uniform().max(1e-12), rng.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let mut px = vec![0f32; (W * H) as usize];
    for y in 0..H {
        for x in 0..W {
            let c = centre(x);
            let v =
                0.05 + match band(x) {
                    Some("saturated") => stripe(y, c, 1.6, 1.8),
                    Some("doubled") => stripe(y, c, 0.7, 1.8) + stripe(y, c + 30.0, 0.5, 1.8),
                    Some("too wide") => stripe(y, c, 0.7, 8.0),
                    Some(_) => 0.0,
                    None => stripe(y, c, 0.7, 1.8),
                } + noise * gauss();
            px[(y * W + x) as usize] = v.clamp(0.0, 1.0) as f32;
        }
    }
    px
}

/// RMS error of the centres found (columns outside the bands), and the columns refused inside
/// and outside them.
fn judge(found: &[[f32; 2]]) -> (f64, usize, usize) {
    let (mut sum, mut n, mut refused_good, mut refused_bad) = (0.0, 0usize, 0usize, 0usize);
    for (x, c) in found.iter().enumerate() {
        let x = x as u32;
        match (band(x), c[0] >= 0.0) {
            (None, true) => {
                sum += (f64::from(c[0]) - centre(x)).powi(2);
                n += 1;
            }
            (None, false) => refused_good += 1,
            (Some(_), false) => refused_bad += 1,
            (Some(why), true) => panic!("column {x} ({why}) was not refused: {c:?}"),
        }
    }
    ((sum / n.max(1) as f64).sqrt(), refused_good, refused_bad)
}

#[test]
fn stripes_are_found_to_a_twentieth_of_a_pixel_and_bad_columns_refused() {
    let limits = LineLimits::default();
    for (noise, bound) in [(0.0, 0.02), (0.01, 0.05)] {
        let px = render(noise, 7);
        let image = LineImage {
            width: W,
            height: H,
            pixels: &px,
            axis: ScanAxis::Columns,
        };
        let found = laser_line(&Compute::cpu(), &image, &limits).expect("cpu");
        let (rms, refused_good, refused_bad) = judge(&found);
        eprintln!(
            "noise σ {noise}: {:.4} px RMS over {} columns; {refused_bad} of 40 bad columns refused, {refused_good} good ones",
            rms,
            600 - refused_good
        );
        // Bound: the 0.05 px with noise (contrast 0.7, σ 0.01: SNR 70); 0.02 px
        // without (the log-parabola is exact for a Gaussian; pixel integration of σ 1.8 px
        // leaves it nearly one).
        assert!(rms <= bound, "{rms} px");
        assert_eq!(refused_bad, 40);
        assert_eq!(refused_good, 0);
    }
}

#[test]
fn rows_scan_the_transposed_image_alike() {
    let px = render(0.01, 9);
    let mut t = vec![0f32; px.len()];
    for y in 0..H {
        for x in 0..W {
            t[(x * H + y) as usize] = px[(y * W + x) as usize];
        }
    }
    let limits = LineLimits::default();
    let cols = LineImage {
        width: W,
        height: H,
        pixels: &px,
        axis: ScanAxis::Columns,
    };
    let rows = LineImage {
        width: H,
        height: W,
        pixels: &t,
        axis: ScanAxis::Rows,
    };
    let a = laser_line(&Compute::cpu(), &cols, &limits).expect("columns");
    let b = laser_line(&Compute::cpu(), &rows, &limits).expect("rows");
    assert_eq!(a, b);
    assert!(laser_line(
        &Compute::cpu(),
        &LineImage {
            width: W,
            height: H,
            pixels: &px[1..],
            axis: ScanAxis::Rows
        },
        &limits
    )
    .is_err());
}

#[test]
fn gpu_agrees_with_the_mirror() {
    let Some(gpu) = gpu_or_skip("laser_line gpu_agrees_with_the_mirror") else {
        return;
    };
    let limits = LineLimits::default();
    let (mut agree, mut total, mut worst) = (0usize, 0usize, 0f32);
    for seed in 0..4 {
        let px = render(0.02, 100 + seed);
        let image = LineImage {
            width: W,
            height: H,
            pixels: &px,
            axis: ScanAxis::Columns,
        };
        let cpu = laser_line(&Compute::cpu(), &image, &limits).expect("cpu");
        let on_gpu = laser_line(&gpu, &image, &limits).expect("gpu");
        for (c, g) in cpu.iter().zip(&on_gpu) {
            total += 1;
            if (c[0] >= 0.0) == (g[0] >= 0.0) {
                agree += 1;
                if c[0] >= 0.0 {
                    worst = worst.max((c[0] - g[0]).abs());
                }
            }
        }
    }
    eprintln!("laser line, GPU against CPU: validity agrees on {agree} of {total} columns; centres within {worst:e} px");
    // The bounds: validity on 99.9 % of columns, centres within 1e-3 px (log differs
    // by an ulp or two between the two).
    assert!(agree * 1000 >= total * 999, "{agree} of {total}");
    assert!(worst <= 1e-3, "{worst}");
}
