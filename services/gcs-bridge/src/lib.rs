//! The ground link: MAVLink 2 over UDP to a ground station (telemetry out; pose setpoints and
//! commands in) and to a motion-capture relay (mocap in), with signing, a system-id filter
//! and a bounded amount of work per cycle. ARCHITECTURE.md, "The ground link", describes it.
//!
//! - [`commands`]: commands forwarded to the commander, answered once, timed out;
//! - [`config`]: `gcs-bridge.toml` and the signing key file;
//! - [`inbound`]: every received frame checked and counted; setpoints paired, commands
//!   mapped, mocap converted ([`frames`]);
//! - [`inject`]: MAV_CMD_INJECT_FAILURE mapped onto the fault tool's catalog;
//! - [`missions`]: the mission protocol's answers (every list empty, uploads refused);
//! - [`params`], [`param_protocol`]: the tunable config as MAVLink parameters, a set carried
//!   out as a hot-swap;
//! - [`px4_mode`]: the flight mode in PX4's encoding, both ways;
//! - [`requests`]: what the bridge answers itself (AUTOPILOT_VERSION);
//! - [`retries`]: a resent command answered once, never carried out twice;
//! - [`telemetry`]: the bus as MAVLink messages, at their rates;
//! - [`udp`]: the socket's receive thread and drops, and the stack clock;
//! - [`unknown_command`]: a command id outside the dialect, read and answered by hand.
//!
//! Everything here takes time as an argument; the binary supplies the clock, the socket and
//! the bus.

pub mod commands;
pub mod config;
pub mod frames;
pub mod inbound;
pub mod inject;
pub mod missions;
pub mod param_protocol;
pub mod params;
pub mod px4_mode;
pub mod requests;
pub mod retries;
pub mod telemetry;
pub mod udp;
pub mod unknown_command;

pub use config::{read_signing_key, GcsBridgeConfig, GcsConfigError, KeyError};
pub use inbound::{CommandRequest, Inbound, InboundCounters, InboundSettings, InboundSide};
