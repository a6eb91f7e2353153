//! The exchanges of a cycle: targets out, positions back, status now and then.

use super::LineDriver;
use crate::config::ROTOR_COUNT;
use crate::drive::{Reading, TiltFault, NUMBER_ANSWER_BYTES, OK_ANSWER_BYTES};
use crate::link::{Expect, LinkError, Reply};
use crate::probe::check_status;
use crate::protocol::{frame, Answer};
use crate::values::Quantity;

const POSITION: Expect = Expect::Number(Quantity::Position);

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
            self.slots[i].target_sent(counts);
            sent.push(i);
        }
        if sent.is_empty() {
            return Ok((false, refused));
        }
        // Only when every drive of the line is ready: a broadcast would also reach a drive that
        // is faulted or needs homing.
        let all_ready = ready.len() == self.slots.len() && sent.len() == self.slots.len();
        if self.slots.len() > 1 && all_ready {
            // Every drive starts at once; ANSW0 on all of them, so nobody answers.
            let result = self.link.as_mut().map(|l| l.send(&frame(None, "M", None)));
            if let Some(Err(e)) = result {
                self.lose_port(&e);
                return Err(());
            }
            for &i in &sent {
                self.slots[i].target_moved();
            }
        } else {
            for &i in &sent {
                let m = frame(self.slots[i].setup.node, "M", None);
                let confirmed = self.exchange(i, &m, Expect::Ok)?.is_some();
                let slot = &mut self.slots[i];
                slot.target_moved();
                if let (true, Some(target)) = (confirmed, slot.last_target) {
                    slot.target_confirmed(target);
                }
            }
        }
        Ok((true, refused))
    }

    pub(super) fn read_position(&mut self, i: usize) -> Result<(), ()> {
        let reading = self.fetch_position(i)?;
        self.slots[i].read(reading);
        Ok(())
    }

    /// Drive `i`'s position, checked against what its shaft can have done; not yet taken as
    /// its reading.
    pub(super) fn fetch_position(&mut self, i: usize) -> Result<Reading, ()> {
        let pos = frame(self.slots[i].setup.node, "POS", None);
        let reply = self.exchange(i, &pos, POSITION)?.ok_or(())?;
        let Answer::Number(counts) = reply.answer else {
            return Err(());
        };
        let slot = &self.slots[i];
        if let Some(sign) = slot.reset_sign(Some(counts), None) {
            self.reset_seen(i, sign);
            return Err(());
        }
        if let Some(previous) = slot.reading {
            // The drive sampled both readings after their requests had gone out and before
            // this answer was read: they lie at most this far apart.
            let dt = std::time::Instant::now()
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
        Ok(Reading {
            counts,
            tilt_rad: slot.setup.conversion.to_rad(counts),
            stamp_ns: self.clock_at(reply.sent_at),
            asked_at: reply.sent_at,
        })
    }

    /// `OST`, and on a silent line `TPOS` (the commands there are never confirmed).
    pub(super) fn poll_status(&mut self, i: usize) -> Result<(), ()> {
        self.check_ost(i)?;
        if self.silent {
            let reply = self.query_target(i)?;
            self.check_target(i, reply.0, &[self.slots[i].last_target])?;
        }
        Ok(())
    }

    pub(super) fn check_ost(&mut self, i: usize) -> Result<(), ()> {
        let ost = frame(self.slots[i].setup.node, "OST", None);
        let status = Expect::Number(Quantity::Status);
        if let Some(Answer::Number(bits)) = self.exchange(i, &ost, status)?.map(|r| r.answer) {
            if let Err(f) = check_status(bits) {
                self.after_failure(i, f.fault, f.reason);
                return Err(());
            }
        }
        Ok(())
    }

    /// `TPOS`: the target and how many owed answers its reply showed to be missing.
    pub(super) fn query_target(&mut self, i: usize) -> Result<(i64, u32), ()> {
        let tpos = frame(self.slots[i].setup.node, "TPOS", None);
        let reply = self.exchange(i, &tpos, POSITION)?.ok_or(())?;
        match reply.answer {
            Answer::Number(t) => Ok((t, reply.unanswered_before)),
            _ => Err(()),
        }
    }

    /// A drive's target must be one it was sent (`allowed`); 0 where none was is a reset.
    pub(super) fn check_target(
        &mut self,
        i: usize,
        target: i64,
        allowed: &[Option<i64>],
    ) -> Result<(), ()> {
        if let Some(sign) = self.slots[i].reset_sign(None, Some(target)) {
            self.reset_seen(i, sign);
            return Err(());
        }
        let expected: Vec<i64> = allowed.iter().flatten().copied().collect();
        if !expected.is_empty() && !expected.contains(&target) {
            let reason = format!("TPOS {target}, but LA {expected:?} was sent");
            self.after_failure(i, TiltFault::CommandRejected, reason);
            return Err(());
        }
        if expected.contains(&target) {
            self.slots[i].target_confirmed(target);
        }
        Ok(())
    }

    /// One exchange with drive `i`; a failure is recorded on the drive. `Ok(None)` for a frame
    /// that gets no answer in this line's mode.
    pub(super) fn exchange(
        &mut self,
        i: usize,
        bytes: &[u8],
        expect: Expect,
    ) -> Result<Option<Reply>, ()> {
        let node = self.slots[i].setup.node;
        let Some(link) = self.link.as_mut() else {
            return Err(());
        };
        let result = if expect == Expect::Ok && self.silent {
            link.send(bytes).map(|_| None)
        } else {
            let answer_bytes = if expect == Expect::Ok {
                OK_ANSWER_BYTES
            } else {
                NUMBER_ANSWER_BYTES
            };
            link.request(bytes, node, expect, answer_bytes).map(Some)
        };
        result.map_err(|e| {
            if matches!(e, LinkError::Io(_)) {
                self.lose_port(&e);
            } else {
                self.after_failure(i, TiltFault::from_link(&e), e.to_string());
            }
        })
    }

    /// An instant on the driver's clock, ns: never later than the instant itself.
    fn clock_at(&self, at: std::time::Instant) -> u64 {
        // The clock is read first: `now` is then no earlier than the clock's own instant.
        let clock_now = (self.clock)();
        let now = std::time::Instant::now();
        let ago = now.saturating_duration_since(at).as_nanos();
        clock_now.saturating_sub(u64::try_from(ago).unwrap_or(u64::MAX))
    }
}
