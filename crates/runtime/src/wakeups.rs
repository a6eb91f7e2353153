//! Counts of the wake-up path, per process: what the ports notified, how often a wait slept in
//! the kernel, how often it was woken, and how many wake-ups found nothing new to read. The
//! data path is cheap; these say what the wake-up path costs around it.
//!
//! Counted always (a relaxed atomic add each). Reported once at exit: in the process's log and,
//! when `VOLIRO_WAKEUP_COUNTS_DIR` is set, as `<dir>/<process>-<pid>.json` for `voliro bench`.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;

/// The environment variable naming the directory the counts are written to at exit.
pub const COUNTS_DIR_ENV: &str = "VOLIRO_WAKEUP_COUNTS_DIR";

static PUBLISHES_NOTIFYING: AtomicU64 = AtomicU64::new(0);
static LISTENERS_NOTIFIED: AtomicU64 = AtomicU64::new(0);
static WAKE_SYSCALLS: AtomicU64 = AtomicU64::new(0);
static WAITS: AtomicU64 = AtomicU64::new(0);
static SLEEPS: AtomicU64 = AtomicU64::new(0);
static WOKEN: AtomicU64 = AtomicU64::new(0);
static EMPTY_WAKES: AtomicU64 = AtomicU64::new(0);
static TIMEOUTS: AtomicU64 = AtomicU64::new(0);

/// One process's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct WakeupCounts {
    /// Publishes on a topic with a wake-up (one notification each).
    pub notifications: u64,
    /// Listeners those notifications reached (iceoryx2 events: one datagram each), or, with
    /// the futex doorbell, the processes sleeping on the topic when it rang.
    pub listeners_notified: u64,
    /// Kernel calls the notifications made (iceoryx2: one per listener; doorbell: one
    /// FUTEX_WAKE, only while someone sleeps).
    pub wake_syscalls: u64,
    /// Calls to a port's wait.
    pub waits: u64,
    /// Waits that went to sleep in the kernel (the rest returned at once: something was
    /// already signalled).
    pub sleeps: u64,
    /// Waits that returned because of a notification (fresh or stale).
    pub woken: u64,
    /// Wake-ups after which the port had nothing new to read: a stale notification, or one
    /// meant for a sample already taken.
    pub empty_wakes: u64,
    /// Waits that ran out their timeout.
    pub timeouts: u64,
}

pub(crate) fn notified(listeners: u64, syscalls: u64) {
    PUBLISHES_NOTIFYING.fetch_add(1, Ordering::Relaxed);
    LISTENERS_NOTIFIED.fetch_add(listeners, Ordering::Relaxed);
    WAKE_SYSCALLS.fetch_add(syscalls, Ordering::Relaxed);
}

/// One wait: whether it slept in the kernel, and whether a notification ended it.
pub(crate) fn waited(slept: bool, woken: bool) {
    WAITS.fetch_add(1, Ordering::Relaxed);
    SLEEPS.fetch_add(slept as u64, Ordering::Relaxed);
    if woken {
        WOKEN.fetch_add(1, Ordering::Relaxed);
    } else {
        TIMEOUTS.fetch_add(1, Ordering::Relaxed);
    }
}

pub(crate) fn empty_wake() {
    EMPTY_WAKES.fetch_add(1, Ordering::Relaxed);
}

/// The counts of this process so far.
pub fn counts() -> WakeupCounts {
    WakeupCounts {
        notifications: PUBLISHES_NOTIFYING.load(Ordering::Relaxed),
        listeners_notified: LISTENERS_NOTIFIED.load(Ordering::Relaxed),
        wake_syscalls: WAKE_SYSCALLS.load(Ordering::Relaxed),
        waits: WAITS.load(Ordering::Relaxed),
        sleeps: SLEEPS.load(Ordering::Relaxed),
        woken: WOKEN.load(Ordering::Relaxed),
        empty_wakes: EMPTY_WAKES.load(Ordering::Relaxed),
        timeouts: TIMEOUTS.load(Ordering::Relaxed),
    }
}

/// Logs the counts and, if `VOLIRO_WAKEUP_COUNTS_DIR` is set, writes them there.
pub fn report(process: &str) {
    let counts = counts();
    tracing::info!(
        process,
        mechanism = crate::doorbell::mechanism().name(),
        notifications = counts.notifications,
        listeners_notified = counts.listeners_notified,
        wake_syscalls = counts.wake_syscalls,
        waits = counts.waits,
        sleeps = counts.sleeps,
        woken = counts.woken,
        empty_wakes = counts.empty_wakes,
        timeouts = counts.timeouts,
        "wake-up counts"
    );
    let Some(dir) = std::env::var_os(COUNTS_DIR_ENV) else {
        return;
    };
    let path = std::path::Path::new(&dir).join(format!("{process}-{}.json", std::process::id()));
    let written = serde_json::to_string(&counts)
        .map_err(|e| e.to_string())
        .and_then(|text| std::fs::write(&path, text).map_err(|e| e.to_string()));
    if let Err(reason) = written {
        tracing::warn!(path = %path.display(), %reason, "cannot write the wake-up counts");
    }
}
