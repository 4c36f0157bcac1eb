//! Tele-3D, the handheld laser-plane scanner (the second seed paper): a camera and a laser
//! plane on one rigid body with an attitude sensor. [`LaserPlane`] is its triangulation (Eq. 1)
//! and the laser's frame (Eq. 6).

pub mod calib_capture;
pub mod capture;
pub mod imu_calib;
mod laser;
pub mod laser_calib;
pub mod motion;
pub mod pipeline;
pub mod profile;
pub mod register;
pub mod trajectory;

pub use capture::{HandheldCapture, HandheldFrame, HandheldManifest};
pub use laser::LaserPlane;
pub use pipeline::{
    reconstruct_handheld, HandheldOptions, HandheldProgress, HandheldReport, HandheldResult,
};
