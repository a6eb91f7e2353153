//! The fuzz test's inputs: valid frames from the mavlink encoder, frames refused for one known
//! reason each, CRC-valid junk, MAVLink 1 traffic, random bytes and mutated frames.

use mavlink::dialects::common::{HighresImuUpdatedFlags, MavMessage, HIGHRES_IMU_DATA};
use mavlink::{MavHeader, MavlinkVersion, Message};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::{
    DecodeCounters, Frame, Signature, CRC_LEN, HEADER_LEN, IFLAG_SIGNED, SIGNATURE_LEN, STX_V2,
};

pub(super) struct Gen {
    pub(super) rng: ChaCha8Rng,
    pub(super) known_ids: Vec<u32>,
}

impl Gen {
    fn header(&mut self) -> MavHeader {
        MavHeader {
            system_id: self.rng.random::<u8>().into(),
            component_id: self.rng.random(),
            sequence: self.rng.random(),
        }
    }

    fn message(&mut self) -> MavMessage {
        let r = &mut self.rng;
        match r.random_range(0..4) {
            // Enum fields in their ranges (MAV_TYPE to 49, MAV_AUTOPILOT to 20, MAV_STATE to 8).
            0 => loop {
                let mut p = [0u8; 9];
                r.fill(&mut p[..4]);
                p[4..].copy_from_slice(&[
                    r.random_range(0..50),
                    r.random_range(0..21),
                    r.random(),
                    r.random_range(0..9),
                    r.random(),
                ]);
                if let Ok(m) = MavMessage::parse(MavlinkVersion::V2, 0, &p) {
                    break m;
                }
            },
            1 | 2 => {
                // Finite: a NaN would not compare equal to itself once decoded.
                let v: [f32; 6] = std::array::from_fn(|_| r.random_range(-1e4..1e4));
                MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                    time_usec: r.random(),
                    xacc: v[0],
                    yacc: v[1],
                    zacc: v[2],
                    xgyro: v[3],
                    zmag: v[4],
                    temperature: v[5],
                    fields_updated: HighresImuUpdatedFlags::from_bits_retain(r.random()),
                    id: r.random(),
                    ..HIGHRES_IMU_DATA::DEFAULT
                })
            }
            _ => {
                let id = self.known_ids[r.random_range(0..self.known_ids.len())];
                MavMessage::default_message_from_id(id).expect("a known id")
            }
        }
    }

    /// A valid MAVLink 2 frame, signed now and then, and what it decodes to.
    pub(super) fn frame(&mut self) -> (Vec<u8>, Frame) {
        let (header, message) = (self.header(), self.message());
        let mut bytes = Vec::new();
        mavlink::write_v2_msg(&mut bytes, header, &message).unwrap();
        let signed = self.rng.random_range(0..8) == 0;
        if signed {
            bytes[2] = IFLAG_SIGNED;
            reseal(&mut bytes);
            let signature: [u8; SIGNATURE_LEN] = self.rng.random();
            bytes.extend(signature);
        }
        let frame = Frame {
            system_id: bytes[5],
            component_id: bytes[6],
            sequence: bytes[4],
            message,
            signature: if signed {
                Signature::Unchecked
            } else {
                Signature::Unsigned
            },
        };
        (bytes, frame)
    }

    /// A valid frame whose only start marker is its first byte, so that a refusal of it moves
    /// exactly one counter.
    pub(super) fn lone_frame(&mut self) -> Vec<u8> {
        loop {
            let (bytes, _) = self.frame();
            if !bytes[1..].contains(&STX_V2) {
                break bytes;
            }
        }
    }

    /// A frame the filter must refuse, and the counters it must move.
    pub(super) fn refused(&mut self) -> (Vec<u8>, DecodeCounters) {
        let mut bytes = self.lone_frame();
        let crc_at = HEADER_LEN + usize::from(bytes[1]);
        let mut expected = DecodeCounters {
            noise_bytes: bytes.len() as u64 - 1,
            ..DecodeCounters::default()
        };
        let r = &mut self.rng;
        let mut flip = |r: &mut ChaCha8Rng, at: usize| loop {
            let flipped = bytes[at] ^ (1 << r.random_range(0..8));
            if flipped != STX_V2 {
                bytes[at] = flipped;
                break;
            }
        };
        match r.random_range(0..5) {
            0 => {
                let at = crc_at + r.random_range(0..CRC_LEN);
                flip(r, at);
                expected.crc_errors = 1;
            }
            1 => {
                // Sequence, system, component or payload: the CRC sees every one-bit error.
                let at = loop {
                    let at = r.random_range(3..crc_at);
                    if !(7..HEADER_LEN).contains(&at) {
                        break at;
                    }
                };
                flip(r, at);
                expected.crc_errors = 1;
            }
            2 => {
                bytes[2] = loop {
                    let flags: u8 = r.random();
                    if flags & !IFLAG_SIGNED != 0 && flags != STX_V2 {
                        break flags;
                    }
                };
                expected.unsupported_flags = 1;
            }
            3 => {
                bytes[7..HEADER_LEN].copy_from_slice(&loop {
                    let id: [u8; 3] = r.random();
                    let id32 = u32::from_le_bytes([id[0], id[1], id[2], 0]);
                    let known = MavMessage::default_message_from_id(id32).is_some();
                    if !known && !id.contains(&STX_V2) {
                        break id;
                    }
                });
                expected.unknown_messages = 1;
            }
            _ => {
                // A HEARTBEAT with no such MAV_TYPE under a valid CRC: taken whole, then refused.
                let mut payload: [u8; 9] = r.random();
                payload[4] = r.random_range(200..=255);
                let parse_error = DecodeCounters {
                    parse_errors: 1,
                    ..DecodeCounters::default()
                };
                return (self.sealed(0, &payload), parse_error);
            }
        }
        (bytes, expected)
    }

    /// A frame of message `id` around `payload`, with the CRC a sender would give it.
    fn sealed(&mut self, id: u32, payload: &[u8]) -> Vec<u8> {
        let signed = self.rng.random_range(0..8) == 0;
        let len = u8::try_from(payload.len()).unwrap();
        let mut bytes = vec![STX_V2, len, u8::from(signed), 0];
        bytes.extend(self.rng.random::<[u8; 3]>());
        bytes.extend(&id.to_le_bytes()[..3]);
        bytes.extend(payload);
        bytes.extend([0; CRC_LEN]);
        reseal(&mut bytes);
        if signed {
            bytes.extend(self.rng.random::<[u8; SIGNATURE_LEN]>());
        }
        bytes
    }

    /// A known id, a random payload of a random length, a valid CRC: a frame or a parse error.
    pub(super) fn sealed_junk(&mut self) -> Vec<u8> {
        let id = self.known_ids[self.rng.random_range(0..self.known_ids.len())];
        let payload: Vec<u8> = (0..self.rng.random_range(0..=255))
            .map(|_| self.rng.random())
            .collect();
        self.sealed(id, &payload)
    }

    /// MAVLink 1 traffic, which this MAVLink 2 link takes for noise.
    pub(super) fn v1_frame(&mut self) -> Vec<u8> {
        loop {
            let (header, message) = (self.header(), self.message());
            let mut bytes = Vec::new();
            if mavlink::write_v1_msg(&mut bytes, header, &message).is_ok() {
                break bytes;
            }
        }
    }

    pub(super) fn random_bytes(&mut self) -> Vec<u8> {
        let len = self.rng.random_range(0..300);
        // One in three is thick with start markers, to make many candidates.
        let thick = self.rng.random_range(0..3) == 0;
        (0..len)
            .map(|_| match self.rng.random_range(0..16) {
                0..=3 if thick => STX_V2,
                _ => self.rng.random(),
            })
            .collect()
    }

    pub(super) fn mutant(&mut self) -> Vec<u8> {
        let mut bytes = self.frame().0;
        for _ in 0..self.rng.random_range(1..=3) {
            let (n, r) = (bytes.len(), &mut self.rng);
            match r.random_range(0..6) {
                0 if n > 0 => bytes[r.random_range(0..n)] ^= 1 << r.random_range(0..8),
                1 => bytes.insert(r.random_range(0..=n), r.random()),
                2 if n > 0 => {
                    bytes.remove(r.random_range(0..n));
                }
                3 => bytes.truncate(r.random_range(0..=n)),
                4 if n > 0 => {
                    let from = r.random_range(0..n);
                    let chunk = bytes[from..r.random_range(from..=n)].to_vec();
                    let at = r.random_range(0..=n);
                    bytes.splice(at..at, chunk);
                }
                _ => {
                    bytes.truncate(r.random_range(0..=n));
                    let other = self.frame().0;
                    bytes.extend_from_slice(&other[self.rng.random_range(0..=other.len())..]);
                }
            }
        }
        bytes
    }
}

/// Writes the CRC a sender would over the frame's header and payload.
fn reseal(bytes: &mut [u8]) {
    let crc_at = HEADER_LEN + usize::from(bytes[1]);
    let id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
    let crc = mavlink::calculate_crc(&bytes[1..crc_at], MavMessage::extra_crc(id));
    bytes[crc_at..crc_at + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
}
