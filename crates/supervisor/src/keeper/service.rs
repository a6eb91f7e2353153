//! `voliro keeper`: the state keeper of a stack run by systemd, where no supervisor is. It
//! keeps the newest handover state of every swappable process (as `voliro launch`'s
//! supervisor does) and, once a process has stopped publishing, offers it to the next
//! instance: the units start those with `--resume`, so a unit that systemd restarts resumes
//! from its dead instance's last cycle instead of from zero.
//!
//! It takes each state out every 2 ms, before the dead process's memory is cleaned up (the
//! next instance does that when it starts, `RestartSec` after the death). A state is offered
//! only while it is fresh (`MAX_OFFER_AGE`): a process stopped on purpose and started much
//! later starts from its initial state (and the process itself refuses a state older than
//! `[keeper] max_state_age_s` of stack time).
//!
//! The keeper's own death loses no state: each state it offers is also written to
//! `<state dir>/<process>.state` (`keeper/file.rs`), and a keeper that starts reads those back
//! and offers them again, as long as no newer state of that process comes. What stays lost is a
//! process that dies within the keeper's 20 ms stop detection of the keeper's own death: two
//! deaths at once, whose restart then starts from the initial state and says so.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use super::StateKeeper;
use voliro_runtime::prelude::*;
use voliro_runtime::systemd::SystemdNotifier;
use voliro_runtime::task::HealthReporter;

/// A state whose cycle has not moved for this long belongs to a process that stopped.
const STOPPED_AFTER: Duration = Duration::from_millis(20);
/// A state older than this is not offered: it belongs to another flight.
const MAX_OFFER_AGE: Duration = Duration::from_secs(10);

struct Kept {
    cycle_ns: u64,
    changed: Instant,
    offered: bool,
}

pub fn run(bus: &Bus, state_dir: &std::path::Path) -> anyhow::Result<()> {
    let names: Vec<&str> = voliro_interfaces::SWAPPABLE_PROCESSES
        .iter()
        .map(|(name, _)| *name)
        .collect();
    let mut keeper = StateKeeper::open(bus, &names)?;
    let mut health = HealthReporter::new(bus)?;
    let mut systemd = SystemdNotifier::from_env();
    health.state = voliro_interfaces::HealthState::Running;
    health.publish()?;
    systemd.ready();
    tracing::info!(
        namespace = bus.namespace(),
        state_dir = %state_dir.display(),
        "keeping the handover state of {names:?}"
    );
    let mut kept: HashMap<&str, Kept> = HashMap::new();
    for &name in &names {
        if let Some((cycle_ns, age)) = keeper.load(name, state_dir) {
            tracing::info!(
                process = name,
                after_cycle_ns = cycle_ns,
                saved_s_ago = age.as_secs_f64(),
                "a kept state read back from the previous keeper's file"
            );
            kept.insert(
                name,
                Kept {
                    cycle_ns,
                    changed: Instant::now().checked_sub(age).unwrap_or_else(Instant::now),
                    offered: false,
                },
            );
        }
    }
    let mut last_health = Instant::now();
    while !shutdown_requested() {
        for &name in &names {
            let Some(cycle_ns) = keeper.capture(name)? else {
                continue;
            };
            let entry = kept.entry(name).or_insert(Kept {
                cycle_ns,
                changed: Instant::now(),
                offered: false,
            });
            if entry.cycle_ns != cycle_ns {
                *entry = Kept {
                    cycle_ns,
                    changed: Instant::now(),
                    offered: false,
                };
            }
            let stopped = entry.changed.elapsed();
            if !entry.offered && stopped >= STOPPED_AFTER && stopped <= MAX_OFFER_AGE {
                entry.offered = keeper.offer(name)?;
                if let Err(e) = keeper.save(name, state_dir) {
                    tracing::error!(
                        process = name,
                        dir = %state_dir.display(),
                        error = %e,
                        "cannot write the kept state: a keeper restart would lose it"
                    );
                }
                tracing::info!(
                    process = name,
                    after_cycle_ns = cycle_ns,
                    "it stopped publishing: its state is kept for its next instance"
                );
            }
        }
        keeper.deliver()?;
        // Pinged once a round: a keeper that stops taking states out is restarted.
        health.record_cycle(Duration::ZERO);
        systemd.alive();
        if last_health.elapsed() >= Duration::from_millis(100) {
            health.publish()?;
            last_health = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    systemd.stopping();
    Ok(())
}
