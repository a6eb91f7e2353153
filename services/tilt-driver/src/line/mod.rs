//! One serial line and its drives: start-up, the command cycle (targets out, positions back,
//! status now and then), fault detection and recovery.
//!
//! A port with one drive runs `ANSW2` by default: every command is confirmed, and the manual's
//! error strings arrive as they happen. A shared line runs `ANSW0` on every node, because the
//! broadcast `M` that starts all drives at once would otherwise draw colliding answers (the
//! manual: in a network only one drive may answer unasked); there the driver verifies with
//! queries (`POS` each cycle, `OST` and `TPOS` now and then).

use std::time::{Duration, Instant};

use crate::budget::{cycle_bytes, CycleBytes, LinePlan};
use crate::config::ROTOR_COUNT;
use crate::drive::{DriveSetup, DriveSlot, Recovery, TiltFault};
use crate::link::Link;
use crate::transport::Connector;

mod exchange;
mod recovery;

/// Probes of each drive at start-up before it counts as not coming up.
pub const STARTUP_ATTEMPTS: usize = 3;

/// A clock for the read stamps, ns (the service passes the runtime's).
pub type Clock = std::sync::Arc<dyn Fn() -> u64 + Send + Sync>;

/// Settings shared by every line.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSettings {
    pub baud_rate: u32,
    pub reply_margin: Duration,
    pub resync_quiet: Duration,
    pub reprobe_period: Duration,
    pub status_every: u32,
    /// A port with one drive confirms commands (`ANSW2`); shared lines never do.
    pub confirm_single: bool,
    pub expected_type: String,
    pub home_at_startup: bool,
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleOutcome {
    /// Targets went out to at least one drive.
    pub commanded: bool,
    /// Commands skipped by the line's own limit check (the service refuses them earlier).
    pub refused: u64,
}

/// A serial line: one port, one or more drives.
pub struct LineDriver {
    connector: Box<dyn Connector>,
    link: Option<Link>,
    settings: LineSettings,
    slots: Vec<DriveSlot>,
    /// Drives to home (`HO`) at start-up: placed at their zero by hand (`--rehome`).
    rehome: Vec<bool>,
    silent: bool,
    /// The port was just opened: bytes from before belong to nobody.
    fresh: bool,
    next_reconnect: Instant,
    cycle: u64,
    clock: Clock,
}

impl LineDriver {
    pub fn new(
        connector: Box<dyn Connector>,
        drives: Vec<DriveSetup>,
        settings: LineSettings,
        clock: Clock,
    ) -> Self {
        let silent = is_silent(drives.len(), settings.confirm_single);
        Self {
            connector,
            link: None,
            settings,
            rehome: vec![false; drives.len()],
            slots: drives.into_iter().map(DriveSlot::new).collect(),
            silent,
            fresh: false,
            next_reconnect: Instant::now(),
            cycle: 0,
            clock,
        }
    }

    pub fn port(&self) -> &str {
        self.connector.port()
    }

    pub fn slots(&self) -> &[DriveSlot] {
        &self.slots
    }

    /// The line's link, while the port is open.
    pub fn link(&self) -> Option<&Link> {
        self.link.as_ref()
    }

    /// Reports drive `name` as needing homing from the start (it did when the driver last
    /// ran): it is never probed, enabled or sent anything. False if no such drive.
    pub fn latch_homing(&mut self, name: &str, reason: &str) -> bool {
        let Some(slot) = self.slots.iter_mut().find(|s| s.setup.name == name) else {
            return false;
        };
        slot.latch_homing(reason.to_string());
        true
    }

    /// Homes drive `name` at start-up: `HO` makes its present position 0. Only for a drive
    /// put at its zero by hand. False if no such drive.
    pub fn rehome(&mut self, name: &str) -> bool {
        let Some(i) = self.slots.iter().position(|s| s.setup.name == name) else {
            return false;
        };
        self.rehome[i] = true;
        true
    }

    pub fn plan(&self) -> LinePlan {
        LinePlan {
            silent: self.silent,
            broadcast_move: self.slots.len() > 1,
            status_every: self.settings.status_every,
        }
    }

    /// The worst-case bytes of one command cycle, and the rate they allow.
    pub fn budget(&self) -> (CycleBytes, f64) {
        let setups: Vec<DriveSetup> = self.slots.iter().map(|s| s.setup.clone()).collect();
        let bytes = cycle_bytes(&setups, self.plan());
        (bytes, bytes.rate_hz(self.settings.baud_rate))
    }

    /// Opens the port and probes every drive. Returns the drives that did not come up, each
    /// with the reason.
    pub fn start(&mut self) -> Vec<(String, String)> {
        let latched = |s: &DriveSlot| s.recovery == Recovery::Homing;
        if self.slots.iter().all(latched) {
            return Vec::new();
        }
        self.next_reconnect = Instant::now();
        if !self.ensure_link() {
            let reason = format!("port {}: cannot open it", self.port());
            return self
                .slots
                .iter()
                .filter(|s| !latched(s))
                .map(|s| (s.setup.name.clone(), reason.clone()))
                .collect();
        }
        let mut failures = Vec::new();
        for i in 0..self.slots.len() {
            if self.slots[i].recovery == Recovery::Homing {
                continue;
            }
            let home = self.settings.home_at_startup || self.rehome[i];
            let mut result = self.probe_slot(i, home);
            // A drive may be slow to answer once (just powered, a line still settling).
            for _ in 1..STARTUP_ATTEMPTS {
                if result.is_ok() || self.link.is_none() {
                    break;
                }
                if self.ensure_link() {
                    result = self.probe_slot(i, home);
                }
            }
            if let Err(f) = result {
                failures.push((
                    self.slots[i].setup.name.clone(),
                    format!("port {}: {}", self.port(), f.reason),
                ));
            }
        }
        failures
    }

    /// One cycle: reconnect and re-probe what is due, send `tilt` (if given) to every ready
    /// drive, read their positions, and read some drives' status.
    pub fn cycle(&mut self, tilt: Option<&[f64; ROTOR_COUNT]>) -> CycleOutcome {
        self.cycle += 1;
        let mut outcome = CycleOutcome::default();
        if !self.ensure_link() {
            return outcome;
        }
        let now = Instant::now();
        for i in 0..self.slots.len() {
            if !self.slots[i].is_ready() && now >= self.slots[i].next_probe {
                let failed = match self.slots[i].recovery {
                    Recovery::Resume { .. } => self.resume(i).is_err(),
                    Recovery::Probe => self.probe_slot(i, false).is_err(),
                    Recovery::Homing => false,
                };
                if failed && self.link.is_none() {
                    return outcome;
                }
            }
        }
        let ready: Vec<usize> = (0..self.slots.len())
            .filter(|&i| self.slots[i].is_ready())
            .collect();
        // A failed check may leave answers owed: nobody else is asked before they are settled.
        if ready.is_empty() || self.settle_line().is_err() {
            return outcome;
        }
        if let Some(tilt) = tilt {
            match self.send_targets(tilt, &ready) {
                Ok((sent, refused)) => {
                    outcome.commanded = sent;
                    outcome.refused = refused;
                }
                Err(()) => return outcome,
            }
        }
        for &i in &ready {
            if self.read_position(i).is_err() {
                return outcome;
            }
        }
        let k = u64::from(self.settings.status_every.max(1));
        for &i in &ready {
            if (self.cycle + i as u64).is_multiple_of(k) && self.poll_status(i).is_err() {
                return outcome;
            }
        }
        outcome
    }

    /// Opens the port if it is closed and a reconnect is due.
    fn ensure_link(&mut self) -> bool {
        if self.link.is_none() {
            let now = Instant::now();
            if now < self.next_reconnect {
                return false;
            }
            self.next_reconnect = now + self.settings.reprobe_period;
            match self.connector.connect() {
                Ok(t) => {
                    tracing::info!(port = self.connector.port(), "port open");
                    self.link = Some(Link::new(
                        t,
                        self.settings.baud_rate,
                        self.settings.reply_margin,
                    ));
                    self.fresh = true;
                    for s in &mut self.slots {
                        if s.recovery != Recovery::Homing {
                            s.next_probe = now;
                        }
                    }
                }
                Err(e) => {
                    for i in 0..self.slots.len() {
                        self.set_fault(i, TiltFault::PortLost, format!("cannot open port: {e}"));
                    }
                    return false;
                }
            }
        }
        if std::mem::take(&mut self.fresh) {
            let quiet = self.settings.resync_quiet;
            if let Some(Err(e)) = self.link.as_mut().map(|l| l.wait_quiet(quiet)) {
                self.lose_port(&e);
                return false;
            }
        }
        true
    }
}

/// Whether a line runs `ANSW0` (queries only): every shared line, and a single drive unless
/// it confirms commands.
pub fn is_silent(drives: usize, confirm_single: bool) -> bool {
    drives > 1 || !confirm_single
}
