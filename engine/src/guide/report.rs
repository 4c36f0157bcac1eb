//! `arch3d-guide-report/1`: what `arch3d guide` writes — one guided implant with its log, or
//! the trials on simulated arches with their summary and the contribution of each error source.

use serde::{Deserialize, Serialize};

use super::Deviations;
use crate::formats::Versioned;
use crate::robot::LogEntry;

/// Mean and worst of one deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Largest.
    pub max: f64,
}

impl Stat {
    /// The mean and largest of `values` (zeros for none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
        for v in values {
            sum += v;
            max = max.max(v);
            n += 1;
        }
        Self {
            mean: if n == 0 { 0.0 } else { sum / n as f64 },
            max,
        }
    }
}

/// The deviations over a set of trials.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Trials summarised.
    pub trials: usize,
    /// Entry deviation (mm).
    pub entry_mm: Stat,
    /// Apex deviation (mm).
    pub apex_mm: Stat,
    /// Angular deviation (degrees).
    pub angle_deg: Stat,
    /// Depth deviation, absolute (mm).
    pub depth_mm: Stat,
    /// CT-to-scan registration error, RMS over the CT surface's vertices (mm).
    pub ct_registration_mm: Stat,
}

impl Summary {
    /// The summary of `trials`.
    pub fn of(trials: &[TrialRecord]) -> Self {
        Self {
            trials: trials.len(),
            entry_mm: Stat::of(trials.iter().map(|t| t.deviations.entry_mm)),
            apex_mm: Stat::of(trials.iter().map(|t| t.deviations.apex_mm)),
            angle_deg: Stat::of(trials.iter().map(|t| t.deviations.angle_deg)),
            depth_mm: Stat::of(trials.iter().map(|t| t.deviations.depth_mm.abs())),
            ct_registration_mm: Stat::of(trials.iter().map(|t| t.ct_registration_mm)),
        }
    }
}

/// One simulated trial: a plan on a simulated arch guided end to end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Index of the trial.
    pub trial: usize,
    /// Seed of its arch, CT, robot and plan.
    pub seed: u64,
    /// `lower` or `upper`.
    pub jaw: String,
    /// The implant's site.
    pub fdi: u32,
    /// The placed implant against the plan, from the simulator's ground truth.
    pub deviations: Deviations,
    /// The same as the robot's model sees it (encoders, slide, calibrated geometry).
    pub model_deviations: Deviations,
    /// CT-to-scan registration error against the truth, RMS over the CT vertices (mm).
    pub ct_registration_mm: f64,
    /// The registration's own residual (mm).
    pub ct_residual_mm: f64,
    /// RMS tip residual of the robot calibration before and after (mm).
    pub calibration_rms_mm: [f64; 2],
}

/// One error source's share: the trials re-run with only it on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceRow {
    /// Which source.
    pub source: String,
    /// The deviations with only it on.
    pub summary: Summary,
}

/// One implant guided on a robot (`arch3d guide --plan ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuidedImplant {
    /// Index in the plan.
    pub implant: usize,
    /// Its site.
    pub fdi: u32,
    /// Planned entry, arch frame (mm).
    pub entry_arch_mm: [f64; 3],
    /// Planned apex, arch frame (mm).
    pub apex_arch_mm: [f64; 3],
    /// The joints reached: stage x, y (mm), crank, roll (degrees).
    pub joints: [f64; 4],
    /// Where the slide stopped (mm).
    pub slide_mm: f64,
    /// The placed implant against the plan, as the robot's model sees it.
    pub model_deviations: Deviations,
    /// Against the simulator's ground truth (a simulated robot only).
    #[serde(default)]
    pub truth_deviations: Option<Deviations>,
    /// The registration's residual (mm).
    pub ct_residual_mm: f64,
    /// Every command and reading.
    pub log: Vec<LogEntry>,
}

/// `arch3d-guide-report/1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuideReport {
    /// `arch3d-guide-report/1`.
    pub format: String,
    /// `sim` or `serial:PORT`.
    pub robot: String,
    /// Seed of the trials (absent for a single guidance).
    #[serde(default)]
    pub seed: Option<u64>,
    /// Summary of the trials with every error on (absent for a single guidance).
    #[serde(default)]
    pub summary: Option<Summary>,
    /// Each error source's share.
    #[serde(default)]
    pub sources: Vec<SourceRow>,
    /// Every trial.
    #[serde(default)]
    pub trials: Vec<TrialRecord>,
    /// Implants guided from a plan.
    #[serde(default)]
    pub guided: Vec<GuidedImplant>,
}

impl Versioned for GuideReport {
    const FORMAT: &'static str = "arch3d-guide-report/1";
}
