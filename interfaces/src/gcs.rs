//! The ground link (`services/gcs-bridge`): what a ground station asks of the commander, and
//! what the commander answers.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{FlightPhase, Header};

/// A full pose setpoint from the ground station: SET_POSITION_TARGET_LOCAL_NED and
/// SET_ATTITUDE_TARGET paired by the bridge. The commander checks it (finite, a unit
/// quaternion, inside its geofence) and flies it only in `FlightPhase::Offboard`, through its
/// rate limiter.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::OffboardSetpoint::v8")]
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

/// What an operator asks the commander to do: the ground station through the gcs-bridge, or the
/// command line (`voliro arm`, ...). Both take the commander's one path for operator commands.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::GcsCommandKind::v8")]
pub enum GcsCommandKind {
    /// Nothing (never sent).
    #[default]
    None,
    /// Arm and start the mission: only on the ground, once every pre-arm check passes.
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
    /// Arm if disarmed (the pre-arm checks apply) and climb to `altitude_m` above where the
    /// vehicle armed, then hold there.
    Takeoff,
    /// The emergency stop: the rotors stop. On the ground it is a disarm; in the air only with
    /// `force` = 1, and then the vehicle falls.
    Kill,
    /// Return to launch: fly at the present height to above where the vehicle armed, then
    /// land there. Only in the air.
    ReturnToLaunch,
}

/// A command from the ground station (COMMAND_LONG), forwarded by the gcs-bridge.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::GcsCommand::v8")]
pub struct GcsCommand {
    pub header: Header,
    /// Increasing per bridge instance; the commander answers it in `CommanderStatus`.
    pub command_id: u64,
    pub kind: GcsCommandKind,
    /// The MAVLink system id that sent it (0: the command line).
    pub source_system_id: u32,
    /// `Takeoff`: the height to climb to above where the vehicle armed, m.
    pub altitude_m: f64,
    /// `Kill`: 1 to stop the rotors in the air too.
    pub force: u32,
    pub reserved: u32,
}

/// The commander's answer to a [`GcsCommand`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::GcsCommandResult::v8")]
pub enum GcsCommandResult {
    /// No command answered yet.
    #[default]
    None,
    /// Done: the phase changed (or already was what was asked).
    Accepted,
    /// Not now: e.g. a disarm in the air, offboard without a fresh setpoint.
    Denied,
}

/// The commander's view for operators, published at 10 Hz and whenever it answers a command.
/// Read by the gcs-bridge (COMMAND_ACK, STATUSTEXT, SYS_STATUS), the command line and tests.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::CommanderStatus::v8")]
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
    /// Why the last command was answered as it was: the failing pre-arm check of a refused
    /// arm, the phase that forbids a command, or what was done. UTF-8, NUL-padded.
    pub command_reason: [u8; 96],
    /// 1 while every pre-arm check passes (an arm would be accepted).
    pub prearm_ok: u32,
    /// 1 while armed, 1 while in the air.
    pub armed: u32,
    pub in_air: u32,
    pub phase: FlightPhase,
    /// The first pre-arm check that fails, while one does. UTF-8, NUL-padded.
    pub prearm_failure: [u8; 96],
    /// Home in W (NED), m: where the vehicle armed (a return to launch lands there); before
    /// the first arm, where it would arm (the estimate, while usable on the ground).
    pub home_position_m: [f64; 3],
    /// 1 once `home_position_m` is known.
    pub home_set: u32,
    pub reserved: u32,
}

impl Default for CommanderStatus {
    fn default() -> Self {
        Self {
            header: Header::default(),
            command_id: 0,
            command_result: GcsCommandResult::default(),
            command_instance_id: 0,
            offboard_accepted: 0,
            offboard_refused_malformed: 0,
            offboard_refused_outside_fence: 0,
            command_reason: [0; 96],
            prearm_ok: 0,
            armed: 0,
            in_air: 0,
            phase: FlightPhase::default(),
            prearm_failure: [0; 96],
            home_position_m: [0.0; 3],
            home_set: 0,
            reserved: 0,
        }
    }
}
