//! The exchanges of a cycle (targets, positions, status) and the bookkeeping of a failure.

use std::time::Instant;

use super::LineDriver;
use crate::config::ROTOR_COUNT;
use crate::drive::{
    check_status, Reading, Recovery, TiltFault, NUMBER_ANSWER_BYTES, OK_ANSWER_BYTES,
    RESUME_ATTEMPTS,
};
use crate::link::{Expect, LinkError};
use crate::protocol::{frame, Answer};

impl LineDriver {
    pub(super) fn send_targets(
        &mut self,
        tilt: &[f64; ROTOR_COUNT],
        ready: &[usize],
    ) -> Result<(bool, u64), ()> {
        let mut sent = Vec::new();
        let mut refused = 0;
        for &i in ready {
            let setup = &self.slots[i].setup;
            let alpha = tilt[setup.rotor_index];
            if let Err(e) = setup.limits.check(alpha) {
                tracing::warn!(drive = %setup.name, error = %e, "target refused before sending");
                refused += 1;
                continue;
            }
            let counts = setup.conversion.to_counts(alpha);
            let la = frame(setup.node, "LA", Some(counts));
            self.exchange(i, &la, Expect::Ok)?;
            self.slots[i].last_target = Some(counts);
            sent.push(i);
        }
        if sent.is_empty() {
            return Ok((false, refused));
        }
        let all_ready = ready.len() == self.slots.len() && sent.len() == self.slots.len();
        if self.slots.len() > 1 && all_ready {
            // Every drive starts at once; ANSW0 on all of them, so nobody answers.
            let result = self.link.as_mut().map(|l| l.send(&frame(None, "M", None)));
            if let Some(Err(e)) = result {
                self.lose_port(&e);
                return Err(());
            }
        } else {
            for &i in &sent {
                let m = frame(self.slots[i].setup.node, "M", None);
                self.exchange(i, &m, Expect::Ok)?;
            }
        }
        Ok((true, refused))
    }

    pub(super) fn read_position(&mut self, i: usize) -> Result<(), ()> {
        let pos = frame(self.slots[i].setup.node, "POS", None);
        let asked = Instant::now();
        let counts = match self.exchange(i, &pos, Expect::Number)? {
            Some(Answer::Number(n)) => n,
            _ => return Ok(()),
        };
        let now = Instant::now();
        // The drive sampled the position as it began to answer, one answer's bytes ago.
        let answer_bytes = counts.to_string().len() as u64 + 2;
        let byte_ns = self
            .link
            .as_ref()
            .map_or(0, |l| l.byte_time().as_nanos() as u64);
        let stamp_ns = (self.clock)().saturating_sub(answer_bytes * byte_ns);
        let slot = &self.slots[i];
        if let Some(previous) = slot.reading {
            // The drive sampled both readings somewhere between asking and answering: they
            // lie at most this far apart, however late either answer was delivered.
            let dt = now
                .saturating_duration_since(previous.asked_at)
                .as_secs_f64();
            // A dropped digit looks like a jump no shaft can make.
            let reachable = slot.setup.max_rate_counts_s() * dt * 1.25 + 300.0;
            if ((counts - previous.counts) as f64).abs() > reachable {
                let reason = format!(
                    "POS {counts} after {} {:.1} ms earlier: faster than SP allows",
                    previous.counts,
                    dt * 1e3
                );
                self.after_failure(i, TiltFault::Garbage, reason);
                return Err(());
            }
        }
        let slot = &mut self.slots[i];
        slot.reading = Some(Reading {
            counts,
            tilt_rad: slot.setup.conversion.to_rad(counts),
            stamp_ns,
            asked_at: asked,
        });
        Ok(())
    }

    pub(super) fn poll_status(&mut self, i: usize) -> Result<(), ()> {
        let node = self.slots[i].setup.node;
        if let Some(Answer::Number(bits)) =
            self.exchange(i, &frame(node, "OST", None), Expect::Number)?
        {
            if let Err(f) = check_status(bits) {
                self.after_failure(i, f.fault, f.reason);
                return Err(());
            }
        }
        if self.silent {
            if let Some(Answer::Number(target)) =
                self.exchange(i, &frame(node, "TPOS", None), Expect::Number)?
            {
                let expected = self.slots[i].last_target;
                if expected.is_some_and(|e| e != target) {
                    let reason = format!("TPOS {target}, but LA {expected:?} was sent");
                    self.after_failure(i, TiltFault::CommandRejected, reason);
                    return Err(());
                }
            }
        }
        Ok(())
    }

    /// One exchange with drive `i`; a failure is recorded on the drive. `Ok(None)` for a frame
    /// that gets no answer in this line's mode.
    fn exchange(&mut self, i: usize, bytes: &[u8], expect: Expect) -> Result<Option<Answer>, ()> {
        let Some(link) = self.link.as_mut() else {
            return Err(());
        };
        let result = if expect == Expect::Ok && self.silent {
            link.send(bytes).map(|()| None)
        } else {
            let answer_bytes = if expect == Expect::Ok {
                OK_ANSWER_BYTES
            } else {
                NUMBER_ANSWER_BYTES
            };
            link.request(bytes, expect, false, answer_bytes).map(Some)
        };
        result.map_err(|e| {
            if matches!(e, LinkError::Io(_)) {
                self.lose_port(&e);
            } else {
                self.after_failure(i, TiltFault::from_link(&e), e.to_string());
            }
        })
    }

    /// Records a fault on drive `i`; a line that may hold stray bytes is resynced first thing
    /// next cycle.
    pub(super) fn after_failure(&mut self, i: usize, fault: TiltFault, reason: String) {
        if fault == TiltFault::PortLost {
            self.lose_port_reason(reason);
            return;
        }
        let transient = matches!(fault, TiltFault::Timeout | TiltFault::Garbage);
        if transient {
            self.dirty = true;
        }
        // One answer lost to a latency spike must not cost a reprobe period of tilt control, nor
        // stop the shaft (a probe ends holding the present position): a drive that was running
        // is first only checked again, at once, a few times; then probed at once; only a probe
        // that fails waits the reprobe period.
        let now = Instant::now();
        let period = self.settings.reprobe_period;
        let slot = &self.slots[i];
        let (recovery, next_probe) = if !transient {
            (Recovery::Probe, now + period)
        } else if slot.is_ready() {
            let left = RESUME_ATTEMPTS;
            (Recovery::Resume { left }, now)
        } else {
            match slot.recovery {
                Recovery::Resume { left } if left > 1 => (Recovery::Resume { left: left - 1 }, now),
                Recovery::Resume { .. } => (Recovery::Probe, now),
                Recovery::Probe => (Recovery::Probe, now + period),
            }
        };
        self.set_fault(i, fault, reason);
        self.slots[i].recovery = recovery;
        self.slots[i].next_probe = next_probe;
    }

    /// Checks a drive that lost an answer while running: its position (which must be one the
    /// shaft can have reached) and its status. It answers, so it is trusted again, with the
    /// settings and target it had.
    pub(super) fn resume(&mut self, i: usize) -> Result<(), ()> {
        self.read_position(i)?;
        self.poll_status(i)?;
        let port = self.connector.port().to_string();
        let slot = &mut self.slots[i];
        tracing::info!(drive = %slot.setup.name, %port, after = ?slot.fault, "drive answering again");
        slot.fault = TiltFault::None;
        slot.reason = None;
        Ok(())
    }

    pub(super) fn lose_port(&mut self, e: &LinkError) {
        self.lose_port_reason(e.to_string());
    }

    fn lose_port_reason(&mut self, reason: String) {
        self.link = None;
        self.next_reconnect = Instant::now() + self.settings.reprobe_period;
        for i in 0..self.slots.len() {
            self.set_fault(i, TiltFault::PortLost, reason.clone());
        }
    }

    pub(super) fn set_fault(&mut self, i: usize, fault: TiltFault, reason: String) {
        let port = self.connector.port().to_string();
        let slot = &mut self.slots[i];
        if slot.fault != fault {
            tracing::warn!(drive = %slot.setup.name, port = %port, fault = ?fault, %reason, "tilt drive fault");
        }
        // The last reading stays, with its stamp: the fault says it is no longer current.
        slot.fault = fault;
        slot.reason = Some(reason);
    }
}
