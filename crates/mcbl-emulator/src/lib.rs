//! An emulator of Faulhaber MCBL 300x motion controllers on pseudo-terminals, with fault injection.
//! The library behind the `mcbl-emulator` tool (`tools/mcbl-emulator/`), the simulator's emulated
//! drives and the tilt-driver's tests.
//!
//! The layers, from the inside out:
//! - [`drive::Drive`]: one controller's state (position, target, enable, answer mode, limits,
//!   temperature, `OST` bits) and what it does with each command of the manual's chapter 5 that a
//!   position host uses; its shaft moves through a [`shaft::ShaftModel`] advanced by an explicit
//!   `dt` (the default is the `SP` rate limit followed by a first-order lag).
//! - [`line::LineCore`]: the drives sharing one RS232 line: frame assembly, node addressing,
//!   answer collisions, the injected [`fault::Fault`]s, and a record of every byte received.
//! - [`memory::MemoryLine`]: a line as an in-memory `Read + Write` stream, for unit tests.
//! - [`server::Emulator`]: each line on its own pseudo-terminal and thread, with the baud
//!   rate's byte timing (10 bits a byte), and an optional stable symlink per line.
//! - [`control`]: the text commands of the `mcbl-emulator` binary's standard input.
//!
//! Where the emulator has to choose what the manual leaves open, it says so in the item's
//! documentation (answer-mode gating, `M` on a disabled drive, the over-temperature string).

pub mod config;
pub mod control;
pub mod drive;
pub mod fault;
pub mod frame;
pub mod line;
pub mod memory;
mod pty;
pub mod record;
pub mod server;
pub mod shaft;

#[cfg(test)]
mod drive_tests;

pub mod prelude {
    pub use crate::config::{DriveSpec, EmulatorConfig, LineSpec};
    pub use crate::drive::{answer, ost, Drive, DriveSnapshot, COUNTS_PER_MOTOR_REV};
    pub use crate::fault::{Fault, FaultKind};
    pub use crate::frame::HostFrame;
    pub use crate::line::LineCore;
    pub use crate::memory::MemoryLine;
    pub use crate::record::{ReceiveLog, SentAnswer};
    pub use crate::server::{Emulator, EmulatorError};
    pub use crate::shaft::{ExternalShaft, RateLimitedLag, ShaftInput, ShaftModel};
}
