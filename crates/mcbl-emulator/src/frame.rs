//! Host frames as a drive reads them: `[node]COMMAND[argument]<CR>`, spaces ignored, case
//! ignored (manual, chapter 5 preamble).

/// Longest frame the emulated drive buffers; longer input is discarded up to the next CR.
pub const MAX_FRAME_BYTES: usize = 64;

/// One command from the host, as parsed by a drive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostFrame {
    /// The node number in front of the command; `None` addresses every drive on the line.
    pub node: Option<u8>,
    /// The command letters, upper case.
    pub command: String,
    /// The numeric argument, if any.
    pub argument: Option<i64>,
}

/// A frame that cannot be executed, and the node it was meant for (as far as it could be read).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{error}")]
pub struct BadFrame {
    pub node: Option<u8>,
    pub error: FrameError,
}

/// Why a frame cannot be executed. Each maps onto one of the manual's error strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// No command letters, or bytes that are not ASCII: `Unknown command`.
    #[error("unknown command")]
    UnknownCommand,
    /// The text after the command letters is not a decimal integer: `Invalid parameter`.
    #[error("invalid parameter")]
    InvalidParameter,
    /// The node number is above 255: no drive can be meant, so none answers.
    #[error("node number out of range")]
    NodeOutOfRange,
}

/// Parses the bytes of one frame, without its CR.
pub fn parse_frame(raw: &[u8]) -> Result<HostFrame, BadFrame> {
    let bad = |node, error| BadFrame { node, error };
    let text: Vec<u8> = raw
        .iter()
        .copied()
        .filter(|b| *b != b' ' && *b != b'\n')
        .map(|b| b.to_ascii_uppercase())
        .collect();
    if !text.iter().all(|b| b.is_ascii_graphic()) {
        return Err(bad(None, FrameError::UnknownCommand));
    }
    let digits_end = text
        .iter()
        .position(|b| !b.is_ascii_digit())
        .unwrap_or(text.len());
    let node = if digits_end == 0 {
        None
    } else {
        let value: u32 = std::str::from_utf8(&text[..digits_end])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or(bad(None, FrameError::NodeOutOfRange))?;
        Some(u8::try_from(value).map_err(|_| bad(None, FrameError::NodeOutOfRange))?)
    };
    let rest = &text[digits_end..];
    let letters_end = rest
        .iter()
        .position(|b| !b.is_ascii_alphabetic())
        .unwrap_or(rest.len());
    if letters_end == 0 {
        return Err(bad(node, FrameError::UnknownCommand));
    }
    let command = String::from_utf8_lossy(&rest[..letters_end]).into_owned();
    let argument_text = &rest[letters_end..];
    let argument = if argument_text.is_empty() {
        None
    } else {
        Some(parse_integer(argument_text).ok_or(bad(node, FrameError::InvalidParameter))?)
    };
    Ok(HostFrame {
        node,
        command,
        argument,
    })
}

fn parse_integer(text: &[u8]) -> Option<i64> {
    let (sign, digits) = match text.first() {
        Some(b'-') => (-1, &text[1..]),
        Some(b'+') => (1, &text[1..]),
        _ => (1, text),
    };
    if digits.is_empty() || !digits.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let magnitude: i64 = std::str::from_utf8(digits).ok()?.parse().ok()?;
    Some(sign * magnitude)
}

/// Collects host bytes into frames at each CR.
#[derive(Debug, Default)]
pub struct FrameAssembler {
    buffer: Vec<u8>,
    overflowed: bool,
}

impl FrameAssembler {
    /// Feeds one byte; returns the frame's bytes when a CR completes it. An overlong frame is
    /// dropped whole: a real drive's buffer overflows and the command is lost.
    pub fn push(&mut self, byte: u8) -> Option<Vec<u8>> {
        if byte == b'\r' {
            let overflowed = std::mem::take(&mut self.overflowed);
            let frame = std::mem::take(&mut self.buffer);
            return (!overflowed).then_some(frame);
        }
        if self.buffer.len() >= MAX_FRAME_BYTES {
            self.overflowed = true;
            self.buffer.clear();
        }
        if !self.overflowed {
            self.buffer.push(byte);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_command_and_argument_are_split_ignoring_spaces_and_case() {
        let frame = parse_frame(b"3 la -1 200").unwrap();
        assert_eq!(frame.node, Some(3));
        assert_eq!(frame.command, "LA");
        assert_eq!(frame.argument, Some(-1200));
        let frame = parse_frame(b"POS").unwrap();
        assert_eq!((frame.node, frame.argument), (None, None));
        assert_eq!(
            parse_frame(b"+12").unwrap_err().error,
            FrameError::UnknownCommand
        );
        let bad = parse_frame(b"4LA1.5").unwrap_err();
        assert_eq!(
            (bad.node, bad.error),
            (Some(4), FrameError::InvalidParameter)
        );
    }

    #[test]
    fn malformed_frames_map_to_the_manual_errors() {
        assert_eq!(
            parse_frame(b"").unwrap_err().error,
            FrameError::UnknownCommand
        );
        assert_eq!(
            parse_frame(b"12").unwrap_err().error,
            FrameError::UnknownCommand
        );
        assert_eq!(
            parse_frame(b"LA12x").unwrap_err().error,
            FrameError::InvalidParameter
        );
        assert_eq!(
            parse_frame(b"LA-").unwrap_err().error,
            FrameError::InvalidParameter
        );
        assert_eq!(
            parse_frame(b"256POS").unwrap_err().error,
            FrameError::NodeOutOfRange
        );
        assert_eq!(
            parse_frame(&[b'P', 0xB0, b'S']).unwrap_err().error,
            FrameError::UnknownCommand
        );
        assert_eq!(
            parse_frame(b"LA99999999999999999999").unwrap_err().error,
            FrameError::InvalidParameter
        );
    }

    #[test]
    fn assembler_splits_at_cr_and_drops_overlong_frames() {
        let mut assembler = FrameAssembler::default();
        let mut frames = Vec::new();
        let mut input = b"POS\rEN\r".to_vec();
        input.extend(std::iter::repeat_n(b'A', MAX_FRAME_BYTES + 5));
        input.extend(b"\rGN\r");
        for byte in input {
            if let Some(frame) = assembler.push(byte) {
                frames.push(frame);
            }
        }
        assert_eq!(
            frames,
            vec![b"POS".to_vec(), b"EN".to_vec(), b"GN".to_vec()]
        );
    }
}
