//! Seeded fuzzing of the MCBL answer parser: a million random, real and mutated answers, fed to
//! the line splitter in random pieces. Every line must come out once, read as the whole line
//! reads, and every malformed one must be reported as such.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voliro_tilt_driver::protocol::ErrorAnswer::{self, *};
use voliro_tilt_driver::protocol::{classify, Answer, LineSplitter, Malformed, MAX_LINE_BYTES};

const INPUTS: usize = 1_000_000;

type Reading = Result<Answer, Malformed>;

const ERRORS: [(&str, ErrorAnswer); 5] = [
    ("Unknown command", UnknownCommand),
    ("Invalid parameter", InvalidParameter),
    ("Command not available", CommandNotAvailable),
    ("Overtemperature \u{2013} drive disabled", Overtemperature),
    ("Overtemperature - drive disabled", Overtemperature),
];

/// What a line (its bytes before the LF) reads as when it is seen whole: the splitter must
/// agree whatever pieces the line arrived in.
fn whole_line(line: &[u8]) -> Reading {
    let body = line.strip_suffix(b"\r");
    if body.map_or(line.len(), <[u8]>::len) > MAX_LINE_BYTES {
        return Err(Malformed::TooLong);
    }
    let Some(body) = body else {
        return Err(Malformed::MissingCr);
    };
    if body.contains(&b'\r') {
        return Err(Malformed::StrayCr);
    }
    classify(body)
}

fn printable(rng: &mut ChaCha8Rng, len: usize) -> String {
    (0..len)
        .map(|_| char::from(rng.random_range(0x20..=0x7E_u8)))
        .collect()
}

/// An answer a drive sends, CR LF included, and what it means.
fn answer(rng: &mut ChaCha8Rng) -> (Vec<u8>, Answer) {
    let (text, answer) = match rng.random_range(0..6) {
        0 => ("OK".to_string(), Answer::Ok),
        1 => {
            let n: i32 = if rng.random() {
                rng.random()
            } else {
                rng.random_range(-1000..1000)
            };
            (n.to_string(), Answer::Number(n.into()))
        }
        2 => {
            let (text, error) = ERRORS[rng.random_range(0..ERRORS.len())];
            (text.to_string(), Answer::Error(error))
        }
        3 => {
            let c = if rng.random() { 'p' } else { 'v' };
            (c.to_string(), Answer::Notification(c))
        }
        // `GTYP` and `VER` as the emulator answers them.
        4 => {
            let id =
                ["MCBL 3002 S RS", "Version: 4.1 MCBL 3002 (emulated)"][rng.random_range(0..2)];
            (id.to_string(), Answer::Text(id.into()))
        }
        // The prefix keeps random text from reading as a number, `OK`, a notification or an
        // error; the length goes up to the longest line accepted.
        _ => {
            let len = rng.random_range(0..=MAX_LINE_BYTES - 5);
            let text = format!("MCBL {}", printable(rng, len));
            (text.clone(), Answer::Text(text))
        }
    };
    let mut bytes = text.into_bytes();
    bytes.extend_from_slice(b"\r\n");
    (bytes, answer)
}

/// A line that is not an answer of the protocol, CR LF included, and the error it must give.
fn malformed(rng: &mut ChaCha8Rng) -> (Vec<u8>, Malformed) {
    match rng.random_range(0..32) {
        0..=5 => {
            // The word alone identifies the overtemperature answer, whatever follows it.
            let (mut line, _) = loop {
                let a = answer(rng);
                let fits = a.0.len() - 2 < MAX_LINE_BYTES;
                if fits && a.1 != Answer::Error(Overtemperature) {
                    break a;
                }
            };
            let bad = loop {
                let b: u8 = rng.random();
                if !(0x20..=0x7E).contains(&b) && b != b'\r' && b != b'\n' {
                    break b;
                }
            };
            line.insert(rng.random_range(0..=line.len() - 2), bad);
            (line, Malformed::NotAscii)
        }
        6..=11 => {
            let (mut line, _) = answer(rng);
            line.remove(line.len() - 2);
            (line, Malformed::MissingCr)
        }
        12..=17 => {
            // A lost LF merges two answers.
            let (mut line, _) = answer(rng);
            let (second, _) = answer(rng);
            line.pop();
            line.extend_from_slice(&second);
            let body = line.len() - 2;
            let e = if body > MAX_LINE_BYTES {
                Malformed::TooLong
            } else {
                Malformed::StrayCr
            };
            (line, e)
        }
        18..=20 => (b"\r\n".to_vec(), Malformed::Empty),
        21..=25 => {
            let text = if rng.random() {
                // From 2^31 + 1 up: -2^31 is still a 32-bit value.
                let big = i64::from(i32::MAX) + 2 + rng.random_range(0..i64::MAX / 2);
                (if rng.random() { big } else { -big }).to_string()
            } else {
                // 20 digits and more, the first not a zero: beyond even 64 bits.
                let tail: String = (0..rng.random_range(19..MAX_LINE_BYTES))
                    .map(|_| char::from(rng.random_range(b'0'..=b'9')))
                    .collect();
                format!("{}{tail}", rng.random_range(1..=9))
            };
            let line = format!("{text}\r\n").into_bytes();
            (line, Malformed::NumberOutOfRange)
        }
        // Now and then garbage that goes on and on before its line end: reported once, and
        // never held.
        k => {
            let len = match k {
                31 => rng.random_range(400..=4000),
                _ => rng.random_range(MAX_LINE_BYTES + 1..=300),
            };
            let mut line: Vec<u8> = (0..len)
                .map(|_| match rng.random() {
                    b'\n' => b'\r',
                    b => b,
                })
                .collect();
            line.extend_from_slice(b"\r\n");
            (line, Malformed::TooLong)
        }
    }
}

fn random_bytes(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let len = rng.random_range(0..300);
    if rng.random() {
        return (0..len).map(|_| rng.random()).collect();
    }
    // Line ends and printable text often enough to make lines that are nearly answers.
    (0..len)
        .map(|_| match rng.random_range(0..10) {
            0 => b'\r',
            1 => b'\n',
            2 => rng.random(),
            _ => rng.random_range(0x20..=0x7E),
        })
        .collect()
}

fn mutant(rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut bytes = answer(rng).0;
    for _ in 0..rng.random_range(1..=3) {
        let n = bytes.len();
        match rng.random_range(0..6) {
            0 if n > 0 => bytes[rng.random_range(0..n)] ^= 1 << rng.random_range(0..8),
            1 => bytes.insert(rng.random_range(0..=n), rng.random()),
            2 if n > 0 => {
                bytes.remove(rng.random_range(0..n));
            }
            3 => bytes.truncate(rng.random_range(0..=n)),
            4 if n > 0 => {
                let from = rng.random_range(0..n);
                let chunk = bytes[from..rng.random_range(from..=n)].to_vec();
                let at = rng.random_range(0..=n);
                bytes.splice(at..at, chunk);
            }
            _ => {
                let other = answer(rng).0;
                bytes.truncate(rng.random_range(0..=n));
                bytes.extend_from_slice(&other[rng.random_range(0..=other.len())..]);
            }
        }
    }
    bytes
}

/// The splitter under test, and the readings it owes.
#[derive(Default)]
struct Check {
    splitter: LineSplitter,
    owed: VecDeque<Reading>,
    lines: u64,
    malformed_owed: u64,
    malformed_seen: u64,
    valid_after_garbage: u64,
    last_was_garbage: bool,
}

impl Check {
    fn owe(&mut self, reading: Reading) {
        self.malformed_owed += u64::from(reading.is_err());
        self.owed.push_back(reading);
    }

    fn feed(&mut self, piece: &[u8]) {
        self.splitter.push(piece);
        while let Some(reading) = self.splitter.next_line() {
            let owed = self.owed.pop_front().expect("a line that was never sent");
            assert_eq!(reading, owed, "line {}", self.lines);
            self.lines += 1;
            self.malformed_seen += u64::from(reading.is_err());
            self.valid_after_garbage += u64::from(reading.is_ok() && self.last_was_garbage);
            self.last_was_garbage = reading.is_err();
        }
        // Garbage without a line end must not pile up.
        assert!(self.splitter.buffered() <= MAX_LINE_BYTES + 1);
    }
}

#[test]
fn every_malformed_mcbl_answer_is_counted_and_none_panics() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut check = Check::default();
    let mut kinds = [0u64; 4];
    let mut held = Vec::new();
    for _ in 0..INPUTS {
        let kind = [0, 0, 0, 1, 1, 2, 2, 3, 3, 3][rng.random_range(0..10)];
        kinds[kind] += 1;
        let input = match kind {
            0 => {
                let (bytes, answer) = answer(&mut rng);
                check.owe(Ok(answer));
                bytes
            }
            1 => {
                let (bytes, error) = malformed(&mut rng);
                check.owe(Err(error));
                bytes
            }
            _ => {
                let mut bytes = [random_bytes, mutant][kind - 2](&mut rng);
                // Ended, so that the next input starts a line of its own.
                if !bytes.is_empty() && !bytes.ends_with(b"\n") {
                    bytes.extend_from_slice(b"\r\n");
                }
                for line in bytes.split_inclusive(|b| *b == b'\n') {
                    check.owe(whole_line(&line[..line.len() - 1]));
                }
                bytes
            }
        };
        // Pieces of random size; the tail of one input sometimes goes with the next one.
        held.extend_from_slice(&input);
        let mut rest = &held[..];
        let keep = if rng.random_range(0..4) == 0 {
            rng.random_range(0..=rest.len())
        } else {
            0
        };
        while rest.len() > keep {
            let most = [1, 8, 64, 512][rng.random_range(0..4)];
            let take = rng.random_range(1..=most).min(rest.len() - keep);
            check.feed(&rest[..take]);
            rest = &rest[take..];
        }
        held = rest.to_vec();
    }
    check.feed(&held);
    assert_eq!(check.owed.len(), 0, "lines that never came out");
    assert_eq!(check.malformed_seen, check.malformed_owed);
    assert_eq!(check.splitter.buffered(), 0);
    println!(
        "inputs: {kinds:?} (real, malformed, random, mutated); malformed lines {} reported {}; \
         real answers read right after garbage {}",
        check.malformed_owed, check.malformed_seen, check.valid_after_garbage
    );
}

#[test]
fn garbage_that_never_ends_a_line_is_reported_once_and_never_held() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut splitter = LineSplitter::default();
    let mut readings = Vec::new();
    for _ in 0..20_000 {
        let piece: Vec<u8> = (0..64)
            .map(|_| rng.random::<u8>())
            .filter(|b| *b != b'\n')
            .collect();
        splitter.push(&piece);
        readings.extend(std::iter::from_fn(|| splitter.next_line()));
        assert!(splitter.buffered() <= MAX_LINE_BYTES + 1);
    }
    splitter.push(b"\r\nOK\r\n");
    readings.extend(std::iter::from_fn(|| splitter.next_line()));
    assert_eq!(readings, [Err(Malformed::TooLong), Ok(Answer::Ok)]);
}
