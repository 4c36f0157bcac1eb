//! The arch3d engine: camera model, rig, patterns, captures, reconstruction, calibration, stage
//! kinematics, device traits and the capture loop, reports and point-cloud I/O. Nothing here
//! prints; the CLI reports.

#![warn(missing_docs)]

pub mod attitude;
pub mod bench;
pub mod calib;
pub mod camera;
pub mod capture;
pub(crate) mod cellhash;
pub mod cloud;
pub mod device;
pub(crate) mod disjoint;
pub mod error;
pub mod formats;
pub mod fsutil;
pub mod fuse;
pub mod guide;
pub mod handheld;
pub mod image;
pub mod io;
pub mod json_fields;
pub mod mesh;
pub mod opencv;
pub mod patterns;
pub mod plan;
pub mod ply;
pub mod reconstruct;
pub mod register;
pub mod report;
pub mod rig;
pub mod robot;
pub mod rpc;
pub mod scan;
pub mod solve;
pub mod stage;
pub mod words;

pub use arch3d_kernels as kernels;
pub use error::{Error, Result};
