//! The tilt-motor driver: Faulhaber MCBL 300x ASCII protocol over serialport.
//!
//! From the inside out:
//! - [`protocol`]: frames out, answer lines in (garbage detected, resync at the next CR LF);
//! - [`transport`]: the byte pipe (a `serialport` device, or any `Read + Write` fake);
//! - [`link`]: one exchange at a time on a line, with deadlines from the byte timing, every
//!   answer matched to its request ([`link::ledger`]);
//! - [`values`]: the values an answer can have (a negative `OST` cannot);
//! - [`units`]: tilt angle ↔ counts (gear ratio, zero offset, direction) and the limits every
//!   command is checked against before a byte is sent; it and [`config`] (`tilt-driver.toml`)
//!   live in `voliro-hardware-config`, shared with the simulator's emulated drives;
//! - [`drive`]: a drive's setup and fault state, and the signs of a drive that has reset;
//! - [`probe`]: the start-up probe (GTYP/VER, answer mode, speed, acceleration, limits,
//!   enable), which refuses a drive that has reset;
//! - [`line`]: one port with one drive or an RS232 network: the command cycle, fault detection
//!   and recovery;
//! - [`budget`]: bytes per cycle → the command rate a line allows; the rate achieved;
//! - [`mailbox`] and [`service`]: the line threads, fed the newest command only;
//! - [`homing`]: the drives that need homing, kept across restarts, and `--rehome`;
//! - [`stamps`]: read stamps onto the stack clock, fixed once per reading.
//!
//! No iceoryx2 here: `main.rs` converts to and from the bus messages.

pub mod budget;
pub mod drive;
pub mod homing;
pub mod line;
pub mod link;
pub mod mailbox;
pub mod probe;
pub mod protocol;
pub mod service;
pub mod stamps;
pub mod transport;
pub mod values;

// `tilt-driver.toml` and the units: shared with the simulator's emulated drives.
pub use voliro_hardware_config::tilt_driver::{config, units};

pub mod prelude {
    pub use crate::config::{DriveConfig, TiltDriverConfig, ROTOR_COUNT};
    pub use crate::drive::TiltFault;
    pub use crate::homing::{Homing, HomingState};
    pub use crate::line::Clock;
    pub use crate::service::{CommandRefused, StartError, TiltDriver, TiltSnapshot};
    pub use crate::stamps::StackStamps;
    pub use crate::transport::{Connector, IoConnector, SerialConnector};
    pub use crate::units::{TiltConversion, TiltLimits, CABLE_TRAVEL_RAD};
}

#[cfg(test)]
mod line_tests;
#[cfg(test)]
mod reset_tests;
