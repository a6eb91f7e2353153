//! `esc-bridge.toml`: the flight controller's address, the ids, rates and watchdogs, and the
//! throttle curve that turns a rotor speed into an ESC throttle.

pub mod address;
pub mod config;
pub mod curve;

pub use address::{Address, AddressError};
pub use config::{EscBridgeConfig, EscConfigError};
pub use curve::{CurveError, SpeedError, ThrottleCurve};
