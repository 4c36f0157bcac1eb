//! Decoding kernel (`shaders/decode.wgsl`): per camera pixel, the projector coordinate along one
//! axis (column or row) and a quality. This file holds the plans, the inputs, their checks and
//! the entry point; `gpu.rs` the dispatch; `cpu/` the mirror (`gray.rs` the Gray axes' passes,
//! `phase.rs` the phase axes', `mod.rs` the band decoder that runs them).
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

use crate::context::Compute;
use crate::contract::decode as shader;
use crate::Error;

pub(crate) mod cpu;
pub(crate) mod gpu;
#[cfg(test)]
mod tests;

pub(crate) use cpu::resize_outputs;
pub use cpu::{decode_cpu, decode_cpu_into, BandDecoder, BandScratch};
pub use gpu::{DecodeKernel, DeviceTile};

/// Marks an invalid stripe index (the shader's `INVALID`).
pub const INVALID: u32 = shader::INVALID;
/// Marks a frame that a plan does not use.
pub const NO_FRAME: u32 = u32::MAX;

/// How an axis is coded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum AxisKind {
    /// Gray code alone, subpixel from stripe boundaries.
    Gray = shader::KIND_GRAY,
    /// Gray code picks the period of an N-step phase shift.
    GrayPhase = shader::KIND_GRAY_PHASE,
    /// N-step phase shift unwrapped by a one-period cue sequence.
    TwoFrequency = shader::KIND_TWO_FREQUENCY,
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
    /// Factor from the decoded pattern coordinate to the projector coordinate written out
    /// (the Gray-code step; 1 when pattern and projector pixels are one).
    pub coord_scale: f32,
    /// Padding to the uniform buffer's 16-byte multiple.
    pub pad: u32,
}

impl AxisPlan {
    /// The axis kind, or an error for a value the shader does not know.
    pub fn axis_kind(&self) -> Result<AxisKind, Error> {
        match self.kind {
            shader::KIND_GRAY => Ok(AxisKind::Gray),
            shader::KIND_GRAY_PHASE => Ok(AxisKind::GrayPhase),
            shader::KIND_TWO_FREQUENCY => Ok(AxisKind::TwoFrequency),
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

    pub(crate) fn check(&self, plans: &[AxisPlan]) -> Result<(), Error> {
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
