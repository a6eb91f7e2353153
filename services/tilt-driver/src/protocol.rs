//! The MCBL ASCII protocol, host side: frames out, answer lines in (manual chapter 5: a frame is
//! `[node]COMMAND[argument]<CR>`, an answer or asynchronous event is text ended by `<CR><LF>`).

/// Longest answer line accepted; longer input is garbage (`VER` is the longest real answer).
pub const MAX_LINE_BYTES: usize = 80;
/// Longest numeric answer: sign, ten digits, CR LF.
pub const NUMBER_ANSWER_BYTES: usize = 13;
/// `OK` CR LF.
pub const OK_ANSWER_BYTES: usize = 4;

/// The bytes of one command.
pub fn frame(node: Option<u8>, command: &str, argument: Option<i64>) -> Vec<u8> {
    let mut text = String::with_capacity(16);
    if let Some(n) = node {
        text.push_str(&n.to_string());
    }
    text.push_str(command);
    if let Some(a) = argument {
        text.push_str(&a.to_string());
    }
    text.push('\r');
    text.into_bytes()
}

/// The four error answers of `ANSW2` (manual chapter 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorAnswer {
    UnknownCommand,
    InvalidParameter,
    CommandNotAvailable,
    /// `Overtemperature – drive disabled`.
    Overtemperature,
}

/// One well-formed answer line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    Ok,
    Number(i64),
    /// `GTYP`, `GSER`, `VER`: any other printable text.
    Text(String),
    /// An asynchronous event: `p` (position attained, `NP`) or `v` (speed reached, `NV`).
    Notification(char),
    Error(ErrorAnswer),
}

/// Why a line is not an answer of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Malformed {
    /// A byte outside printable ASCII.
    #[error("a byte outside printable ASCII")]
    NotAscii,
    /// LF without the CR before it.
    #[error("LF without CR")]
    MissingCr,
    /// A CR inside the line (a lost LF merged two answers).
    #[error("CR inside a line")]
    StrayCr,
    /// Longer than [`MAX_LINE_BYTES`] before its CR LF.
    #[error("line longer than {MAX_LINE_BYTES} bytes")]
    TooLong,
    /// An empty line.
    #[error("empty line")]
    Empty,
    /// Digits that do not fit the drive's 32-bit values.
    #[error("number out of the 32-bit range")]
    NumberOutOfRange,
}

/// Classifies one line, without its CR LF.
pub fn classify(line: &[u8]) -> Result<Answer, Malformed> {
    if line.is_empty() {
        return Err(Malformed::Empty);
    }
    // The manual prints an en dash in this answer; whatever byte the firmware sends there, the
    // word identifies it.
    if line.len() >= 15 && line[..15].eq_ignore_ascii_case(b"overtemperature") {
        return Ok(Answer::Error(ErrorAnswer::Overtemperature));
    }
    if !line.iter().all(|b| (0x20..=0x7E).contains(b)) {
        return Err(Malformed::NotAscii);
    }
    let text = std::str::from_utf8(line).map_err(|_| Malformed::NotAscii)?;
    let errors = [
        ("unknown command", ErrorAnswer::UnknownCommand),
        ("invalid parameter", ErrorAnswer::InvalidParameter),
        ("command not available", ErrorAnswer::CommandNotAvailable),
    ];
    if let Some((_, e)) = errors.iter().find(|(t, _)| text.eq_ignore_ascii_case(t)) {
        return Ok(Answer::Error(*e));
    }
    match text {
        "OK" => return Ok(Answer::Ok),
        "p" | "v" => return Ok(Answer::Notification(text.chars().next().unwrap_or('p'))),
        _ => {}
    }
    let digits = text.strip_prefix(['-', '+']).unwrap_or(text);
    if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
        return text
            .parse::<i64>()
            .ok()
            .filter(|v| i32::try_from(*v).is_ok())
            .map(Answer::Number)
            .ok_or(Malformed::NumberOutOfRange);
    }
    Ok(Answer::Text(text.to_string()))
}

/// Splits received bytes into classified lines.
#[derive(Debug, Default)]
pub struct LineSplitter {
    buffer: Vec<u8>,
    /// The tail of an overlong line is still coming: it is discarded up to its LF.
    discarding: bool,
}

impl LineSplitter {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Bytes received but not yet part of a complete line.
    pub fn buffered(&self) -> usize {
        self.buffer.len()
    }

    /// Drops the line in progress, up to its LF: its tail must not pass for a line of its own.
    pub fn drop_partial(&mut self) {
        if !self.buffer.is_empty() {
            self.buffer.clear();
            self.discarding = true;
        }
    }

    /// The next complete line, classified.
    pub fn next_line(&mut self) -> Option<Result<Answer, Malformed>> {
        let Some(lf) = self.buffer.iter().position(|b| *b == b'\n') else {
            if text_len(&self.buffer) > MAX_LINE_BYTES {
                self.buffer.clear();
                let first = !self.discarding;
                self.discarding = true;
                return first.then_some(Err(Malformed::TooLong));
            }
            return None;
        };
        let line: Vec<u8> = self.buffer.drain(..=lf).collect();
        if std::mem::take(&mut self.discarding) {
            return self.next_line();
        }
        let body = &line[..line.len() - 1];
        // The same limit as above, or the answer would depend on how the bytes were read.
        if text_len(body) > MAX_LINE_BYTES {
            return Some(Err(Malformed::TooLong));
        }
        let Some(body) = body.strip_suffix(b"\r") else {
            return Some(Err(Malformed::MissingCr));
        };
        if body.contains(&b'\r') {
            return Some(Err(Malformed::StrayCr));
        }
        Some(classify(body))
    }
}

/// The length of a line's text, not counting the CR that may end it: a CR still waiting for
/// its LF does not make the longest answer too long.
fn text_len(line: &[u8]) -> usize {
    line.len() - usize::from(line.ends_with(b"\r"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_carry_node_command_argument_and_cr() {
        assert_eq!(frame(None, "POS", None), b"POS\r");
        assert_eq!(frame(Some(3), "LA", Some(-768_000)), b"3LA-768000\r");
        assert_eq!(frame(Some(12), "M", None), b"12M\r");
    }

    #[test]
    fn answers_are_classified_as_the_manual_lists_them() {
        assert_eq!(classify(b"OK"), Ok(Answer::Ok));
        assert_eq!(classify(b"98956"), Ok(Answer::Number(98956)));
        assert_eq!(classify(b"-12"), Ok(Answer::Number(-12)));
        assert_eq!(classify(b"p"), Ok(Answer::Notification('p')));
        assert_eq!(
            classify(b"Invalid parameter"),
            Ok(Answer::Error(ErrorAnswer::InvalidParameter))
        );
        for overheated in [
            "Overtemperature \u{2013} drive disabled".as_bytes(),
            b"Overtemperature - drive disabled",
        ] {
            assert_eq!(
                classify(overheated),
                Ok(Answer::Error(ErrorAnswer::Overtemperature))
            );
        }
        assert_eq!(
            classify(b"MCBL 3002 S RS"),
            Ok(Answer::Text("MCBL 3002 S RS".into()))
        );
        assert_eq!(classify(&[0xC3, 0x9F]), Err(Malformed::NotAscii));
        assert_eq!(classify(b"99999999999"), Err(Malformed::NumberOutOfRange));
        assert_eq!(classify(b""), Err(Malformed::Empty));
    }

    #[test]
    fn the_splitter_resyncs_at_each_lf_after_garbage() {
        let mut s = LineSplitter::default();
        s.push(b"12\r\nOK\n\xff\xfe\r\n7\rOK\r\n-5");
        assert_eq!(s.next_line(), Some(Ok(Answer::Number(12))));
        assert_eq!(s.next_line(), Some(Err(Malformed::MissingCr)));
        assert_eq!(s.next_line(), Some(Err(Malformed::NotAscii)));
        assert_eq!(s.next_line(), Some(Err(Malformed::StrayCr)));
        assert_eq!(s.next_line(), None);
        assert_eq!(s.buffered(), 2);
        s.push(b"\r\n");
        assert_eq!(s.next_line(), Some(Ok(Answer::Number(-5))));
    }

    #[test]
    fn an_overlong_line_is_reported_once_and_dropped_to_its_lf() {
        let mut s = LineSplitter::default();
        s.push(&[b'x'; MAX_LINE_BYTES + 1]);
        assert_eq!(s.next_line(), Some(Err(Malformed::TooLong)));
        s.push(&[b'x'; MAX_LINE_BYTES + 1]);
        assert_eq!(s.next_line(), None);
        s.push(b"xx\r\nOK\r\n");
        assert_eq!(s.next_line(), Some(Ok(Answer::Ok)));
    }

    #[test]
    fn a_dropped_partial_line_takes_its_tail_with_it() {
        let mut s = LineSplitter::default();
        s.push(b"-366");
        s.drop_partial();
        s.push(b"69\r\n12\r\n");
        assert_eq!(s.next_line(), Some(Ok(Answer::Number(12))));
        assert_eq!(s.next_line(), None);
    }

    // Found by tests/fuzz.rs: the length was checked only while a line waited for its LF, so
    // an overlong line that came in one read with its CR LF passed as text (or, without its CR,
    // as a missing CR), and the same bytes in two reads were too long.
    #[test]
    fn an_overlong_line_is_too_long_even_when_its_lf_comes_in_the_same_read() {
        let long = [b'x'; MAX_LINE_BYTES + 1];
        for line in [[&long[..], b"\r\n"].concat(), [&long[..], b"\n"].concat()] {
            let mut whole = LineSplitter::default();
            whole.push(&line);
            assert_eq!(whole.next_line(), Some(Err(Malformed::TooLong)));
            let mut split = LineSplitter::default();
            split.push(&line[..MAX_LINE_BYTES + 1]);
            assert_eq!(split.next_line(), Some(Err(Malformed::TooLong)));
            split.push(&line[MAX_LINE_BYTES + 1..]);
            assert_eq!(split.next_line(), None);
        }
    }

    // The same bug from the other side, also found by tests/fuzz.rs: the longest answer was
    // too long when its LF came a read after its CR.
    #[test]
    fn the_longest_answer_is_read_whether_its_cr_and_lf_come_together_or_apart() {
        let mut line = vec![b'x'; MAX_LINE_BYTES];
        line.extend_from_slice(b"\r\n");
        for cut in [MAX_LINE_BYTES, MAX_LINE_BYTES + 1, line.len()] {
            let mut s = LineSplitter::default();
            s.push(&line[..cut]);
            let early = s.next_line();
            s.push(&line[cut..]);
            let readings: Vec<_> = early.into_iter().chain(s.next_line()).collect();
            let longest = Ok(Answer::Text("x".repeat(MAX_LINE_BYTES)));
            assert_eq!(readings, [longest], "cut after {cut} bytes");
        }
    }
}
