//! The requests the bridge answers itself, because only it knows the answer: what the link
//! speaks (AUTOPILOT_VERSION, on MAV_CMD_REQUEST_MESSAGE 148 or
//! MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, which QGroundControl and MAVSDK send first when they
//! connect) and what the bus told it (HOME_POSITION, on MAV_CMD_REQUEST_MESSAGE 242 or
//! MAV_CMD_GET_HOME_POSITION, which MAVSDK repeats until it has one). Nothing here reaches the
//! commander.

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavProtocolCapability, MavResult, AUTOPILOT_VERSION_DATA,
    HOME_POSITION_DATA,
};

use crate::inbound::CommandRequest;

/// AUTOPILOT_VERSION's message id.
const AUTOPILOT_VERSION_ID: f32 = 148.0;
/// HOME_POSITION's message id.
const HOME_POSITION_ID: f32 = 242.0;

/// What the bridge knows of the vehicle to answer with.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Known {
    /// Home in W (NED), m, once the commander has one (`CommanderStatus::home_position_m`).
    pub home_m: Option<[f64; 3]>,
}

/// HOME_POSITION of `home_m` (W, NED, m): a local frame only. The vehicle flies in a
/// motion-capture volume with no geodetic origin, so latitude, longitude and altitude are 0,
/// and the approach vector is 0 (no landing approach).
pub fn home_position(home_m: [f64; 3], time_usec: u64) -> MavMessage {
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        x: home_m[0] as f32,
        y: home_m[1] as f32,
        z: home_m[2] as f32,
        q: [1.0, 0.0, 0.0, 0.0],
        time_usec,
        ..Default::default()
    })
}

/// What the link can do, and only that: MAVLink 2 (signed or not), COMMAND_INT, the two
/// offboard setpoints it pairs into a pose, and the parameter protocol ([`crate::params`]; its
/// values are REAL32, for which PX4's bytewise encoding and the C cast agree, so the bit is
/// PX4's). No mission, FTP or termination protocol is served yet, so none of their bits is set.
pub fn capabilities() -> MavProtocolCapability {
    MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
}

/// AUTOPILOT_VERSION: the capabilities, and this build's version in PX4's byte layout
/// (major, minor, patch, FIRMWARE_VERSION_TYPE; 0: development).
pub fn autopilot_version() -> MavMessage {
    let part = |s: &str| s.parse::<u32>().unwrap_or(0).min(255);
    let mut version = env!("CARGO_PKG_VERSION").split('.');
    let (major, minor, patch) = (
        part(version.next().unwrap_or("0")),
        part(version.next().unwrap_or("0")),
        part(version.next().unwrap_or("0")),
    );
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        flight_sw_version: (major << 24) | (minor << 16) | (patch << 8),
        ..Default::default()
    })
}

/// The answer to a request the bridge serves itself: the result, the messages to send after
/// the COMMAND_ACK, and why if it is refused. None: not such a request.
/// (REQUEST_AUTOPILOT_CAPABILITIES is deprecated for REQUEST_MESSAGE, but clients still send it.)
#[allow(deprecated)]
pub fn answer(
    request: &CommandRequest,
    known: &Known,
    time_usec: u64,
) -> Option<(MavResult, Vec<MavMessage>, Option<String>)> {
    let home = || match known.home_m {
        Some(home_m) => (
            MavResult::MAV_RESULT_ACCEPTED,
            vec![home_position(home_m, time_usec)],
            None,
        ),
        None => (
            MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
            Vec::new(),
            Some("no home yet: the estimate has not tracked on the ground".into()),
        ),
    };
    match request.command {
        MavCmd::MAV_CMD_GET_HOME_POSITION => Some(home()),
        MavCmd::MAV_CMD_REQUEST_MESSAGE if request.params[0] == HOME_POSITION_ID => Some(home()),
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => Some((
            MavResult::MAV_RESULT_ACCEPTED,
            vec![autopilot_version()],
            None,
        )),
        MavCmd::MAV_CMD_REQUEST_MESSAGE if request.params[0] == AUTOPILOT_VERSION_ID => Some((
            MavResult::MAV_RESULT_ACCEPTED,
            vec![autopilot_version()],
            None,
        )),
        MavCmd::MAV_CMD_REQUEST_MESSAGE => Some((
            MavResult::MAV_RESULT_UNSUPPORTED,
            Vec::new(),
            Some(format!(
                "message {} is not sent on request (only AUTOPILOT_VERSION 148, HOME_POSITION 242)",
                request.params[0]
            )),
        )),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(command: MavCmd, param1: f32) -> CommandRequest {
        CommandRequest {
            command,
            kind: None,
            params: [param1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            system_id: 255,
            component_id: 190,
            confirmation: 0,
        }
    }

    #[test]
    #[allow(deprecated)]
    fn autopilot_version_is_sent_on_either_request_with_the_true_capabilities() {
        for r in [
            request(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0),
            request(MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
        ] {
            let (result, messages, reason) = answer(&r, &Known::default(), 0).expect("answered");
            assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
            assert_eq!(reason, None);
            let [MavMessage::AUTOPILOT_VERSION(v)] = messages.as_slice() else {
                panic!("{messages:?}")
            };
            assert!(v
                .capabilities
                .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT));
            // Parameters; no mission protocol yet: a ground station must not expect one.
            assert!(v
                .capabilities
                .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE));
            assert!(!v
                .capabilities
                .intersects(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT));
            let [major, minor, patch] =
                [24, 16, 8].map(|shift| (v.flight_sw_version >> shift) & 0xFF);
            assert_eq!(
                format!("{major}.{minor}.{patch}"),
                env!("CARGO_PKG_VERSION")
            );
        }
    }

    #[test]
    #[allow(deprecated)]
    fn home_is_sent_on_either_request_once_known_and_refused_for_now_before() {
        for r in [
            request(MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0),
            request(MavCmd::MAV_CMD_GET_HOME_POSITION, 0.0),
        ] {
            let (result, messages, reason) = answer(&r, &Known::default(), 0).unwrap();
            assert_eq!(result, MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
            assert!(messages.is_empty() && reason.unwrap().contains("no home"));
            let known = Known {
                home_m: Some([0.25, -0.5, -0.15]),
            };
            let (result, messages, _) = answer(&r, &known, 7).unwrap();
            assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
            let [MavMessage::HOME_POSITION(h)] = messages.as_slice() else {
                panic!("{messages:?}")
            };
            assert_eq!((h.x, h.y, h.z, h.time_usec), (0.25, -0.5, -0.15, 7));
        }
    }

    #[test]
    fn another_message_on_request_is_unsupported_with_a_reason_and_commands_pass_by() {
        let known = Known::default();
        let (result, messages, reason) =
            answer(&request(MavCmd::MAV_CMD_REQUEST_MESSAGE, 33.0), &known, 0).expect("answered");
        assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED);
        assert!(messages.is_empty());
        assert!(reason.unwrap().contains("message 33"));
        assert!(answer(&request(MavCmd::MAV_CMD_NAV_LAND, 0.0), &known, 0).is_none());
    }
}
