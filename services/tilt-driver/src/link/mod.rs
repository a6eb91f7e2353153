//! Exchanges on one line: a frame out, the answer it calls for back, within a deadline computed
//! from the byte timing. One exchange at a time: on a shared line only the addressed drive may
//! talk, and it must be done before the next one is asked. Every answer is matched to its
//! request through the [`ledger`]: a late answer is placed on its own request, never read as a
//! newer one's.

use std::io;
use std::time::{Duration, Instant};

use crate::protocol::{Answer, ErrorAnswer, LineSplitter, Malformed};
use crate::transport::Transport;
use crate::values::Quantity;

pub mod ledger;
mod settle;

use ledger::{Class, Ledger, Placed};

/// What an exchange waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    Ok,
    Number(Quantity),
    Text,
}

impl Expect {
    fn class(self) -> Class {
        match self {
            Expect::Ok => Class::Confirm,
            Expect::Number(_) => Class::Number,
            Expect::Text => Class::Text,
        }
    }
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
    /// A well-formed line no owed answer can be (a stray or unasked-for answer).
    #[error("`{command}`: unexpected answer {answer:?}")]
    Unexpected { command: String, answer: Answer },
    /// The answer, but a value it cannot have.
    #[error("`{command}`: answered {value}, {why}")]
    Impossible {
        command: String,
        value: i64,
        why: &'static str,
    },
    /// The drive answered with one of the manual's error strings.
    #[error("`{command}`: the drive answered {error:?}")]
    Rejected { command: String, error: ErrorAnswer },
    /// Another node still owes answers on this shared line: asking now could mix them up.
    #[error("`{command}`: node {owing:?} still owes answers on this line")]
    Unsettled { command: String, owing: Option<u8> },
    /// The port failed or vanished.
    #[error("port I/O: {0}")]
    Io(#[from] io::Error),
}

/// A request's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub answer: Answer,
    /// When the request's last byte had left: the earliest the drive can have sampled what it
    /// answers (an answer that arrives later may have been held on the way, by an adapter's
    /// latency timer or the scheduler, so its arrival says nothing about the sample).
    pub sent_at: Instant,
    /// Older owed answers this one showed to be missing (the drive answered this frame but
    /// not those before it).
    pub unanswered_before: u32,
}

/// Byte counters of a line, for the budget report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub bytes_sent: u64,
    pub bytes_received: u64,
    pub notifications: u64,
    /// Answers that came after their request had timed out.
    pub late_answers: u64,
    /// Marker queries sent to settle owed answers.
    pub markers: u64,
    /// Owed answers given up on (a shared line's silent node).
    pub forgotten: u64,
}

/// One open line.
pub struct Link {
    transport: Box<dyn Transport>,
    splitter: LineSplitter,
    byte_time: Duration,
    margin: Duration,
    /// When the bytes already handed to the port will have left it.
    tx_busy_until: Instant,
    ledger: Ledger,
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
            ledger: Ledger::default(),
            stats: LinkStats::default(),
        }
    }

    /// Sends a frame that gets no answer (`ANSW0`, or a broadcast); returns when its last
    /// byte will have left.
    pub fn send(&mut self, frame: &[u8]) -> Result<Instant, LinkError> {
        // Taken before the write: the bytes cannot start leaving earlier, and a thread delayed
        // after the write must not make them look later than they were.
        let before = Instant::now();
        self.transport.write_all(frame)?;
        self.stats.bytes_sent += frame.len() as u64;
        self.tx_busy_until = self.tx_busy_until.max(before) + self.byte_time * len_u32(frame.len());
        Ok(self.tx_busy_until)
    }

    /// Sends a command that may or may not be confirmed (an `ANSW` change: its own `OK`
    /// depends on the mode the drive was in). Owing it is safe either way: the next answer of
    /// another class settles it.
    pub fn send_unsure(&mut self, frame: &[u8], node: Option<u8>) -> Result<(), LinkError> {
        self.check_node(frame, node)?;
        self.send(frame)?;
        self.ledger.owe(node, Class::Confirm);
        Ok(())
    }

    /// Sends `frame` to `node` and waits for the answer of kind `expect`; `answer_bytes` is the
    /// longest expected answer, CR LF included, for the deadline. Lines that are late answers
    /// to earlier requests are passed over; the answer is this request's only if the ledger
    /// places it so.
    pub fn request(
        &mut self,
        frame: &[u8],
        node: Option<u8>,
        expect: Expect,
        answer_bytes: usize,
    ) -> Result<Reply, LinkError> {
        self.check_node(frame, node)?;
        let command = command_of(frame);
        let sent_at = self.send(frame)?;
        self.ledger.owe(node, expect.class());
        self.ledger.take_unanswered();
        let deadline = sent_at + self.byte_time * len_u32(answer_bytes) + self.margin;
        let started = Instant::now();
        let mut last_read = false;
        loop {
            while let Some(line) = self.splitter.next_line() {
                let answer = line.map_err(|what| LinkError::Garbage {
                    command: command.clone(),
                    what,
                })?;
                let Some(class) = Class::of(&answer) else {
                    if matches!(answer, Answer::Notification(_)) {
                        self.stats.notifications += 1;
                        continue;
                    }
                    return Err(LinkError::Unexpected { command, answer });
                };
                match self.ledger.place(class) {
                    Placed::Newest => {
                        let unanswered_before = self.ledger.take_unanswered();
                        let answer = accept(answer, expect, &command)?;
                        return Ok(Reply {
                            answer,
                            sent_at,
                            unanswered_before,
                        });
                    }
                    Placed::Older => self.stats.late_answers += 1,
                    Placed::Unowed => return Err(LinkError::Unexpected { command, answer }),
                }
            }
            if last_read {
                self.transport.resume_output()?;
                return Err(LinkError::Timeout {
                    command,
                    waited_ms: started.elapsed().as_secs_f64() * 1e3,
                });
            }
            // Past the deadline, one more read that does not wait: a thread that was not
            // scheduled until after the deadline must still see an answer that arrived in time.
            let wait = deadline.saturating_duration_since(Instant::now());
            last_read = wait.is_zero();
            self.read(wait)?;
        }
    }

    /// Whether every answer asked for has come or is known never to come.
    pub fn is_settled(&self) -> bool {
        self.ledger.is_empty()
    }

    /// The node that owes answers, if any.
    pub fn owing(&self) -> Option<Option<u8>> {
        (!self.ledger.is_empty()).then(|| self.ledger.node())
    }

    pub fn byte_time(&self) -> Duration {
        self.byte_time
    }

    fn check_node(&self, frame: &[u8], node: Option<u8>) -> Result<(), LinkError> {
        match self.owing() {
            Some(owing) if owing != node => Err(LinkError::Unsettled {
                command: command_of(frame),
                owing,
            }),
            _ => Ok(()),
        }
    }

    /// Reads what arrives within `wait` into the splitter; the number of bytes.
    fn read(&mut self, wait: Duration) -> Result<usize, LinkError> {
        let mut buf = [0u8; 128];
        let n = self.transport.read_some(&mut buf, wait)?;
        self.stats.bytes_received += n as u64;
        self.splitter.push(&buf[..n]);
        Ok(n)
    }
}

/// The answer as the request's, or why it cannot be.
fn accept(answer: Answer, expect: Expect, command: &str) -> Result<Answer, LinkError> {
    let command = command.to_string();
    match (answer, expect) {
        (Answer::Error(error), _) => Err(LinkError::Rejected { command, error }),
        (Answer::Number(value), Expect::Number(quantity)) => match quantity.impossible(value) {
            Some(why) => Err(LinkError::Impossible {
                command,
                value,
                why,
            }),
            None => Ok(Answer::Number(value)),
        },
        (answer, _) => Ok(answer),
    }
}

fn command_of(frame: &[u8]) -> String {
    String::from_utf8_lossy(frame).trim_end().to_string()
}

/// One byte on the wire: start bit, 8 data bits, stop bit.
pub fn byte_time(baud_rate: u32) -> Duration {
    Duration::from_secs_f64(10.0 / f64::from(baud_rate.max(1)))
}

fn len_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests;
