//! Settling a line: making sure every answer owed on it has come or never will, before the
//! ledger's caller relies on an empty ledger (another node of a shared line, a drive checked
//! again after a fault).

use std::time::{Duration, Instant};

use super::ledger::{Class, Placed};
use super::{len_u32, Link, LinkError};
use crate::protocol::{frame, Answer, MAX_LINE_BYTES, NUMBER_ANSWER_BYTES};

/// Markers one settling sends at most. Each answered marker settles at least one owed answer
/// besides itself, so a drive that answers needs few; one that does not fails the first.
const MAX_MARKERS: usize = 8;

impl Link {
    /// Settles the owed answers with markers: queries of a class other than the oldest owed
    /// answer's (`GTYP`, whose text nothing else answers; or `POS` when text is owed). The
    /// marker's answer is placed on the oldest owed answer of its class and settles everything
    /// older (the ledger's argument), so each answered marker shortens the ledger, and once a
    /// marker is placed as the newest answer nothing older can still come. Fails with the
    /// marker's timeout if the drive does not answer it.
    pub fn settle(&mut self) -> Result<(), LinkError> {
        self.drain()?;
        for _ in 0..MAX_MARKERS {
            let Some(head) = self.ledger.head() else {
                return Ok(());
            };
            let (command, class, answer_bytes) = match head {
                Class::Text => ("POS", Class::Number, NUMBER_ANSWER_BYTES),
                Class::Confirm | Class::Number => ("GTYP", Class::Text, MAX_LINE_BYTES),
            };
            let node = self.ledger.node();
            let marker = frame(node, command, None);
            let sent_at = self.send(&marker)?;
            self.ledger.owe(node, class);
            self.stats.markers += 1;
            let deadline = sent_at + self.byte_time * len_u32(answer_bytes) + self.margin;
            let started = Instant::now();
            loop {
                let placed_marker_class = self.place_lines().contains(&class);
                if self.ledger.is_empty() {
                    return Ok(());
                }
                if placed_marker_class {
                    break;
                }
                let wait = deadline.saturating_duration_since(Instant::now());
                if wait.is_zero() && self.read(Duration::ZERO)? == 0 {
                    return Err(LinkError::Timeout {
                        command: format!("{} (marker)", super::command_of(&marker)),
                        waited_ms: started.elapsed().as_secs_f64() * 1e3,
                    });
                }
                self.read(wait)?;
            }
        }
        Err(LinkError::Timeout {
            command: format!("{MAX_MARKERS} markers"),
            waited_ms: 0.0,
        })
    }

    /// Reads until the line has been silent for `quiet` (at most 20 × `quiet`), placing what
    /// comes; true once silent, or once the ledger is settled.
    pub fn wait_quiet(&mut self, quiet: Duration) -> Result<bool, LinkError> {
        let owed = !self.ledger.is_empty();
        let give_up = Instant::now() + quiet * 20;
        while Instant::now() < give_up {
            let n = self.read(quiet)?;
            self.place_lines();
            if n == 0 || (owed && self.ledger.is_empty()) {
                return Ok(true);
            }
        }
        Ok(false)
    }

    /// Gives up on the owed answers: only for a shared line's node that stayed silent through a
    /// marker and a quiet period, so that the other nodes can be driven. A line in progress is
    /// dropped up to its end, so that its tail cannot pass for an answer.
    pub fn forget(&mut self) -> u32 {
        let n = self.ledger.forget();
        self.stats.forgotten += u64::from(n);
        self.splitter.drop_partial();
        n
    }

    /// Reads what has already arrived and places it, without waiting.
    fn drain(&mut self) -> Result<(), LinkError> {
        while self.read(Duration::ZERO)? > 0 {}
        self.place_lines();
        Ok(())
    }

    /// Places every complete line on the ledger; the classes placed. Lines no owed answer can
    /// be are dropped: nobody waits for them.
    fn place_lines(&mut self) -> Vec<Class> {
        let mut placed = Vec::new();
        while let Some(line) = self.splitter.next_line() {
            let Ok(answer) = line else { continue };
            if matches!(answer, Answer::Notification(_)) {
                self.stats.notifications += 1;
            }
            let Some(class) = Class::of(&answer) else {
                continue;
            };
            if self.ledger.place(class) != Placed::Unowed {
                self.stats.late_answers += 1;
                placed.push(class);
            }
        }
        placed
    }
}
