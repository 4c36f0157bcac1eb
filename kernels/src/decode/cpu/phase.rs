//! The mirror of the shader's phase passes (`classify` for Gray + phase and two-frequency
//! axes): wrapped phases, the period from the Gray stripe or the cue, the unwrapped
//! coordinate.

use super::{any, Level, Mirror, StepTrig, CLASSIFY_BLOCK};
use crate::contract::decode as shader;
use crate::decode::{AxisKind, INVALID};
use crate::math::{atan2_f32, floor_f32};

/// 2π, the shader's `TAU`.
const TAU: f32 = shader::TAU;

pub(super) fn step_trig(steps: u32) -> StepTrig {
    (0..steps)
        .map(|j| {
            let d = TAU * j as f32 / steps as f32;
            (d.sin(), d.cos())
        })
        .collect()
}

impl<T: Level> Mirror<'_, T> {
    /// [`Self::phase_pixel`] for the tile's pixels, in blocks of [`CLASSIFY_BLOCK`]. Gray +
    /// phase: a block without a lit pixel (which `phase_pixel` requires) is filled whole, its
    /// phase frames unread; the stripes of the others are classified block by block.
    pub(super) fn phase_rows(&self, coord: &mut [f32], quality: &mut [f32]) {
        let plan = &self.plan;
        let gray_phase = plan.kind == AxisKind::GrayPhase as u32;
        let blocks = coord
            .chunks_mut(CLASSIFY_BLOCK)
            .zip(quality.chunks_mut(CLASSIFY_BLOCK));
        for (b, (coord, quality)) in blocks.enumerate() {
            let (p0, n) = (b * CLASSIFY_BLOCK, coord.len());
            let mut stripes = [INVALID; CLASSIFY_BLOCK];
            if gray_phase {
                let lit = self.lit_block(p0, n);
                if !any(&lit) {
                    coord.fill(f32::NAN);
                    quality.fill(0.0);
                    continue;
                }
                self.block_codes(p0, &lit, &mut stripes[..n]);
            }
            let fine = self.phase_sums(plan.phase_first, self.fine_trig, p0, n);
            let cue = if gray_phase {
                None
            } else {
                Some(self.phase_sums(plan.cue_first, self.cue_trig, p0, n))
            };
            for (j, (c, q)) in coord.iter_mut().zip(quality.iter_mut()).enumerate() {
                let cue = cue.as_ref().map_or((0.0, 0.0), |k| (k.s[j], k.c[j]));
                let fine = (fine.s[j], fine.c[j], fine.amp[j]);
                let (u, quality) = self.phase_pixel(p0 + j, stripes[j], fine, cue);
                (*c, *q) = (u * plan.coord_scale, quality);
            }
        }
    }

    /// The sums s = Σ v_j sin δ_j, c = Σ v_j cos δ_j of `phase_of` in the shader, and the
    /// amplitude 2/N·|(s, c)|, of the `n` ≤ [`CLASSIFY_BLOCK`] pixels from `p0`: step by step
    /// over contiguous samples (so that the loops vectorise), each pixel's sums taking the
    /// shader's additions in its order. The phase itself is taken only where the amplitude
    /// passes ([`phase_angle`]), which spares the arctangent of every unlit pixel.
    fn phase_sums(&self, first: u32, trig: &[(f32, f32)], p0: usize, n: usize) -> PhaseSums {
        let mut out = PhaseSums {
            s: [0.0; CLASSIFY_BLOCK],
            c: [0.0; CLASSIFY_BLOCK],
            amp: [0.0; CLASSIFY_BLOCK],
        };
        for (j, (sin, cos)) in trig.iter().enumerate() {
            let v = self.frame_from(first + j as u32, p0, n);
            for ((s, c), v) in out.s.iter_mut().zip(out.c.iter_mut()).zip(v) {
                let v = v.level() * self.scale;
                *s += v * sin;
                *c += v * cos;
            }
        }
        let norm = 2.0 / trig.len() as f32;
        for ((a, s), c) in out.amp.iter_mut().zip(&out.s).zip(&out.c) {
            *a = norm * (s * s + c * c).sqrt();
        }
        out
    }

    /// (coordinate, quality) of pixel `p`; quality 0 when invalid. `stripe`: Gray + phase, the
    /// pixel's `gray_stripe` in the shader (from [`Self::block_codes`]); `fine`, `cue`: the
    /// pixel's phase sums and amplitude ([`Self::phase_sums`]; `cue` for two frequencies).
    fn phase_pixel(
        &self,
        p: usize,
        stripe: u32,
        (s, c, amp): (f32, f32, f32),
        cue: (f32, f32),
    ) -> (f32, f32) {
        let plan = &self.plan;
        if !(amp >= plan.min_modulation) {
            return (f32::NAN, 0.0);
        }
        let gray_phase = plan.kind == AxisKind::GrayPhase as u32;
        let coarse_px = if gray_phase {
            let w = self.level(plan.white, p);
            let b = self.level(plan.black, p);
            if !(w - b > plan.shadow_threshold) {
                return (f32::NAN, 0.0);
            }
            if !(amp >= plan.min_modulation_ratio * 0.5 * (w - b)) {
                return (f32::NAN, 0.0);
            }
            if stripe == INVALID {
                return (f32::NAN, 0.0);
            }
            stripe as f32 * plan.stripe_width + 0.5 * (plan.stripe_width - 1.0)
        } else {
            phase_angle(cue.0, cue.1) / TAU * plan.cue_period
        };
        let fine_px = phase_angle(s, c) / TAU * plan.phase_period;
        let u = unwrap_px(fine_px, coarse_px, plan.phase_period);
        if u < -0.5 || u > plan.extent - 0.5 {
            return (f32::NAN, 0.0);
        }
        if gray_phase
            && plan.max_stripe_offset > 0.0
            && !((u - coarse_px).abs() <= plan.max_stripe_offset)
        {
            return (f32::NAN, 0.0);
        }
        (u, (2.0 * amp / 255.0).min(1.0))
    }
}

/// [`Mirror::phase_sums`] of a block of pixels.
struct PhaseSums {
    s: [f32; CLASSIFY_BLOCK],
    c: [f32; CLASSIFY_BLOCK],
    amp: [f32; CLASSIFY_BLOCK],
}

/// The phase in [0, 2π) of the sums `s`, `c` (see `phase_of` in the shader).
fn phase_angle(s: f32, c: f32) -> f32 {
    let phi = atan2_f32(s, c);
    if phi < 0.0 {
        phi + TAU
    } else {
        phi
    }
}

fn unwrap_px(fine_px: f32, coarse_px: f32, period: f32) -> f32 {
    let n = floor_f32((coarse_px - fine_px) / period + 0.5);
    fine_px + n * period
}
