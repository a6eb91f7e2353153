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
