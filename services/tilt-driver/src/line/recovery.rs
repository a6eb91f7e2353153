//! A failure's bookkeeping, the checks and the probe that bring a drive back, and settling the
//! line.

use std::time::Instant;

use super::LineDriver;
use crate::drive::{Reading, Recovery, TiltFault, OK_ANSWER_BYTES, RESUME_ATTEMPTS};
use crate::link::{Expect, LinkError};
use crate::probe::{probe, ProbeFailure, ProbeSettings};
use crate::protocol::frame;

impl LineDriver {
    /// Records a fault on drive `i` and how it is to be brought back.
    pub(super) fn after_failure(&mut self, i: usize, fault: TiltFault, reason: String) {
        if self.slots[i].recovery == Recovery::Homing {
            return;
        }
        if fault == TiltFault::PortLost {
            self.lose_port_reason(reason);
            return;
        }
        if fault == TiltFault::NeedsHoming {
            let port = self.connector.port().to_string();
            let slot = &mut self.slots[i];
            tracing::error!(drive = %slot.setup.name, %port, %reason,
                "tilt drive needs homing: not commanded again until re-homed (--rehome)");
            slot.latch_homing(reason);
            return;
        }
        let transient = matches!(fault, TiltFault::Timeout | TiltFault::Garbage);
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
                Recovery::Probe | Recovery::Homing => (Recovery::Probe, now + period),
            }
        };
        self.set_fault(i, fault, reason);
        self.slots[i].recovery = recovery;
        self.slots[i].next_probe = next_probe;
    }

    /// Probes drive `i` from scratch (`crate::probe`), once the line is settled and, for a
    /// drive run before, once it has shown that it has not reset.
    pub(super) fn probe_slot(&mut self, i: usize, home: bool) -> Result<(), ProbeFailure> {
        if let Err(reason) = self.settle_line() {
            self.after_failure(i, TiltFault::Timeout, reason.clone());
            return Err(ProbeFailure {
                fault: TiltFault::Timeout,
                reason,
            });
        }
        // A drive run before must not be taken as it is now if it has reset since.
        let known = self.slots[i].last_target.is_some();
        if known && !home && self.check_unchanged(i, false).is_err() {
            return Err(ProbeFailure {
                fault: self.slots[i].fault,
                reason: self.slots[i].reason.clone().unwrap_or_default(),
            });
        }
        let settings = ProbeSettings {
            expected_type: self.settings.expected_type.clone(),
            silent: self.silent,
            home,
            // `VER` once: its long answer is only for the log.
            read_version: self.slots[i].identity.is_none(),
        };
        let Some(link) = self.link.as_mut() else {
            return Err(ProbeFailure {
                fault: TiltFault::PortLost,
                reason: "port closed".into(),
            });
        };
        let result = probe(link, &self.slots[i].setup, &settings);
        self.slots[i].next_probe = Instant::now() + self.settings.reprobe_period;
        match result {
            Ok(report) => {
                let slot = &mut self.slots[i];
                tracing::info!(
                    drive = %slot.setup.name, port = self.connector.port(), device = %report.device_type,
                    version = ?report.version, position_counts = report.position_counts, "drive ready"
                );
                slot.fault = TiltFault::None;
                slot.reason = None;
                slot.reset_suspected = false;
                slot.reading = None;
                slot.place = Some(report.position_counts);
                slot.last_target = Some(report.position_counts);
                slot.held_target = None;
                // The probe's own LA and M were confirmed.
                slot.confirmed_target = Some(report.position_counts);
                self.rehome[i] = false;
                let version = report
                    .version
                    .or_else(|| slot.identity.take().map(|(_, v)| v))
                    .unwrap_or_default();
                slot.identity = Some((report.device_type, version));
                Ok(())
            }
            Err(failure) => {
                self.after_failure(i, failure.fault, failure.reason.clone());
                Err(failure)
            }
        }
    }

    /// Checks a drive that lost an answer while running before anything is sent to it again:
    /// once the line is settled, that it has not reset (`check_unchanged`) and its status. A
    /// drive that passes is trusted again with the settings and target it had.
    pub(super) fn resume(&mut self, i: usize) -> Result<(), ()> {
        if let Err(reason) = self.settle_line() {
            self.after_failure(i, TiltFault::Timeout, reason);
            return Err(());
        }
        let reading = self.check_unchanged(i, true)?;
        self.check_ost(i)?;
        let port = self.connector.port().to_string();
        let slot = &mut self.slots[i];
        tracing::info!(drive = %slot.setup.name, %port, after = ?slot.fault, "drive answering again");
        slot.read(reading);
        slot.fault = TiltFault::None;
        slot.reason = None;
        slot.reset_suspected = false;
        Ok(())
    }

    /// A sign of a reset on drive `i`. A reset is for good, so it must show again, on a check
    /// of its own after the line is settled, before the drive is latched: one garbled or
    /// stray line (a digit lost, another node's late answer on a shared line) must not cost a
    /// drive for the flight. Meanwhile the drive is faulted and sent nothing that moves it.
    pub(super) fn reset_seen(&mut self, i: usize, sign: String) {
        if std::mem::replace(&mut self.slots[i].reset_suspected, true) {
            self.after_failure(i, TiltFault::NeedsHoming, format!("it has reset: {sign}"));
        } else {
            let reason = format!("{sign}: a reset, if it shows again");
            self.after_failure(i, TiltFault::Garbage, reason);
            // Checked again at once, not after a reprobe period: until then the drive is out
            // either way, and a reset is better named sooner.
            self.slots[i].next_probe = Instant::now();
        }
    }

    /// Checks that drive `i` has not reset since it last answered, sending it nothing that
    /// could move it: its position (one the shaft can have reached, not a counter back at 0),
    /// its target (not the power-on 0 where none was sent; with `strict`, one of the last two
    /// sent) and, on a line that confirms commands, that it still does: a command whose `OK`
    /// never came while the query after it was answered shows the drive is no longer in
    /// `ANSW2`. The position read, not yet taken as the drive's reading.
    pub(super) fn check_unchanged(&mut self, i: usize, strict: bool) -> Result<Reading, ()> {
        let reading = self.fetch_position(i)?;
        let unconfirmed = !self.silent && self.reassert_limits_unconfirmed(i)?;
        let (target, unanswered) = self.query_target(i)?;
        if unconfirmed && unanswered > 0 {
            let sign = "APL1 got no OK although the TPOS after it was answered: the drive no \
                longer confirms commands (ANSW2 lost)"
                .to_string();
            self.reset_seen(i, sign);
            return Err(());
        }
        let slot = &self.slots[i];
        let allowed = if strict {
            vec![slot.last_target, slot.held_target]
        } else {
            Vec::new()
        };
        self.check_target(i, target, &allowed)?;
        Ok(reading)
    }

    /// Sends `APL1` again (a setting the probe made; it moves nothing); true if its `OK` did
    /// not come in time.
    fn reassert_limits_unconfirmed(&mut self, i: usize) -> Result<bool, ()> {
        let node = self.slots[i].setup.node;
        let Some(link) = self.link.as_mut() else {
            return Err(());
        };
        let apl = frame(node, "APL", Some(1));
        match link.request(&apl, node, Expect::Ok, OK_ANSWER_BYTES) {
            Ok(_) => Ok(false),
            Err(LinkError::Timeout { .. }) => Ok(true),
            Err(e) if matches!(e, LinkError::Io(_)) => {
                self.lose_port(&e);
                Err(())
            }
            Err(e) => {
                self.after_failure(i, TiltFault::from_link(&e), e.to_string());
                Err(())
            }
        }
    }

    /// Whether the line can be used: every answer owed on it has come or provably never will
    /// (markers, see `Link::settle`). On a shared line a node that stays silent through its
    /// marker and then `resync_quiet` is presumed to have lost its answers, so that the other
    /// nodes can still be driven; a single drive's line is never given up on this way.
    pub(super) fn settle_line(&mut self) -> Result<(), String> {
        let shared = self.slots.len() > 1;
        let quiet = self.settings.resync_quiet;
        let Some(link) = self.link.as_mut() else {
            return Err("port closed".into());
        };
        if link.is_settled() {
            return Ok(());
        }
        let owing = link.owing();
        let error = match link.settle() {
            Ok(()) => return Ok(()),
            Err(e) => e,
        };
        let reason = format!("answers still owed, and the marker: {error}");
        if matches!(error, LinkError::Io(_)) {
            self.lose_port(&error);
            return Err(reason);
        }
        if !shared {
            return Err(reason);
        }
        match link.wait_quiet(quiet) {
            Ok(true) => {
                if !link.is_settled() {
                    let forgotten = link.forget();
                    tracing::warn!(port = self.connector.port(), node = ?owing.flatten(), forgotten,
                        marker = %error, "answers presumed lost: the node stayed silent");
                }
                Ok(())
            }
            Ok(false) => Err(format!("{reason}; the line never went quiet")),
            Err(e) => {
                self.lose_port(&e);
                Err(reason)
            }
        }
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

    /// Records `fault` on drive `i`, unless it needs homing: that stays until re-homed.
    pub(super) fn set_fault(&mut self, i: usize, fault: TiltFault, reason: String) {
        let port = self.connector.port().to_string();
        let slot = &mut self.slots[i];
        if slot.recovery == Recovery::Homing {
            return;
        }
        if slot.fault != fault {
            tracing::warn!(drive = %slot.setup.name, port = %port, fault = ?fault, %reason, "tilt drive fault");
        }
        // The last reading stays, with its stamp: the fault says it is no longer current.
        slot.fault = fault;
        slot.reason = Some(reason);
    }
}
