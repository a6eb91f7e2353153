//! Faults that can be injected into an emulated drive, and what they do to its answers.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Reply delay of [`Fault::LateReply`] when none is given: longer than any sane reply timeout.
pub const DEFAULT_LATE_REPLY_DELAY: Duration = Duration::from_millis(60);

/// One injectable fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The drive executes commands but sends nothing back.
    NoReply,
    /// Every answer is replaced by non-ASCII noise (as a baud-rate mismatch produces), ended by
    /// CR LF.
    Garbage,
    /// Every answer leaves this much later than the byte timing allows.
    LateReply { delay: Duration },
    /// One byte, at a seeded random place, is missing from every answer.
    DroppedByte,
    /// The housing is too hot: the drive disables itself and refuses to move.
    Overtemperature,
    /// The shaft is blocked and `OST` reports a deviation error.
    DeviationError,
    /// The device is gone: alone on its port, the pseudo-terminal disappears; on a shared
    /// line, the node neither hears nor answers.
    Vanish,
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
}

impl FaultKind {
    pub const ALL: [FaultKind; 7] = [
        FaultKind::NoReply,
        FaultKind::Garbage,
        FaultKind::LateReply,
        FaultKind::DroppedByte,
        FaultKind::Overtemperature,
        FaultKind::DeviationError,
        FaultKind::Vanish,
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
#[error("unknown fault `{0}` (known: no-reply, garbage, late, drop-byte, overtemperature, deviation, vanish)")]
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
        }
    }
}

/// The faults that change a drive's answers on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireFaults {
    pub no_reply: bool,
    pub garbage: bool,
    pub late: Option<Duration>,
    pub dropped_byte: bool,
    /// Vanished from a shared line: deaf and mute.
    pub absent: bool,
}

impl WireFaults {
    /// The bytes that actually leave for an answer `line`, and the extra delay; `None` if
    /// nothing leaves.
    pub fn apply(&self, line: &str, rng: &mut ChaCha8Rng) -> Option<(Vec<u8>, Duration)> {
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
        Some((bytes, self.late.unwrap_or(Duration::ZERO)))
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
        let clean = WireFaults::default();
        assert_eq!(
            clean.apply("OK", &mut rng),
            Some((b"OK\r\n".to_vec(), Duration::ZERO))
        );
        let mute = WireFaults {
            no_reply: true,
            ..clean
        };
        assert_eq!(mute.apply("OK", &mut rng), None);
        let noisy = WireFaults {
            garbage: true,
            ..clean
        };
        let (bytes, _) = noisy.apply("12345", &mut rng).unwrap();
        assert!(bytes.ends_with(b"\r\n"));
        assert!(bytes[..bytes.len() - 2].iter().all(|b| *b >= 0x80));
        let lossy = WireFaults {
            dropped_byte: true,
            late: Some(Duration::from_millis(5)),
            ..clean
        };
        let (bytes, delay) = lossy.apply("12345", &mut rng).unwrap();
        assert_eq!(bytes.len(), 6);
        assert_eq!(delay, Duration::from_millis(5));
    }

    #[test]
    fn a_collision_is_the_and_of_the_answers() {
        let a = b"OK\r\n".to_vec();
        let b = b"12\r\n".to_vec();
        let c = collide(&[a, b]);
        assert_eq!(c, vec![b'O' & b'1', b'K' & b'2', b'\r', b'\n']);
        assert_eq!("Drop-Byte".parse::<FaultKind>(), Ok(FaultKind::DroppedByte));
        assert!("melted".parse::<FaultKind>().is_err());
    }
}
