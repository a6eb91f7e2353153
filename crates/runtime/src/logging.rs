//! The tracing setup every process uses.

use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;

/// Logs to stderr, filtered by `RUST_LOG` (default `info`), each line tagged with the process.
/// Also quietens iceoryx2's own logger to warnings, which would otherwise print on stdout.
pub fn init_tracing(process_name: &str) {
    init_tracing_at(process_name, "info");
}

/// As [`init_tracing`], with `default_filter` where `RUST_LOG` is not set (a benchmark that
/// prints a table wants only warnings).
pub fn init_tracing_at(process_name: &str, default_filter: &str) {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default_filter));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour only for a person at a terminal; logs written to files stay plain text.
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .try_init();
    tracing::info!(process = process_name, pid = std::process::id(), "starting");
}

/// Lets one message through per second and counts the ones it held back: what a 1 kHz loop
/// says about a condition that lasts (a refused input, a failing port) without flooding the log.
#[derive(Debug, Clone, Copy, Default)]
pub struct Throttle {
    last_ns: Option<u64>,
    held_back: u64,
}

impl Throttle {
    const PERIOD_NS: u64 = 1_000_000_000;

    /// `Some(held back since the last one)` if a message may go out at `now_ns`.
    pub fn allow(&mut self, now_ns: u64) -> Option<u64> {
        match self.last_ns {
            Some(last) if now_ns.saturating_sub(last) < Self::PERIOD_NS => {
                self.held_back += 1;
                None
            }
            _ => {
                self.last_ns = Some(now_ns);
                Some(std::mem::take(&mut self.held_back))
            }
        }
    }
}

#[cfg(test)]
mod throttle_tests {
    use super::Throttle;

    const SECOND_NS: u64 = 1_000_000_000;

    #[test]
    fn the_throttle_passes_one_message_per_second() {
        let mut t = Throttle::default();
        assert_eq!(t.allow(0), Some(0));
        assert_eq!(t.allow(SECOND_NS / 2), None);
        assert_eq!(t.allow(SECOND_NS - 1), None);
        assert_eq!(t.allow(SECOND_NS), Some(2));
        assert_eq!(t.allow(SECOND_NS + 1), None);
    }
}
