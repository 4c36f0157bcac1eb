//! The CPU mirror of `shaders/decode.wgsl`: a [`Mirror`] of one tile of the shader (its
//! Gray passes in `gray.rs`, its phase passes in `phase.rs`) run band by band by
//! [`BandDecoder`], for the whole image ([`decode_cpu`]) or for a caller's own bands.

use super::{AxisDecode, AxisKind, AxisPlan, FrameView, Samples, INVALID};
use crate::par::for_each_queued;
use crate::Error;
use gray::{Change, LineFit};
use phase::step_trig;

pub(crate) mod gray;
mod phase;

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
}

/// Whether any flag is set, without an early exit (so that the test vectorises).
fn any(flags: &[bool]) -> bool {
    flags.iter().fold(false, |any, f| any | f)
}

/// Pixels per block of the classification: 64 8-bit samples, one cache line of each frame.
const CLASSIFY_BLOCK: usize = 64;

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
        let mut scratch: Vec<BandScratch> = (0..threads.max(1))
            .map(|_| BandScratch::default())
            .collect();
        for_each_queued(bands, &mut scratch, |(r0, coord, quality), scratch| {
            self.decode_band(k, r0, scratch, coord, quality);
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
                    let (c, q) = m.refine(codes, fits, p0 + j);
                    (coord[j], quality[j]) = (c * plan.coord_scale, q);
                }
            }
        }
    }
}

/// One band of output rows for a worker: first row, coordinates, qualities.
type Band<'a> = (usize, &'a mut [f32], &'a mut [f32]);
