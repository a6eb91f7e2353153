//! Seeded fuzzing of the MAVLink frame filter: a million valid, refused, random and mutated
//! inputs, fed in random pieces. A refused frame moves its counter by exactly one, a frame
//! after garbage still comes out, and a stream cut anywhere decodes as the same bytes seen whole.

mod inputs;

use super::*;
use inputs::Gen;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const INPUTS: usize = 1_000_000;
/// No start marker, and long enough to settle any candidate that began before it.
const SETTLE: [u8; MAX_FRAME_LEN] = [0; MAX_FRAME_LEN];

fn minus(a: DecodeCounters, b: DecodeCounters) -> DecodeCounters {
    DecodeCounters {
        noise_bytes: a.noise_bytes - b.noise_bytes,
        crc_errors: a.crc_errors - b.crc_errors,
        unknown_messages: a.unknown_messages - b.unknown_messages,
        unsupported_flags: a.unsupported_flags - b.unsupported_flags,
        truncated: a.truncated - b.truncated,
        parse_errors: a.parse_errors - b.parse_errors,
        frames: a.frames - b.frames,
    }
}

/// Feeds `bytes` in pieces of random sizes: the frames decoded and the counters moved.
fn feed(rng: &mut ChaCha8Rng, d: &mut FrameDecoder, bytes: &[u8]) -> (Vec<Frame>, DecodeCounters) {
    let before = d.counters();
    let mut frames = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let most = [1, 8, 64, 512, rest.len()][rng.random_range(0..5)];
        let take = rng.random_range(1..=most.min(rest.len()));
        d.push(&rest[..take], |f| frames.push(f));
        // A candidate is settled as soon as its declared length has arrived.
        assert!(d.buffer.len() < MAX_FRAME_LEN, "{}", d.buffer.len());
        rest = &rest[take..];
    }
    (frames, minus(d.counters(), before))
}

fn only(moved: impl FnOnce(&mut DecodeCounters)) -> DecodeCounters {
    let mut c = DecodeCounters::default();
    moved(&mut c);
    c
}

#[test]
fn every_malformed_mavlink_frame_is_counted_and_none_panics() {
    let mut g = Gen {
        rng: ChaCha8Rng::seed_from_u64(8),
        known_ids: (0..=u32::from(u16::MAX))
            .filter(|id| MavMessage::default_message_from_id(*id).is_some())
            .collect(),
    };
    let (mut stream, mut whole, mut datagrams) = (
        FrameDecoder::new(),
        FrameDecoder::new(),
        FrameDecoder::new(),
    );
    let mut kinds = [0u64; 7];
    let (mut refused, mut resynced, mut swallowed) = (DecodeCounters::default(), 0u64, 0u64);
    for _ in 0..INPUTS {
        let kind =
            [0, 0, 0, 0, 0, 1, 2, 2, 2, 2, 3, 3, 4, 5, 5, 5, 6, 6, 6, 6][g.rng.random_range(0..20)];
        let v1 = (kind == 1).then(|| g.v1_frame());
        // A MAVLink 1 frame with a start marker inside is garbage like any other.
        let kind = match &v1 {
            Some(bytes) if bytes.contains(&STX_V2) => 5,
            _ => kind,
        };
        kinds[kind] += 1;
        match kind {
            0 => {
                let (bytes, frame) = g.frame();
                let (got, moved) = feed(&mut g.rng, &mut stream, &bytes);
                assert_eq!(got, [frame]);
                assert_eq!(moved, only(|c| c.frames = 1));
            }
            1 => {
                let bytes = v1.unwrap_or_default();
                let (got, moved) = feed(&mut g.rng, &mut stream, &bytes);
                assert!(got.is_empty());
                assert_eq!(moved, only(|c| c.noise_bytes = bytes.len() as u64));
            }
            2 => {
                let (bytes, expected) = g.refused();
                let (got, moved) = feed(&mut g.rng, &mut stream, &bytes);
                assert!(got.is_empty(), "{bytes:02x?}");
                assert_eq!(moved, expected, "{bytes:02x?}");
                refused.crc_errors += expected.crc_errors;
                refused.unsupported_flags += expected.unsupported_flags;
                refused.unknown_messages += expected.unknown_messages;
                refused.parse_errors += expected.parse_errors;
            }
            3 => {
                let bytes = g.sealed_junk();
                let (got, moved) = feed(&mut g.rng, &mut stream, &bytes);
                let taken =
                    only(|c| (c.frames, c.parse_errors) = (moved.frames, moved.parse_errors));
                assert_eq!(moved, taken, "{bytes:02x?}");
                assert_eq!(moved.frames + moved.parse_errors, 1, "{bytes:02x?}");
                assert_eq!(got.len() as u64, moved.frames);
            }
            4 => {
                // Whole frames, then one cut off by the end of the datagram.
                let mut datagram = Vec::new();
                let mut sent = Vec::new();
                for _ in 0..g.rng.random_range(0..3) {
                    let (bytes, frame) = g.frame();
                    datagram.extend(bytes);
                    sent.push(frame);
                }
                let cut = g.lone_frame();
                let kept = g.rng.random_range(1..cut.len());
                datagram.extend(&cut[..kept]);
                let before = datagrams.counters();
                let mut got = Vec::new();
                datagrams.push_datagram(&datagram, |f| got.push(f));
                assert_eq!(got, sent);
                let expected = only(|c| {
                    (c.frames, c.truncated) = (sent.len() as u64, 1);
                    c.noise_bytes = kept as u64 - 1;
                });
                assert_eq!(minus(datagrams.counters(), before), expected);
                refused.truncated += 1;
            }
            _ => {
                // Garbage, a valid frame, and enough quiet to settle whatever the garbage began.
                let mut bytes = match v1 {
                    Some(bytes) => bytes,
                    None if kind == 5 => g.random_bytes(),
                    None => g.mutant(),
                };
                let (after, frame) = g.frame();
                bytes.extend(after);
                bytes.extend(SETTLE);
                let (got, moved) = feed(&mut g.rng, &mut stream, &bytes);
                let before = whole.counters();
                let mut want = Vec::new();
                whole.push_datagram(&bytes, |f| want.push(f));
                assert_eq!(got, want, "{bytes:02x?}");
                assert_eq!(moved, minus(whole.counters(), before), "{bytes:02x?}");
                assert!(stream.buffer.is_empty());
                if got.last() == Some(&frame) {
                    resynced += 1;
                } else {
                    // Only a frame begun in the garbage that passes its CRC may take the valid
                    // frame's first bytes: a signature cut short (it is not checked), or a frame
                    // cut short whose missing CRC byte the valid frame's start marker matches.
                    assert!(moved.frames + moved.parse_errors > 0, "{bytes:02x?}");
                    swallowed += 1;
                }
            }
        }
    }
    println!(
        "inputs {kinds:?} (valid, MAVLink 1, refused, CRC-valid junk, cut datagrams, random, \
         mutated); refused as expected {refused:?}; stream {:?}; datagrams {:?}; \
         valid frames after garbage decoded {resynced}, taken by a frame in the garbage {swallowed}",
        stream.counters(),
        datagrams.counters()
    );
}
