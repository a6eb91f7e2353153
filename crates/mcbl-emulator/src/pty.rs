//! The thread that serves one line on a pseudo-terminal, with the baud rate's byte timing:
//! a host byte arrives one byte time after the previous one, and an answer of n bytes is
//! written n byte times after the line is free to send it.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use crate::line::{LineCore, Outgoing};
use crate::record::SentAnswer;

/// Longest sleep of the line thread: shafts advance and fault changes apply at least this often.
const MAX_IDLE: Duration = Duration::from_millis(2);
/// Answers recorded per line before the record stops (a guard for long benches).
const RECORD_LIMIT_ANSWERS: usize = 1 << 20;

/// What the line thread shares with the emulator's handle.
pub(crate) struct LineShared {
    pub name: String,
    pub core: Mutex<LineCore>,
    /// Every answer written, with its timing.
    pub answers: Mutex<Vec<SentAnswer>>,
    /// Whether the line should exist (false: vanished).
    pub present: AtomicBool,
    /// The current pseudo-terminal's path, while it exists.
    pub pty_path: Mutex<Option<PathBuf>>,
    /// The stable symlink, if configured.
    pub link: Option<PathBuf>,
}

impl LineShared {
    pub fn core(&self) -> MutexGuard<'_, LineCore> {
        self.core.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn answers(&self) -> MutexGuard<'_, Vec<SentAnswer>> {
        self.answers.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn pty_path(&self) -> Option<PathBuf> {
        self.pty_path
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    fn set_pty_path(&self, path: Option<PathBuf>) {
        *self.pty_path.lock().unwrap_or_else(|e| e.into_inner()) = path;
    }
}

/// A live pseudo-terminal. The emulator keeps the slave open too, so that the master never sees
/// a hang-up while no host is connected.
pub(crate) struct Pty {
    master: TTYPort,
    _slave: TTYPort,
}

/// Creates the pseudo-terminal and points the symlink at it.
pub(crate) fn open_pty(shared: &LineShared) -> Result<Pty, String> {
    let (master, slave) = TTYPort::pair().map_err(|e| format!("openpty: {e}"))?;
    let path = slave
        .name()
        .map(PathBuf::from)
        .ok_or_else(|| "the pseudo-terminal has no name".to_string())?;
    if let Some(link) = &shared.link {
        replace_link(link, &path).map_err(|e| format!("symlink {}: {e}", link.display()))?;
    }
    shared.set_pty_path(Some(path));
    Ok(Pty {
        master,
        _slave: slave,
    })
}

fn replace_link(link: &Path, target: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(link) {
        Ok(()) => {}
        Err(e) if e.kind() == ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::os::unix::fs::symlink(target, link)
}

pub(crate) fn remove_link(shared: &LineShared) {
    if let Some(link) = &shared.link {
        let _ = std::fs::remove_file(link);
    }
}

/// An answer waiting for its time.
struct Pending {
    /// When it is written.
    due: Instant,
    /// When its request had arrived.
    request_at: Instant,
    answer: Outgoing,
}

/// The timing state of one line.
struct Timing {
    byte_time: Duration,
    latency: Duration,
    /// Host bytes read from the pty, with the instant each finishes arriving on the wire.
    incoming: VecDeque<(Instant, u8)>,
    rx_clock: Instant,
    tx_free: Instant,
    /// The newest answer's due time: a byte stream cannot overtake itself.
    last_due: Instant,
    outgoing: Vec<Pending>,
}

impl Timing {
    fn new(baud_rate: u32, latency: Duration) -> Self {
        let now = Instant::now();
        Self {
            byte_time: Duration::from_secs_f64(10.0 / f64::from(baud_rate.max(1))),
            latency,
            incoming: VecDeque::new(),
            rx_clock: now,
            tx_free: now,
            last_due: now,
            outgoing: Vec::new(),
        }
    }

    fn reset(&mut self) {
        let now = Instant::now();
        self.incoming.clear();
        self.outgoing.clear();
        self.rx_clock = now;
        self.tx_free = now;
        self.last_due = now;
    }

    fn arrived(&mut self, read_at: Instant, bytes: &[u8]) {
        for &b in bytes {
            self.rx_clock = self.rx_clock.max(read_at) + self.byte_time;
            self.incoming.push_back((self.rx_clock, b));
        }
    }

    fn schedule(&mut self, earliest: Instant, request_at: Instant, answer: Outgoing) {
        // A stall holds the line: what is answered after it leaves after it.
        let start = self.tx_free.max(earliest) + answer.stall;
        let n = u32::try_from(answer.bytes.len()).unwrap_or(u32::MAX);
        self.tx_free = start + self.byte_time * n;
        // A late-reply delay does not hold the line, but answers still leave in order: one
        // scheduled after a late one (the fault just cleared) must not overtake it.
        let due = (self.tx_free + answer.extra_delay).max(self.last_due);
        self.last_due = due;
        self.outgoing.push(Pending {
            due,
            request_at,
            answer,
        });
    }

    /// When the line next has something to do: a host frame completes (only its CR can draw an
    /// answer, so the bytes before it need no wake-up of their own), or an answer is due.
    fn next_event(&self) -> Option<Instant> {
        let rx = self
            .incoming
            .iter()
            .find(|(_, b)| *b == b'\r')
            .map(|(t, _)| *t);
        let tx = self.outgoing.iter().map(|p| p.due).min();
        match (rx, tx) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

/// Serves `shared` until `stop`: the body of a line's thread.
pub(crate) fn serve(
    shared: Arc<LineShared>,
    mut pty: Option<Pty>,
    baud_rate: u32,
    latency: Duration,
    stop: Arc<AtomicBool>,
) {
    let mut timing = Timing::new(baud_rate, latency);
    let mut last_advance = Instant::now();
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        let wanted = shared.present.load(Ordering::Relaxed);
        if wanted && pty.is_none() {
            match open_pty(&shared) {
                Ok(fresh) => {
                    pty = Some(fresh);
                    timing.reset();
                    tracing::info!(line = %shared.name, path = ?shared.pty_path(), "line is back");
                }
                Err(e) => tracing::warn!(line = %shared.name, error = %e, "cannot restore line"),
            }
        } else if !wanted && pty.is_some() {
            pty = None;
            shared.set_pty_path(None);
            remove_link(&shared);
            timing.reset();
            tracing::info!(line = %shared.name, "line vanished");
        }
        let now = Instant::now();
        let wait = timing
            .next_event()
            .map_or(MAX_IDLE, |t| t.saturating_duration_since(now))
            .min(MAX_IDLE);
        match &mut pty {
            None => std::thread::sleep(MAX_IDLE),
            Some(p) => read_host(p, wait, &mut timing, &mut buf, &shared.name),
        }
        let now = Instant::now();
        {
            let mut core = shared.core();
            // Shafts first, so that a `POS` completed now reads where the shaft is now.
            let dt = now.saturating_duration_since(last_advance).as_secs_f64();
            last_advance = now;
            for note in core.advance(dt) {
                timing.schedule(now, now, note);
            }
            while let Some(&(at, byte)) = timing.incoming.front() {
                if at > now {
                    break;
                }
                timing.incoming.pop_front();
                if let Some(answer) = core.receive_byte(byte) {
                    timing.schedule(at + timing.latency, at, answer);
                }
            }
        }
        if let Some(p) = &mut pty {
            write_due(p, &mut timing, now, &shared);
        } else {
            timing.outgoing.clear();
        }
    }
    remove_link(&shared);
}

fn read_host(p: &mut Pty, wait: Duration, timing: &mut Timing, buf: &mut [u8], line: &str) {
    if p.master.set_timeout(wait).is_err() {
        return;
    }
    match p.master.read(buf) {
        Ok(n) => timing.arrived(Instant::now(), &buf[..n]),
        Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::Interrupted => {}
        Err(e) => {
            tracing::debug!(line, error = %e, "pty read failed");
            std::thread::sleep(MAX_IDLE);
        }
    }
}

fn write_due(p: &mut Pty, timing: &mut Timing, now: Instant, shared: &LineShared) {
    // Due times never decrease (`schedule`), so the queue is already in order.
    let due = timing
        .outgoing
        .partition_point(|pending| pending.due <= now);
    for pending in timing.outgoing.drain(..due) {
        let _ = p.master.set_timeout(Duration::from_millis(50));
        let bytes = pending.answer.bytes;
        if let Err(e) = p.master.write_all(&bytes) {
            // A host that stopped reading fills the pty; the answer is lost, as on a wire.
            tracing::debug!(line = %shared.name, error = %e, "answer dropped");
            continue;
        }
        let mut answers = shared.answers();
        if answers.len() < RECORD_LIMIT_ANSWERS {
            answers.push(SentAnswer {
                request: pending.answer.request,
                bytes,
                request_at: pending.request_at,
                written_at: Instant::now(),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_arrive_and_answers_leave_at_ten_bits_a_byte() {
        let baud = 10_000; // 1 ms a byte
        let mut timing = Timing::new(baud, Duration::from_micros(300));
        let t0 = timing.rx_clock + Duration::from_secs(1);
        let ms = Duration::from_millis;
        // A burst written at once still arrives one byte time apart.
        timing.arrived(t0, b"POS\r");
        let arrivals: Vec<Instant> = timing.incoming.iter().map(|(t, _)| *t).collect();
        assert_eq!(
            arrivals,
            vec![t0 + ms(1), t0 + ms(2), t0 + ms(3), t0 + ms(4)]
        );
        // A byte read later than the line would deliver it arrives a byte time after the read.
        timing.arrived(t0 + ms(10), b"X");
        assert_eq!(timing.incoming.back().map(|(t, _)| *t), Some(t0 + ms(11)));
        // The answer to the frame ending at t0 + 4 ms: latency, then 3 bytes of 1 ms.
        let cr = t0 + ms(4);
        let answer = |text: &[u8], extra_delay, stall| Outgoing {
            bytes: text.to_vec(),
            extra_delay,
            stall,
            request: None,
        };
        timing.schedule(cr + timing.latency, cr, answer(b"0\r\n", ms(0), ms(0)));
        let first = cr + Duration::from_micros(300) + ms(3);
        assert_eq!(timing.outgoing[0].due, first);
        assert_eq!(timing.outgoing[0].request_at, cr);
        // A second answer queues behind the first on the wire, plus its late-reply delay.
        timing.schedule(cr, cr, answer(b"OK\r\n", ms(50), ms(0)));
        assert_eq!(timing.outgoing[1].due, first + ms(4) + ms(50));
        // One scheduled behind a late one cannot overtake it.
        timing.schedule(cr, cr, answer(b"1\r\n", ms(0), ms(0)));
        assert_eq!(timing.outgoing[2].due, first + ms(4) + ms(50));
        // A stall holds the line: the answer starts after it, and so does the next one.
        timing.schedule(cr, cr, answer(b"2\r\n", ms(0), ms(45)));
        let stalled = first + ms(4) + ms(3) + ms(45) + ms(3);
        assert_eq!(timing.outgoing[3].due, stalled);
        timing.schedule(cr, cr, answer(b"3\r\n", ms(0), ms(0)));
        assert_eq!(timing.outgoing[4].due, stalled + ms(3));
        // The next thing to happen is the CR of `POS\r` arriving, not its first byte.
        assert_eq!(timing.next_event(), Some(t0 + ms(4)));
    }
}
