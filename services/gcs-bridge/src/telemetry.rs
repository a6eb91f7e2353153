//! Telemetry to the ground station: what the bus says, as MAVLink, at the configured rates.
//!
//! - HEARTBEAT: MAV_TYPE_HEXAROTOR, MAV_AUTOPILOT_PX4; `custom_mode` the commander's phase as
//!   PX4's mode ([`crate::px4_mode`]: disarmed AUTO.READY, mission AUTO.MISSION, hold
//!   AUTO.LOITER, land AUTO.LAND, take-off AUTO.TAKEOFF, offboard OFFBOARD, return AUTO.RTL);
//!   `base_mode` CUSTOM_MODE, STABILIZE and GUIDED enabled, AUTO in the AUTO modes, SAFETY_ARMED while
//!   armed; `system_status` STANDBY on the ground, ACTIVE armed, CRITICAL in a failsafe.
//! - EXTENDED_SYS_STATE with each heartbeat: the landed state from the phase (on the ground,
//!   taking off, in the air, landing).
//! - TIMESYNC and PING: answers to the ground station's requests.
//! - SYS_STATUS: one sensor bit per service (below): present once heard, enabled while it
//!   runs, healthy unless it reports Degraded or InputRefused or has fallen silent; `errors_comm` is what the
//!   bridge refused (saturating), `drop_rate_comm` the share of datagrams the flood guard
//!   dropped in the last report period, in 0.01 %. Three bits are the vehicle's, not a
//!   service's: PREARM_CHECK, healthy exactly while the commander's pre-arm checks pass (an arm
//!   would be accepted; MAVSDK's `health().is_armable`), and VISION_POSITION, healthy while the
//!   estimate is Tracking (mocap fused, no IMU stand-in; MAVSDK's `is_local_position_ok`), and
//!   GEOFENCE, healthy unless the vehicle is in the air beside the geofence box or above its
//!   ceiling (the commander's box, as the parameters say; its floor binds setpoints, and the
//!   vehicle passes below it at every take-off and landing). Each is present and enabled once its source has been heard.
//! - ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY (LOCAL_NED / BODY_FRD, velocity in the
//!   body frame, the position and attitude variances on the pose covariance's diagonal): the
//!   estimator's state.
//! - ACTUATOR_OUTPUT_STATUS: `actuator[0..6]` the six rotor speeds, rad/s, `actuator[6..12]` the
//!   six tilts, rad, both measured (`actuators/state`), in the paper's rotor order;
//!   `active` has bits 0..11 set.
//! - NAMED_VALUE_INT: the bridge's and the commander's refusal counters (`counters_hz`).
//! - STATUSTEXT: phase changes, failsafes, services turning degraded or silent, refusals.

use mavlink::dialects::common::*;
use mavlink::types::CharArray;
use mavlink::{MavHeader, SigningData};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use voliro_runtime::prelude::interfaces::{
    ActuatorState, FailsafeCause, FlightPhase, PoseSetpoint, StateEstimate,
};

use crate::px4_mode;

/// The services SYS_STATUS reports, each on the sensor bit closest to its job.
pub const SERVICE_BITS: [(&str, MavSysStatusSensor); 7] = [
    ("estimator", MavSysStatusSensor::MAV_SYS_STATUS_AHRS),
    (
        "position-control",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL,
    ),
    (
        "attitude-control",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION,
    ),
    (
        "allocator",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS,
    ),
    (
        "commander",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL,
    ),
    (
        "tilt-driver",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION,
    ),
    (
        "esc-bridge",
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO,
    ),
];

/// One service as SYS_STATUS sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServiceHealth {
    pub present: bool,
    pub running: bool,
    pub healthy: bool,
}

/// The vehicle's own SYS_STATUS bits, from the commander's status and the estimate (None:
/// not heard yet).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VehicleChecks {
    /// Every pre-arm check passes.
    pub prearm_ok: Option<bool>,
    /// The estimate is Tracking.
    pub position_tracking: Option<bool>,
    /// No breach of the geofence box is seen: false only while the vehicle is in the air beside
    /// the box or above its ceiling (its floor binds setpoints, not the vehicle).
    pub inside_fence: Option<bool>,
}

/// Encodes frames in one sequence, signed when a key is configured.
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signing: Option<SigningData>,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8, signing: Option<SigningData>) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            signing,
        }
    }

    pub fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        self.encode_any(message)
    }

    /// Any message type, in the same sequence and signing (a COMMAND_ACK outside the dialect:
    /// [`crate::unknown_command`]).
    pub fn encode_any<M: mavlink::Message>(&mut self, message: &M) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut bytes = Vec::with_capacity(64);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg_signed(&mut bytes, header, message, self.signing.as_ref());
        bytes
    }
}

/// A message stream at a fixed rate.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    period_ns: Option<u64>,
    next_ns: u64,
}

impl Schedule {
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (rate_hz > 0.0).then(|| (1e9 / rate_hz).round() as u64),
            next_ns: 0,
        }
    }

    /// Whether it is due at `now_ns`; if so, the next one is one period on (a late one is
    /// not made up for).
    pub fn due(&mut self, now_ns: u64) -> bool {
        let Some(period_ns) = self.period_ns else {
            return false;
        };
        // The clock stepped back (the stack clock learnt from the IMU after the wall clock
        // stood in for it): start again from now.
        if now_ns.saturating_add(period_ns) < self.next_ns {
            self.next_ns = now_ns;
        }
        if now_ns < self.next_ns {
            return false;
        }
        self.next_ns = if now_ns - self.next_ns > period_ns {
            now_ns + period_ns
        } else {
            self.next_ns + period_ns
        };
        true
    }
}

/// MAVLink's `time_boot_ms` from the stack clock.
pub fn time_boot_ms(stamp_ns: u64) -> u32 {
    (stamp_ns / 1_000_000) as u32
}

fn attitude(e: &StateEstimate) -> UnitQuaternion<f64> {
    let q = e.attitude_q_wxyz;
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

pub fn heartbeat(setpoint: Option<&PoseSetpoint>) -> MavMessage {
    let armed = setpoint.is_some_and(|s| s.armed != 0);
    let failsafe = setpoint.is_some_and(|s| {
        !matches!(
            s.failsafe,
            FailsafeCause::None | FailsafeCause::Commanded | FailsafeCause::MissionFinished
        )
    });
    let phase = setpoint.map_or(FlightPhase::Disarmed, |s| s.phase);
    let (main_mode, sub_mode) = px4_mode::of_phase(phase);
    // As PX4 sets them: every mode here stabilises and holds position; AUTO flies on its own,
    // OFFBOARD on the ground station's setpoints.
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    if main_mode == px4_mode::main::AUTO {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
    }
    let system_status = match (setpoint, armed, failsafe) {
        (None, _, _) => MavState::MAV_STATE_BOOT,
        (_, _, true) => MavState::MAV_STATE_CRITICAL,
        (_, true, _) => MavState::MAV_STATE_ACTIVE,
        _ => MavState::MAV_STATE_STANDBY,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: px4_mode::custom_mode(main_mode, sub_mode),
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode,
        system_status,
        mavlink_version: 3,
    })
}

/// EXTENDED_SYS_STATE: the landed state from the commander's phase (MAVSDK's `landed_state()`
/// and `in_air()`), sent with every heartbeat.
pub fn extended_sys_state(setpoint: Option<&PoseSetpoint>) -> MavMessage {
    let landed_state = match setpoint {
        None => MavLandedState::MAV_LANDED_STATE_UNDEFINED,
        Some(s) => match s.phase {
            FlightPhase::Disarmed => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            FlightPhase::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            FlightPhase::Land => MavLandedState::MAV_LANDED_STATE_LANDING,
            FlightPhase::Mission
            | FlightPhase::Hold
            | FlightPhase::Offboard
            | FlightPhase::Return => {
                if s.in_air != 0 {
                    MavLandedState::MAV_LANDED_STATE_IN_AIR
                } else {
                    MavLandedState::MAV_LANDED_STATE_ON_GROUND
                }
            }
        },
    };
    MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
        vtol_state: MavVtolState::MAV_VTOL_STATE_MC,
        landed_state,
    })
}

/// The answer to a ground station's TIMESYNC request: its `ts1` back, our clock in `tc1`, ns.
pub fn timesync_reply(ts1: i64, now_ns: u64, system_id: u8, component_id: u8) -> MavMessage {
    MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: i64::try_from(now_ns).unwrap_or(i64::MAX),
        ts1,
        target_system: system_id,
        target_component: component_id,
    })
}

/// The answer to a ground station's PING: the same `seq` and time, addressed to it. (PING is
/// deprecated in favour of TIMESYNC, but ground stations still send it.)
#[allow(deprecated)]
pub fn ping_reply(seq: u32, time_usec: u64, system_id: u8, component_id: u8) -> MavMessage {
    MavMessage::PING(PING_DATA {
        time_usec,
        seq,
        target_system: system_id,
        target_component: component_id,
    })
}

pub fn sys_status(
    services: &[ServiceHealth; SERVICE_BITS.len()],
    vehicle: &VehicleChecks,
    refused: u64,
    drop_rate_centi_percent: u16,
) -> MavMessage {
    let mut present = MavSysStatusSensor::empty();
    let mut enabled = MavSysStatusSensor::empty();
    let mut health = MavSysStatusSensor::empty();
    let vehicle_bits = [
        (
            MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK,
            vehicle.prearm_ok,
        ),
        (
            MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_VISION_POSITION,
            vehicle.position_tracking,
        ),
        (
            MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE,
            vehicle.inside_fence,
        ),
    ];
    let service_bits = SERVICE_BITS.iter().zip(services).map(|((_, bit), s)| {
        let seen = s.present.then_some(s.healthy);
        (*bit, seen, s.running)
    });
    let all = service_bits.chain(vehicle_bits.map(|(bit, seen)| (bit, seen, seen.is_some())));
    for (bit, seen, running) in all {
        if let Some(healthy) = seen {
            present |= bit;
            if healthy {
                health |= bit;
            }
        }
        if running {
            enabled |= bit;
        }
    }
    MavMessage::SYS_STATUS(SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: enabled,
        onboard_control_sensors_health: health,
        load: 0,
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        drop_rate_comm: drop_rate_centi_percent,
        errors_comm: refused.min(u64::from(u16::MAX)) as u16,
        ..Default::default()
    })
}

pub fn attitude_quaternion(e: &StateEstimate) -> MavMessage {
    let q = e.attitude_q_wxyz;
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: time_boot_ms(e.header.cycle_stamp_ns),
        q1: q[0] as f32,
        q2: q[1] as f32,
        q3: q[2] as f32,
        q4: q[3] as f32,
        rollspeed: e.body_rate_rad_s[0] as f32,
        pitchspeed: e.body_rate_rad_s[1] as f32,
        yawspeed: e.body_rate_rad_s[2] as f32,
        ..Default::default()
    })
}

pub fn local_position_ned(e: &StateEstimate) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: time_boot_ms(e.header.cycle_stamp_ns),
        x: e.position_m[0] as f32,
        y: e.position_m[1] as f32,
        z: e.position_m[2] as f32,
        vx: e.velocity_m_s[0] as f32,
        vy: e.velocity_m_s[1] as f32,
        vz: e.velocity_m_s[2] as f32,
    })
}

/// Indices of the diagonal of a row-major upper triangle of a 6×6 matrix (21 entries).
const UPPER_TRIANGLE_DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

pub fn odometry(e: &StateEstimate) -> MavMessage {
    let q = attitude(e);
    let v_body = q.inverse_transform_vector(&Vector3::from(e.velocity_m_s));
    let mut pose_covariance = [0.0f32; 21];
    // δp (world, m²) then δθ (body, rad²): the estimator's diagonal.
    let variances = [
        e.covariance_diagonal[0],
        e.covariance_diagonal[1],
        e.covariance_diagonal[2],
        e.covariance_diagonal[6],
        e.covariance_diagonal[7],
        e.covariance_diagonal[8],
    ];
    for (i, v) in UPPER_TRIANGLE_DIAGONAL.iter().zip(variances) {
        pose_covariance[*i] = v as f32;
    }
    // The estimator's velocity covariance is in the world frame, not the body frame this
    // message asks for: unknown, as MAVLink spells it.
    let mut velocity_covariance = [0.0f32; 21];
    velocity_covariance[0] = f32::NAN;
    let w = e.attitude_q_wxyz;
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: e.header.cycle_stamp_ns / 1000,
        x: e.position_m[0] as f32,
        y: e.position_m[1] as f32,
        z: e.position_m[2] as f32,
        q: [w[0] as f32, w[1] as f32, w[2] as f32, w[3] as f32],
        vx: v_body.x as f32,
        vy: v_body.y as f32,
        vz: v_body.z as f32,
        rollspeed: e.body_rate_rad_s[0] as f32,
        pitchspeed: e.body_rate_rad_s[1] as f32,
        yawspeed: e.body_rate_rad_s[2] as f32,
        pose_covariance,
        velocity_covariance,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VIO,
        ..Default::default()
    })
}

pub fn actuator_output_status(a: &ActuatorState) -> MavMessage {
    let mut actuator = [0.0f32; 32];
    for (i, w) in a.rotor_speed_rad_s.iter().enumerate() {
        actuator[i] = *w as f32;
    }
    for (i, t) in a.tilt_rad.iter().enumerate() {
        actuator[6 + i] = *t as f32;
    }
    MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
        time_usec: a.measured_stamp_ns / 1000,
        active: 0x0fff,
        actuator,
    })
}

pub fn named_value(stamp_ns: u64, name: &str, value: u64) -> MavMessage {
    MavMessage::NAMED_VALUE_INT(NAMED_VALUE_INT_DATA {
        time_boot_ms: time_boot_ms(stamp_ns),
        value: value.min(i32::MAX as u64) as i32,
        name: CharArray::from(fixed::<10>(name)),
    })
}

/// Bytes of text one STATUSTEXT carries.
const STATUSTEXT_BYTES: usize = 50;

/// `text` as STATUSTEXTs. One that fits goes as one message with `id` 0 (MAVLink: the only
/// chunk). A longer one is cut at character boundaries into chunks that share a nonzero `id`,
/// numbered by `chunk_seq` from 0; MAVLink takes a chunk holding a NUL as the last, so a text
/// that fills its last chunk exactly gets an empty one after it. Ground stations that know
/// chunks (QGroundControl, MAVSDK) show the whole text; others show each chunk.
pub fn status_text(severity: MavSeverity, text: &str) -> Vec<MavMessage> {
    static NEXT_ID: std::sync::atomic::AtomicU16 = std::sync::atomic::AtomicU16::new(1);
    let message = |chunk: &str, id: u16, chunk_seq: u8| {
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity,
            text: CharArray::from(fixed::<STATUSTEXT_BYTES>(chunk)),
            id,
            chunk_seq,
        })
    };
    if text.len() <= STATUSTEXT_BYTES {
        return vec![message(text, 0, 0)];
    }
    let mut chunks = Vec::new();
    let mut rest = text;
    while !rest.is_empty() {
        let mut end = rest.len().min(STATUSTEXT_BYTES);
        while !rest.is_char_boundary(end) {
            end -= 1;
        }
        chunks.push(&rest[..end]);
        rest = &rest[end..];
    }
    if chunks.last().is_some_and(|c| c.len() == STATUSTEXT_BYTES) {
        chunks.push("");
    }
    // chunk_seq is a u8: beyond 256 chunks (12 kB) the text is cut, and it never gets that long.
    chunks.truncate(usize::from(u8::MAX) + 1);
    let id = loop {
        let id = NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if id != 0 {
            break id;
        }
    };
    chunks
        .iter()
        .enumerate()
        .map(|(seq, chunk)| message(chunk, id, seq as u8))
        .collect()
}

pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        // MAVLink: the percentage while IN_PROGRESS, UINT8_MAX when unknown.
        progress: if result == MavResult::MAV_RESULT_IN_PROGRESS {
            u8::MAX
        } else {
            0
        },
        target_system,
        target_component,
        ..Default::default()
    })
}

/// `text`'s first N bytes, NUL-padded (MAVLink's char arrays; a text of exactly N has no NUL).
fn fixed<const N: usize>(text: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = text.len().min(N);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The chunks of `messages` as MAVLink's reassembly reads them: (id, seq, text).
    fn chunks(messages: &[MavMessage]) -> Vec<(u16, u8, String)> {
        messages
            .iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(d) => {
                    let bytes: [u8; STATUSTEXT_BYTES] = d.text.into();
                    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                    (
                        d.id,
                        d.chunk_seq,
                        String::from_utf8(bytes[..end].to_vec()).unwrap(),
                    )
                }
                other => panic!("not a STATUSTEXT: {other:?}"),
            })
            .collect()
    }

    #[test]
    fn a_long_status_text_goes_in_chunks_that_reassemble_to_it() {
        let short = chunks(&status_text(
            MavSeverity::MAV_SEVERITY_INFO,
            "hold: mocap lost",
        ));
        assert_eq!(short, vec![(0, 0, "hold: mocap lost".to_string())]);

        let long = "inject: SYSTEM_MOTOR instance 7: no rotor-7; the vehicle's are rotor-1..6 (°)";
        let parts = chunks(&status_text(MavSeverity::MAV_SEVERITY_INFO, long));
        assert_eq!(parts.len(), 2, "{parts:?}");
        assert!(parts.iter().all(|(id, _, _)| *id != 0 && *id == parts[0].0));
        assert_eq!(
            parts.iter().map(|(_, seq, _)| *seq).collect::<Vec<_>>(),
            [0, 1]
        );
        let joined: String = parts.iter().map(|(_, _, t)| t.as_str()).collect();
        assert_eq!(joined, long);
        // The last chunk holds a NUL: it is known to be the last.
        assert!(parts.last().unwrap().2.len() < STATUSTEXT_BYTES);

        // A text that fills its chunks exactly ends with an empty one; a character that
        // would straddle a chunk boundary starts the next chunk instead.
        let exact = "x".repeat(2 * STATUSTEXT_BYTES);
        let parts = chunks(&status_text(MavSeverity::MAV_SEVERITY_INFO, &exact));
        assert_eq!(parts.len(), 3, "{parts:?}");
        assert_eq!(parts[2].2, "");
        let straddling = format!("{}°{}", "x".repeat(STATUSTEXT_BYTES - 1), "y".repeat(10));
        let parts = chunks(&status_text(MavSeverity::MAV_SEVERITY_INFO, &straddling));
        assert_eq!(parts[0].2.len(), STATUSTEXT_BYTES - 1);
        assert!(parts[1].2.starts_with('°'));
        assert_eq!(
            parts.iter().map(|(_, _, t)| t.as_str()).collect::<String>(),
            straddling
        );
        // Each long text has an id of its own.
        let again = chunks(&status_text(MavSeverity::MAV_SEVERITY_INFO, long));
        assert_ne!(
            again[0].0,
            chunks(&status_text(MavSeverity::MAV_SEVERITY_INFO, long))[0].0
        );
    }

    #[test]
    fn a_schedule_keeps_its_rate_and_does_not_make_up_for_a_late_call() {
        let mut s = Schedule::new(50.0);
        let due: usize = (0..1000u64).filter(|t| s.due(t * 1_000_000)).count();
        assert_eq!(due, 50);
        let mut off = Schedule::new(0.0);
        assert!(!(0..1000u64).any(|t| off.due(t * 1_000_000)));
        let mut late = Schedule::new(10.0);
        assert!(late.due(0));
        assert!(late.due(5_000_000_000));
        assert!(!late.due(5_050_000_000));
        assert!(late.due(5_100_000_000));
        // A clock that steps back starts the schedule again.
        assert!(late.due(1_000_000));
        assert!(!late.due(2_000_000));
    }

    #[test]
    fn odometry_velocity_is_in_the_body_frame() {
        // Yawed 90° right: north in the world is left (−y) in the body.
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let e = StateEstimate {
            attitude_q_wxyz: [q.w, q.i, q.j, q.k],
            velocity_m_s: [1.0, 0.0, 0.0],
            ..Default::default()
        };
        let MavMessage::ODOMETRY(o) = odometry(&e) else {
            panic!()
        };
        assert!(o.vx.abs() < 1e-6 && (o.vy + 1.0).abs() < 1e-6 && o.vz.abs() < 1e-6);
    }
}
