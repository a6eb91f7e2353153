//! Exchanges on one line: a frame out, the answer it calls for back, within a deadline computed
//! from the byte timing. One exchange at a time: on a shared line only the addressed drive may
//! talk, and it must be done before the next one is asked.

use std::io;
use std::time::{Duration, Instant};

use crate::protocol::{Answer, ErrorAnswer, LineSplitter, Malformed};
use crate::transport::Transport;

/// What an exchange waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    Ok,
    Number,
    Text,
}

/// Why an exchange failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// No complete answer before the deadline.
    #[error("`{command}`: no answer within {waited_ms:.1} ms")]
    Timeout { command: String, waited_ms: f64 },
    /// A line that is not an answer of the protocol.
    #[error("`{command}`: garbage ({what})")]
    Garbage { command: String, what: Malformed },
    /// A well-formed answer of the wrong kind (another drive's, or a stale one).
    #[error("`{command}`: unexpected answer {answer:?}")]
    Unexpected { command: String, answer: Answer },
    /// The drive answered with one of the manual's error strings.
    #[error("`{command}`: the drive answered {error:?}")]
    Rejected { command: String, error: ErrorAnswer },
    /// The port failed or vanished.
    #[error("port I/O: {0}")]
    Io(#[from] io::Error),
}

/// Byte counters of a line, for the budget report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub bytes_sent: u64,
    pub bytes_received: u64,
    pub notifications: u64,
    pub stale_bytes_discarded: u64,
}

/// One open line.
pub struct Link {
    transport: Box<dyn Transport>,
    splitter: LineSplitter,
    byte_time: Duration,
    margin: Duration,
    /// When the bytes already handed to the port will have left it.
    tx_busy_until: Instant,
    pub stats: LinkStats,
}

impl Link {
    pub fn new(transport: Box<dyn Transport>, baud_rate: u32, margin: Duration) -> Self {
        Self {
            transport,
            splitter: LineSplitter::default(),
            byte_time: byte_time(baud_rate),
            margin,
            tx_busy_until: Instant::now(),
            stats: LinkStats::default(),
        }
    }

    /// Sends a frame that gets no answer (`ANSW0`, or a broadcast).
    pub fn send(&mut self, frame: &[u8]) -> Result<(), LinkError> {
        self.transport.write_all(frame)?;
        self.stats.bytes_sent += frame.len() as u64;
        let now = Instant::now();
        self.tx_busy_until = self.tx_busy_until.max(now) + self.byte_time * len_u32(frame.len());
        Ok(())
    }

    /// Sends `frame` and waits for the answer of kind `expect`; `answer_bytes` is the longest
    /// expected answer, CR LF included, for the deadline. With `skip_stale`, `OK` lines (and,
    /// waiting for text, numbers) before the answer are passed over: a mode change confirmed or
    /// not, or a late answer still trailing when a drive is probed again.
    pub fn request(
        &mut self,
        frame: &[u8],
        expect: Expect,
        skip_stale: bool,
        answer_bytes: usize,
    ) -> Result<Answer, LinkError> {
        let command = String::from_utf8_lossy(frame).trim_end().to_string();
        if self.splitter.buffered() > 0 {
            // Bytes nobody asked for: a late answer. They must not pass as this one.
            self.stats.stale_bytes_discarded += self.splitter.buffered() as u64;
            self.splitter.clear();
        }
        self.send(frame)?;
        let started = Instant::now();
        let deadline =
            self.tx_busy_until.max(started) + self.byte_time * len_u32(answer_bytes) + self.margin;
        let mut buf = [0u8; 128];
        let mut last_read = false;
        loop {
            while let Some(line) = self.splitter.next_line() {
                let answer = line.map_err(|what| LinkError::Garbage {
                    command: command.clone(),
                    what,
                })?;
                match (answer, expect) {
                    (Answer::Notification(_), _) => self.stats.notifications += 1,
                    (Answer::Ok, _) if skip_stale && expect != Expect::Ok => {}
                    (Answer::Number(_), Expect::Text) if skip_stale => {}
                    (a @ Answer::Ok, Expect::Ok)
                    | (a @ Answer::Number(_), Expect::Number)
                    | (a @ Answer::Text(_), Expect::Text) => return Ok(a),
                    (Answer::Error(error), _) => {
                        return Err(LinkError::Rejected { command, error })
                    }
                    (answer, _) => return Err(LinkError::Unexpected { command, answer }),
                }
            }
            if last_read {
                return Err(LinkError::Timeout {
                    command,
                    waited_ms: started.elapsed().as_secs_f64() * 1e3,
                });
            }
            // Past the deadline, one more read that does not wait: a thread that was not
            // scheduled until after the deadline must still see an answer that arrived in time.
            let wait = deadline.saturating_duration_since(Instant::now());
            last_read = wait.is_zero();
            let n = self.transport.read_some(&mut buf, wait)?;
            self.stats.bytes_received += n as u64;
            self.splitter.push(&buf[..n]);
        }
    }

    /// After a timeout or garbage: drops everything buffered, then waits until the line has
    /// been silent for `quiet` (at most 20 × `quiet`), so that a late answer is not taken for
    /// the next one.
    pub fn resync(&mut self, quiet: Duration) -> Result<(), LinkError> {
        self.stats.stale_bytes_discarded += self.splitter.buffered() as u64;
        self.splitter.clear();
        self.transport.discard_input()?;
        let give_up = Instant::now() + quiet * 20;
        let mut buf = [0u8; 128];
        while Instant::now() < give_up {
            let n = self.transport.read_some(&mut buf, quiet)?;
            if n == 0 {
                break;
            }
            self.stats.stale_bytes_discarded += n as u64;
        }
        Ok(())
    }

    pub fn byte_time(&self) -> Duration {
        self.byte_time
    }
}

/// One byte on the wire: start bit, 8 data bits, stop bit.
pub fn byte_time(baud_rate: u32) -> Duration {
    Duration::from_secs_f64(10.0 / f64::from(baud_rate.max(1)))
}

fn len_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}
