//! Waiting for other processes of the stack, through their health reports.

use std::time::{Duration, Instant};

use voliro_interfaces::{Health, HealthState, HEALTH};

use crate::bus::{Bus, BusError};
use crate::ports::Subscriber;
use crate::task::{shutdown_requested, HealthReporter};

/// Why the peers did not all come up.
#[derive(Debug, thiserror::Error)]
pub enum PeersError {
    #[error("these processes did not report Running within {timeout:?}: {missing:?}")]
    Timeout {
        timeout: Duration,
        missing: Vec<String>,
    },
    #[error("stopped while waiting for {0:?}")]
    Interrupted(Vec<String>),
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// The process name in a health report.
pub fn health_name(health: &Health) -> String {
    let len = health
        .name
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(health.name.len());
    String::from_utf8_lossy(&health.name[..len]).into_owned()
}

/// Waits until every process in `names` has reported Running on the health topic. Health has
/// a history of one per publisher, so a report sent before this call still counts.
pub fn wait_until_running(
    bus: &Bus,
    names: &[String],
    timeout: Duration,
) -> Result<(), PeersError> {
    let mut health: Subscriber<Health> = bus.waking_subscriber(HEALTH, 64)?;
    // This process says it is starting meanwhile, so that a supervisor sees it alive.
    let mut own = HealthReporter::new(bus)?;
    let mut last_report: Option<Instant> = None;
    let mut missing: Vec<String> = names.to_vec();
    let start = Instant::now();
    while !missing.is_empty() {
        if last_report.is_none_or(|at| at.elapsed() >= Duration::from_millis(100)) {
            own.publish()?;
            last_report = Some(Instant::now());
        }
        if shutdown_requested() {
            return Err(PeersError::Interrupted(missing));
        }
        if start.elapsed() > timeout {
            return Err(PeersError::Timeout { timeout, missing });
        }
        health.receive_each(|h| {
            if h.state == HealthState::Running {
                let name = health_name(h);
                missing.retain(|m| *m != name);
            }
        })?;
        health.wait(Duration::from_millis(50))?;
    }
    Ok(())
}
