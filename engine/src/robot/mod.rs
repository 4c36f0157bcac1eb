//! The 2+1 DOF implant-guidance robot (Arch3D §5): its four-bar linkage (`fourbar.rs`,
//! Freudenstein's equation, both assembly branches, dead centres) and its kinematics on the
//! slider stage (`kinematics.rs`: joints to drill axis and back); its drive (`drive.rs`: motor
//! steps and encoder counts to joint angles and back); its description file
//! (`file.rs`, `arch3d-robot/1`).

pub mod drive;
pub mod file;
pub mod fourbar;
pub mod kinematics;

pub use drive::{Drive, DriveFault};
pub use file::{LimitsJson, RobotFile, ToolJson};
pub use fourbar::{FourBar, FourBarFault};
pub use kinematics::{Axis, Joints, Limits, Robot, Tool, Unreachable};
