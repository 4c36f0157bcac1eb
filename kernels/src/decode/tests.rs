//! The decode kernel's unit tests: bands against the whole image, and inputs that do not fit.

use super::*;
use cpu::gray::binary_to_gray;

/// A Gray plan with white and black references on frames 0 and 1 and `bits` planes after.
fn gray_plan(bits: u32) -> AxisPlan {
    AxisPlan {
        kind: AxisKind::Gray as u32,
        white: 0,
        black: 1,
        gray_first: 2,
        gray_bits: bits,
        stripe_width: 1.0,
        stripe_count: 1 << bits.min(31),
        extent: 1024.0,
        search_radius: 8,
        fit_lines: 3,
        shadow_threshold: 10.0,
        coord_scale: 1.0,
        ..bytemuck::Zeroable::zeroed()
    }
}

fn view(samples: &[u8], frames: u32) -> FrameView<'_> {
    FrameView {
        samples: Samples::U8(samples),
        width: 4,
        height: 2,
        frames,
        level_scale: 1.0,
    }
}

fn input_error(r: Result<Vec<AxisDecode>, Error>) -> String {
    match r {
        Err(Error::Input(m)) => m,
        other => panic!("expected an input error, got {other:?}"),
    }
}

/// Gray-coded frames (white, black, `bits` planes) of a W × H camera that sees projector
/// column 2.3·x + 0.7·y + 5·sin(y / 9) at pixel (x, y), with an unlit corner.
fn wavy_gray_frames(bits: u32) -> (Vec<u8>, u32, u32) {
    const W: usize = 150;
    const H: usize = 200;
    let frames = 2 + bits as usize;
    let mut samples = vec![0u8; frames * W * H];
    for y in 0..H {
        for x in 0..W {
            let i = y * W + x;
            if x + y < 40 {
                continue;
            }
            let u = 2.3 * x as f32 + 0.7 * y as f32 + 5.0 * (y as f32 / 9.0).sin();
            let code = binary_to_gray(u.max(0.0) as u32);
            samples[i] = 230;
            samples[W * H + i] = 20;
            for b in 0..bits as usize {
                let bit = (code >> (bits as usize - 1 - b)) & 1;
                // A soft edge: the level follows the column's distance into its stripe.
                let frac = u - u.floor();
                let level = if bit == 1 {
                    200.0 - 60.0 * frac
                } else {
                    50.0 + 60.0 * frac
                };
                samples[(2 + b) * W * H + i] = level as u8;
            }
        }
    }
    (samples, W as u32, H as u32)
}

#[test]
fn bands_decode_as_the_whole_image() {
    let (samples, width, height) = wavy_gray_frames(10);
    let view = FrameView {
        samples: Samples::U8(&samples),
        width,
        height,
        frames: 12,
        level_scale: 1.0,
    };
    // Codes along rows (one line of context) and along columns (the search radius).
    let rows_plan = AxisPlan {
        scan_axis: 1,
        ..gray_plan(10)
    };
    let plans = [gray_plan(10), rows_plan];
    let whole = decode_cpu(&view, &plans, 2).expect("decode");
    let decoder = BandDecoder::new(&view, &plans).expect("decoder");
    let mut scratch = BandScratch::default();
    let mut band = Vec::new();
    let w = width as usize;
    let mut fitted = 0;
    // Bands that match no band height of the decoder's own, the last one short.
    for (r0, r1) in [(0, 37), (37, 101), (101, 102), (102, 200)] {
        decoder.decode_rows((r0, r1), &mut scratch, &mut band);
        for (k, (b, whole)) in band.iter().zip(&whole).enumerate() {
            let rows = r0 * w..r1 * w;
            let same =
                |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same(&b.coord, &whole.coord[rows.clone()]),
                "axis {k}, rows {r0}..{r1}"
            );
            assert!(
                same(&b.quality, &whole.quality[rows]),
                "axis {k}, rows {r0}..{r1}"
            );
            fitted += b.quality.iter().filter(|q| **q > 0.5).count();
        }
    }
    // Most lit pixels got a subpixel fit (quality above the stripe centre's half).
    assert!(fitted > width as usize * height as usize / 2, "{fitted}");
    // Rows beyond the image are left out.
    decoder.decode_rows((190, 260), &mut scratch, &mut band);
    assert_eq!(band[0].coord.len(), 10 * w);
    decoder.decode_rows((250, 260), &mut scratch, &mut band);
    assert!(band.iter().all(|b| b.coord.is_empty()));
}

#[test]
fn inputs_that_do_not_fit_are_named() {
    let samples = vec![0u8; 4 * 2 * 12];
    let short = input_error(decode_cpu(&view(&samples[..90], 12), &[gray_plan(10)], 1));
    assert!(short.contains("holds 90 samples"), "{short}");
    let beyond = input_error(decode_cpu(&view(&samples, 12), &[gray_plan(11)], 1));
    assert!(beyond.contains("plan uses frame 12"), "{beyond}");
    let samples = vec![0u8; 4 * 2 * 19];
    let wide = input_error(decode_cpu(&view(&samples, 19), &[gray_plan(17)], 1));
    assert!(wide.contains("17 Gray bits"), "{wide}");
    assert!(decode_cpu(&view(&samples, 19), &[gray_plan(16)], 1).is_ok());
}
