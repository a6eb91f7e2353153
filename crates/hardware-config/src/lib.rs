//! The drivers' config types, shared by each driver and by the simulator's emulated hardware,
//! so that the emulated devices are configured from the very files the drivers read:
//! - [`tilt_driver`]: `tilt-driver.toml` ([`tilt_driver::TiltDriverConfig`]) and the tilt
//!   angle ↔ drive counts conversion and limits ([`tilt_driver::units`]);
//! - [`esc_bridge`]: `esc-bridge.toml` ([`esc_bridge::EscBridgeConfig`]), its `address` and the
//!   throttle curve ([`esc_bridge::ThrottleCurve`]).
//!
//! Pure data and validation: no I/O here. The drivers re-export these modules from their old
//! paths (`voliro_tilt_driver::config`, `voliro_esc_bridge::curve`, ...).

pub mod esc_bridge;
pub mod tilt_driver;
