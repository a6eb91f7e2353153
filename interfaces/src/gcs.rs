//! The ground link (`services/gcs-bridge`): what a ground station asks of the commander, and
//! what the commander answers.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::Header;

/// A full pose setpoint from the ground station: SET_POSITION_TARGET_LOCAL_NED and
/// SET_ATTITUDE_TARGET paired by the bridge. The commander checks it (finite, a unit
/// quaternion, inside its geofence) and flies it only in `FlightPhase::Offboard`, through its
/// rate limiter.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::OffboardSetpoint::v4")]
pub struct OffboardSetpoint {
    pub header: Header,
    /// The ground station's `time_boot_ms` of the position half, ms.
    pub source_time_boot_ms: u32,
    /// The MAVLink system id that sent it.
    pub source_system_id: u32,
    /// Position of the centre of gravity in W (NED), m.
    pub position_m: [f64; 3],
    /// `q_wb`, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
}

/// What the ground station asks the commander to do.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::GcsCommandKind::v4")]
pub enum GcsCommandKind {
    /// Nothing (never sent).
    #[default]
    None,
    /// Arm and start the mission (on the ground, with a usable estimate).
    Arm,
    /// Disarm: only on the ground; in the air it is refused (it would drop the vehicle).
    Disarm,
    /// Hold the present setpoint at rest.
    Hold,
    /// Land where the vehicle is.
    Land,
    /// Enter offboard: fly the ground station's setpoints (needs a fresh one).
    OffboardStart,
    /// Leave offboard: hold.
    OffboardStop,
}

/// A command from the ground station (COMMAND_LONG), forwarded by the gcs-bridge.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::GcsCommand::v4")]
pub struct GcsCommand {
    pub header: Header,
    /// Increasing per bridge instance; the commander answers it in `CommanderStatus`.
    pub command_id: u64,
    pub kind: GcsCommandKind,
    /// The MAVLink system id that sent it.
    pub source_system_id: u32,
}

/// The commander's answer to a [`GcsCommand`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::GcsCommandResult::v4")]
pub enum GcsCommandResult {
    /// No command answered yet.
    #[default]
    None,
    /// Done: the phase changed (or already was what was asked).
    Accepted,
    /// Not now: e.g. a disarm in the air, offboard without a fresh setpoint.
    Denied,
}

/// The commander's view of the ground link, published at 10 Hz and whenever it answers a
/// command. Read by the gcs-bridge (COMMAND_ACK, STATUSTEXT) and by tests.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::CommanderStatus::v4")]
pub struct CommanderStatus {
    pub header: Header,
    /// The last command answered, and how.
    pub command_id: u64,
    pub command_result: GcsCommandResult,
    /// The instance of the bridge whose command it was (`header.instance_id` of the command).
    pub command_instance_id: u32,
    /// Offboard setpoints taken as the new target.
    pub offboard_accepted: u64,
    /// Offboard setpoints refused: a non-finite value or an attitude that is no unit
    /// quaternion.
    pub offboard_refused_malformed: u64,
    /// Offboard setpoints refused: outside the geofence box.
    pub offboard_refused_outside_fence: u64,
}
