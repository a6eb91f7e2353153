//! An emulated line as an in-memory `Read + Write` stream, without byte timing: the fake a host
//! library's unit tests talk to.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex, MutexGuard};

use crate::line::LineCore;

/// A [`LineCore`] behind `Read + Write`. Answers are readable as soon as the frame is written;
/// a late answer (the late-reply and late-answer faults) is held back until the host writes
/// again, so it arrives after the host has given up on it, and ahead of the answers to what the
/// host writes then. Reading with nothing to read is `WouldBlock`. A brown-out lasts this many
/// writes' worth of `step_per_write_s`.
#[derive(Clone)]
pub struct MemoryLine {
    inner: Arc<Mutex<Inner>>,
}

struct Inner {
    core: LineCore,
    readable: VecDeque<u8>,
    held_back: Vec<u8>,
    /// Simulated seconds the shafts advance per write.
    step_per_write_s: f64,
    /// When false, every read and write fails as a vanished device would.
    present: bool,
}

impl MemoryLine {
    pub fn new(core: LineCore, step_per_write_s: f64) -> Self {
        Self {
            inner: Arc::new(Mutex::new(Inner {
                core,
                readable: VecDeque::new(),
                held_back: Vec::new(),
                step_per_write_s,
                present: true,
            })),
        }
    }

    /// Runs `f` on the line's drives (inject faults, read state).
    pub fn with_core<R>(&self, f: impl FnOnce(&mut LineCore) -> R) -> R {
        f(&mut self.lock().core)
    }

    /// Makes the device vanish (`false`) or come back (`true`).
    pub fn set_present(&self, present: bool) {
        let mut inner = self.lock();
        inner.present = present;
        if !present {
            inner.readable.clear();
            inner.held_back.clear();
        }
    }

    pub fn is_present(&self) -> bool {
        self.lock().present
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panicking test thread must not take the other handles down with it.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

fn gone() -> io::Error {
    io::Error::new(io::ErrorKind::BrokenPipe, "emulated device vanished")
}

impl Read for MemoryLine {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let mut inner = self.lock();
        if !inner.present {
            return Err(gone());
        }
        if inner.readable.is_empty() {
            return Err(io::ErrorKind::WouldBlock.into());
        }
        let n = buf.len().min(inner.readable.len());
        for (slot, byte) in buf.iter_mut().zip(inner.readable.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }
}

impl Write for MemoryLine {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut inner = self.lock();
        if !inner.present {
            return Err(gone());
        }
        let late = std::mem::take(&mut inner.held_back);
        inner.readable.extend(late);
        let step = inner.step_per_write_s;
        let mut answers = inner.core.advance(step);
        answers.extend(inner.core.receive(buf));
        for answer in answers {
            if answer.extra_delay.is_zero() && answer.stall.is_zero() && inner.held_back.is_empty()
            {
                inner.readable.extend(answer.bytes);
            } else {
                inner.held_back.extend(answer.bytes);
            }
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}
