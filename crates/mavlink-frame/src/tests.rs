use super::*;
use mavlink::dialects::common::{
    MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
};
use mavlink::MavHeader;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn header(system_id: u8, component_id: u8, sequence: u8) -> MavHeader {
    MavHeader {
        system_id: system_id.into(),
        component_id,
        sequence,
    }
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn imu(time_usec: u64) -> MavMessage {
    MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec,
        xacc: 0.25,
        yacc: -0.5,
        zacc: -9.75,
        xgyro: 0.125,
        ..HIGHRES_IMU_DATA::DEFAULT
    })
}

fn encode(message: &MavMessage, sequence: u8) -> Vec<u8> {
    let mut out = Vec::new();
    mavlink::write_v2_msg(&mut out, header(1, 1, sequence), message).unwrap();
    out
}

fn decode_stream(decoder: &mut FrameDecoder, bytes: &[u8]) -> Vec<Frame> {
    let mut frames = Vec::new();
    decoder.push(bytes, |f| frames.push(f));
    frames
}

#[test]
fn a_frame_from_the_mavlink_encoder_decodes_to_the_same_message() {
    let mut d = FrameDecoder::new();
    let frames = decode_stream(&mut d, &encode(&imu(42), 7));
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].message, imu(42));
    assert_eq!(
        (
            frames[0].system_id,
            frames[0].component_id,
            frames[0].sequence
        ),
        (1, 1, 7)
    );
    assert_eq!(d.counters().frames, 1);
    assert_eq!(d.counters().malformed(), 0);
}

#[test]
fn a_stream_split_at_every_byte_still_decodes() {
    let mut bytes = encode(&heartbeat(), 0);
    bytes.extend(encode(&imu(1), 1));
    let mut d = FrameDecoder::new();
    let mut frames = Vec::new();
    for b in &bytes {
        d.push(std::slice::from_ref(b), |f| frames.push(f));
    }
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1].message, imu(1));
    assert_eq!(d.counters().noise_bytes, 0);
}

#[test]
fn a_corrupted_frame_is_counted_and_the_next_one_survives() {
    let mut bad = encode(&imu(5), 3);
    bad[14] ^= 0x40;
    let mut bytes = bad;
    bytes.extend(encode(&imu(6), 4));
    let mut d = FrameDecoder::new();
    let frames = decode_stream(&mut d, &bytes);
    assert_eq!(frames.len(), 1);
    assert_eq!(frames[0].message, imu(6));
    assert_eq!(d.counters().crc_errors, 1);
}

#[test]
fn random_garbage_between_frames_loses_no_frame() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut bytes = Vec::new();
    let mut sent = Vec::new();
    for k in 0..200u64 {
        let noise: Vec<u8> = (0..rng.random_range(0..60)).map(|_| rng.random()).collect();
        bytes.extend(noise);
        // A stray start marker right before a frame must not swallow it.
        if k % 7 == 0 {
            bytes.push(STX_V2);
        }
        bytes.extend(encode(&imu(k), k as u8));
        sent.push(imu(k));
    }
    let mut d = FrameDecoder::new();
    let mut got = Vec::new();
    for chunk in bytes.chunks(37) {
        d.push(chunk, |f| got.push(f.message));
    }
    assert_eq!(got, sent);
    let c = d.counters();
    assert!(c.noise_bytes > 1000, "{c:?}");
    assert!(c.malformed() > 0, "the stray markers are counted: {c:?}");
}

#[test]
fn unknown_ids_and_unsupported_flags_are_refused() {
    let mut unknown = encode(&heartbeat(), 0);
    unknown[7..10].copy_from_slice(&[0x60, 0xEA, 0x00]); // id 60000
    let mut flagged = encode(&heartbeat(), 1);
    flagged[2] = 0x80;
    let mut bytes = unknown;
    bytes.extend(flagged);
    bytes.extend(encode(&heartbeat(), 2));
    let mut d = FrameDecoder::new();
    let frames = decode_stream(&mut d, &bytes);
    assert_eq!(frames.len(), 1);
    let c = d.counters();
    assert_eq!((c.unknown_messages, c.unsupported_flags), (1, 1), "{c:?}");
}

#[test]
fn a_valid_crc_on_an_invalid_enum_is_a_parse_error() {
    let mut frame = encode(&heartbeat(), 0);
    let payload_len = usize::from(frame[1]);
    frame[HEADER_LEN + 4] = 250; // mavtype: no such MAV_TYPE
    let crc_at = HEADER_LEN + payload_len;
    let crc = mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(0));
    frame[crc_at..crc_at + 2].copy_from_slice(&crc.to_le_bytes());
    let mut d = FrameDecoder::new();
    assert!(decode_stream(&mut d, &frame).is_empty());
    assert_eq!(d.counters().parse_errors, 1);
}

#[test]
fn a_signed_frame_is_decoded_without_trusting_its_signature() {
    let mut frame = encode(&heartbeat(), 0);
    // The flags are under the CRC: set the bit, then recompute it as a signer would.
    frame[2] = IFLAG_SIGNED;
    let crc_at = frame.len() - CRC_LEN;
    let crc = mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(0));
    frame[crc_at..].copy_from_slice(&crc.to_le_bytes());
    frame.extend([0u8; SIGNATURE_LEN]);
    frame.extend(encode(&imu(9), 1));
    let mut d = FrameDecoder::new();
    let frames = decode_stream(&mut d, &frame);
    assert_eq!(frames.len(), 2, "{:?}", d.counters());
}

#[test]
fn a_datagram_cut_short_is_truncated_and_forgotten() {
    let whole = encode(&imu(1), 0);
    let mut d = FrameDecoder::new();
    let mut frames = Vec::new();
    d.push_datagram(&whole[..20], |f| frames.push(f));
    assert!(frames.is_empty());
    assert_eq!(d.counters().truncated, 1);
    // The next datagram starts clean: the cut frame's tail does not complete anything.
    d.push_datagram(&whole, |f| frames.push(f));
    assert_eq!(frames.len(), 1);
    assert_eq!(d.counters().truncated, 1);
}

#[test]
fn the_stream_buffer_stays_bounded() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut d = FrameDecoder::new();
    for _ in 0..1000 {
        let chunk: Vec<u8> = (0..64).map(|_| rng.random()).collect();
        d.push(&chunk, |_| {});
        assert!(d.buffer.len() < MAX_FRAME_LEN, "{}", d.buffer.len());
    }
}
