//! The `main` of every service: parse arguments, set up tracing, run, report the outcome.

use std::fmt::Display;
use std::process::ExitCode;

/// Runs `body` as the process `name`. An error is logged with its whole cause chain and the
/// process exits non-zero; nothing panics on the way out.
pub fn service_main<A: clap::Parser, E: Display>(
    name: &str,
    body: impl FnOnce(A) -> Result<(), E>,
) -> ExitCode {
    // Before anything starts a thread, so that every thread inherits it.
    let scheduling = crate::realtime::apply_from_env();
    crate::task::latch_termination_signals();
    let args = A::parse();
    crate::logging::init_tracing(name);
    match scheduling {
        crate::realtime::Scheduling::Normal => {}
        crate::realtime::Scheduling::Fifo(priority) => {
            tracing::info!(process = name, priority, "real-time scheduling: SCHED_FIFO");
        }
        crate::realtime::Scheduling::Refused(reason) => {
            tracing::warn!(process = name, %reason, "no real-time scheduling; running at normal priority");
        }
    }
    let outcome = body(args);
    crate::wakeups::report(name);
    match outcome {
        Ok(()) => {
            tracing::info!(process = name, "stopped cleanly");
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!(process = name, "{e:#}");
            ExitCode::FAILURE
        }
    }
}
