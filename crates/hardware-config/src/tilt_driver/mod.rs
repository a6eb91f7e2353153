//! `tilt-driver.toml` and the units every tilt command is converted to and checked in.

pub mod config;
pub mod units;

pub use config::{ConfigError, DriveConfig, TiltDriverConfig, ROTOR_COUNT};
pub use units::{LimitError, TiltConversion, TiltLimits, CABLE_TRAVEL_RAD};
