//! What the colours show: decoding quality, which file (view) a point came from, the signed
//! deviation from a reference (the trueness map dental QC tools show), or the file's own
//! colours. The quality and deviation maps are the engine's, the same as in its GLB files.

use arch3d_engine::io::{deviation_colour, quality_colour};

/// A colouring of the loaded points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourMode {
    /// Grey by decoding quality (white = strong), where the file has it.
    Quality,
    /// One colour per file opened (a view each).
    View,
    /// Signed distance to the reference mesh, blue below, green on, red above.
    Deviation,
    /// The colours stored in the file (a GLB's vertex colours).
    Stored,
}

impl ColourMode {
    /// Every mode with its label.
    pub const ALL: [(ColourMode, &'static str); 4] = [
        (ColourMode::Quality, "Quality"),
        (ColourMode::View, "View"),
        (ColourMode::Deviation, "Deviation"),
        (ColourMode::Stored, "File colours"),
    ];

    /// The mode's label.
    pub fn label(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(m, _)| *m == self)
            .map_or("", |(_, l)| l)
    }
}

/// Distinct colours for views, cycled.
const VIEW_PALETTE: [[f32; 3]; 10] = [
    [0.12, 0.47, 0.71],
    [1.00, 0.50, 0.05],
    [0.17, 0.63, 0.17],
    [0.84, 0.15, 0.16],
    [0.58, 0.40, 0.74],
    [0.55, 0.34, 0.29],
    [0.89, 0.47, 0.76],
    [0.50, 0.50, 0.50],
    [0.74, 0.74, 0.13],
    [0.09, 0.75, 0.81],
];

/// The colour of view `k`.
pub fn view_colour(k: usize) -> [f32; 3] {
    VIEW_PALETTE[k % VIEW_PALETTE.len()]
}

/// Colour shown where a mode has no value for a point (no quality, no reference).
pub const NO_VALUE: [f32; 3] = [0.75, 0.72, 0.66];

/// 8-bit RGBA of a colour.
pub fn rgba8(c: [f32; 3]) -> [u8; 4] {
    let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(c[0]), q(c[1]), q(c[2]), 255]
}

/// Per-point colours under `mode` of the `points` of layer `view`: `quality`, `deviation_mm`
/// and `stored` are what the model has; missing ones give [`NO_VALUE`].
pub fn colours(
    mode: ColourMode,
    (points, view): (usize, usize),
    quality: Option<&[f32]>,
    (deviation_mm, range_mm): (Option<&[f32]>, f32),
    stored: Option<&[[f32; 3]]>,
) -> Vec<[u8; 4]> {
    let pick = |i: usize| -> [f32; 3] {
        match mode {
            ColourMode::Quality => quality.map_or(NO_VALUE, |q| quality_colour(q[i])),
            ColourMode::View => view_colour(view),
            ColourMode::Deviation => deviation_mm.map_or(NO_VALUE, |d| {
                if d[i].is_finite() {
                    deviation_colour(d[i], range_mm)
                } else {
                    NO_VALUE
                }
            }),
            ColourMode::Stored => stored.map_or(NO_VALUE, |s| s[i]),
        }
    };
    (0..points).map(|i| rgba8(pick(i))).collect()
}

/// Counts of values in equal bins over `lo..hi` (values outside go to the end bins).
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// Lower edge of the first bin.
    pub lo: f32,
    /// Upper edge of the last bin.
    pub hi: f32,
    /// Values per bin.
    pub counts: Vec<u32>,
}

impl Histogram {
    /// The histogram of the finite `values` in `bins` bins over `lo..hi`.
    pub fn of(values: &[f32], lo: f32, hi: f32, bins: usize) -> Self {
        let bins = bins.max(1);
        let mut counts = vec![0u32; bins];
        let width = (hi - lo) / bins as f32;
        for v in values.iter().filter(|v| v.is_finite()) {
            let k = ((v - lo) / width).floor().clamp(0.0, (bins - 1) as f32) as usize;
            counts[k] += 1;
        }
        Self { lo, hi, counts }
    }

    /// Centre of bin `k`.
    pub fn centre(&self, k: usize) -> f32 {
        self.lo + (k as f32 + 0.5) * (self.hi - self.lo) / self.counts.len() as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_use_the_engine_maps_and_mark_missing_values() {
        let q = [0.0, 1.0];
        let d = [-0.05, f32::NAN];
        let c = colours(ColourMode::Quality, (2, 0), Some(&q), (None, 0.05), None);
        assert_eq!(c[1], rgba8(quality_colour(1.0)));
        let c = colours(ColourMode::Deviation, (2, 0), None, (Some(&d), 0.05), None);
        assert_eq!(c[0], rgba8(deviation_colour(-0.05, 0.05)));
        assert_eq!(c[1], rgba8(NO_VALUE));
        let c = colours(ColourMode::View, (2, 11), None, (None, 0.05), None);
        assert_eq!(c[1], rgba8(view_colour(1)));
    }

    #[test]
    fn histogram_bins_and_clamps() {
        let h = Histogram::of(
            &[-1.0, -0.045, 0.005, 0.049, 2.0, f32::NAN],
            -0.05,
            0.05,
            10,
        );
        assert_eq!(h.counts.iter().sum::<u32>(), 5);
        assert_eq!(h.counts[0], 2);
        assert_eq!(h.counts[5], 1);
        assert_eq!(h.counts[9], 2);
        assert!((h.centre(0) + 0.045).abs() < 1e-6);
    }
}
