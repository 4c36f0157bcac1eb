//! What the engine asks of a scanner: a projector that shows pattern frames, cameras that take
//! one synchronised frame each, and a slider stage that moves in motor steps. The traits are
//! small request/answer calls with no callbacks and no async runtime, so that a serial or USB
//! driver, a replay of files on disk or the simulator can implement them alike. The stage is
//! polled (`start_move`, then `status`) rather than blocking, because a microcontroller answers a
//! move command at once and reports its progress when asked.

mod capture_loop;
mod external;
mod robot;

pub use capture_loop::{
    capture_views, move_to, CaptureProgress, ScanPlan, StageMotion, ViewCapture,
};

pub use external::{DriverInfo, DriverTimeouts, ExternalScanner};
pub use robot::{DepthCue, ImplantRobot, RobotStatus, RobotTarget};

use crate::error::Result;
use crate::image::GrayImage;

/// A projector that shows 8-bit grey frames of a fixed size.
pub trait Projector {
    /// Width and height of the projector's frames, pixels.
    fn projector_size(&self) -> (u32, u32);
    /// Shows `pixels` (row-major, `width * height` bytes, 0 = black) until the next call.
    fn show(&mut self, pixels: &[u8]) -> Result<()>;
}

/// Cameras that capture one frame each, all at the same instant.
pub trait Cameras {
    /// The cameras' names, as in the rig, in the order [`Cameras::capture`] returns them.
    fn camera_names(&self) -> Vec<String>;
    /// Bits per sample of the captured frames (8, 10, 12 or 16).
    fn bit_depth(&self) -> u32;
    /// Triggers every camera once and returns their frames, in [`Cameras::camera_names`] order.
    fn capture(&mut self) -> Result<Vec<GrayImage>>;
}

/// Which way up the scanner plate is: the Arch3D arm turns the whole plate by 180° for the
/// upper arch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Plate {
    /// Looking down at the lower arch.
    #[default]
    Lower,
    /// Turned by 180° about the stage's x axis, looking up at the upper arch.
    Upper,
}

/// What a stage reports when polled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StageStatus {
    /// Where the stage's step counters are, motor steps per axis (x, y).
    pub steps: [i64; 2],
    /// True while a move is under way.
    pub moving: bool,
}

/// The motorised x–y slider stage that carries the optical head, with its tilt cam and plate.
pub trait Stage {
    /// Starts a move of both axes to `target_steps` and returns at once.
    fn start_move(&mut self, target_steps: [i64; 2]) -> Result<()>;
    /// Where the stage is and whether it still moves.
    fn status(&mut self) -> Result<StageStatus>;
    /// Sets the lateral tilt of the optical head (radians about the stage's y axis).
    fn set_tilt(&mut self, tilt_rad: f64) -> Result<()>;
    /// Turns the plate for the lower or the upper arch.
    fn set_plate(&mut self, plate: Plate) -> Result<()>;
}

/// A whole scanner: anything that is a projector, cameras and a stage at once.
pub trait Scanner: Projector + Cameras + Stage {}

impl<T: Projector + Cameras + Stage> Scanner for T {}
