//! Frames made by the codecs, seen by a camera through a known smooth map of projector
//! coordinates, decode back to those coordinates.

use arch3d_engine::capture::FrameStack;
use arch3d_engine::image::Pixels;
use arch3d_engine::kernels::decode::decode_cpu;
use arch3d_engine::patterns::{Axes, Codec, DecodeParams};

const PROJ: (u32, u32) = (400, 300);
const CAM: (u32, u32) = (480, 360);

/// Projector pixel seen by camera pixel (x, y): a gentle, non-integer, slightly curved map.
fn truth(x: f64, y: f64) -> (f64, f64) {
    (
        0.71 * x + 0.05 * y + 12.3 + 2.0 * (y / 50.0).sin(),
        -0.03 * x + 0.69 * y + 20.7,
    )
}

/// 16-bit frames without noise (quantisation negligible), uniform albedo 0.8 over an ambient of
/// 0.05. Gray frames are point-sampled at the pixel centre, so their edges are sharp.
fn render(codec: &Codec) -> FrameStack {
    let n = codec.frame_count(PROJ.0, PROJ.1);
    let mut samples = Vec::with_capacity((CAM.0 * CAM.1 * n) as usize);
    for i in 0..n {
        let frame = codec.frame(i, PROJ.0, PROJ.1).expect("frame");
        for y in 0..CAM.1 {
            for x in 0..CAM.0 {
                let (px, py) = truth(f64::from(x), f64::from(y));
                let v = 0.05 + 0.8 * frame.intensity(px, py);
                samples.push((v * 65535.0).round() as u16);
            }
        }
    }
    FrameStack {
        width: CAM.0,
        height: CAM.1,
        frames: n,
        bit_depth: 16,
        samples: Pixels::U16(samples),
    }
}

/// (RMS, max) error in projector pixels over the decoded pixels, per axis, and the share decoded.
fn errors(codec: &Codec) -> Vec<(f64, f64, f64)> {
    let stack = render(codec);
    let plans: Vec<_> = codec
        .plans(PROJ.0, PROJ.1, &DecodeParams::default())
        .into_iter()
        .map(|(_, p)| p)
        .collect();
    let out = decode_cpu(&stack.view(), &plans, 2).expect("decode");
    out.iter()
        .enumerate()
        .map(|(axis, d)| {
            let (mut sq, mut max, mut n) = (0.0, 0.0f64, 0usize);
            for (i, (&c, &q)) in d.coord.iter().zip(&d.quality).enumerate() {
                if q <= 0.0 {
                    continue;
                }
                let t = truth(f64::from(i as u32 % CAM.0), f64::from(i as u32 / CAM.0));
                let e = f64::from(c) - if axis == 0 { t.0 } else { t.1 };
                sq += e * e;
                max = max.max(e.abs());
                n += 1;
            }
            ((sq / n as f64).sqrt(), max, n as f64 / d.coord.len() as f64)
        })
        .collect()
}

#[test]
fn phase_codecs_decode_to_the_rendered_coordinates() {
    for codec in [
        Codec::GrayPhase {
            axes: Axes::Both,
            period: 16,
            steps: 8,
        },
        Codec::TwoFrequencyPhase {
            axes: Axes::Both,
            periods: 12,
            steps: 4,
        },
    ] {
        for (axis, (rms, max, share)) in errors(&codec).into_iter().enumerate() {
            eprintln!(
                "{} axis {axis}: {:.1} % decoded, RMS {rms:.2e} px, max {max:.2e} px",
                codec.name(),
                100.0 * share
            );
            assert!(share > 0.95, "{}: {share}", codec.name());
            // Without noise the phase is exact up to f32 rounding and the 16-bit quantisation.
            assert!(
                max <= 0.02,
                "{} axis {axis}: max error {max} px",
                codec.name()
            );
        }
    }
}

#[test]
fn gray_codecs_decode_to_the_rendered_coordinates() {
    for (codec, stripe_px) in [
        (
            Codec::GrayInverse {
                axes: Axes::Both,
                step: 1,
            },
            1.0,
        ),
        (
            Codec::GrayReference {
                axes: Axes::Both,
                skip_lsb: 1,
                step: 1,
            },
            2.0,
        ),
    ] {
        for (axis, (rms, max, share)) in errors(&codec).into_iter().enumerate() {
            eprintln!(
                "{} axis {axis}: {:.1} % decoded, RMS {rms:.3} px, max {max:.3} px",
                codec.name(),
                100.0 * share
            );
            assert!(share > 0.95, "{}: {share}", codec.name());
            // Point-sampled sharp edges place each crossing at mid-pixel: up to half a camera
            // pixel (0.36 projector px at this scale) per edge; the fit over neighbouring edges
            // averages that down. Pixels at the image border, with a boundary on one side only,
            // take the stripe centre: within half a stripe.
            assert!(rms <= 0.15, "{} axis {axis}: RMS {rms} px", codec.name());
            assert!(
                max <= 0.5 * stripe_px + 1e-3,
                "{} axis {axis}: max {max} px",
                codec.name()
            );
        }
    }
}
