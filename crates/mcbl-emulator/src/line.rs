//! One serial line and the drives on it, without any timing: bytes from the host go in,
//! answers come out. The pty server adds the byte timing; tests and in-memory fakes use it as
//! is.

use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::drive::Drive;
use crate::fault::{collide, Fault, FaultKind, WireAnswer, WireFaults};
use crate::frame::{parse_frame, FrameAssembler, HostFrame};

/// Bytes the recorder keeps per line before it stops recording (a guard for long benches).
pub const RECORD_LIMIT_BYTES: usize = 16 << 20;

/// An answer leaving the line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    pub bytes: Vec<u8>,
    /// Added to the byte timing (a late-reply fault).
    pub extra_delay: Duration,
    /// The line is held this long before the answer starts (a late-answer fault): the answers
    /// after it wait behind it.
    pub stall: Duration,
    /// The frame it answers; `None` for an asynchronous notification.
    pub request: Option<HostFrame>,
}

impl Outgoing {
    fn new(answer: WireAnswer, request: Option<HostFrame>) -> Self {
        Self {
            bytes: answer.bytes,
            extra_delay: answer.extra_delay,
            stall: answer.stall,
            request,
        }
    }
}

pub use crate::record::{ReceiveLog, SentAnswer};

/// A drive on a line, with its name and injected faults.
pub struct EmulatedDrive {
    pub name: String,
    pub drive: Drive,
    pub wire: WireFaults,
    /// Seconds of a brown-out left: until then the drive neither hears nor answers.
    pub power_back_in_s: Option<f64>,
}

impl EmulatedDrive {
    fn hears(&self, node: Option<u8>) -> bool {
        !self.wire.absent && self.power_back_in_s.is_none() && self.drive.is_addressed(node)
    }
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
                    power_back_in_s: None,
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
            Fault::LateAnswer { delay } => d.wire.late_once = Some(delay),
            Fault::BrownOut { silence } => {
                d.drive.lose_power();
                d.power_back_in_s = Some(silence.as_secs_f64());
            }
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
            FaultKind::LateAnswer => d.wire.late_once = None,
            // The supply comes back now: the reset is what a brown-out is.
            FaultKind::BrownOut => {
                if d.power_back_in_s.take().is_some() {
                    d.drive.power_up();
                }
            }
        }
    }

    /// Whether drive `index` still has the fault: the one-shot faults (a late answer, a
    /// brown-out) clear themselves once they have happened.
    pub fn has(&self, index: usize, kind: FaultKind) -> bool {
        let Some(d) = self.drives.get(index) else {
            return false;
        };
        let s = d.drive.snapshot();
        match kind {
            FaultKind::NoReply => d.wire.no_reply,
            FaultKind::Garbage => d.wire.garbage,
            FaultKind::LateReply => d.wire.late.is_some(),
            FaultKind::DroppedByte => d.wire.dropped_byte,
            FaultKind::Overtemperature => s.status_bits & crate::drive::ost::OVERTEMPERATURE != 0,
            FaultKind::DeviationError => s.status_bits & crate::drive::ost::DEVIATION_ERROR != 0,
            FaultKind::Vanish => d.wire.absent,
            FaultKind::LateAnswer => d.wire.late_once.is_some(),
            FaultKind::BrownOut => d.power_back_in_s.is_some(),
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
        let mut replies: Vec<WireAnswer> = Vec::new();
        for d in &mut self.drives {
            if !d.hears(node) {
                continue;
            }
            let answer = match &parsed {
                Ok(frame) => d.drive.execute(frame),
                Err(bad) => d.drive.reject(bad.error),
            };
            if let Some(wire) = answer.and_then(|a| d.wire.apply(&a, &mut self.rng)) {
                replies.push(wire);
            }
        }
        let request = parsed.ok();
        match replies.len() {
            0 => None,
            1 => replies.pop().map(|a| Outgoing::new(a, request)),
            _ => {
                let bytes: Vec<Vec<u8>> = replies.iter().map(|r| r.bytes.clone()).collect();
                let longest = |f: fn(&WireAnswer) -> Duration| replies.iter().map(f).max();
                let merged = WireAnswer {
                    bytes: collide(&bytes),
                    extra_delay: longest(|r| r.extra_delay).unwrap_or_default(),
                    stall: longest(|r| r.stall).unwrap_or_default(),
                };
                Some(Outgoing::new(merged, request))
            }
        }
    }

    /// Advances every shaft by `dt_s`, and the brown-outs towards their end; returns the
    /// asynchronous notifications that fired.
    pub fn advance(&mut self, dt_s: f64) -> Vec<Outgoing> {
        let mut out = Vec::new();
        for d in &mut self.drives {
            let note = d.drive.advance(dt_s);
            if let Some(left) = &mut d.power_back_in_s {
                *left -= dt_s.max(0.0);
                if *left <= 0.0 {
                    d.power_back_in_s = None;
                    d.drive.power_up();
                }
                continue;
            }
            if let Some(wire) = note.and_then(|n| d.wire.apply(&n, &mut self.rng)) {
                out.push(Outgoing::new(wire, None));
            }
        }
        out
    }
}
