//! What the engine asks of the implant robot (Arch3D §5): two rod motors and the slider stage
//! it rides on, moved in motor steps; two encoders on the crank and the roll; a linear scale on
//! the dentist's manual slide; and a depth-stop signal the dentist sees. Like the scanner's
//! stage it is polled: `start_move` returns at once and `status` reports progress, so a serial
//! controller, the simulator or a replay implement it alike, with no callbacks and no runtime.

use crate::error::Result;

/// A move of every motor the robot has, to absolute step counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotTarget {
    /// The two rod motors' step counters (rod 1, rod 2).
    pub rod_steps: [i64; 2],
    /// The slider stage's step counters (x, y).
    pub stage_steps: [i64; 2],
}

/// What the robot reports when polled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobotStatus {
    /// Where the rod motors' step counters are (what was commanded and stepped, not where
    /// the rods are: steps can be lost and the worm gears have backlash).
    pub rod_steps: [i64; 2],
    /// Where the stage's step counters are (x, y).
    pub stage_steps: [i64; 2],
    /// The crank and roll encoders' counts.
    pub encoder_counts: [i64; 2],
    /// The manual slide's scale reading (µm along the drill axis).
    pub slide_um: i64,
    /// True while a move is under way.
    pub moving: bool,
}

/// The signal the dentist sees while advancing the manual slide (a lamp or a tone).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthCue {
    /// No guidance under way.
    Off,
    /// Advance: the planned depth is more than the near distance away.
    Advance,
    /// Slow down: the planned depth is near.
    Near,
    /// Stop: the planned depth is reached.
    Stop,
}

/// The implant robot's controller.
pub trait ImplantRobot {
    /// Starts a move of every motor to `target` and returns at once.
    fn start_move(&mut self, target: RobotTarget) -> Result<()>;
    /// Where the motors, encoders and slide are, and whether a move is under way.
    fn status(&mut self) -> Result<RobotStatus>;
    /// Stops every motor at once (the counters keep where they stopped).
    fn stop(&mut self) -> Result<()>;
    /// Shows the dentist how far the drill is from its planned depth.
    fn set_depth_cue(&mut self, cue: DepthCue) -> Result<()>;
}
