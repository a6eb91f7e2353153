//! A command whose id our MAVLink dialect does not define (a vendor's, or a newer MAVLink's)
//! still gets its COMMAND_ACK, UNSUPPORTED: a ground station that hears nothing retries and
//! then reports a lost link, not a refusal.
//!
//! The dialect's parser refuses such a frame (MAV_CMD is a closed enum), and its COMMAND_ACK
//! cannot be written with the dialect's types for the same reason. So both ends are by hand,
//! from the message definitions: COMMAND_LONG's and COMMAND_INT's `command` at payload offset
//! 28 and their targets at 30 and 31 (both have 28 bytes of wider fields first), and
//! COMMAND_ACK's payload `command` (u16), `result` (u8), `progress` (u8), `result_param2`
//! (i32), `target_system`, `target_component`.

use mavlink::dialects::common::{MavMessage, MavResult};
use mavlink::error::ParserError;
use mavlink::{MavlinkVersion, Message};
use voliro_mavlink_frame::RawFrame;

const COMMAND_INT_ID: u32 = 75;
const COMMAND_LONG_ID: u32 = 76;
const COMMAND_ACK_ID: u32 = 77;

/// The command id and target of a COMMAND_LONG or COMMAND_INT frame that did not parse.
pub fn read(raw: &RawFrame) -> Option<(u16, u8)> {
    if !matches!(raw.message_id, COMMAND_LONG_ID | COMMAND_INT_ID) {
        return None;
    }
    let command = u16::from_le_bytes([raw.byte(28), raw.byte(29)]);
    Some((command, raw.byte(30)))
}

/// COMMAND_ACK for a command id outside the dialect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawCommandAck {
    pub command: u16,
    pub result: MavResult,
    pub target_system: u8,
    pub target_component: u8,
}

impl Message for RawCommandAck {
    fn message_id(&self) -> u32 {
        COMMAND_ACK_ID
    }

    fn message_name(&self) -> &'static str {
        "COMMAND_ACK"
    }

    fn target_system_id(&self) -> Option<u8> {
        Some(self.target_system)
    }

    fn target_component_id(&self) -> Option<u8> {
        Some(self.target_component)
    }

    fn target_system_id_mut(&mut self) -> Option<&mut u8> {
        Some(&mut self.target_system)
    }

    fn target_component_id_mut(&mut self) -> Option<&mut u8> {
        Some(&mut self.target_component)
    }

    fn ser(&self, _version: MavlinkVersion, bytes: &mut [u8]) -> usize {
        let [c0, c1] = self.command.to_le_bytes();
        let payload = [
            c0,
            c1,
            self.result as u8,
            0, // progress
            0, // result_param2, 4 bytes
            0,
            0,
            0,
            self.target_system,
            self.target_component,
        ];
        // MAVLink 2 sends no trailing zero bytes, but at least one byte.
        let len = payload.iter().rposition(|&b| b != 0).map_or(1, |i| i + 1);
        bytes[..len].copy_from_slice(&payload[..len]);
        len
    }

    fn parse(_version: MavlinkVersion, msgid: u32, _payload: &[u8]) -> Result<Self, ParserError> {
        Err(ParserError::UnknownMessage { id: msgid })
    }

    fn message_id_from_name(name: &str) -> Option<u32> {
        (name == "COMMAND_ACK").then_some(COMMAND_ACK_ID)
    }

    fn default_message_from_id(_id: u32) -> Option<Self> {
        None
    }

    fn extra_crc(id: u32) -> u8 {
        MavMessage::extra_crc(id)
    }
}

/// A COMMAND_LONG from `system_id` to `target_system` for command `id`, which may lie outside
/// the dialect: one for a known command, its id patched and its CRC made again, as a ground
/// station sends it for a command our dialect lacks.
#[cfg(test)]
pub(crate) fn command_long_of_id(id: u16, system_id: u8, target_system: u8) -> Vec<u8> {
    use mavlink::dialects::common::{MavCmd, COMMAND_LONG_DATA};
    let message = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_LAND,
        target_system,
        target_component: 1,
        param1: 2.5,
        ..Default::default()
    });
    let header = mavlink::MavHeader {
        system_id: system_id.into(),
        component_id: 190,
        sequence: 0,
    };
    let mut bytes = Vec::new();
    mavlink::write_v2_msg(&mut bytes, header, &message).expect("into a Vec");
    let payload_len = usize::from(bytes[1]);
    bytes[10 + 28..10 + 30].copy_from_slice(&id.to_le_bytes());
    let crc = mavlink::calculate_crc(&bytes[1..10 + payload_len], MavMessage::extra_crc(76));
    bytes[10 + payload_len..12 + payload_len].copy_from_slice(&crc.to_le_bytes());
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::COMMAND_ACK_DATA;
    use mavlink::MavHeader;
    use voliro_mavlink_frame::FrameDecoder;

    #[test]
    fn the_hand_written_ack_is_what_the_dialect_writes_for_a_command_it_knows() {
        // MAV_CMD_NAV_LAND is 21: our ACK of "21" and the dialect's must be the same bytes.
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 9,
        };
        let ours = RawCommandAck {
            command: 21,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            target_system: 245,
            target_component: 190,
        };
        let theirs = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: mavlink::dialects::common::MavCmd::MAV_CMD_NAV_LAND,
            result: MavResult::MAV_RESULT_UNSUPPORTED,
            target_system: 245,
            target_component: 190,
            ..Default::default()
        });
        let (mut a, mut b) = (Vec::new(), Vec::new());
        mavlink::write_v2_msg(&mut a, header, &ours).unwrap();
        mavlink::write_v2_msg(&mut b, header, &theirs).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn a_command_long_of_an_unknown_id_is_read_from_its_bytes() {
        let bytes = command_long_of_id(45000, 245, 1);
        let mut decoder = FrameDecoder::new();
        let mut raws = Vec::new();
        decoder.push_datagram_with_unparsed(&bytes, |f| panic!("parsed: {f:?}"), |r| raws.push(r));
        let [raw] = raws.as_slice() else {
            panic!("{raws:?}")
        };
        assert_eq!(read(raw), Some((45000, 1)));
        assert_eq!((raw.system_id, raw.component_id), (245, 190));
        assert_eq!(decoder.counters().parse_errors, 1);
    }
}
