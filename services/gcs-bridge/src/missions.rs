//! The mission protocol's answers while this vehicle flies no ground station's mission (its
//! missions are the scenarios, `config/scenarios/`): every list (mission, fence, rally) is
//! empty, a clear has nothing to clear, and an upload is refused, with its reason, at its first
//! message. A ground station that connects (QGroundControl loads all three lists) finishes its
//! plan transfer at once instead of timing out, and one that uploads learns why it cannot.

use mavlink::dialects::common::{
    MavMessage, MavMissionResult, MavMissionType, MISSION_ACK_DATA, MISSION_COUNT_DATA,
};

/// What a ground station asked of the mission protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MissionRequest {
    /// MISSION_REQUEST_LIST: download a list.
    List(MavMissionType),
    /// MISSION_COUNT: the start of an upload.
    Upload(MavMissionType),
    /// MISSION_CLEAR_ALL.
    Clear(MavMissionType),
}

/// The answer to `request` from `(system_id, component_id)`, and why, if it is refused.
pub fn answer(
    request: &MissionRequest,
    (system_id, component_id): (u8, u8),
) -> (MavMessage, Option<String>) {
    let ack = |mission_type, result| {
        MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: system_id,
            target_component: component_id,
            mavtype: result,
            mission_type,
            opaque_id: 0,
        })
    };
    match *request {
        MissionRequest::List(mission_type) => (
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 0,
                target_system: system_id,
                target_component: component_id,
                mission_type,
                opaque_id: 0,
            }),
            None,
        ),
        MissionRequest::Clear(mission_type) => {
            (ack(mission_type, MavMissionResult::MAV_MISSION_ACCEPTED), None)
        }
        MissionRequest::Upload(mission_type) => (
            ack(mission_type, MavMissionResult::MAV_MISSION_UNSUPPORTED),
            Some(format!(
                "{mission_type:?} upload refused: this vehicle flies its own missions (config/scenarios), not a ground station's yet"
            )),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_list_is_empty_a_clear_is_accepted_and_an_upload_refused_with_its_reason() {
        for t in [
            MavMissionType::MAV_MISSION_TYPE_MISSION,
            MavMissionType::MAV_MISSION_TYPE_FENCE,
            MavMissionType::MAV_MISSION_TYPE_RALLY,
        ] {
            let (m, why) = answer(&MissionRequest::List(t), (255, 190));
            let MavMessage::MISSION_COUNT(c) = m else {
                panic!("{m:?}")
            };
            assert_eq!((c.count, c.mission_type, c.target_system), (0, t, 255));
            assert!(why.is_none());
            let (m, _) = answer(&MissionRequest::Clear(t), (255, 190));
            assert!(matches!(m, MavMessage::MISSION_ACK(a)
                if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED && a.mission_type == t));
            let (m, why) = answer(&MissionRequest::Upload(t), (255, 190));
            assert!(matches!(m, MavMessage::MISSION_ACK(a)
                if a.mavtype == MavMissionResult::MAV_MISSION_UNSUPPORTED));
            assert!(why.unwrap().contains("upload refused"));
        }
    }
}
