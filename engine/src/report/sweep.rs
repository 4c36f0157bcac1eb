//! `arch3d-sweep/1`: single-view trueness of the simulator with each effect turned up alone.

use serde::{Deserialize, Serialize};

use crate::formats::Versioned;

/// `arch3d-sweep/1`: what `arch3d sim sweep -o` writes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// `arch3d-sweep/1`.
    pub format: String,
    /// The rig preset.
    pub preset: String,
    /// The simulation seed.
    pub seed: u64,
    /// One row per effect setting.
    pub rows: Vec<SweepRecord>,
}

impl Versioned for SweepReport {
    const FORMAT: &'static str = "arch3d-sweep/1";
}

/// One effect setting's single-view trueness.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRecord {
    /// What was changed from the defaults.
    pub effect: String,
    /// Points reconstructed.
    pub points: usize,
    /// RMS distance to the ground truth, mm.
    pub rms_mm: f64,
    /// 95th percentile of |distance|, mm.
    pub p95_mm: f64,
    /// Share of the seen (lit) surface covered.
    pub coverage_seen: f64,
    /// Share of the surface lit within 75° of its normal covered.
    pub coverage_measurable: f64,
}
