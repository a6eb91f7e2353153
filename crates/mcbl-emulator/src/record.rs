//! What the emulator records of a line's traffic, for tests to assert on: every byte the host
//! sent, and (on a pseudo-terminal) every answer with the instants that bound its timing.

use std::time::Instant;

use crate::frame::HostFrame;

/// Everything the host sent on a line.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReceiveLog {
    /// Every byte, in order.
    pub bytes: Vec<u8>,
    /// Every frame that parsed.
    pub frames: Vec<HostFrame>,
}

/// An answer as it left a pseudo-terminal line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SentAnswer {
    /// The frame it answers; `None` for an asynchronous notification.
    pub request: Option<HostFrame>,
    pub bytes: Vec<u8>,
    /// When the request's CR had arrived: the drive sampled what it reports after this.
    pub request_at: Instant,
    /// When the answer's last byte was written: the host can read it from then on.
    pub written_at: Instant,
}

impl SentAnswer {
    /// The answer's text without its CR LF.
    pub fn text(&self) -> String {
        let body = self.bytes.strip_suffix(b"\r\n").unwrap_or(&self.bytes);
        String::from_utf8_lossy(body).into_owned()
    }
}
