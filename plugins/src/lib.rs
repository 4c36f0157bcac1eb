//! Frontends that implement the engine's device traits. The first is the simulated scanner
//! ([`sim`]): procedural dental arches, a ray-traced image formation model of a projector and
//! cameras, and a slider stage with realistic faults; and the implant robot's serial driver
//! ([`serial`]) with a firmware simulator to test it against.

#![warn(missing_docs)]

pub mod serial;
pub mod sim;
