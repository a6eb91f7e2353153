//! Messages of the hardware drivers: the tilt-motor driver and the ESC bridge.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::Header;
use crate::ROTOR_COUNT;

/// What is wrong with one tilt drive, if anything.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::DriveFault::v8")]
pub enum DriveFault {
    /// Answering and enabled.
    #[default]
    None,
    /// Not yet through start-up (GTYP/VER, limits, enable).
    NotReady,
    /// No answer within the reply timeout.
    Timeout,
    /// An answer that is not in the protocol.
    Garbage,
    /// The drive reported `Overtemperature – drive disabled` or OST bit 7.
    Overtemperature,
    /// OST bit 5: the position deviation exceeded the drive's limit.
    DeviationError,
    /// The serial port failed or vanished.
    PortLost,
    /// The drive answered a command with an error string.
    CommandRejected,
    /// The drive has reset since it was homed (a brown-out: its position counter restarted at
    /// 0 wherever the shaft stood, its target or answer mode are back at their power-on
    /// values), so its counts no longer say where the shaft is. The tilt-driver no longer
    /// commands it and keeps this fault, across its own restarts too, until the drive is
    /// re-homed explicitly (`tilt-driver --rehome <drive>`).
    NeedsHoming,
}

/// The tilt drives' measured state, published by the tilt-driver.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::TiltState::v8")]
pub struct TiltState {
    pub header: Header,
    /// Output-shaft angle of each tilt from its cable-neutral home, rad.
    pub tilt_rad: [f64; ROTOR_COUNT],
    /// When each reading was taken, on the stack clock, ns.
    pub read_stamp_ns: [u64; ROTOR_COUNT],
    pub fault: [DriveFault; ROTOR_COUNT],
    /// Commands per second per drive that the serial budget allows.
    pub budget_command_rate_hz: f64,
    /// Commands per second per drive actually sent, over the last second.
    pub achieved_command_rate_hz: f64,
    /// Commands refused before any byte was sent (out of travel or limits, non-finite).
    pub refused_commands: u64,
}

/// The ESC bridge's view of the flight-controller link.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::EscStatus::v8")]
pub struct EscStatus {
    pub header: Header,
    /// 1 once the flight controller reports armed.
    pub armed: u32,
    /// 1 while the flight controller's heartbeats arrive within `heartbeat_timeout_s` and its
    /// frames within `fc_silence_timeout_s` (esc-bridge.toml).
    pub link_alive: u32,
    /// The bridge's failsafe: 0 none (following, or disarmed); 1 the actuator commands are
    /// stale and the last one is held unchanged; 2 stale beyond the hold, so no setpoints go
    /// to the flight controller and its own offboard-loss failsafe flies. Never a ramp or a
    /// cut (ARCHITECTURE.md, "The ESC bridge's failsafe").
    pub failsafe: u32,
    pub reserved: u32,
    /// Normalised ESC outputs last sent, 0..1, rotor order 1..6.
    pub output: [f64; ROTOR_COUNT],
    /// Frames that failed to parse, or came from a foreign system, and were dropped.
    pub dropped_frames: u64,
    /// Time since the last heartbeat, ms.
    pub heartbeat_age_ms: u64,
    /// Rotor speeds measured by the ESCs' telemetry, rad/s, rotor order 1..6; valid when
    /// `rotor_speed_stamp_ns` is not 0.
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    /// When the ESCs measured them, on the stack clock, ns; 0: no telemetry.
    pub rotor_speed_stamp_ns: u64,
}
