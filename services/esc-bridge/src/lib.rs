//! The ESC bridge: the MAVLink 2 link to the flight controller, which is the stack's IMU source
//! and its PWM output stage.
//!
//! # What goes over the link
//! - **Out, ESC outputs: SET_ACTUATOR_CONTROL_TARGET (139)**, at `output_rate_hz`, in
//!   `control_group`, each rotor on its `output_channel`, as normalised throttle 0..1.
//!   It is the one MAVLink message with which PX4 takes direct actuator values from an
//!   offboard computer (in OFFBOARD mode, forwarded as `actuator_controls_<group>` to the mixer,
//!   which must pass controls 0..5 straight to the six ESC outputs). The alternatives do not fit:
//!   COMMAND_LONG with MAV_CMD_DO_SET_ACTUATOR (187) is an acknowledged command meant for
//!   occasional servo moves, and PX4 maps it to only three auxiliary controls of group 3;
//!   ACTUATOR_OUTPUT_STATUS (375) and ACTUATOR_CONTROL_TARGET (140) are telemetry *from* the
//!   FC. One frame carries all six rotors (55 bytes; 400 Hz is a quarter of a 921.6 kbaud
//!   link). Caveat: PX4 v1.14 removed the handler along with the mixers; there, direct motor
//!   control is offered only over uXRCE-DDS (`ActuatorMotors`), so this bridge targets PX4
//!   v1.13 or a firmware that keeps the handler.
//! - **Out, HEARTBEAT** at `heartbeat_rate_hz`, as MAV_TYPE_ONBOARD_CONTROLLER.
//! - **In, HEARTBEAT**: the link watchdog and the arming state (MAV_MODE_FLAG_SAFETY_ARMED).
//! - **In, HIGHRES_IMU (105)**: published on the bus as `ImuSample` (see [`imu`]).
//! - **In, ESC_STATUS (291)**: the ESCs' measured rotor speeds, published in `EscStatus`
//!   (see [`telemetry`]).
//!
//! # Safety rules (see [`output`])
//! Outputs are exactly zero until the FC reports armed and a fresh command has arrived; a
//! stale command is held unchanged for `command_hold_s`, after which the bridge stops sending
//! setpoints so that the FC's own offboard-loss failsafe flies; nothing here ever ramps or cuts
//! the thrust of an armed vehicle. Non-finite or out-of-range rotor speeds are refused before
//! anything is sent ([`curve`]). Only frames of the configured
//! FC system/component id are trusted; malformed and foreign frames are counted and dropped
//! ([`frame`], [`inbound`]).
//!
//! Everything here takes time as an argument; the binary supplies the clock and the bus.

pub mod events;
/// The MAVLink 2 decoder, shared with the gcs-bridge.
pub use voliro_mavlink_frame as frame;
pub mod imu;
pub mod inbound;
pub mod link;
pub mod outbound;
pub mod output;
pub mod send;
pub mod telemetry;
pub mod timesync;
pub mod transport;

// `esc-bridge.toml` and the throttle curve: shared with the simulator's emulated FC and ESCs.
pub use voliro_hardware_config::esc_bridge::{config, curve};

pub use config::{EscBridgeConfig, EscConfigError};
pub use curve::{CurveError, SpeedError, ThrottleCurve};
pub use inbound::{Inbound, ReceiveCounters, ReceiveSide};
pub use link::{LinkMonitor, LinkView};
pub use output::{Output, OutputState};
pub use send::{SendSide, StatusReport, Tick};
pub use telemetry::{EscTelemetry, RotorSpeeds};

/// Rotor units, in the paper's order.
pub const ROTOR_COUNT: usize = voliro_vehicle::ROTOR_COUNT_USIZE;
