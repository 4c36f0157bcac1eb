//! The 2+1 DOF implant-guidance robot (Arch3D §5): its four-bar linkage (`fourbar.rs`,
//! Freudenstein's equation, both assembly branches, dead centres) and its kinematics on the
//! slider stage (`kinematics.rs`: joints to drill axis and back); its drive (`drive.rs`: motor
//! steps and encoder counts to joint angles and back); its description file
//! (`file.rs`, `arch3d-robot/1`); its calibration from measured drill tips (`calibrate.rs`);
//! the pose that puts the drill on a planned axis (`pose.rs`, Clarabel QPs); and its control
//! (`control.rs`: closed loop on the encoders, safety stops, depth guidance).

pub mod calibrate;
pub mod control;
pub mod drive;
pub mod file;
pub mod fourbar;
pub mod kinematics;
pub mod pose;

pub use calibrate::{calibrate, RobotCalibration, TipObservation, TipObservationsFile};
pub use control::{ControlOptions, Controller, DepthProgress, LogEntry};
pub use drive::{Drive, DriveFault};
pub use file::{LimitsJson, RobotFile, ToolJson};
pub use fourbar::{FourBar, FourBarFault};
pub use kinematics::{Axis, Joints, Limits, Robot, Tool, Unreachable, Workspace};
pub use pose::{optimise_pose, PoseSolution};
