//! systemd's service notification (`Type=notify`): READY=1 once the process's ports exist and
//! its loop runs, and WATCHDOG=1 only while its cycles progress, so that systemd restarts a
//! process whose loop hangs or whose trigger has stopped. Outside systemd (no `NOTIFY_SOCKET`)
//! every call does nothing.

use std::time::{Duration, Instant};

/// The notifications of one process.
pub struct SystemdNotifier {
    /// Half the watchdog period systemd asked for, if it asked.
    ping_every: Option<Duration>,
    last_ping: Instant,
    cycles_at_last_ping: u64,
}

impl SystemdNotifier {
    pub fn from_env() -> Self {
        let watchdog = sd_notify::watchdog_enabled();
        if let Some(period) = watchdog {
            tracing::info!(
                watchdog_s = period.as_secs_f64(),
                "systemd watchdog: pinging while cycles progress"
            );
        }
        Self {
            ping_every: watchdog.map(|p| p / 2),
            last_ping: Instant::now(),
            cycles_at_last_ping: 0,
        }
    }

    /// The ports exist and the loop runs.
    pub fn ready(&self) {
        send(&[sd_notify::NotifyState::Ready], "READY=1");
    }

    /// Called after cycles (or on idle wake-ups) with the cycle count so far: pings the
    /// watchdog at most every half period, and only if a cycle has run since the last ping.
    pub fn progress(&mut self, cycles: u64) {
        let Some(every) = self.ping_every else {
            return;
        };
        if self.last_ping.elapsed() < every || cycles == self.cycles_at_last_ping {
            return;
        }
        self.last_ping = Instant::now();
        self.cycles_at_last_ping = cycles;
        send(&[sd_notify::NotifyState::Watchdog], "WATCHDOG=1");
    }

    pub fn stopping(&self) {
        send(&[sd_notify::NotifyState::Stopping], "STOPPING=1");
    }
}

fn send(state: &[sd_notify::NotifyState], what: &str) {
    if let Err(e) = sd_notify::notify(state) {
        tracing::warn!(notification = what, error = %e, "cannot notify systemd");
    }
}
