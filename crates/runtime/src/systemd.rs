//! systemd's service notification (`Type=notify`): READY=1 once the process's ports exist and
//! its loop runs, and WATCHDOG=1 while that loop goes round, whether or not inputs came, so that
//! systemd restarts a process whose own loop hangs. A trigger that stops is not this process's
//! fault: pinging only on cycles once made systemd SIGABRT every healthy consumer of a stalled
//! producer (the ESC bridge waiting for the FC link at boot). Stale inputs are a matter for
//! health and the commander's failsafe. Outside systemd (no `NOTIFY_SOCKET`) every call does
//! nothing.

use std::time::{Duration, Instant};

/// The notifications of one process.
pub struct SystemdNotifier {
    /// Half the watchdog period systemd asked for, if it asked.
    ping_every: Option<Duration>,
    last_ping: Instant,
}

impl SystemdNotifier {
    pub fn from_env() -> Self {
        let watchdog = sd_notify::watchdog_enabled();
        if let Some(period) = watchdog {
            tracing::info!(
                watchdog_s = period.as_secs_f64(),
                "systemd watchdog: pinging while the loop runs"
            );
        }
        Self {
            ping_every: watchdog.map(|p| p / 2),
            last_ping: Instant::now(),
        }
    }

    /// The ports exist and the loop runs.
    pub fn ready(&self) {
        send(&[sd_notify::NotifyState::Ready], "READY=1");
    }

    /// Called on every turn of the loop (after cycles and on idle wake-ups alike): pings the
    /// watchdog at most every half period.
    pub fn alive(&mut self) {
        let Some(every) = self.ping_every else {
            return;
        };
        if self.last_ping.elapsed() < every {
            return;
        }
        self.last_ping = Instant::now();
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
