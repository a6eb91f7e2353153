//! Faults that can be injected into an emulated drive, and what they do to its answers.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Reply delay of [`Fault::LateReply`] when none is given: longer than any sane reply timeout.
pub const DEFAULT_LATE_REPLY_DELAY: Duration = Duration::from_millis(60);
/// Delay of [`Fault::LateAnswer`] when none is given: past the tilt-driver's `reply_margin_s`
/// (20 ms) and its `resync_quiet_s` (10 ms) together, as in the driver's issue 8.
pub const DEFAULT_LATE_ANSWER_DELAY: Duration = Duration::from_millis(45);
/// Silence of [`Fault::BrownOut`] when none is given.
pub const DEFAULT_BROWN_OUT_SILENCE: Duration = Duration::from_millis(100);

/// One injectable fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The drive executes commands but sends nothing back.
    NoReply,
    /// Every answer is replaced by non-ASCII noise (as a baud-rate mismatch produces), ended by
    /// CR LF.
    Garbage,
    /// Every answer leaves this much later than the byte timing allows (a slow pipe: the
    /// answers keep their spacing and their order).
    LateReply { delay: Duration },
    /// The next answer, and only it, leaves this much late; the answers after it queue behind
    /// it, as behind a drive or an adapter that stalled once. The fault then clears itself.
    LateAnswer { delay: Duration },
    /// One byte, at a seeded random place, is missing from every answer.
    DroppedByte,
    /// The housing is too hot: the drive disables itself and refuses to move.
    Overtemperature,
    /// The shaft is blocked and `OST` reports a deviation error.
    DeviationError,
    /// The device is gone: alone on its port, the pseudo-terminal disappears; on a shared
    /// line, the node neither hears nor answers.
    Vanish,
    /// The supply sags: the drive is deaf and mute for `silence` (its shaft stops, disabled),
    /// then starts again in its power-on state: its power-on `ANSW` (1 as shipped), disabled,
    /// target 0 and its position counter 0 wherever the shaft stands, the speed, acceleration
    /// and limits it was shipped with. Its node number and baud rate are kept (EEPROM). The
    /// fault then clears itself.
    BrownOut { silence: Duration },
}

/// A fault without its parameters, to clear it or to name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    NoReply,
    Garbage,
    LateReply,
    DroppedByte,
    Overtemperature,
    DeviationError,
    Vanish,
    LateAnswer,
    BrownOut,
}

impl FaultKind {
    pub const ALL: [FaultKind; 9] = [
        FaultKind::NoReply,
        FaultKind::Garbage,
        FaultKind::LateReply,
        FaultKind::DroppedByte,
        FaultKind::Overtemperature,
        FaultKind::DeviationError,
        FaultKind::Vanish,
        FaultKind::LateAnswer,
        FaultKind::BrownOut,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FaultKind::NoReply => "no-reply",
            FaultKind::Garbage => "garbage",
            FaultKind::LateReply => "late",
            FaultKind::DroppedByte => "drop-byte",
            FaultKind::Overtemperature => "overtemperature",
            FaultKind::DeviationError => "deviation",
            FaultKind::Vanish => "vanish",
            FaultKind::LateAnswer => "late-once",
            FaultKind::BrownOut => "brown-out",
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A fault name that is not one of [`FaultKind::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown fault `{0}` (known: no-reply, garbage, late, late-once, drop-byte, overtemperature, deviation, vanish, brown-out)")]
pub struct UnknownFault(pub String);

impl FromStr for FaultKind {
    type Err = UnknownFault;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FaultKind::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownFault(s.to_string()))
    }
}

impl Fault {
    pub fn kind(&self) -> FaultKind {
        match self {
            Fault::NoReply => FaultKind::NoReply,
            Fault::Garbage => FaultKind::Garbage,
            Fault::LateReply { .. } => FaultKind::LateReply,
            Fault::DroppedByte => FaultKind::DroppedByte,
            Fault::Overtemperature => FaultKind::Overtemperature,
            Fault::DeviationError => FaultKind::DeviationError,
            Fault::Vanish => FaultKind::Vanish,
            Fault::LateAnswer { .. } => FaultKind::LateAnswer,
            Fault::BrownOut { .. } => FaultKind::BrownOut,
        }
    }
}

/// The faults that change a drive's answers on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireFaults {
    pub no_reply: bool,
    pub garbage: bool,
    pub late: Option<Duration>,
    /// The stall before the next answer ([`Fault::LateAnswer`]), taken by that answer.
    pub late_once: Option<Duration>,
    pub dropped_byte: bool,
    /// Vanished from a shared line: deaf and mute.
    pub absent: bool,
}

/// What leaves the drive for one answer line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireAnswer {
    pub bytes: Vec<u8>,
    /// Added to this answer alone ([`Fault::LateReply`]).
    pub extra_delay: Duration,
    /// The line is held this long before the answer starts ([`Fault::LateAnswer`]).
    pub stall: Duration,
}

impl WireFaults {
    /// The bytes that actually leave for an answer `line`, and their delays; `None` if nothing
    /// leaves. A pending [`Fault::LateAnswer`] is used up by the first answer that leaves.
    pub fn apply(&mut self, line: &str, rng: &mut ChaCha8Rng) -> Option<WireAnswer> {
        if self.no_reply || self.absent {
            return None;
        }
        let mut bytes = if self.garbage {
            let mut noise: Vec<u8> = (0..line.len().max(1))
                .map(|_| rng.random_range(0x80..=0xFF))
                .collect();
            noise.extend_from_slice(b"\r\n");
            noise
        } else {
            let mut text = line.as_bytes().to_vec();
            text.extend_from_slice(b"\r\n");
            text
        };
        if self.dropped_byte {
            let at = rng.random_range(0..bytes.len());
            bytes.remove(at);
        }
        Some(WireAnswer {
            bytes,
            extra_delay: self.late.unwrap_or(Duration::ZERO),
            stall: self.late_once.take().unwrap_or(Duration::ZERO),
        })
    }
}

/// Two drives answering at once on one line: the line idles high and any transmitter pulls it
/// low, so the receiver sees the bitwise AND of the overlapping bytes.
pub fn collide(replies: &[Vec<u8>]) -> Vec<u8> {
    let length = replies.iter().map(Vec::len).max().unwrap_or(0);
    (0..length)
        .map(|i| {
            replies
                .iter()
                .fold(0xFF, |acc, r| acc & r.get(i).copied().unwrap_or(0xFF))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn faults_change_the_answer_as_documented() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut clean = WireFaults::default();
        let answer = clean.apply("OK", &mut rng).unwrap();
        assert_eq!(answer.bytes, b"OK\r\n".to_vec());
        assert_eq!(
            (answer.extra_delay, answer.stall),
            (Duration::ZERO, Duration::ZERO)
        );
        let mut mute = WireFaults {
            no_reply: true,
            ..clean
        };
        assert_eq!(mute.apply("OK", &mut rng), None);
        let mut noisy = WireFaults {
            garbage: true,
            ..clean
        };
        let bytes = noisy.apply("12345", &mut rng).unwrap().bytes;
        assert!(bytes.ends_with(b"\r\n"));
        assert!(bytes[..bytes.len() - 2].iter().all(|b| *b >= 0x80));
        let mut lossy = WireFaults {
            dropped_byte: true,
            late: Some(Duration::from_millis(5)),
            ..clean
        };
        let answer = lossy.apply("12345", &mut rng).unwrap();
        assert_eq!(answer.bytes.len(), 6);
        assert_eq!(answer.extra_delay, Duration::from_millis(5));
        let mut stalled = WireFaults {
            late_once: Some(Duration::from_millis(45)),
            ..clean
        };
        assert_eq!(
            stalled.apply("1", &mut rng).unwrap().stall,
            Duration::from_millis(45)
        );
        assert_eq!(
            stalled.apply("2", &mut rng).unwrap().stall,
            Duration::ZERO,
            "once"
        );
    }

    #[test]
    fn a_collision_is_the_and_of_the_answers() {
        let a = b"OK\r\n".to_vec();
        let b = b"12\r\n".to_vec();
        let c = collide(&[a, b]);
        assert_eq!(c, vec![b'O' & b'1', b'K' & b'2', b'\r', b'\n']);
        assert_eq!("Drop-Byte".parse::<FaultKind>(), Ok(FaultKind::DroppedByte));
        assert_eq!("brown-out".parse::<FaultKind>(), Ok(FaultKind::BrownOut));
        assert_eq!("late-once".parse::<FaultKind>(), Ok(FaultKind::LateAnswer));
        assert!("melted".parse::<FaultKind>().is_err());
    }
}
