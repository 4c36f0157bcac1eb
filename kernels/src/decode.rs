//! Decoding kernel (`shaders/decode.wgsl`): per camera pixel, the projector coordinate along one
//! axis (column or row) and a quality, with its GPU dispatch and CPU mirror.
//!
//! One [`AxisPlan`] describes where an axis's frames sit in the frame stack and how to decode
//! them. Semantics (both paths):
//! - Gray axes: a pixel is lit when white − black exceeds `shadow_threshold`; each bit is the sign
//!   of pattern − inverse (or pattern − (white+black)/2 without inverses); the stripe index is the
//!   Gray-decoded code. Each stripe boundary along `scan_axis` is located at the zero crossing of
//!   the one bit that changes there (signals normalised by the local white − black). The subpixel
//!   coordinate is a weighted least-squares line through up to three boundaries on each side of
//!   the pixel (within six camera pixels, along one monotonic run of stripes), evaluated at the
//!   pixel; with one boundary a side it is linear interpolation between them. Steps of up to four
//!   stripes between neighbouring pixels (stripes finer than a pixel) join the fit at low weight.
//!   Where a side has no boundary, or the pixel's code is a local extremum of its line, the stripe
//!   centre is used at half quality; a pixel whose nearest steps are both too large is a wrong
//!   code and rejected.
//! - Gray + phase axes: the wrapped phase of N shifts gives the position within a period, the Gray
//!   stripe (half a period wide) picks the period.
//! - Two-frequency axes: the phase of a one-period cue sequence picks the period.
//!
//! Invalid pixels have coordinate NaN and quality 0.

use std::f32::consts::TAU;

use crate::context::{Compute, GpuContext};
use crate::{gpu, Error};

/// Marks an invalid stripe index.
pub const INVALID: u32 = u32::MAX;
/// Marks a frame that a plan does not use.
pub const NO_FRAME: u32 = u32::MAX;

/// How an axis is coded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum AxisKind {
    /// Gray code alone, subpixel from stripe boundaries.
    Gray = 0,
    /// Gray code picks the period of an N-step phase shift.
    GrayPhase = 1,
    /// N-step phase shift unwrapped by a one-period cue sequence.
    TwoFrequency = 2,
}

/// Decoding recipe for one axis, shared verbatim with the shader (`struct Plan`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct AxisPlan {
    /// [`AxisKind`] as u32.
    pub kind: u32,
    /// Frame index of the full-white reference, or [`NO_FRAME`].
    pub white: u32,
    /// Frame index of the full-black reference, or [`NO_FRAME`].
    pub black: u32,
    /// Frame index of the most significant Gray plane.
    pub gray_first: u32,
    /// Number of projected Gray planes.
    pub gray_bits: u32,
    /// 1 when every plane is a (pattern, inverse) pair of frames.
    pub gray_inverse: u32,
    /// Frame index of the first fine phase step.
    pub phase_first: u32,
    /// Number of fine phase steps.
    pub phase_steps: u32,
    /// Frame index of the first cue phase step (two-frequency only).
    pub cue_first: u32,
    /// Number of cue phase steps.
    pub cue_steps: u32,
    /// 0: the boundaries are searched along camera rows (x); 1: along camera columns (y).
    pub scan_axis: u32,
    /// Farthest boundary search in camera pixels.
    pub search_radius: u32,
    /// Projector pixels per Gray stripe.
    pub stripe_width: f32,
    /// Number of valid Gray stripes.
    pub stripe_count: u32,
    /// Projector pixels per fine phase period.
    pub phase_period: f32,
    /// Projector pixels per cue period.
    pub cue_period: f32,
    /// Projector size along the axis in pixels.
    pub extent: f32,
    /// Least white − black, in 8-bit levels, of a lit pixel.
    pub shadow_threshold: f32,
    /// Least phase amplitude, in 8-bit levels.
    pub min_modulation: f32,
    /// Gray axes: scan lines (odd; 1 = this line only) whose boundaries join the subpixel fit.
    pub fit_lines: u32,
    /// Gray + phase: least phase amplitude over half of white − black. Light that reaches a
    /// pixel defocused or scattered from elsewhere (shadow edges, translucent material) keeps
    /// its brightness but loses its modulation. 0 = no test.
    pub min_modulation_ratio: f32,
    /// Gray + phase: farthest an unwrapped coordinate may lie from its Gray stripe's centre,
    /// projector pixels (a Gray code read wrongly lands it farther). 0 = no test.
    pub max_stripe_offset: f32,
    /// Padding to the uniform buffer's 16-byte multiple.
    pub pad: [u32; 2],
}

impl AxisPlan {
    /// The axis kind, or an error for a value the shader does not know.
    pub fn axis_kind(&self) -> Result<AxisKind, Error> {
        match self.kind {
            0 => Ok(AxisKind::Gray),
            1 => Ok(AxisKind::GrayPhase),
            2 => Ok(AxisKind::TwoFrequency),
            k => Err(Error::Input(format!("unknown axis kind {k}"))),
        }
    }

    /// Every frame index the plan reads.
    pub fn frames_used(&self) -> Vec<u32> {
        let mut v = Vec::new();
        let kind = self.axis_kind().ok();
        if kind != Some(AxisKind::TwoFrequency) {
            v.extend([self.white, self.black]);
            let per_bit = if self.gray_inverse == 1 { 2 } else { 1 };
            v.extend(self.gray_first..self.gray_first + per_bit * self.gray_bits);
        }
        if kind != Some(AxisKind::Gray) {
            v.extend(self.phase_first..self.phase_first + self.phase_steps);
        }
        if kind == Some(AxisKind::TwoFrequency) {
            v.extend(self.cue_first..self.cue_first + self.cue_steps);
        }
        v
    }

    /// Rows of context a tile needs above and below its output rows.
    pub fn halo_rows(&self) -> u32 {
        match (self.kind == AxisKind::Gray as u32, self.scan_axis) {
            (true, 1) => self.search_radius,
            (true, _) => self.fit_lines / 2,
            _ => 0,
        }
    }
}

/// The frames of one camera: `frames` images of `width` × `height`, frame-major, row-major.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// The samples.
    pub samples: Samples<'a>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Number of frames.
    pub frames: u32,
    /// Factor from a stored sample to 8-bit levels (1 for 8-bit frames).
    pub level_scale: f32,
}

/// Stored samples, 8 or 16 bits.
#[derive(Debug, Clone, Copy)]
pub enum Samples<'a> {
    /// 8-bit samples.
    U8(&'a [u8]),
    /// 16-bit samples (10, 12 or 16 significant bits).
    U16(&'a [u16]),
}

impl FrameView<'_> {
    /// Pixels per frame.
    pub(crate) fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    fn check(&self, plans: &[AxisPlan]) -> Result<(), Error> {
        let len = match self.samples {
            Samples::U8(s) => s.len(),
            Samples::U16(s) => s.len(),
        };
        if len != self.pixels() * self.frames as usize {
            return Err(Error::Input(format!(
                "frame stack holds {len} samples, expected {} frames of {}x{}",
                self.frames, self.width, self.height
            )));
        }
        for plan in plans {
            plan.axis_kind()?;
            if plan.gray_bits > 16 {
                return Err(Error::Input(format!(
                    "plan has {} Gray bits; at most 16 (65,536 stripes) are decoded",
                    plan.gray_bits
                )));
            }
            if let Some(f) = plan.frames_used().into_iter().find(|&f| f >= self.frames) {
                return Err(Error::Input(format!(
                    "plan uses frame {f} of a stack of {} frames",
                    self.frames
                )));
            }
        }
        Ok(())
    }
}

/// The result for one axis: per pixel, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisDecode {
    /// Projector coordinate in projector pixels (pixel centres at integers); NaN when invalid.
    pub coord: Vec<f32>,
    /// Quality in 0..=1 (modulation as a share of full scale); 0 when invalid.
    pub quality: Vec<f32>,
}

/// Decodes every plan on the chosen compute path.
pub fn decode(
    compute: &Compute,
    view: &FrameView,
    plans: &[AxisPlan],
) -> Result<Vec<AxisDecode>, Error> {
    match compute {
        Compute::Gpu(ctx) => DecodeKernel::new(ctx)?.run(ctx, view, plans),
        Compute::Cpu { threads } => decode_cpu(view, plans, *threads),
    }
}

// ---------------------------------------------------------------------------------------------
// CPU mirror

trait Level: Copy + Send + Sync + PartialOrd {
    /// The stored sample as f32 (before the level scale).
    fn level(self) -> f32;
    /// 2·pattern > white + black on the stored integers, in the narrowest type that holds
    /// the sum (so that the comparison vectorises widely).
    fn above_mid(pattern: Self, white: Self, black: Self) -> bool;
}
impl Level for u8 {
    #[inline(always)]
    fn level(self) -> f32 {
        f32::from(self)
    }
    #[inline(always)]
    fn above_mid(pattern: Self, white: Self, black: Self) -> bool {
        2 * u16::from(pattern) > u16::from(white) + u16::from(black)
    }
}
impl Level for u16 {
    #[inline(always)]
    fn level(self) -> f32 {
        f32::from(self)
    }
    #[inline(always)]
    fn above_mid(pattern: Self, white: Self, black: Self) -> bool {
        2 * u32::from(pattern) > u32::from(white) + u32::from(black)
    }
}

/// The mirror of one tile of the shader: `height` rows starting at global pixel `base`; every
/// pixel index below is relative to the tile, as `p` is in the shader.
struct Mirror<'a, T> {
    samples: &'a [T],
    pixels: usize,
    base: usize,
    width: usize,
    height: usize,
    scale: f32,
    plan: AxisPlan,
    /// sin and cos of 2πj/steps for the fine and the cue steps (the shader's `phase_of`).
    fine_trig: &'a [(f32, f32)],
    cue_trig: &'a [(f32, f32)],
}

fn step_trig(steps: u32) -> StepTrig {
    (0..steps)
        .map(|j| {
            let d = TAU * j as f32 / steps as f32;
            (d.sin(), d.cos())
        })
        .collect()
}

impl<T: Level> Mirror<'_, T> {
    #[inline(always)]
    fn level(&self, f: u32, p: usize) -> f32 {
        self.samples[f as usize * self.pixels + self.base + p].level() * self.scale
    }

    /// Frame `f` over the tile's `n` pixels from `p`.
    fn frame_from(&self, f: u32, p: usize, n: usize) -> &[T] {
        let start = f as usize * self.pixels + self.base + p;
        &self.samples[start..start + n]
    }

    /// `gray_stripe` for the first `codes.len()` pixels of the tile, in blocks of
    /// [`CLASSIFY_BLOCK`] pixels: the references first, and the Gray planes only of a block
    /// with a lit pixel (an unlit pixel's planes say nothing, and most of an image is unlit);
    /// within a block plane by plane, so that the inner loops run over contiguous samples (and
    /// vectorise).
    ///
    /// Codes of up to 16 bits ([`FrameView::check`]) are built in u16 lanes. The bits are
    /// compared on the stored integers, which gives the shader's f32 signs
    /// exactly: pattern − inverse keeps its sign under any positive scale (distinct products
    /// of integers below 2^16 by one f32 never round together), and without a scale
    /// pattern − (white + black)/2 > 0 is 2·pattern > white + black.
    fn classify(&self, codes: &mut [u32]) {
        for (b, codes) in codes.chunks_mut(CLASSIFY_BLOCK).enumerate() {
            let p0 = b * CLASSIFY_BLOCK;
            let lit = self.lit_block(p0, codes.len());
            if any(&lit) {
                self.block_codes(p0, &lit, codes);
            } else {
                codes.fill(INVALID);
            }
        }
    }

    /// `gray_stripe` of the `codes.len()` ≤ [`CLASSIFY_BLOCK`] pixels from `p0`, whose lit
    /// tests are `lit`: plane by plane, so that the inner loops run over contiguous samples
    /// (and vectorise).
    fn block_codes(&self, p0: usize, lit: &[bool; CLASSIFY_BLOCK], codes: &mut [u32]) {
        let (plan, s, n) = (&self.plan, self.scale, codes.len());
        let (white, black) = (
            self.frame_from(plan.white, p0, n),
            self.frame_from(plan.black, p0, n),
        );
        let mut g = [0u16; CLASSIFY_BLOCK];
        let g = &mut g[..n];
        for i in 0..plan.gray_bits {
            if plan.gray_inverse == 1 {
                let pat = self.frame_from(plan.gray_first + 2 * i, p0, n);
                let inv = self.frame_from(plan.gray_first + 2 * i + 1, p0, n);
                for ((g, p), q) in g.iter_mut().zip(pat).zip(inv) {
                    *g = (*g << 1) | u16::from(p > q);
                }
            } else if s == 1.0 {
                let pat = self.frame_from(plan.gray_first + i, p0, n);
                for (((g, p), w), b) in g.iter_mut().zip(pat).zip(white).zip(black) {
                    *g = (*g << 1) | u16::from(T::above_mid(*p, *w, *b));
                }
            } else {
                let pat = self.frame_from(plan.gray_first + i, p0, n);
                for (((g, p), w), b) in g.iter_mut().zip(pat).zip(white).zip(black) {
                    let mid = 0.5 * (w.level() * s + b.level() * s);
                    *g = (*g << 1) | u16::from(p.level() * s - mid > 0.0);
                }
            }
        }
        for ((c, g), lit) in codes.iter_mut().zip(g.iter()).zip(lit) {
            let k = gray_to_binary(u32::from(*g));
            *c = if *lit && k < plan.stripe_count {
                k
            } else {
                INVALID
            };
        }
    }

    /// Whether each of the `n` ≤ [`CLASSIFY_BLOCK`] pixels from `p0` is lit: white − black
    /// above the shadow threshold (the shader's test, in the same f32 arithmetic); false
    /// beyond `n`.
    fn lit_block(&self, p0: usize, n: usize) -> [bool; CLASSIFY_BLOCK] {
        let (plan, s) = (&self.plan, self.scale);
        let (white, black) = (
            self.frame_from(plan.white, p0, n),
            self.frame_from(plan.black, p0, n),
        );
        let mut lit = [false; CLASSIFY_BLOCK];
        for ((l, w), b) in lit.iter_mut().zip(white).zip(black) {
            *l = w.level() * s - b.level() * s > plan.shadow_threshold;
        }
        lit
    }

    /// [`Self::phase_pixel`] for the tile's pixels, in blocks of [`CLASSIFY_BLOCK`]. Gray +
    /// phase: a block without a lit pixel (which `phase_pixel` requires) is filled whole, its
    /// phase frames unread; the stripes of the others are classified block by block.
    fn phase_rows(&self, coord: &mut [f32], quality: &mut [f32]) {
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
                (*c, *q) = self.phase_pixel(p0 + j, stripes[j], fine, cue);
            }
        }
    }

    fn bit_signal(&self, i: u32, p: usize) -> f32 {
        let w = self.level(self.plan.white, p);
        let b = self.level(self.plan.black, p);
        let s = if self.plan.gray_inverse == 1 {
            self.level(self.plan.gray_first + 2 * i, p)
                - self.level(self.plan.gray_first + 2 * i + 1, p)
        } else {
            self.level(self.plan.gray_first + i, p) - 0.5 * (w + b)
        };
        s / (w - b).max(1.0)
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

    /// See `crossings` in the shader: the crossing between pixel `p` and the next pixel `q`
    /// of its scan line, whose codes differ.
    fn crossing(&self, p: usize, q: usize, cp: u32, cq: u32) -> [f32; 2] {
        let plan = &self.plan;
        if cp == INVALID || cq == INVALID {
            return [-1.0, 0.0];
        }
        let jump = cp.max(cq) - cp.min(cq);
        if jump > MAX_JUMP {
            return [-1.0, 0.0];
        }
        if jump > 1 {
            return [0.5, JUMP_WEIGHT];
        }
        let plane = plan.gray_bits - 1 - (binary_to_gray(cp) ^ binary_to_gray(cq)).trailing_zeros();
        let (a, b) = (self.bit_signal(plane, p), self.bit_signal(plane, q));
        let t = if (a > 0.0) != (b > 0.0) {
            (a / (a - b)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        [t, (a - b).abs().max(JUMP_WEIGHT)]
    }

    /// Every valid pixel's own-line scans (see `scan` in the shader), line by line: the places
    /// where the code changes along a line are listed once, with their crossings, and each
    /// pixel's scans walk that list from its position outwards. The list holds exactly the
    /// pixels at which the shader's step-by-step scan meets a new code, in the same order, so
    /// every scan takes the shader's steps. `positions` and `changes` are scratch space.
    fn all_line_scans(
        &self,
        codes: &[u32],
        fits: &mut [LineFit],
        positions: &mut Vec<u32>,
        changes: &mut Vec<Change>,
    ) {
        let (lines, len, stride, line_step) = if self.plan.scan_axis == 1 {
            (self.width, self.height, self.width, 1)
        } else {
            (self.height, self.width, 1, self.width)
        };
        for line in 0..lines {
            let at = |a: usize| line * line_step + a * stride;
            // The positions first (without a branch per pixel), then their crossings.
            positions.resize(len, 0);
            let mut n = 0;
            let last = len.saturating_sub(1);
            let mut a = 0;
            while a < last {
                // Along a row, blocks without a change (unlit ones, mostly) are passed whole.
                let block = (last - a).min(CHANGE_BLOCK);
                if stride == 1 {
                    let here = &codes[at(a)..at(a) + block];
                    let next = &codes[at(a) + 1..at(a) + block + 1];
                    if here
                        .iter()
                        .zip(next)
                        .fold(true, |same, (x, y)| same & (x == y))
                    {
                        a += block;
                        continue;
                    }
                    for (b, (x, y)) in (a..).zip(here.iter().zip(next)) {
                        positions[n] = b as u32;
                        n += usize::from(x != y);
                    }
                } else {
                    for b in a..a + block {
                        positions[n] = b as u32;
                        n += usize::from(codes[at(b)] != codes[at(b + 1)]);
                    }
                }
                a += block;
            }
            changes.clear();
            changes.extend(positions[..n].iter().map(|&a| {
                let (p, q) = (at(a as usize), at(a as usize + 1));
                let (before, after) = (codes[p], codes[q]);
                let lit = before != INVALID && after != INVALID;
                let (lo, hi) = (before.min(after), before.max(after));
                Change {
                    at: a as usize,
                    before,
                    after,
                    crossing: self.crossing(p, q, before, after),
                    back_sign: if before > after { 1 } else { -1 },
                    continues: lit && hi - lo <= MAX_JUMP,
                    // Between stripes lo and hi: the middle of the edges the step crosses.
                    edge: if lit {
                        0.5 * (lo + 1 + hi) as f32 * self.plan.stripe_width - 0.5
                    } else {
                        0.0
                    },
                }
            }));
            // Stripe by stripe: the pixels after change k − 1 up to change k share a code and
            // have changes[..k] before them; unlit stripes are skipped whole.
            let mut start = 0;
            for k in 0..changes.len() + 1 {
                let end = changes.get(k).map_or(len.saturating_sub(1), |e| e.at);
                let c = codes[at(start)];
                if c != INVALID {
                    for a in start..end + 1 {
                        fits[at(a)] = LineFit::of(
                            &self.scan_back(&changes[..k], a),
                            &self.scan_ahead(&changes[k..], a),
                        );
                    }
                }
                start = end + 1;
            }
        }
    }

    /// The scan from the pixel at line position `a` towards the line's start, over the
    /// changes before it (nearest last). The code on a change's near side is the one the scan
    /// holds there (the pixel's own, then each change's far side), as in the shader.
    fn scan_back(&self, changes: &[Change], a: usize) -> Scan {
        let mut out = Scan::default();
        for e in changes.iter().rev() {
            // The change is first seen at the pixel e.at, d steps from the scanned pixel.
            let d = a - e.at;
            if d > self.plan.search_radius as usize || e.before == INVALID {
                break;
            }
            if !take(&mut out, e, e.back_sign, -(d as f32)) {
                break;
            }
        }
        out
    }

    /// The scan from the pixel at line position `a` towards the line's end, over the changes
    /// at and after it (nearest first).
    fn scan_ahead(&self, changes: &[Change], a: usize) -> Scan {
        let mut out = Scan::default();
        for e in changes {
            // The change is first seen at the pixel e.at + 1, d steps from the scanned pixel.
            let d = e.at + 1 - a;
            if d > self.plan.search_radius as usize || e.after == INVALID {
                break;
            }
            if !take(&mut out, e, -e.back_sign, (d - 1) as f32) {
                break;
            }
        }
        out
    }

    /// See `refine` in the shader. `fits` holds every valid pixel's [`LineFit`]: the
    /// neighbouring lines' fits at the same position are those pixels' own, so each is
    /// computed once.
    fn refine(&self, codes: &[u32], fits: &[LineFit], p: usize) -> (f32, f32) {
        let plan = &self.plan;
        let c = codes[p];
        if c == INVALID {
            return (f32::NAN, 0.0);
        }
        // Lines beside this one: the next rows (column codes) or columns (row codes).
        let (across, across_limit, across_step) = if plan.scan_axis == 1 {
            (p % self.width, self.width, 1)
        } else {
            (p / self.width, self.height, self.width)
        };
        let own = &fits[p];
        let contrast = ((self.level(plan.white, p) - self.level(plan.black, p)) / 255.0).min(1.0);
        if own.state == FitState::Usable {
            let mut sums = FitSums {
                m: own.moments,
                ..FitSums::default()
            };
            let mut lines = 0;
            for k in 1..=(plan.fit_lines / 2) as usize {
                for side in 0..2 {
                    let (q, off) = if side == 0 {
                        if k > across {
                            continue;
                        }
                        (p - k * across_step, -(k as f32))
                    } else {
                        if across + k >= across_limit {
                            continue;
                        }
                        (p + k * across_step, k as f32)
                    };
                    let cq = codes[q];
                    if cq == INVALID || cq.max(c) - cq.min(c) > MAX_JUMP {
                        continue;
                    }
                    // The same run of stripes: a usable fit whose steps go the same ways.
                    let line = &fits[q];
                    if line.state != FitState::Usable || line.back_sign != own.back_sign {
                        continue;
                    }
                    sums.add(&line.moments, off);
                    lines += 1;
                }
            }
            if let Some(coord) = sums.solve(lines > 0) {
                return (coord, contrast);
            }
        }
        if own.state == FitState::Broken {
            return (f32::NAN, 0.0);
        }
        (
            c as f32 * plan.stripe_width + 0.5 * (plan.stripe_width - 1.0),
            0.5 * contrast,
        )
    }
}

/// The normal equations of coord = c0 + c1·along + c2·across over the lines of a fit, by
/// their distinct entries: every boundary has the regressors (1, pos, across), so a line at
/// offset a across adds its moments, a·(w, wp, we) and a²·w. These are the sums `accumulate`
/// in the shader forms (its matrix holds each off-diagonal sum twice), term for term in the
/// same order, so the two solve the same system.
#[derive(Default)]
struct FitSums {
    m: Moments,
    a_w: f32,
    a_wp: f32,
    a_we: f32,
    aa_w: f32,
}

impl FitSums {
    /// Adds the line with moments `sc` at offset `a` across (the own line, at 0, starts the
    /// sums: its a-terms are zeros).
    fn add(&mut self, sc: &Moments, a: f32) {
        let m = &mut self.m;
        m.w += sc.w;
        m.wp += sc.wp;
        m.wpp += sc.wpp;
        m.we += sc.we;
        m.wpe += sc.wpe;
        self.a_w += a * sc.w;
        self.a_wp += a * sc.wp;
        self.a_we += a * sc.we;
        self.aa_w += a * a * sc.w;
    }

    /// c0 by Cramer's rule, or `None` for a singular system. Without `across` lines (one
    /// line only) the across term is undetermined and fixed at zero, as in the shader.
    fn solve(&self, across: bool) -> Option<f32> {
        let m = &self.m;
        let (a_w, a_wp, aa_w) = if across {
            (self.a_w, self.a_wp, self.aa_w)
        } else {
            (0.0, 0.0, 1.0)
        };
        let (m0, m1, m2) = ([m.w, m.wp, a_w], [m.wp, m.wpp, a_wp], [a_w, a_wp, aa_w]);
        let det = det3(m0, m1, m2);
        (det.abs() > 1e-9).then(|| det3([m.we, m.wpe, self.a_we], m1, m2) / det)
    }
}

/// A place along a scan line where the code changes, between the pixel at line position `at`
/// and the next: the codes on either side (either may be [`INVALID`]), the crossing there,
/// the sign of the stripe step read towards the line's start (ahead it is the opposite),
/// whether the step continues a run (both sides lit, at most [`MAX_JUMP`] stripes) and the
/// boundary's projector coordinate.
#[derive(Clone, Copy)]
struct Change {
    at: usize,
    before: u32,
    after: u32,
    crossing: [f32; 2],
    back_sign: i8,
    continues: bool,
    edge: f32,
}

/// One step of `scan` in the shader, at change `e` met with step sign `sign`: adds the
/// boundary at `pos_a` + its crossing, or ends the scan (`false`).
#[inline(always)]
fn take(out: &mut Scan, e: &Change, sign: i8, pos_a: f32) -> bool {
    if !e.continues || (out.n > 0 && sign != out.step_sign) {
        if out.n == 0 {
            out.first = 2;
        }
        return false;
    }
    // Positions are relative to the scanned pixel, as in the shader.
    let [t, weight] = e.crossing;
    let pos = pos_a + t;
    if out.n > 0 && pos.abs() > FIT_SPAN {
        return false;
    }
    out.m.w += weight;
    out.m.wp += weight * pos;
    out.m.wpp += weight * pos * pos;
    out.m.we += weight * e.edge;
    out.m.wpe += weight * pos * e.edge;
    if out.n == 0 {
        out.first = 1;
        out.step_sign = sign;
    }
    out.n += 1;
    usize::from(out.n) < FIT_EDGES
}

/// [`Mirror::phase_sums`] of a block of pixels.
struct PhaseSums {
    s: [f32; CLASSIFY_BLOCK],
    c: [f32; CLASSIFY_BLOCK],
    amp: [f32; CLASSIFY_BLOCK],
}

/// Pixels per block of the classification: 64 8-bit samples, one cache line of each frame.
const CLASSIFY_BLOCK: usize = 64;
/// Pixels per block of the change search along a row.
const CHANGE_BLOCK: usize = 16;

/// Boundaries used for one side of a subpixel fit (see `scan` in the shader).
const FIT_EDGES: usize = 3;
/// Farthest boundary used in a fit, in camera pixels.
const FIT_SPAN: f32 = 6.0;
/// Largest stripe step between neighbouring pixels that continues a run (stripes finer than a
/// camera pixel); such steps cross at mid-pixel with weight [`JUMP_WEIGHT`].
const MAX_JUMP: u32 = 4;
/// Fit weight of a multi-stripe step.
const JUMP_WEIGHT: f32 = 0.1;

/// Boundaries as the weighted moments of the fit: with pos the camera position along the scan
/// axis relative to the pixel, edge the boundary's projector coordinate and w its weight, the
/// sums of w, w·pos, w·pos², w·edge and w·pos·edge (the shader's `Scan` fields).
#[derive(Default, Clone, Copy)]
struct Moments {
    w: f32,
    wp: f32,
    wpp: f32,
    we: f32,
    wpe: f32,
}

/// The boundaries one scan found (the shader's `Scan`). `first`: 0 = no boundary, 1 = a
/// boundary, 2 = the first step broke the run.
#[derive(Default, Clone, Copy)]
struct Scan {
    m: Moments,
    n: u8,
    first: u8,
    step_sign: i8,
}

/// What a pixel's own line gives the fits (its own and its neighbours'), from its two scans:
/// their moments together (the shader's `both`), whether they make a fit, and the stripe
/// step's direction towards the line's start. Small, so that a band's fits stay in cache.
#[derive(Default, Clone, Copy)]
struct LineFit {
    moments: Moments,
    state: FitState,
    back_sign: i8,
}

/// How a pixel's two scans end.
#[derive(Default, Clone, Copy, PartialEq, Eq)]
enum FitState {
    /// A boundary on each side, the stripes running one way through the pixel.
    Usable,
    /// Both first steps broke the run: a wrong code.
    Broken,
    /// Otherwise: the stripe centre.
    #[default]
    Centre,
}

impl LineFit {
    fn of(lo: &Scan, hi: &Scan) -> Self {
        let state = if lo.first == 1 && hi.first == 1 && lo.step_sign == -hi.step_sign {
            FitState::Usable
        } else if lo.first == 2 && hi.first == 2 {
            FitState::Broken
        } else {
            FitState::Centre
        };
        let (a, b) = (&lo.m, &hi.m);
        LineFit {
            moments: Moments {
                w: a.w + b.w,
                wp: a.wp + b.wp,
                wpp: a.wpp + b.wpp,
                we: a.we + b.we,
                wpe: a.wpe + b.wpe,
            },
            state,
            back_sign: lo.step_sign,
        }
    }
}

fn det3(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> f32 {
    a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
}

/// Whether any flag is set, without an early exit (so that the test vectorises).
fn any(flags: &[bool]) -> bool {
    flags.iter().fold(false, |any, f| any | f)
}

/// The prefix XOR of the bits from the top, in five shifts (no data-dependent loop, so that
/// `classify` vectorises).
fn gray_to_binary(g: u32) -> u32 {
    let mut b = g ^ (g >> 16);
    b ^= b >> 8;
    b ^= b >> 4;
    b ^= b >> 2;
    b ^ (b >> 1)
}

fn binary_to_gray(b: u32) -> u32 {
    b ^ (b >> 1)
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

/// atan2(y, x) in f32 within 3e-7 rad (the unit test's bound; libm's `atan2f` costs several
/// times as much, and every lit pixel of a phase axis takes one or two). The ratio of the
/// smaller to the larger magnitude lies in [0, 1]; above tan(π/8) it is reduced by
/// atan t = π/4 + atan((t − 1)/(t + 1)), and Cephes' `atanf` polynomial takes the rest.
/// Zeros and non-finite input go to libm.
fn atan2_f32(y: f32, x: f32) -> f32 {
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
fn floor_f32(x: f32) -> f32 {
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

fn unwrap_px(fine_px: f32, coarse_px: f32, period: f32) -> f32 {
    let n = floor_f32((coarse_px - fine_px) / period + 0.5);
    fine_px + n * period
}

/// The CPU mirror of [`DecodeKernel::run`].
pub fn decode_cpu(
    view: &FrameView,
    plans: &[AxisPlan],
    threads: usize,
) -> Result<Vec<AxisDecode>, Error> {
    let mut out = Vec::new();
    decode_cpu_into(view, plans, threads, &mut out)?;
    Ok(out)
}

/// As [`decode_cpu`], reusing the buffers of `out` (a scanner decoding view after view then
/// allocates, and page-faults, nothing).
pub fn decode_cpu_into(
    view: &FrameView,
    plans: &[AxisPlan],
    threads: usize,
    out: &mut Vec<AxisDecode>,
) -> Result<(), Error> {
    let decoder = BandDecoder::new(view, plans)?;
    resize_outputs(out, plans.len(), view.pixels());
    for (k, o) in out.iter_mut().enumerate() {
        decoder.decode_axis(k, threads, o);
    }
    Ok(())
}

/// `out` as `axes` decodes of `pixels` pixels each. Every element is then written by the
/// decoder, so a reused buffer is only resized (shrunk or grown), not refilled first.
pub(crate) fn resize_outputs(out: &mut Vec<AxisDecode>, axes: usize, pixels: usize) {
    out.truncate(axes);
    out.resize_with(axes, || AxisDecode {
        coord: Vec::new(),
        quality: Vec::new(),
    });
    for o in out.iter_mut() {
        o.coord.resize(pixels, f32::NAN);
        o.quality.resize(pixels, 0.0);
    }
}

/// Output rows per band of the CPU mirror: small enough that a band's codes and line fits stay
/// in cache, large enough that the halo (recomputed by both neighbours) costs little.
fn band_rows(halo: usize) -> usize {
    (4 * halo).max(32)
}

/// The CPU mirror band by band: every plan decoded over any rows of an image, for a caller
/// that works through the image in bands of its own (the reconstruction decodes, triangulates
/// and packs each band while it is in cache) as well as for [`decode_cpu`].
pub struct BandDecoder<'a> {
    view: FrameView<'a>,
    plans: Vec<AxisPlan>,
    /// Per plan, sin and cos of the fine and of the cue phase steps.
    trig: Vec<(StepTrig, StepTrig)>,
}

/// sin and cos of 2πj/steps for each phase step j ([`step_trig`]).
type StepTrig = Vec<(f32, f32)>;

/// One worker's reusable buffers for [`BandDecoder::decode_rows`].
#[derive(Default)]
pub struct BandScratch {
    codes: Vec<u32>,
    fits: Vec<LineFit>,
    positions: Vec<u32>,
    changes: Vec<Change>,
}

impl<'a> BandDecoder<'a> {
    /// A decoder of `plans` over the frames `view`, or the error of a stack that does not
    /// hold what the plans read.
    pub fn new(view: &FrameView<'a>, plans: &[AxisPlan]) -> Result<Self, Error> {
        view.check(plans)?;
        Ok(BandDecoder {
            view: *view,
            plans: plans.to_vec(),
            trig: plans
                .iter()
                .map(|p| (step_trig(p.phase_steps), step_trig(p.cue_steps)))
                .collect(),
        })
    }

    /// Rows per band that suit every plan: the largest of their bands (see [`band_rows`]).
    pub fn band_rows(&self) -> usize {
        let halo = self.plans.iter().map(|p| p.halo_rows() as usize).max();
        band_rows(halo.unwrap_or(0))
    }

    /// Decodes rows `r0..r1` of every plan into `out` (one entry per plan, each resized to the
    /// rows' pixels), reading the rows of context the plans need around them. Rows beyond the
    /// image are left out.
    pub fn decode_rows(
        &self,
        (r0, r1): (usize, usize),
        scratch: &mut BandScratch,
        out: &mut Vec<AxisDecode>,
    ) {
        let height = self.view.height as usize;
        let (r0, r1) = (r0.min(height), r1.min(height));
        let r1 = r1.max(r0);
        resize_outputs(out, self.plans.len(), (r1 - r0) * self.view.width as usize);
        for (k, o) in out.iter_mut().enumerate() {
            self.decode_band(k, r0, scratch, &mut o.coord, &mut o.quality);
        }
    }

    /// Plan `k` over the whole image into `out` (of the image's size), on `threads` threads.
    fn decode_axis(&self, k: usize, threads: usize, out: &mut AxisDecode) {
        let width = self.view.width as usize;
        let band = band_rows(self.plans[k].halo_rows() as usize);
        // Workers take the next band from a queue, so that one that meets the lit part of the
        // image does not hold the others up.
        let bands: Vec<Band> = out
            .coord
            .chunks_mut(band * width)
            .zip(out.quality.chunks_mut(band * width))
            .enumerate()
            .map(|(i, (c, q))| (i * band, c, q))
            .collect();
        let queue = std::sync::Mutex::new(bands.into_iter());
        let next = || {
            queue
                .lock()
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .next()
        };
        std::thread::scope(|s| {
            for _ in 0..threads.max(1) {
                let next = &next;
                s.spawn(move || {
                    let mut scratch = BandScratch::default();
                    while let Some((r0, coord, quality)) = next() {
                        self.decode_band(k, r0, &mut scratch, coord, quality);
                    }
                });
            }
        });
    }

    /// Plan `k` over the rows from `r0` that `coord` and `quality` hold.
    fn decode_band(
        &self,
        k: usize,
        r0: usize,
        scratch: &mut BandScratch,
        coord: &mut [f32],
        quality: &mut [f32],
    ) {
        match self.view.samples {
            Samples::U8(s) => self.decode_band_of(s, k, r0, scratch, coord, quality),
            Samples::U16(s) => self.decode_band_of(s, k, r0, scratch, coord, quality),
        }
    }

    fn decode_band_of<T: Level>(
        &self,
        samples: &[T],
        k: usize,
        r0: usize,
        scratch: &mut BandScratch,
        coord: &mut [f32],
        quality: &mut [f32],
    ) {
        let (width, height) = (self.view.width as usize, self.view.height as usize);
        let plan = self.plans[k];
        let r1 = r0 + coord.len() / width;
        let mirror = |t0: usize, t1: usize| Mirror {
            samples,
            pixels: self.view.pixels(),
            base: t0 * width,
            width,
            height: t1 - t0,
            scale: self.view.level_scale,
            plan,
            fine_trig: &self.trig[k].0,
            cue_trig: &self.trig[k].1,
        };
        if plan.kind != AxisKind::Gray as u32 {
            mirror(r0, r1).phase_rows(coord, quality);
            return;
        }
        let halo = plan.halo_rows() as usize;
        let (t0, t1) = (r0.saturating_sub(halo), (r1 + halo).min(height));
        let m = mirror(t0, t1);
        let len = (t1 - t0) * width;
        let BandScratch {
            codes,
            fits,
            positions,
            changes,
        } = scratch;
        codes.resize(len, INVALID);
        fits.resize(len, LineFit::default());
        let (codes, fits) = (&mut codes[..len], &mut fits[..len]);
        m.classify(codes);
        // Every valid pixel's own-line scans, once: each is used by its own fit and by the
        // fits of the lines beside it. An invalid pixel's entry is never read (fits look only
        // at valid pixels), so it is not written.
        m.all_line_scans(codes, fits, positions, changes);
        let first = (r0 - t0) * width;
        let own = &codes[first..first + coord.len()];
        let blocks = coord
            .chunks_mut(CLASSIFY_BLOCK)
            .zip(quality.chunks_mut(CLASSIFY_BLOCK))
            .zip(own.chunks(CLASSIFY_BLOCK));
        // Block by block: most of an image is unlit, and its blocks are filled whole.
        for (b, ((coord, quality), own)) in blocks.enumerate() {
            coord.fill(f32::NAN);
            quality.fill(0.0);
            if !own.iter().fold(false, |lit, &c| lit | (c != INVALID)) {
                continue;
            }
            let p0 = first + b * CLASSIFY_BLOCK;
            for (j, code) in own.iter().enumerate() {
                if *code != INVALID {
                    (coord[j], quality[j]) = m.refine(codes, fits, p0 + j);
                }
            }
        }
    }
}

/// One band of output rows for a worker: first row, coordinates, qualities.
type Band<'a> = (usize, &'a mut [f32], &'a mut [f32]);

// ---------------------------------------------------------------------------------------------
// GPU dispatch

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Geometry {
    width: u32,
    tile_rows: u32,
    out_row0: u32,
    out_rows: u32,
    frame_stride: u32,
    sample_bits: u32,
    level_scale: f32,
    _pad: u32,
}

/// The compiled decode pipelines for one device.
pub struct DecodeKernel {
    layout: wgpu::BindGroupLayout,
    classify: wgpu::ComputePipeline,
    crossings: wgpu::ComputePipeline,
    refine: wgpu::ComputePipeline,
}

impl DecodeKernel {
    /// Compiles the kernel for `ctx`.
    pub fn new(ctx: &GpuContext) -> Result<Self, Error> {
        ctx.checked("compiling decode.wgsl", || Self::build(ctx))
    }

    fn build(ctx: &GpuContext) -> Self {
        use wgpu::BufferBindingType as B;
        let module = ctx
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("decode.wgsl"),
                source: wgpu::ShaderSource::Wgsl(include_str!("../shaders/decode.wgsl").into()),
            });
        let layout = ctx
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("decode"),
                entries: &[
                    gpu::layout_entry(0, B::Uniform),
                    gpu::layout_entry(1, B::Uniform),
                    gpu::layout_entry(2, B::Storage { read_only: true }),
                    gpu::layout_entry(3, B::Storage { read_only: false }),
                    gpu::layout_entry(4, B::Storage { read_only: false }),
                    gpu::layout_entry(5, B::Storage { read_only: false }),
                    gpu::layout_entry(6, B::Storage { read_only: false }),
                ],
            });
        let pl = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("decode"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        Self {
            classify: gpu::pipeline(ctx, &pl, &module, "classify"),
            crossings: gpu::pipeline(ctx, &pl, &module, "crossings"),
            refine: gpu::pipeline(ctx, &pl, &module, "refine"),
            layout,
        }
    }

    /// Decodes every plan, in row tiles that fit the device's binding limit.
    pub fn run(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
    ) -> Result<Vec<AxisDecode>, Error> {
        self.run_with_budget(ctx, view, plans, ctx.max_binding_bytes())
    }

    /// As [`DecodeKernel::run`], with tiles sized for a binding of at most `budget_bytes`
    /// (tests use a small budget to exercise the tiling).
    pub fn run_with_budget(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        budget_bytes: u64,
    ) -> Result<Vec<AxisDecode>, Error> {
        let mut results = Vec::new();
        resize_outputs(&mut results, plans.len(), view.pixels());
        ctx.checked("decoding on the GPU", || {
            self.for_each_tile(ctx, view, plans, budget_bytes, 4, |tile| {
                tile.read_back_into(ctx, view.width as usize, &mut results)
            })
        })??;
        Ok(results)
    }

    /// Decodes every plan in row tiles and hands each tile, its decode submitted but still on
    /// the device, to `on_tile` (which may read it back, or run further kernels on it). Tiles
    /// hold as many rows as fit `budget_bytes` per binding: the frames with the plans' halo
    /// rows, and `out_bytes_per_pixel` per output pixel for what `on_tile` makes of a tile (4
    /// for a coordinate; 16 for a point).
    pub fn for_each_tile(
        &self,
        ctx: &GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        budget_bytes: u64,
        out_bytes_per_pixel: u64,
        mut on_tile: impl FnMut(&DeviceTile<'_>) -> Result<(), Error>,
    ) -> Result<(), Error> {
        view.check(plans)?;
        let width = view.width as usize;
        let height = view.height as usize;
        let (bytes_per_sample, sample_bits) = match view.samples {
            Samples::U8(_) => (1usize, 8u32),
            Samples::U16(_) => (2, 16),
        };
        let halo = plans.iter().map(AxisPlan::halo_rows).max().unwrap_or(0) as usize;
        // Samples per frame in the tile, rounded so every frame starts on a 4-byte boundary.
        let row_bytes = (width * bytes_per_sample * view.frames as usize) as u64;
        let max_tile_rows = (budget_bytes / row_bytes.max(1)).saturating_sub(1) as usize;
        let out_row_bytes = (width as u64 * out_bytes_per_pixel.max(4)).max(1);
        let out_rows_per_tile = max_tile_rows
            .saturating_sub(2 * halo)
            .min((budget_bytes / out_row_bytes) as usize)
            .min(height);
        if out_rows_per_tile == 0 {
            return Err(Error::TooLarge(format!(
                "one row of {} frames of width {width} with a halo of {halo} rows exceeds the \
                 {budget_bytes}-byte binding limit",
                view.frames
            )));
        }
        let mut row = 0usize;
        while row < height {
            let out_rows = out_rows_per_tile.min(height - row);
            let tile_row0 = row.saturating_sub(halo);
            let tile_end = (row + out_rows + halo).min(height);
            let tile = self.run_tile(
                ctx,
                view,
                plans,
                (tile_row0, tile_end - tile_row0),
                (row, out_rows),
                sample_bits,
            );
            on_tile(&tile)?;
            row += out_rows;
        }
        Ok(())
    }

    /// Submits the decode of every plan over the image rows `tile_row0..+tile_rows`, for the
    /// output rows `first_out_row..+out_rows` within them.
    fn run_tile<'c>(
        &self,
        ctx: &'c GpuContext,
        view: &FrameView,
        plans: &[AxisPlan],
        (tile_row0, tile_rows): (usize, usize),
        (first_out_row, out_rows): (usize, usize),
        sample_bits: u32,
    ) -> DeviceTile<'c> {
        let width = view.width as usize;
        let tile_pixels = width * tile_rows;
        let samples_per_word = (32 / sample_bits) as usize;
        let frame_stride = tile_pixels.div_ceil(samples_per_word) * samples_per_word;
        let bytes_per_sample = (sample_bits / 8) as usize;
        let frames_buf = gpu::storage(
            ctx,
            (frame_stride * bytes_per_sample * view.frames as usize) as u64,
            "frames",
        );
        let start = tile_row0 * width;
        for f in 0..view.frames as usize {
            let range = f * view.pixels() + start..f * view.pixels() + start + tile_pixels;
            let bytes: &[u8] = match view.samples {
                Samples::U8(s) => &s[range],
                Samples::U16(s) => bytemuck::cast_slice(&s[range]),
            };
            gpu::write_padded(
                ctx,
                &frames_buf,
                (f * frame_stride * bytes_per_sample) as u64,
                bytes,
            );
        }
        let geometry = Geometry {
            width: view.width,
            tile_rows: tile_rows as u32,
            out_row0: (first_out_row - tile_row0) as u32,
            out_rows: out_rows as u32,
            frame_stride: frame_stride as u32,
            sample_bits,
            level_scale: view.level_scale,
            _pad: 0,
        };
        let geo_buf = gpu::uniform(ctx, &geometry, "geometry");
        let codes = gpu::storage(ctx, (tile_pixels * 4) as u64, "codes");
        let crossing = gpu::storage(ctx, (tile_pixels * 8) as u64, "crossing");
        let out_pixels = out_rows * width;
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let mut axes = Vec::with_capacity(plans.len());
        for plan in plans {
            let coord = gpu::storage(ctx, (out_pixels * 4) as u64, "coord");
            let quality = gpu::storage(ctx, (out_pixels * 4) as u64, "quality");
            let plan_buf = gpu::uniform(ctx, plan, "plan");
            let buffers = [
                &geo_buf,
                &plan_buf,
                &frames_buf,
                &codes,
                &coord,
                &quality,
                &crossing,
            ];
            let entries: Vec<_> = buffers
                .iter()
                .enumerate()
                .map(|(binding, b)| wgpu::BindGroupEntry {
                    binding: binding as u32,
                    resource: b.as_entire_binding(),
                })
                .collect();
            let bind = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("decode"),
                layout: &self.layout,
                entries: &entries,
            });
            // The plans share the codes and crossings scratch: their passes run in order.
            gpu::dispatch(ctx, &mut encoder, &self.classify, &bind, tile_pixels as u32);
            if plan.kind == AxisKind::Gray as u32 {
                gpu::dispatch(
                    ctx,
                    &mut encoder,
                    &self.crossings,
                    &bind,
                    tile_pixels as u32,
                );
                gpu::dispatch(ctx, &mut encoder, &self.refine, &bind, out_pixels as u32);
            }
            axes.push((coord, quality));
        }
        ctx.queue.submit([encoder.finish()]);
        DeviceTile {
            first_row: first_out_row,
            rows: out_rows,
            axes,
        }
    }
}

/// One row tile decoded on the device ([`DecodeKernel::for_each_tile`]): `rows` output rows
/// from image row `first_row`, and per plan its coordinate and quality buffers (`rows` × width
/// f32 each, row-major).
pub struct DeviceTile<'c> {
    /// First image row of the tile's output.
    pub first_row: usize,
    /// Output rows.
    pub rows: usize,
    /// Per plan, in plan order: coordinates and qualities.
    pub axes: Vec<(gpu::Pooled<'c>, gpu::Pooled<'c>)>,
}

impl DeviceTile<'_> {
    /// Reads the tile's decoded axes back into their rows of `out`, one whole-image output
    /// per plan (`width` pixels a row).
    pub fn read_back_into(
        &self,
        ctx: &GpuContext,
        width: usize,
        out: &mut [AxisDecode],
    ) -> Result<(), Error> {
        let (at, n) = (self.first_row * width, self.rows * width);
        for ((coord, quality), axis) in self.axes.iter().zip(out.iter_mut()) {
            axis.coord[at..at + n].copy_from_slice(&gpu::read_back::<f32>(ctx, coord, n)?);
            axis.quality[at..at + n].copy_from_slice(&gpu::read_back::<f32>(ctx, quality, n)?);
        }
        Ok(())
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
}
