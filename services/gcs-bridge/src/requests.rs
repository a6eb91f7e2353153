//! The requests the bridge answers itself, because only it knows the answer: what the link
//! speaks (AUTOPILOT_VERSION, on MAV_CMD_REQUEST_MESSAGE 148 or
//! MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, which QGroundControl and MAVSDK send first when they
//! connect) and a message sent on request. Nothing here reaches the commander.

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavProtocolCapability, MavResult, AUTOPILOT_VERSION_DATA,
};

use crate::inbound::CommandRequest;

/// AUTOPILOT_VERSION's message id.
const AUTOPILOT_VERSION_ID: f32 = 148.0;

/// What the link can do, and only that: MAVLink 2 (signed or not), COMMAND_INT, and the two
/// offboard setpoints it pairs into a pose. No parameter, mission, FTP or termination protocol
/// is served yet, so none of their bits is set.
pub fn capabilities() -> MavProtocolCapability {
    MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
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
pub fn answer(request: &CommandRequest) -> Option<(MavResult, Vec<MavMessage>, Option<String>)> {
    match request.command {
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
                "message {} is not sent on request (only AUTOPILOT_VERSION, 148)",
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
            let (result, messages, reason) = answer(&r).expect("answered");
            assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED);
            assert_eq!(reason, None);
            let [MavMessage::AUTOPILOT_VERSION(v)] = messages.as_slice() else {
                panic!("{messages:?}")
            };
            assert!(v
                .capabilities
                .contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT));
            // No parameter or mission protocol yet: a ground station must not expect one.
            assert!(!v.capabilities.intersects(
                MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            ));
            let [major, minor, patch] =
                [24, 16, 8].map(|shift| (v.flight_sw_version >> shift) & 0xFF);
            assert_eq!(
                format!("{major}.{minor}.{patch}"),
                env!("CARGO_PKG_VERSION")
            );
        }
    }

    #[test]
    fn another_message_on_request_is_unsupported_with_a_reason_and_commands_pass_by() {
        let (result, messages, reason) =
            answer(&request(MavCmd::MAV_CMD_REQUEST_MESSAGE, 242.0)).expect("answered");
        assert_eq!(result, MavResult::MAV_RESULT_UNSUPPORTED);
        assert!(messages.is_empty());
        assert!(reason.unwrap().contains("message 242"));
        assert!(answer(&request(MavCmd::MAV_CMD_NAV_LAND, 0.0)).is_none());
    }
}
