//! Calibration: chessboard corner sets, Zhang's closed-form start and the bundle refinement of
//! one camera through [`crate::solve`].

pub mod camera;
pub mod corners;
pub mod detect;
pub mod dlt;
pub mod handeye;
pub mod marked;
pub(crate) mod params;
pub mod procam;
pub mod projector;
pub mod stage;
pub mod stereo;
pub mod zhang;

pub use camera::{
    calibrate_camera, CalibrationReport, CameraCalibration, CameraOptions, DistortionModel,
};
pub use corners::{Board, CornerSet, CornerView, CornersFile};
