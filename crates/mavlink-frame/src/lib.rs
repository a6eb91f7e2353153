//! MAVLink 2 framing with every rejected byte accounted for, and signatures checked.
//!
//! The mavlink crate's own reader (mavlink-core 0.21 `frame_decoder.rs`) skips a frame with a
//! bad checksum or an unknown id silently, so a bridge built on it cannot count what it
//! dropped. This decoder finds the frames itself, checks the CRC with the dialect's
//! CRC_EXTRA, and only then hands the payload to the crate's message parser.
//!
//! A candidate that fails is retried from its second byte, so a real frame that follows a
//! stray start marker is never lost. MAVLink 1 frames are not accepted: the link is MAVLink 2.
//!
//! With a key ([`FrameDecoder::with_signing`]) a signed frame's signature is checked with the
//! mavlink crate's `SigningData` (SHA-256 over key, frame and signature header, its 48 first
//! bits; a timestamp not after the stream's last one is a replay, refused as well), and the
//! verdict travels with the frame: the receiver decides what an unsigned frame may do.

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkV2MessageRaw, MavlinkVersion, Message, SigningConfig, SigningData};

const STX_V2: u8 = 0xFD;
/// Start marker, length, incompatibility and compatibility flags, sequence, system,
/// component, three bytes of message id.
const HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;
/// The largest frame: 255 payload bytes, signed.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + 255 + CRC_LEN + SIGNATURE_LEN;

/// A frame that passed the CRC and the parser.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub system_id: u8,
    pub component_id: u8,
    pub sequence: u8,
    pub message: MavMessage,
    pub signature: Signature,
}

/// A frame that passed the CRC but not the parser: its message id is known, its payload is
/// not (e.g. a COMMAND_LONG whose command this dialect does not define). Given to a caller
/// that must still answer it (a COMMAND_ACK is owed for every command); it stays counted as a
/// parse error.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    pub system_id: u8,
    pub component_id: u8,
    pub message_id: u32,
    /// As received (MAVLink 2 drops trailing zero bytes: read past the end as 0).
    pub payload: Vec<u8>,
    pub signature: Signature,
}

impl RawFrame {
    /// The payload byte at `at`, 0 past the received end.
    pub fn byte(&self, at: usize) -> u8 {
        self.payload.get(at).copied().unwrap_or(0)
    }
}

/// What a frame's signature says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signature {
    /// The frame carries none.
    Unsigned,
    /// Signed, but the decoder has no key to check it with.
    Unchecked,
    /// Signed with the key, and newer than the stream's last signed frame.
    Valid,
    /// Signed with another key, tampered with, or a replay.
    Invalid,
}

/// What the decoder refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeCounters {
    /// Bytes outside any frame candidate (line noise, MAVLink 1 traffic).
    pub noise_bytes: u64,
    /// Candidates whose checksum did not match.
    pub crc_errors: u64,
    /// Candidates with a message id this dialect does not know (their CRC cannot be checked).
    pub unknown_messages: u64,
    /// Candidates with incompatibility flags other than "signed".
    pub unsupported_flags: u64,
    /// Candidates cut off by the end of a datagram.
    pub truncated: u64,
    /// Frames with a valid CRC whose payload the parser refused (e.g. an invalid enum value).
    pub parse_errors: u64,
    /// Frames decoded.
    pub frames: u64,
}

impl DecodeCounters {
    /// Frame candidates refused, whatever the reason.
    pub fn malformed(&self) -> u64 {
        self.crc_errors
            + self.unknown_messages
            + self.unsupported_flags
            + self.truncated
            + self.parse_errors
    }
}

/// Incremental MAVLink 2 decoder for a byte stream (serial) or a sequence of datagrams (UDP).
#[derive(Default)]
pub struct FrameDecoder {
    buffer: Vec<u8>,
    counters: DecodeCounters,
    /// The key, and the replay state of each stream it has seen.
    signing: Option<(SigningConfig, SigningData)>,
}

/// A clone checks with the same key, its replay state starting afresh.
impl Clone for FrameDecoder {
    fn clone(&self) -> Self {
        Self {
            buffer: self.buffer.clone(),
            counters: self.counters,
            signing: self
                .signing
                .as_ref()
                .map(|(c, _)| (c.clone(), SigningData::from_config(c.clone()))),
        }
    }
}

impl std::fmt::Debug for FrameDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameDecoder")
            .field("buffered", &self.buffer.len())
            .field("counters", &self.counters)
            .field("signing", &self.signing.is_some())
            .finish()
    }
}

enum Candidate {
    /// Needs more bytes than have arrived.
    Incomplete,
    /// Not a frame: skip its start marker and look again.
    Reject,
    /// A whole frame of this length, CRC checked.
    Frame(usize),
}

impl FrameDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// A decoder that checks signed frames with `signing`'s key (its `allow_unsigned` is not
    /// used: an unsigned frame comes out as [`Signature::Unsigned`] for the caller to judge).
    pub fn with_signing(signing: SigningConfig) -> Self {
        Self {
            signing: Some((signing.clone(), SigningData::from_config(signing))),
            ..Self::default()
        }
    }

    pub fn counters(&self) -> DecodeCounters {
        self.counters
    }

    /// Feeds stream bytes; a frame split across calls is completed by a later call.
    pub fn push(&mut self, bytes: &[u8], on_frame: impl FnMut(Frame)) {
        self.buffer.extend_from_slice(bytes);
        self.drain(false, on_frame, |_| {});
    }

    /// Feeds one whole datagram: nothing of it is kept for the next one, so a frame cut off
    /// at its end is counted as truncated.
    pub fn push_datagram(&mut self, datagram: &[u8], on_frame: impl FnMut(Frame)) {
        self.push_datagram_with_unparsed(datagram, on_frame, |_| {});
    }

    /// As [`Self::push_datagram`], and the frames that passed the CRC but not the parser go to
    /// `on_unparsed`.
    pub fn push_datagram_with_unparsed(
        &mut self,
        datagram: &[u8],
        on_frame: impl FnMut(Frame),
        on_unparsed: impl FnMut(RawFrame),
    ) {
        self.buffer.clear();
        self.buffer.extend_from_slice(datagram);
        self.drain(true, on_frame, on_unparsed);
        self.buffer.clear();
    }

    fn drain(
        &mut self,
        final_chunk: bool,
        mut on_frame: impl FnMut(Frame),
        mut on_unparsed: impl FnMut(RawFrame),
    ) {
        let mut start = 0;
        loop {
            match self.buffer[start..].iter().position(|&b| b == STX_V2) {
                Some(offset) => {
                    self.counters.noise_bytes += offset as u64;
                    start += offset;
                }
                None => {
                    self.counters.noise_bytes += (self.buffer.len() - start) as u64;
                    start = self.buffer.len();
                    break;
                }
            }
            match self.candidate(start) {
                Candidate::Frame(len) => {
                    let bytes = &self.buffer[start..start + len];
                    let signature = check_signature(self.signing.as_ref().map(|(_, d)| d), bytes);
                    match parse(&mut self.counters, bytes, signature) {
                        Ok(frame) => on_frame(frame),
                        Err(raw) => on_unparsed(raw),
                    }
                    start += len;
                }
                Candidate::Reject => start += 1,
                Candidate::Incomplete if final_chunk => {
                    self.counters.truncated += 1;
                    start += 1;
                }
                Candidate::Incomplete => break,
            }
        }
        self.buffer.drain(..start);
    }

    fn candidate(&mut self, start: usize) -> Candidate {
        let bytes = &self.buffer[start..];
        if bytes.len() < HEADER_LEN {
            return Candidate::Incomplete;
        }
        let incompat = bytes[2];
        if incompat & !IFLAG_SIGNED != 0 {
            self.counters.unsupported_flags += 1;
            return Candidate::Reject;
        }
        let payload_len = usize::from(bytes[1]);
        let signature_len = if incompat & IFLAG_SIGNED != 0 {
            SIGNATURE_LEN
        } else {
            0
        };
        let frame_len = HEADER_LEN + payload_len + CRC_LEN + signature_len;
        if bytes.len() < frame_len {
            return Candidate::Incomplete;
        }
        let message_id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
        if MavMessage::default_message_from_id(message_id).is_none() {
            self.counters.unknown_messages += 1;
            return Candidate::Reject;
        }
        let crc_at = HEADER_LEN + payload_len;
        let expected = u16::from_le_bytes([bytes[crc_at], bytes[crc_at + 1]]);
        let actual = mavlink::calculate_crc(&bytes[1..crc_at], MavMessage::extra_crc(message_id));
        if actual != expected {
            self.counters.crc_errors += 1;
            return Candidate::Reject;
        }
        Candidate::Frame(frame_len)
    }
}

/// The verdict on a CRC-checked frame's signature.
fn check_signature(signing: Option<&SigningData>, frame: &[u8]) -> Signature {
    if frame[2] & IFLAG_SIGNED == 0 {
        return Signature::Unsigned;
    }
    let Some(signing) = signing else {
        return Signature::Unchecked;
    };
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
    if signing.verify_signature(&raw) {
        Signature::Valid
    } else {
        Signature::Invalid
    }
}

/// A CRC-checked frame → its message, or a counted parse error with the frame's bytes.
fn parse(
    counters: &mut DecodeCounters,
    frame: &[u8],
    signature: Signature,
) -> Result<Frame, RawFrame> {
    let payload_len = usize::from(frame[1]);
    let message_id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let payload = &frame[HEADER_LEN..HEADER_LEN + payload_len];
    match MavMessage::parse(MavlinkVersion::V2, message_id, payload) {
        Ok(message) => {
            counters.frames += 1;
            Ok(Frame {
                system_id: frame[5],
                component_id: frame[6],
                sequence: frame[4],
                message,
                signature,
            })
        }
        Err(e) => {
            counters.parse_errors += 1;
            tracing::debug!(message_id, error = %e, "MAVLink frame with a valid CRC did not parse");
            Err(RawFrame {
                system_id: frame[5],
                component_id: frame[6],
                message_id,
                payload: payload.to_vec(),
                signature,
            })
        }
    }
}

#[cfg(test)]
mod fuzz;
#[cfg(test)]
mod tests;
