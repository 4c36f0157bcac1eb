//! The files `arch3d sim scan` writes beside the captures, as typed versioned formats
//! (`arch3d_engine::formats`): `sim.json` (`arch3d-sim/1`, the settings of the simulation),
//! `truth/teeth.json` (`arch3d-teeth/1`) and `truth/stage_poses.json` (`arch3d-stage-poses/1`,
//! each view's true and nominal pose). They are the simulator's own formats, so they live with
//! the simulator; the engine reads none of them.

use arch3d_engine::formats::{PoseRowMajor, Versioned};
use serde::{Deserialize, Serialize};

use super::arch::{Jaw, PlacedTooth};
use super::effects::Effects;
use super::stage::StageFaults;

/// `arch3d-sim/1`: the settings a simulated scan was made with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimRecord {
    /// `arch3d-sim/1`.
    pub format: String,
    /// The jaw.
    pub jaw: Jaw,
    /// The seed of the arch.
    pub seed: u64,
    /// The seed of the image noise and the stage's random faults (absent: `seed`'s).
    #[serde(default)]
    pub capture_seed: Option<u64>,
    /// The rig preset's name.
    pub preset: Option<String>,
    /// Cameras of the rig.
    pub cameras: usize,
    /// Spacing of the view grid along the arch, mm.
    pub grid_mm: f64,
    /// Head tilt, degrees.
    pub tilt_deg: f64,
    /// The image-formation knobs.
    pub effects: Effects,
    /// The stage's faults.
    pub stage_faults: StageFaults,
}

impl Versioned for SimRecord {
    const FORMAT: &'static str = "arch3d-sim/1";
}

/// `arch3d-teeth/1`: the teeth of the simulated arch as placed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeethFile {
    /// `arch3d-teeth/1`.
    pub format: String,
    /// The teeth.
    pub teeth: Vec<PlacedTooth>,
}

impl Versioned for TeethFile {
    const FORMAT: &'static str = "arch3d-teeth/1";
}

/// `arch3d-stage-poses/1`: each view's true pose and the one the nominal stage calibration gives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StagePosesFile {
    /// `arch3d-stage-poses/1`.
    pub format: String,
    /// Per view.
    pub views: Vec<StagePoseRecord>,
}

impl Versioned for StagePosesFile {
    const FORMAT: &'static str = "arch3d-stage-poses/1";
}

/// One view's poses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StagePoseRecord {
    /// The view's folder, `view_NNN`.
    pub view: String,
    /// The stage position the view reports, motor steps per axis.
    pub stage_steps: [i64; 2],
    /// The true `T_arch_scanner`.
    #[serde(rename = "T_arch_scanner_true")]
    pub t_arch_scanner_true: PoseRowMajor,
    /// `T_arch_scanner` by the nominal stage calibration.
    #[serde(rename = "T_arch_scanner_nominal")]
    pub t_arch_scanner_nominal: PoseRowMajor,
}
