//! The implant robot over a serial line: the line protocol (`protocol.rs`), a raw tty and the
//! pseudo-terminal pair (`port.rs`), the host's driver implementing the engine's
//! [`arch3d_engine::device::ImplantRobot`] (`driver.rs`), and a firmware simulator for the
//! controller's side (`firmware.rs`).

pub mod driver;
pub mod firmware;
pub mod port;
pub mod protocol;

pub use driver::SerialRobot;
pub use firmware::{Firmware, FirmwareConfig};
pub use port::{pty_pair, Port};
