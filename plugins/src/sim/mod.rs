//! The simulated scanner.

pub mod arch;
pub mod bvh;
pub mod rng;
pub mod shapes;
pub mod blur;
pub mod effects;
pub mod optics;
pub mod rig;
