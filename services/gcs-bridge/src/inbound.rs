//! Frames from the ground station and the mocap relay: checked, counted, and turned into
//! what the bus carries.
//!
//! Every frame passes, in order: the decoder (CRC, known id, flags; `voliro-mavlink-frame`),
//! the signature (with a key: unsigned, badly signed and replayed frames are refused), the
//! system id (only configured ground stations and relays), the target (ours or broadcast),
//! then the message's own checks (finite, a unit quaternion, a frame we know). What fails is
//! counted by reason in [`InboundCounters`], never acted on.

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavCmd, MavFrame, MavMessage, PositionTargetTypemask,
};
use mavlink::SigningConfig;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use voliro_mavlink_frame::{DecodeCounters, Frame, FrameDecoder, RawFrame, Signature};
use voliro_runtime::prelude::interfaces::GcsCommandKind;

use crate::frames::{enu_to_ned, NedPose};
use crate::missions::MissionRequest;

/// Refusals by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InboundCounters {
    /// Datagrams that held no valid frame at all.
    pub garbage_datagrams: u64,
    /// With a key: frames without a signature.
    pub unsigned: u64,
    /// With a key: frames whose signature is wrong or a replay.
    pub bad_signature: u64,
    /// Frames of a system that is neither a configured ground station nor a relay.
    pub foreign_system: u64,
    /// Setpoints, commands or mocap addressed to another system.
    pub other_target: u64,
    /// A setpoint or mocap pose with a non-finite value or an attitude that is no unit
    /// quaternion.
    pub malformed: u64,
    /// A setpoint in a frame or with a type mask the bridge does not take.
    pub unsupported_setpoint: u64,
    /// A setpoint half that found no partner within the pairing window.
    pub unpaired: u64,
    /// Commands whose id the dialect does not define: answered UNSUPPORTED by hand (their
    /// frames are also in the decoder's `parse_errors`).
    pub unknown_commands: u64,
    /// Mocap poses refused (relay off, unknown frame).
    pub mocap_refused: u64,
    /// Datagrams the receive thread dropped because the queue was full (set by the binary).
    pub flood_dropped: u64,
    /// Datagrams longer than the bridge takes (`MAX_DATAGRAM_BYTES`), dropped unread by the
    /// receive thread (set by the binary): they would make one datagram's work unbounded.
    pub oversized: u64,
    /// Datagrams the kernel dropped because the socket's receive buffer was full (the receive
    /// thread at its budget; set by the binary from /proc/net/udp).
    pub socket_drops: u64,
    /// Pose setpoints paired and passed on.
    pub setpoints: u64,
    /// Commands passed on or answered.
    pub commands: u64,
    /// Mocap poses passed on.
    pub mocap_poses: u64,
}

impl InboundCounters {
    /// Datagrams dropped before they were read: the flood guard's work.
    pub fn link_dropped(&self) -> u64 {
        self.flood_dropped + self.oversized + self.socket_drops
    }

    /// Everything refused, whatever the reason.
    pub fn refused(&self, decode: &DecodeCounters) -> u64 {
        decode.malformed()
            + self.unsigned
            + self.bad_signature
            + self.foreign_system
            + self.other_target
            + self.malformed
            + self.unsupported_setpoint
            + self.unpaired
            + self.mocap_refused
            + self.flood_dropped
            + self.oversized
            + self.socket_drops
    }
}

/// A full pose setpoint, paired from its two halves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseTarget {
    pub system_id: u8,
    pub time_boot_ms: u32,
    pub position_m: [f64; 3],
    /// Unit, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
}

/// A COMMAND_LONG, with what it maps to (None: not implemented, answered UNSUPPORTED).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRequest {
    pub command: MavCmd,
    /// None: not the commander's (INJECT_FAILURE, see [`crate::inject`]) or not implemented.
    pub kind: Option<GcsCommandKind>,
    /// param1..7, as sent.
    pub params: [f32; 7],
    pub system_id: u8,
    pub component_id: u8,
    /// COMMAND_LONG's `confirmation`: 0 for a first transmission, more for a resend
    /// ([`crate::retries`]); COMMAND_INT has none (0).
    pub confirmation: u8,
}

/// What the inbound side produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    Setpoint(PoseTarget),
    Command(CommandRequest),
    /// A COMMAND_LONG or COMMAND_INT of an id our dialect does not define: answered
    /// UNSUPPORTED ([`crate::unknown_command`]).
    UnknownCommand {
        command: u16,
        system_id: u8,
        component_id: u8,
    },
    /// A mission-protocol request ([`crate::missions`]).
    Mission {
        request: crate::missions::MissionRequest,
        system_id: u8,
        component_id: u8,
    },
    /// A parameter request ([`crate::params`]).
    Param {
        request: ParamRequest,
        system_id: u8,
        component_id: u8,
    },
    /// A ground station's TIMESYNC request (`tc1` 0): answered with our clock in `tc1`.
    Timesync {
        ts1: i64,
        system_id: u8,
        component_id: u8,
    },
    /// A ground station's PING request (target 0): answered with the same `seq` and time.
    Ping {
        seq: u32,
        time_usec: u64,
        system_id: u8,
        component_id: u8,
    },
    /// A mocap pose of the marker frame, NED/FRD, and its capture stamp on the stack clock.
    Mocap {
        pose: NedPose,
        capture_stamp_ns: u64,
    },
}

/// A parameter request: PARAM_REQUEST_LIST, PARAM_REQUEST_READ (by name, or by index when the
/// index is not -1), PARAM_SET.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamRequest {
    List,
    Read {
        name: [u8; 16],
        index: i16,
    },
    Set {
        name: [u8; 16],
        value: f32,
        param_type: mavlink::dialects::common::MavParamType,
    },
}

impl ParamRequest {
    /// A request's name, up to its first NUL (16 characters fill the field without one).
    pub fn name_of(bytes: &[u8; 16]) -> String {
        let end = bytes.iter().position(|&b| b == 0).unwrap_or(16);
        String::from_utf8_lossy(&bytes[..end]).into_owned()
    }
}

/// What the inbound side needs of the config.
#[derive(Debug, Clone)]
pub struct InboundSettings {
    pub own_system_id: u8,
    pub ground_station_system_ids: Vec<u8>,
    pub mocap_system_ids: Vec<u8>,
    pub mocap_relay: bool,
    pub mocap_latency_ns: u64,
    pub pairing_window_ms: u32,
    /// A key is configured: only validly signed frames count.
    pub signing: bool,
}

#[derive(Debug, Clone, Copy)]
struct Half<T> {
    system_id: u8,
    time_boot_ms: u32,
    value: T,
    arrival_ns: u64,
}

/// The inbound side's state: the decoder (with the signing state) and the unpaired halves.
pub struct InboundSide {
    settings: InboundSettings,
    decoder: FrameDecoder,
    counters: InboundCounters,
    position: Option<Half<[f64; 3]>>,
    attitude: Option<Half<[f64; 4]>>,
}

/// The slack a half waits for its partner beyond the pairing window, ns: two datagrams sent
/// back to back may be scheduled apart on a loaded ground station.
const PAIRING_SLACK_NS: u64 = 50_000_000;

/// How far from 1 the norm of a received quaternion may be: MAVLink carries float32, and a
/// client's own arithmetic adds a little. It is renormalised after.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl InboundSide {
    pub fn new(settings: InboundSettings, signing: Option<SigningConfig>) -> Self {
        let decoder = match signing {
            Some(s) => FrameDecoder::with_signing(s),
            None => FrameDecoder::new(),
        };
        Self {
            settings,
            decoder,
            counters: InboundCounters::default(),
            position: None,
            attitude: None,
        }
    }

    pub fn counters(&self) -> InboundCounters {
        self.counters
    }

    pub fn decode_counters(&self) -> DecodeCounters {
        self.decoder.counters()
    }

    /// The kernel's drops on the socket so far.
    pub fn count_socket_drops(&mut self, drops: u64) {
        self.counters.socket_drops = drops;
    }

    /// The receive thread's drops so far: a full queue, and oversized datagrams.
    pub fn count_link_drops(&mut self, queue_full: u64, oversized: u64) {
        self.counters.flood_dropped = queue_full;
        self.counters.oversized = oversized;
    }

    /// Takes one datagram that arrived at `now_ns`.
    pub fn on_datagram(&mut self, now_ns: u64, datagram: &[u8], mut out: impl FnMut(Inbound)) {
        let (mut frames, mut unparsed) = (Vec::new(), Vec::new());
        self.decoder.push_datagram_with_unparsed(
            datagram,
            |f| frames.push(f),
            |r| unparsed.push(r),
        );
        if frames.is_empty() && unparsed.is_empty() && !datagram.is_empty() {
            self.counters.garbage_datagrams += 1;
        }
        for frame in frames {
            self.on_frame(now_ns, frame, &mut out);
        }
        for raw in unparsed {
            self.on_unparsed(&raw, &mut out);
        }
    }

    /// A frame the dialect could not parse: only a command is owed an answer, and only one
    /// that passes what every frame must (signature, a ground station, our target). It is
    /// counted once, as the decoder's parse error, whatever becomes of it.
    fn on_unparsed(&mut self, raw: &RawFrame, out: &mut impl FnMut(Inbound)) {
        let Some((command, target_system)) = crate::unknown_command::read(raw) else {
            return;
        };
        let signed_as_needed = !self.settings.signing || raw.signature == Signature::Valid;
        let from_ground_station = self
            .settings
            .ground_station_system_ids
            .contains(&raw.system_id);
        let for_us = target_system == self.settings.own_system_id || target_system == 0;
        if !(signed_as_needed && from_ground_station && for_us) {
            return;
        }
        self.counters.unknown_commands += 1;
        out(Inbound::UnknownCommand {
            command,
            system_id: raw.system_id,
            component_id: raw.component_id,
        });
    }

    /// The signature (with a key) and the sender (a ground station or a relay): what every
    /// frame must pass; what fails is counted.
    fn admitted(&mut self, signature: Signature, system_id: u8) -> bool {
        if self.settings.signing {
            match signature {
                Signature::Valid => {}
                Signature::Unsigned => {
                    self.counters.unsigned += 1;
                    return false;
                }
                Signature::Invalid | Signature::Unchecked => {
                    self.counters.bad_signature += 1;
                    return false;
                }
            }
        }
        let known = self.settings.ground_station_system_ids.contains(&system_id)
            || self.settings.mocap_system_ids.contains(&system_id);
        if !known {
            self.counters.foreign_system += 1;
        }
        known
    }

    /// Drops halves that waited too long for their partner.
    pub fn expire(&mut self, now_ns: u64) {
        let limit_ns = u64::from(self.settings.pairing_window_ms) * 1_000_000 + PAIRING_SLACK_NS;
        if self
            .position
            .is_some_and(|h| now_ns.saturating_sub(h.arrival_ns) > limit_ns)
        {
            self.position = None;
            self.counters.unpaired += 1;
        }
        if self
            .attitude
            .is_some_and(|h| now_ns.saturating_sub(h.arrival_ns) > limit_ns)
        {
            self.attitude = None;
            self.counters.unpaired += 1;
        }
    }

    fn on_frame(&mut self, now_ns: u64, frame: Frame, out: &mut impl FnMut(Inbound)) {
        if !self.admitted(frame.signature, frame.system_id) {
            return;
        }
        let from_ground_station = self
            .settings
            .ground_station_system_ids
            .contains(&frame.system_id);
        let from_relay = self.settings.mocap_system_ids.contains(&frame.system_id);
        let own = self.settings.own_system_id;
        let for_us = |target: u8| target == own || target == 0;
        let from = (frame.system_id, frame.component_id);
        match frame.message {
            // The ground station's own heartbeat and whatever else it sends that we do not
            // act on: taken, not counted as refused.
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(p) if from_ground_station => {
                if !for_us(p.target_system) {
                    self.counters.other_target += 1;
                    return;
                }
                let ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
                    | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
                if p.coordinate_frame != MavFrame::MAV_FRAME_LOCAL_NED
                    || p.type_mask.intersects(ignored)
                {
                    self.counters.unsupported_setpoint += 1;
                    return;
                }
                let position = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
                if !position.iter().all(|v| v.is_finite()) {
                    self.counters.malformed += 1;
                    return;
                }
                // With its yaw, a position is a setpoint by itself (MAVSDK's set_position_ned):
                // level, at that yaw. Without, it is the position half of a full pose.
                if !p
                    .type_mask
                    .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
                {
                    let Some(attitude_q_wxyz) = level_at_yaw(p.yaw) else {
                        self.counters.malformed += 1;
                        return;
                    };
                    self.counters.setpoints += 1;
                    out(Inbound::Setpoint(PoseTarget {
                        system_id: frame.system_id,
                        time_boot_ms: p.time_boot_ms,
                        position_m: position,
                        attitude_q_wxyz,
                    }));
                    return;
                }
                if self.position.take().is_some() {
                    self.counters.unpaired += 1;
                }
                self.position = Some(Half {
                    system_id: frame.system_id,
                    time_boot_ms: p.time_boot_ms,
                    value: position,
                    arrival_ns: now_ns,
                });
                self.pair(out);
            }
            MavMessage::SET_ATTITUDE_TARGET(a) if from_ground_station => {
                if !for_us(a.target_system) {
                    self.counters.other_target += 1;
                    return;
                }
                if a.type_mask
                    .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
                {
                    self.counters.unsupported_setpoint += 1;
                    return;
                }
                let Some(q) = unit_quaternion(&a.q) else {
                    self.counters.malformed += 1;
                    return;
                };
                if self.attitude.take().is_some() {
                    self.counters.unpaired += 1;
                }
                self.attitude = Some(Half {
                    system_id: frame.system_id,
                    time_boot_ms: a.time_boot_ms,
                    value: q,
                    arrival_ns: now_ns,
                });
                self.pair(out);
            }
            MavMessage::COMMAND_LONG(c) if from_ground_station => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(
                    c.target_system,
                    c.command,
                    params,
                    c.confirmation,
                    from,
                    out,
                );
            }
            // The same commands by COMMAND_INT (QGroundControl and MAVSDK send some so): x and
            // y are param5 and 6 as integers (degrees·1e7 in a global frame, which no command
            // here takes), z is param7.
            MavMessage::COMMAND_INT(c) if from_ground_station => {
                let params = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(c.target_system, c.command, params, 0, from, out);
            }
            MavMessage::MISSION_REQUEST_LIST(r) if from_ground_station => {
                let request = MissionRequest::List(r.mission_type);
                self.mission_or_param(r.target_system, Ok(request), from, out);
            }
            MavMessage::MISSION_COUNT(r) if from_ground_station => {
                let request = MissionRequest::Upload(r.mission_type);
                self.mission_or_param(r.target_system, Ok(request), from, out);
            }
            MavMessage::MISSION_CLEAR_ALL(r) if from_ground_station => {
                let request = MissionRequest::Clear(r.mission_type);
                self.mission_or_param(r.target_system, Ok(request), from, out);
            }
            MavMessage::PARAM_REQUEST_LIST(r) if from_ground_station => {
                self.mission_or_param(r.target_system, Err(ParamRequest::List), from, out);
            }
            MavMessage::PARAM_REQUEST_READ(r) if from_ground_station => {
                let request = ParamRequest::Read {
                    name: *r.param_id,
                    index: r.param_index,
                };
                self.mission_or_param(r.target_system, Err(request), from, out);
            }
            MavMessage::PARAM_SET(r) if from_ground_station => {
                let request = ParamRequest::Set {
                    name: *r.param_id,
                    value: r.param_value,
                    param_type: r.param_type,
                };
                self.mission_or_param(r.target_system, Err(request), from, out);
            }
            // Requests only: a TIMESYNC with tc1 set, or a PING addressed to someone, is an
            // answer (to another system's request) and needs none.
            MavMessage::TIMESYNC(t) if from_ground_station && t.tc1 == 0 => {
                out(Inbound::Timesync {
                    ts1: t.ts1,
                    system_id: from.0,
                    component_id: from.1,
                });
            }
            // PING is deprecated in favour of TIMESYNC, but ground stations still send it.
            #[allow(deprecated)]
            MavMessage::PING(p) if from_ground_station && p.target_system == 0 => {
                out(Inbound::Ping {
                    seq: p.seq,
                    time_usec: p.time_usec,
                    system_id: from.0,
                    component_id: from.1,
                });
            }
            MavMessage::ATT_POS_MOCAP(m) if from_relay => {
                let pose = mocap_pose(&[m.x, m.y, m.z], &m.q, false);
                self.mocap(now_ns, pose, out);
            }
            MavMessage::ODOMETRY(o) if from_relay => {
                let pose = match (o.frame_id, o.child_frame_id) {
                    (MavFrame::MAV_FRAME_LOCAL_NED, MavFrame::MAV_FRAME_BODY_FRD) => {
                        mocap_pose(&[o.x, o.y, o.z], &o.q, false)
                    }
                    (MavFrame::MAV_FRAME_LOCAL_ENU, MavFrame::MAV_FRAME_BODY_FRD) => {
                        mocap_pose(&[o.x, o.y, o.z], &o.q, true)
                    }
                    _ => Err(MocapRefusal::Frame),
                };
                self.mocap(now_ns, pose, out);
            }
            _ => {}
        }
    }

    fn command(
        &mut self,
        target_system: u8,
        command: MavCmd,
        params: [f32; 7],
        confirmation: u8,
        (system_id, component_id): (u8, u8),
        out: &mut impl FnMut(Inbound),
    ) {
        if !self.addressed_to_us(target_system) {
            return;
        }
        out(Inbound::Command(CommandRequest {
            command,
            kind: command_kind(command, &params),
            params,
            system_id,
            component_id,
            confirmation,
        }));
    }

    /// A mission (`Ok`) or parameter (`Err`) request, passed on if it is for this vehicle.
    fn mission_or_param(
        &mut self,
        target_system: u8,
        request: Result<MissionRequest, ParamRequest>,
        (system_id, component_id): (u8, u8),
        out: &mut impl FnMut(Inbound),
    ) {
        if !self.addressed_to_us(target_system) {
            return;
        }
        out(match request {
            Ok(request) => Inbound::Mission {
                request,
                system_id,
                component_id,
            },
            Err(request) => Inbound::Param {
                request,
                system_id,
                component_id,
            },
        });
    }

    /// Whether a request to `target_system` is for this vehicle (or all): counted as a
    /// command if so, as another's if not.
    fn addressed_to_us(&mut self, target_system: u8) -> bool {
        if !(target_system == self.settings.own_system_id || target_system == 0) {
            self.counters.other_target += 1;
            return false;
        }
        self.counters.commands += 1;
        true
    }

    fn mocap(
        &mut self,
        now_ns: u64,
        pose: Result<NedPose, MocapRefusal>,
        out: &mut impl FnMut(Inbound),
    ) {
        match pose {
            _ if !self.settings.mocap_relay => self.counters.mocap_refused += 1,
            Ok(pose) => {
                self.counters.mocap_poses += 1;
                out(Inbound::Mocap {
                    pose,
                    capture_stamp_ns: now_ns.saturating_sub(self.settings.mocap_latency_ns),
                });
            }
            Err(MocapRefusal::Malformed) => self.counters.malformed += 1,
            Err(MocapRefusal::Frame) => self.counters.mocap_refused += 1,
        }
    }

    /// Emits a setpoint once both halves of one system are in within the window.
    fn pair(&mut self, out: &mut impl FnMut(Inbound)) {
        let (Some(p), Some(a)) = (self.position, self.attitude) else {
            return;
        };
        if p.system_id != a.system_id
            || p.time_boot_ms.abs_diff(a.time_boot_ms) > self.settings.pairing_window_ms
        {
            return;
        }
        self.position = None;
        self.attitude = None;
        self.counters.setpoints += 1;
        out(Inbound::Setpoint(PoseTarget {
            system_id: p.system_id,
            time_boot_ms: p.time_boot_ms,
            position_m: p.value,
            attitude_q_wxyz: a.value,
        }));
    }
}

enum MocapRefusal {
    Malformed,
    Frame,
}

/// A float32 MAVLink quaternion (w, x, y, z) that is finite and unit within the tolerance,
/// renormalised in f64.
fn unit_quaternion(q: &[f32; 4]) -> Option<[f64; 4]> {
    let q = q.map(f64::from);
    let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    if !(norm.is_finite() && (norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE) {
        return None;
    }
    Some(q.map(|c| c / norm))
}

/// The level attitude at `yaw_rad` about NED's z (down), (w, x, y, z); None if not finite.
fn level_at_yaw(yaw_rad: f32) -> Option<[f64; 4]> {
    let half = f64::from(yaw_rad) / 2.0;
    half.is_finite().then(|| [half.cos(), 0.0, 0.0, half.sin()])
}

fn mocap_pose(position: &[f32; 3], q: &[f32; 4], enu: bool) -> Result<NedPose, MocapRefusal> {
    let p = Vector3::new(
        f64::from(position[0]),
        f64::from(position[1]),
        f64::from(position[2]),
    );
    if !p.iter().all(|v| v.is_finite()) {
        return Err(MocapRefusal::Malformed);
    }
    let q = unit_quaternion(q).ok_or(MocapRefusal::Malformed)?;
    let attitude = UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]));
    let pose = NedPose {
        position_m: p,
        attitude,
    };
    Ok(if enu { enu_to_ned(&pose) } else { pose })
}

/// MAV_CMD_COMPONENT_ARM_DISARM's param2 that forces a disarm in the air.
pub const FORCE_DISARM: f32 = 21196.0;

/// The command's arguments for the commander: `Takeoff`'s height (param7 of NAV_TAKEOFF, m
/// above where the vehicle armed: the vehicle flies in a local frame, there is no AMSL; NaN,
/// or a take-off by DO_SET_MODE, climbs to `default_takeoff_m`) and `Kill`'s force.
pub fn command_args(request: &CommandRequest, default_takeoff_m: f64) -> (f64, u32) {
    match request.kind {
        Some(GcsCommandKind::Takeoff) => {
            let given = f64::from(request.params[6]);
            let by_takeoff = request.command == MavCmd::MAV_CMD_NAV_TAKEOFF;
            let height_m = if by_takeoff && !given.is_nan() {
                given
            } else {
                default_takeoff_m
            };
            (height_m, 0)
        }
        Some(GcsCommandKind::Kill) => (0.0, 1),
        _ => (0.0, 0),
    }
}

/// What a COMMAND_LONG or COMMAND_INT asks for, if the bridge implements it.
///
/// - MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm, 0 disarm; 0 with param2 21196 the emergency
///   stop;
/// - MAV_CMD_NAV_TAKEOFF: a take-off to param7 m (NaN: the configured height);
/// - MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_DO_PAUSE_CONTINUE with param1 0: hold;
/// - MAV_CMD_NAV_LAND, MAV_CMD_DO_LAND_START (MAVProxy's `land`): land where it is;
/// - MAV_CMD_NAV_RETURN_TO_LAUNCH: at the present height back above home, then land;
/// - MAV_CMD_NAV_GUIDED_ENABLE: param1 > 0.5 enters offboard, else leaves it (hold);
/// - MAV_CMD_DO_SET_MODE: PX4's modes ([`crate::px4_mode::requested`]).
///
/// MAV_CMD_INJECT_FAILURE is the fault tool's ([`crate::inject`]); everything else is not
/// implemented ([`unsupported_reason`] says why).
pub fn command_kind(command: MavCmd, params: &[f32; 7]) -> Option<GcsCommandKind> {
    let [p1, p2, ..] = *params;
    match command {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p1 == 1.0 => Some(GcsCommandKind::Arm),
        // param2 = 21196 forces the disarm in flight: MAVLink's emergency stop.
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p1 == 0.0 && p2 == FORCE_DISARM => {
            Some(GcsCommandKind::Kill)
        }
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if p1 == 0.0 => Some(GcsCommandKind::Disarm),
        MavCmd::MAV_CMD_NAV_TAKEOFF => Some(GcsCommandKind::Takeoff),
        MavCmd::MAV_CMD_NAV_LOITER_UNLIM => Some(GcsCommandKind::Hold),
        MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if p1 == 0.0 => Some(GcsCommandKind::Hold),
        MavCmd::MAV_CMD_NAV_LAND => Some(GcsCommandKind::Land),
        // PX4 starts a mission's landing sequence here; this vehicle's missions have none, and
        // MAVProxy's `land` sends it meaning "land now".
        MavCmd::MAV_CMD_DO_LAND_START => Some(GcsCommandKind::Land),
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => Some(GcsCommandKind::ReturnToLaunch),
        MavCmd::MAV_CMD_NAV_GUIDED_ENABLE if p1 > 0.5 => Some(GcsCommandKind::OffboardStart),
        MavCmd::MAV_CMD_NAV_GUIDED_ENABLE if p1.is_finite() => Some(GcsCommandKind::OffboardStop),
        MavCmd::MAV_CMD_DO_SET_MODE => crate::px4_mode::requested(params).ok(),
        _ => None,
    }
}

/// Why a command without a kind is answered UNSUPPORTED, for the STATUSTEXT beside the ACK.
pub fn unsupported_reason(request: &CommandRequest) -> String {
    match request.command {
        MavCmd::MAV_CMD_DO_SET_MODE => crate::px4_mode::requested(&request.params)
            .err()
            .unwrap_or_default(),
        command => format!("{command:?} is not supported"),
    }
}

#[cfg(test)]
mod tests;
