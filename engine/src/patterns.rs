//! Pattern codecs: the frame sequence each one projects, generation of its projector images at
//! any resolution, and the decoding plan for the kernels.
//!
//! Frame layouts (index order of the captured frames):
//! - `gray-inverse` (OpenCV `GrayCodePattern`): for columns then rows, each Gray bit MSB first as
//!   a (pattern, inverse) pair; then white, then black.
//! - `gray-reference` (SLStudio `skull_gray`): white, black, then the Gray bits of
//!   `c >> skip_lsb` MSB first, for columns then rows.
//! - `gray-phase` (Arch3D): white, black, then for columns then rows: the Gray bits of stripes
//!   `period / 2` wide, MSB first, followed by `steps` phase shifts of 1/`steps` period.
//! - `two-frequency-phase` (SLStudio `skull_2x3`): for columns then rows, `steps` shifts with
//!   `periods` periods across the projector, then `steps` shifts of a single period (the cue).
//!
//! A lit Gray bit is 255. Phase frame j has intensity 0.5 + 0.5 cos(2π c / period − 2π j / steps)
//! at projector pixel centre c.

use arch3d_kernels::decode::{AxisKind, AxisPlan, NO_FRAME};
use serde::{Deserialize, Serialize};

/// Which projector axes a codec encodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Axes {
    /// Vertical stripes: projector columns.
    #[default]
    Columns,
    /// Horizontal stripes: projector rows.
    Rows,
    /// Columns, then rows.
    Both,
}

impl Axes {
    /// The axes in frame order.
    pub fn list(self) -> Vec<Axis> {
        match self {
            Axes::Columns => vec![Axis::Column],
            Axes::Rows => vec![Axis::Row],
            Axes::Both => vec![Axis::Column, Axis::Row],
        }
    }
}

/// One projector axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Projector column (x).
    Column,
    /// Projector row (y).
    Row,
}

/// A structured-light pattern sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Codec {
    /// Gray code with an inverse frame per bit, then white and black (OpenCV's layout).
    GrayInverse {
        /// Axes coded.
        #[serde(default)]
        axes: Axes,
        /// Projector pixels per pattern pixel along each axis (OpenCV's `graycode_step`): the
        /// code counts blocks of `step` × `step` projector pixels, and a decoded coordinate is
        /// `step` × the pattern coordinate (see [`Codec::plans`]).
        #[serde(default = "one", skip_serializing_if = "is_one")]
        step: u32,
    },
    /// White, black, then Gray code without inverses (SLStudio's layout).
    GrayReference {
        /// Axes coded.
        #[serde(default)]
        axes: Axes,
        /// Least significant bits not projected (stripes 2^skip_lsb pattern pixels wide).
        #[serde(default)]
        skip_lsb: u32,
        /// Projector pixels per pattern pixel, as for `gray-inverse`.
        #[serde(default = "one", skip_serializing_if = "is_one")]
        step: u32,
    },
    /// White, black, Gray code of half periods, then N phase shifts (Arch3D).
    GrayPhase {
        /// Axes coded.
        #[serde(default)]
        axes: Axes,
        /// Phase period in projector pixels (even, at least 4).
        period: u32,
        /// Number of phase shifts (at least 3).
        steps: u32,
    },
    /// N shifts at `periods` periods across the projector, then N shifts of one period.
    TwoFrequencyPhase {
        /// Axes coded.
        #[serde(default)]
        axes: Axes,
        /// Periods across the projector of the fine sequence.
        periods: u32,
        /// Shifts per sequence (at least 3).
        steps: u32,
    },
}

/// The default Gray-code step.
fn one() -> u32 {
    1
}

/// Whether a step is the default (left out of the JSON).
fn is_one(step: &u32) -> bool {
    *step == 1
}

/// Thresholds and search limits of the decoder, in 8-bit levels whatever the bit depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecodeParams {
    /// Least white − black of a lit pixel.
    pub shadow_threshold: f32,
    /// Least amplitude of a phase sequence.
    pub min_modulation: f32,
    /// Farthest stripe-boundary search in camera pixels.
    pub search_radius: u32,
    /// Gray codes: camera lines (odd) whose stripe boundaries join each pixel's subpixel fit;
    /// 1 uses the pixel's own line only, 3 adds one line on each side.
    pub fit_lines: u32,
    /// Gray + phase: least phase amplitude over half of white − black (0 = no test); rejects
    /// pixels lit mostly by defocused or scattered light.
    pub min_modulation_ratio: f32,
    /// Gray + phase: farthest an unwrapped coordinate may lie from its Gray stripe's centre,
    /// in stripe widths (0 = no test; 0.75 allows a misread last bit at a stripe boundary).
    pub max_stripe_offset: f32,
}

impl DecodeParams {
    /// The first knob outside its meaningful range, as (field, why); `None` when all are in
    /// range (the ranges are documented in `docs/formats.md`). Each range bounds the decoder's
    /// work per pixel as well as keeping its answer meaningful.
    pub fn out_of_range(&self) -> Option<(&'static str, String)> {
        let unit = |v: f32, lo: f32, hi: f32| v >= lo && v <= hi;
        if !unit(self.shadow_threshold, 0.0, 255.0) {
            return Some((
                "shadow_threshold",
                format!("{} is not in 0..=255 levels", self.shadow_threshold),
            ));
        }
        if !unit(self.min_modulation, 0.0, 255.0) {
            return Some((
                "min_modulation",
                format!("{} is not in 0..=255 levels", self.min_modulation),
            ));
        }
        if !(1..=256).contains(&self.search_radius) {
            return Some((
                "search_radius",
                format!("{} is not in 1..=256 camera pixels", self.search_radius),
            ));
        }
        if !(1..=15).contains(&self.fit_lines) || self.fit_lines % 2 == 0 {
            return Some((
                "fit_lines",
                format!("{} is not an odd count of lines in 1..=15", self.fit_lines),
            ));
        }
        if !unit(self.min_modulation_ratio, 0.0, 2.0) {
            return Some((
                "min_modulation_ratio",
                format!("{} is not in 0..=2", self.min_modulation_ratio),
            ));
        }
        if !unit(self.max_stripe_offset, 0.0, 16.0) {
            return Some((
                "max_stripe_offset",
                format!("{} is not in 0..=16 stripe widths", self.max_stripe_offset),
            ));
        }
        None
    }
}

impl Default for DecodeParams {
    fn default() -> Self {
        Self {
            shadow_threshold: 20.0,
            min_modulation: 8.0,
            search_radius: 32,
            fit_lines: 3,
            min_modulation_ratio: 0.0,
            max_stripe_offset: 0.0,
        }
    }
}

fn bits_for(count: u32) -> u32 {
    if count <= 1 {
        1
    } else {
        32 - (count - 1).leading_zeros()
    }
}

fn gray(b: u32) -> u32 {
    b ^ (b >> 1)
}

impl Codec {
    /// A short name for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Codec::GrayInverse { .. } => "gray-inverse",
            Codec::GrayReference { .. } => "gray-reference",
            Codec::GrayPhase { .. } => "gray-phase",
            Codec::TwoFrequencyPhase { .. } => "two-frequency-phase",
        }
    }

    /// Checks the parameters; the message names the parameter.
    pub fn validate(&self) -> Result<(), String> {
        let step = self.step();
        if !(1..=64).contains(&step) {
            return Err(format!("step {step} is not in 1..=64 projector pixels"));
        }
        match *self {
            Codec::GrayReference { skip_lsb, .. } if skip_lsb > 8 => {
                Err(format!("skip_lsb {skip_lsb} is more than 8"))
            }
            Codec::GrayPhase { period, steps, .. } => {
                if period < 4 || period % 2 != 0 {
                    Err(format!("period {period} must be even and at least 4"))
                } else if steps < 3 {
                    Err(format!("steps {steps} must be at least 3"))
                } else {
                    Ok(())
                }
            }
            Codec::TwoFrequencyPhase { periods, steps, .. } => {
                if periods < 2 {
                    Err(format!("periods {periods} must be at least 2"))
                } else if steps < 3 {
                    Err(format!("steps {steps} must be at least 3"))
                } else {
                    Ok(())
                }
            }
            _ => Ok(()),
        }
    }

    fn axes(&self) -> Axes {
        match *self {
            Codec::GrayInverse { axes, .. }
            | Codec::GrayReference { axes, .. }
            | Codec::GrayPhase { axes, .. }
            | Codec::TwoFrequencyPhase { axes, .. } => axes,
        }
    }

    /// Projector pixels per pattern pixel (1 but for a Gray codec with a step).
    fn step(&self) -> u32 {
        match *self {
            Codec::GrayInverse { step, .. } | Codec::GrayReference { step, .. } => step,
            _ => 1,
        }
    }

    /// Pattern pixels per Gray stripe.
    fn pattern_stripe_width(&self) -> u32 {
        match *self {
            Codec::GrayReference { skip_lsb, .. } => 1 << skip_lsb,
            Codec::GrayPhase { period, .. } => period / 2,
            _ => 1,
        }
    }

    /// Projector pixels per Gray stripe.
    fn stripe_width(&self) -> u32 {
        self.step() * self.pattern_stripe_width()
    }

    fn gray_bits(&self, extent: u32) -> u32 {
        bits_for(extent.div_ceil(self.stripe_width()))
    }

    /// Frames per axis block, and frames before the first block.
    fn axis_frames(&self, extent: u32) -> u32 {
        match *self {
            Codec::GrayInverse { .. } => 2 * self.gray_bits(extent),
            Codec::GrayReference { .. } => self.gray_bits(extent),
            Codec::GrayPhase { steps, .. } => self.gray_bits(extent) + steps,
            Codec::TwoFrequencyPhase { steps, .. } => 2 * steps,
        }
    }

    fn extent(axis: Axis, width: u32, height: u32) -> u32 {
        match axis {
            Axis::Column => width,
            Axis::Row => height,
        }
    }

    /// Number of frames for a projector of `width` × `height`.
    pub fn frame_count(&self, width: u32, height: u32) -> u32 {
        let blocks: u32 = self
            .axes()
            .list()
            .iter()
            .map(|&a| self.axis_frames(Self::extent(a, width, height)))
            .sum();
        let refs = match self {
            Codec::TwoFrequencyPhase { .. } => 0,
            _ => 2,
        };
        blocks + refs
    }

    /// (white, black, first frame of each axis block).
    fn layout(&self, width: u32, height: u32) -> (u32, u32, Vec<(Axis, u32)>) {
        let axes = self.axes().list();
        let leading = match self {
            Codec::GrayInverse { .. } | Codec::TwoFrequencyPhase { .. } => 0,
            _ => 2,
        };
        let mut starts = Vec::new();
        let mut at = leading;
        for a in axes {
            starts.push((a, at));
            at += self.axis_frames(Self::extent(a, width, height));
        }
        match self {
            Codec::GrayInverse { .. } => (at, at + 1, starts),
            Codec::TwoFrequencyPhase { .. } => (NO_FRAME, NO_FRAME, starts),
            _ => (0, 1, starts),
        }
    }

    /// Index of the full-white frame, when the codec has one (chessboards are found in it).
    pub fn white_frame(&self, width: u32, height: u32) -> Option<u32> {
        let (white, _, _) = self.layout(width, height);
        (white != NO_FRAME).then_some(white)
    }

    /// Decoding plans, one per axis in frame order.
    pub fn plans(&self, width: u32, height: u32, params: &DecodeParams) -> Vec<(Axis, AxisPlan)> {
        let (white, black, starts) = self.layout(width, height);
        starts
            .into_iter()
            .map(|(axis, first)| {
                // Decoded in pattern pixels (centres at integers), then scaled by the step.
                let step = self.step();
                let bits = self.gray_bits(Self::extent(axis, width, height));
                let extent = Self::extent(axis, width, height).div_ceil(step);
                let sw = self.pattern_stripe_width();
                let mut plan = AxisPlan {
                    kind: AxisKind::Gray as u32,
                    white,
                    black,
                    gray_first: first,
                    gray_bits: bits,
                    gray_inverse: u32::from(matches!(self, Codec::GrayInverse { .. })),
                    phase_first: 0,
                    phase_steps: 0,
                    cue_first: 0,
                    cue_steps: 0,
                    scan_axis: u32::from(axis == Axis::Row),
                    search_radius: params.search_radius,
                    stripe_width: sw as f32,
                    stripe_count: extent.div_ceil(sw),
                    phase_period: 0.0,
                    cue_period: 0.0,
                    extent: extent as f32,
                    shadow_threshold: params.shadow_threshold,
                    min_modulation: params.min_modulation,
                    fit_lines: params.fit_lines,
                    min_modulation_ratio: params.min_modulation_ratio,
                    max_stripe_offset: params.max_stripe_offset * sw as f32,
                    coord_scale: step as f32,
                    pad: 0,
                };
                match *self {
                    Codec::GrayPhase { period, steps, .. } => {
                        plan.kind = AxisKind::GrayPhase as u32;
                        plan.phase_first = first + bits;
                        plan.phase_steps = steps;
                        plan.phase_period = period as f32;
                    }
                    Codec::TwoFrequencyPhase { periods, steps, .. } => {
                        plan.kind = AxisKind::TwoFrequency as u32;
                        plan.gray_bits = 0;
                        plan.phase_first = first;
                        plan.phase_steps = steps;
                        plan.phase_period = extent as f32 / periods as f32;
                        plan.cue_first = first + steps;
                        plan.cue_steps = steps;
                        plan.cue_period = extent as f32;
                    }
                    _ => {}
                }
                (axis, plan)
            })
            .collect()
    }

    /// What frame `index` shows: its name and the 8-bit value at projector pixel (x, y).
    pub fn frame(&self, index: u32, width: u32, height: u32) -> Option<PatternFrame> {
        if index >= self.frame_count(width, height) {
            return None;
        }
        let (white, black, starts) = self.layout(width, height);
        if index == white {
            return Some(PatternFrame {
                name: "white".into(),
                kind: FrameKind::Constant(255),
            });
        }
        if index == black {
            return Some(PatternFrame {
                name: "black".into(),
                kind: FrameKind::Constant(0),
            });
        }
        let (axis, first) = starts.iter().rev().find(|(_, f)| index >= *f).copied()?;
        let extent = Self::extent(axis, width, height);
        let local = index - first;
        let tag = if axis == Axis::Column { "col" } else { "row" };
        let bits = self.gray_bits(extent);
        let gray_frame = |bit_plane: u32, inverse: bool| PatternFrame {
            name: format!(
                "{tag}-gray{bit_plane:02}{}",
                if inverse { "-inv" } else { "" }
            ),
            kind: FrameKind::GrayBit {
                axis,
                stripe_width: self.stripe_width(),
                bit: bits - 1 - bit_plane,
                inverse,
            },
        };
        let phase = |step: u32, steps: u32, period: f64, label: &str| PatternFrame {
            name: format!("{tag}-{label}{step:02}"),
            kind: FrameKind::Phase {
                axis,
                period,
                shift: step as f64 / steps as f64,
            },
        };
        Some(match *self {
            Codec::GrayInverse { .. } => gray_frame(local / 2, local % 2 == 1),
            Codec::GrayReference { .. } => gray_frame(local, false),
            Codec::GrayPhase { period, steps, .. } => {
                if local < bits {
                    gray_frame(local, false)
                } else {
                    phase(local - bits, steps, period as f64, "phase")
                }
            }
            Codec::TwoFrequencyPhase { periods, steps, .. } => {
                if local < steps {
                    phase(local, steps, extent as f64 / periods as f64, "phase")
                } else {
                    phase(local - steps, steps, extent as f64, "cue")
                }
            }
        })
    }
}

/// One projector image of a codec.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternFrame {
    /// File-name friendly name (`col-gray03-inv`, `row-phase02`, `white`).
    pub name: String,
    /// What it shows.
    pub kind: FrameKind,
}

/// The content of a pattern frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameKind {
    /// The same value everywhere.
    Constant(u8),
    /// Bit `bit` of the Gray code of the stripe index `coordinate / stripe_width`.
    GrayBit {
        /// Axis whose coordinate is coded.
        axis: Axis,
        /// Projector pixels per stripe.
        stripe_width: u32,
        /// Bit index (0 = least significant).
        bit: u32,
        /// True for the inverse frame.
        inverse: bool,
    },
    /// 0.5 + 0.5 cos(2π c / period − 2π shift).
    Phase {
        /// Axis whose coordinate is coded.
        axis: Axis,
        /// Period in projector pixels.
        period: f64,
        /// Shift as a fraction of a period.
        shift: f64,
    },
}

impl PatternFrame {
    /// Intensity in 0..=1 at projector pixel (x, y) (continuous in x and y for phase frames, so
    /// a renderer may sample between pixels).
    pub fn intensity(&self, x: f64, y: f64) -> f64 {
        match self.kind {
            FrameKind::Constant(v) => f64::from(v) / 255.0,
            FrameKind::GrayBit {
                axis,
                stripe_width,
                bit,
                inverse,
            } => {
                let c = if axis == Axis::Column { x } else { y };
                let stripe = ((c + 0.5).floor().max(0.0) as u32) / stripe_width;
                let on = (gray(stripe) >> bit) & 1 == 1;
                if on != inverse {
                    1.0
                } else {
                    0.0
                }
            }
            FrameKind::Phase {
                axis,
                period,
                shift,
            } => {
                let c = if axis == Axis::Column { x } else { y };
                0.5 + 0.5 * (std::f64::consts::TAU * (c / period - shift)).cos()
            }
        }
    }

    /// The frame as 8-bit pixels for a projector of `width` × `height`.
    pub fn render(&self, width: u32, height: u32) -> Vec<u8> {
        let mut out = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                out.push((self.intensity(f64::from(x), f64::from(y)) * 255.0).round() as u8);
            }
        }
        out
    }
}

/// `arch3d-patterns/1`: the listing `arch3d patterns` writes beside the images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PatternsListing {
    /// `arch3d-patterns/1`.
    pub format: String,
    /// The codec the images show.
    pub codec: Codec,
    /// The projector's size in pixels.
    pub projector: ProjectorSize,
    /// The image files, in projection order.
    pub frames: Vec<String>,
}

impl crate::formats::Versioned for PatternsListing {
    const FORMAT: &'static str = "arch3d-patterns/1";
}

/// A projector's size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct ProjectorSize {
    pub width: u32,
    pub height: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_counts_match_the_real_layouts() {
        assert_eq!(
            Codec::GrayInverse {
                axes: Axes::Both,
                step: 1,
            }
            .frame_count(1024, 768),
            42
        );
        assert_eq!(
            Codec::GrayReference {
                axes: Axes::Columns,
                skip_lsb: 1,
                step: 1,
            }
            .frame_count(1824, 1140),
            12
        );
        assert_eq!(
            Codec::TwoFrequencyPhase {
                axes: Axes::Columns,
                periods: 16,
                steps: 3
            }
            .frame_count(1824, 1140),
            6
        );
        // Arch3D: 800 px projector, period 16: 100 half-period stripes = 7 Gray bits, 8 shifts.
        assert_eq!(
            Codec::GrayPhase {
                axes: Axes::Columns,
                period: 16,
                steps: 8
            }
            .frame_count(800, 600),
            2 + 7 + 8
        );
    }

    #[test]
    fn opencv_order_is_columns_then_rows_then_white_black() {
        let c = Codec::GrayInverse {
            axes: Axes::Both,
            step: 1,
        };
        let f = |i| c.frame(i, 1024, 768).unwrap().name;
        assert_eq!(f(0), "col-gray00");
        assert_eq!(f(1), "col-gray00-inv");
        assert_eq!(f(20), "row-gray00");
        assert_eq!(f(40), "white");
        assert_eq!(f(41), "black");
        // The MSB of column 600 (binary 1001011000, Gray 1101110100) is lit.
        let msb = c.frame(0, 1024, 768).unwrap();
        assert_eq!(msb.intensity(600.0, 0.0), 1.0);
        assert_eq!(c.frame(2, 1024, 768).unwrap().intensity(600.0, 0.0), 1.0);
        assert_eq!(c.frame(4, 1024, 768).unwrap().intensity(600.0, 0.0), 0.0);
    }
}
