//! Laser-line kernel (`shaders/laser_line.wgsl`): the subpixel centre of a laser stripe on each
//! scan line of an image (Tele-3D's laser-plane profiles), by a weighted Gaussian fit over the
//! stripe's half-maximum run about the brightest sample, with its contrast as the quality; saturated, doubled (reflections) and
//! too-wide peaks refused. This file holds the entry point and its inputs; `gpu.rs` the
//! dispatch and `cpu.rs` the mirror.

use crate::context::Compute;
use crate::Error;

mod cpu;
pub(crate) mod gpu;

pub use cpu::laser_line_cpu;
pub use gpu::LaserLineKernel;

/// Which way the scan lines run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanAxis {
    /// Down each column: a stripe running across the image (one centre row per column).
    Columns,
    /// Along each row: a stripe running down the image (one centre column per row).
    Rows,
}

/// The refusal limits, in the image's intensity unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineLimits {
    /// Least peak contrast (peak minus the scan line's floor).
    pub min_contrast: f32,
    /// A peak at or above this is saturated: its top is flat and its centre unknown.
    pub saturation: f32,
    /// Widest half-maximum run, pixels (a defocused or grazing stripe).
    pub max_width_px: f32,
    /// A second peak above this share of the first's contrast, outside its half-maximum run,
    /// is a reflection: the scan line is refused.
    pub second_peak_share: f32,
}

impl Default for LineLimits {
    /// For an image in 0..1: contrast at least 0.1, saturated at 0.98, at most 12 px wide (a
    /// stripe of σ up to 5 px), a second peak above 40 % of the first refused.
    fn default() -> Self {
        Self {
            min_contrast: 0.1,
            saturation: 0.98,
            max_width_px: 12.0,
            second_peak_share: 0.4,
        }
    }
}

/// An image and how its stripe is scanned.
#[derive(Debug, Clone, Copy)]
pub struct LineImage<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Intensities row-major.
    pub pixels: &'a [f32],
    /// The scan lines' direction.
    pub axis: ScanAxis,
}

impl LineImage<'_> {
    /// Scan lines (columns or rows) and samples on each.
    pub fn lines(&self) -> (u32, u32) {
        match self.axis {
            ScanAxis::Columns => (self.width, self.height),
            ScanAxis::Rows => (self.height, self.width),
        }
    }
}

/// Per scan line: (centre along it in pixels, or -1 where refused; contrast).
pub fn laser_line(
    compute: &Compute,
    image: &LineImage<'_>,
    limits: &LineLimits,
) -> Result<Vec<[f32; 2]>, Error> {
    if image.pixels.len() != image.width as usize * image.height as usize {
        return Err(Error::Input(format!(
            "{} pixels for a {}x{} image",
            image.pixels.len(),
            image.width,
            image.height
        )));
    }
    if image.width < 3 || image.height < 3 {
        return Err(Error::Input("an image of at least 3x3 pixels".into()));
    }
    match compute {
        Compute::Gpu(ctx) => LaserLineKernel::new(ctx)?.run(ctx, image, limits),
        Compute::Cpu { threads } => Ok(laser_line_cpu(image, limits, *threads)),
    }
}
