//! The simulated scanner.

pub mod arch;
pub mod bench;
pub mod blur;
pub mod bvh;
pub mod ct;
pub mod effects;
pub mod fan;
pub mod files;
pub mod guide;
pub mod handheld;
pub mod live;
pub mod optics;
pub mod rig;
pub mod rng;
pub mod robot;
pub mod scan;
pub mod scanner;
pub mod shapes;
pub mod stage;
pub mod sweep;
pub mod target;
