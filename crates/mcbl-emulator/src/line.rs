//! One serial line and the drives on it, without any timing: bytes from the host go in,
//! answers come out. The pty server adds the byte timing; tests and in-memory fakes use it as
//! is.

use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::drive::Drive;
use crate::fault::{collide, Fault, FaultKind, WireFaults};
use crate::frame::{parse_frame, FrameAssembler, HostFrame};

/// Bytes the recorder keeps per line before it stops recording (a guard for long benches).
pub const RECORD_LIMIT_BYTES: usize = 16 << 20;

/// An answer leaving the line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    pub bytes: Vec<u8>,
    /// Added to the byte timing (a late-reply fault).
    pub extra_delay: Duration,
}

/// Everything the host sent on a line, for tests to assert on.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReceiveLog {
    /// Every byte, in order.
    pub bytes: Vec<u8>,
    /// Every frame that parsed.
    pub frames: Vec<HostFrame>,
}

/// A drive on a line, with its name and injected faults.
pub struct EmulatedDrive {
    pub name: String,
    pub drive: Drive,
    pub wire: WireFaults,
}

/// The drives sharing one line.
pub struct LineCore {
    drives: Vec<EmulatedDrive>,
    assembler: FrameAssembler,
    rng: ChaCha8Rng,
    log: ReceiveLog,
}

impl LineCore {
    /// `seed` drives the garbage and dropped-byte faults, so a run can be repeated.
    pub fn new(drives: Vec<(String, Drive)>, seed: u64) -> Self {
        Self {
            drives: drives
                .into_iter()
                .map(|(name, drive)| EmulatedDrive {
                    name,
                    drive,
                    wire: WireFaults::default(),
                })
                .collect(),
            assembler: FrameAssembler::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            log: ReceiveLog::default(),
        }
    }

    pub fn drives(&self) -> &[EmulatedDrive] {
        &self.drives
    }

    pub fn drive_index(&self, name: &str) -> Option<usize> {
        self.drives.iter().position(|d| d.name == name)
    }

    pub fn drive(&self, index: usize) -> Option<&Drive> {
        self.drives.get(index).map(|d| &d.drive)
    }

    pub fn drive_mut(&mut self, index: usize) -> Option<&mut Drive> {
        self.drives.get_mut(index).map(|d| &mut d.drive)
    }

    pub fn log(&self) -> &ReceiveLog {
        &self.log
    }

    pub fn clear_log(&mut self) {
        self.log = ReceiveLog::default();
    }

    /// Injects a fault into drive `index`. [`Fault::Vanish`] here only makes the node deaf and
    /// mute; the server removes the pseudo-terminal of a drive alone on its line.
    pub fn inject(&mut self, index: usize, fault: Fault) {
        let Some(d) = self.drives.get_mut(index) else {
            return;
        };
        match fault {
            Fault::NoReply => d.wire.no_reply = true,
            Fault::Garbage => d.wire.garbage = true,
            Fault::LateReply { delay } => d.wire.late = Some(delay),
            Fault::DroppedByte => d.wire.dropped_byte = true,
            Fault::Overtemperature => d.drive.set_overtemperature(true),
            Fault::DeviationError => d.drive.set_deviation_error(true),
            Fault::Vanish => d.wire.absent = true,
        }
    }

    pub fn clear(&mut self, index: usize, kind: FaultKind) {
        let Some(d) = self.drives.get_mut(index) else {
            return;
        };
        match kind {
            FaultKind::NoReply => d.wire.no_reply = false,
            FaultKind::Garbage => d.wire.garbage = false,
            FaultKind::LateReply => d.wire.late = None,
            FaultKind::DroppedByte => d.wire.dropped_byte = false,
            FaultKind::Overtemperature => d.drive.set_overtemperature(false),
            FaultKind::DeviationError => d.drive.set_deviation_error(false),
            FaultKind::Vanish => d.wire.absent = false,
        }
    }

    /// Feeds host bytes; returns the answers of every frame they complete, in order.
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for &byte in bytes {
            out.extend(self.receive_byte(byte));
        }
        out
    }

    /// Feeds one host byte; returns the answer if it completed a frame that gets one.
    pub fn receive_byte(&mut self, byte: u8) -> Option<Outgoing> {
        if self.log.bytes.len() < RECORD_LIMIT_BYTES {
            self.log.bytes.push(byte);
        }
        let raw = self.assembler.push(byte)?;
        if raw.iter().all(|b| *b == b' ' || *b == b'\n') {
            return None;
        }
        let parsed = parse_frame(&raw);
        let node = match &parsed {
            Ok(frame) => {
                if self.log.frames.len() < RECORD_LIMIT_BYTES / 16 {
                    self.log.frames.push(frame.clone());
                }
                frame.node
            }
            Err(bad) => bad.node,
        };
        let mut replies = Vec::new();
        let mut delay = Duration::ZERO;
        for d in &mut self.drives {
            if d.wire.absent || !d.drive.is_addressed(node) {
                continue;
            }
            let answer = match &parsed {
                Ok(frame) => d.drive.execute(frame),
                Err(bad) => d.drive.reject(bad.error),
            };
            if let Some((bytes, extra)) = answer.and_then(|a| d.wire.apply(&a, &mut self.rng)) {
                replies.push(bytes);
                delay = delay.max(extra);
            }
        }
        match replies.len() {
            0 => None,
            1 => replies.pop().map(|bytes| Outgoing {
                bytes,
                extra_delay: delay,
            }),
            _ => Some(Outgoing {
                bytes: collide(&replies),
                extra_delay: delay,
            }),
        }
    }

    /// Advances every shaft by `dt_s`; returns the asynchronous notifications that fired.
    pub fn advance(&mut self, dt_s: f64) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for d in &mut self.drives {
            if let Some(note) = d.drive.advance(dt_s) {
                if let Some((bytes, extra_delay)) = d.wire.apply(&note, &mut self.rng) {
                    out.push(Outgoing { bytes, extra_delay });
                }
            }
        }
        out
    }
}
