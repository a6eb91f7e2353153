//! Looking at a running stack, after uORB's `listener` and `uorb top`: print a topic's
//! messages, the processes' health, and the iceoryx2 nodes.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use voliro_interfaces as ifc;
use voliro_runtime::bus::{list_nodes, NodeLiveness};
use voliro_runtime::peers::health_name;
use voliro_runtime::prelude::*;

fn listen<T: Message>(
    bus: &Bus,
    topic: ifc::Topic<T>,
    count: usize,
    timeout: Duration,
) -> anyhow::Result<usize> {
    let mut subscriber = bus.waking_subscriber(topic, 64)?;
    let start = Instant::now();
    let mut printed = 0;
    while printed < count && start.elapsed() < timeout && !shutdown_requested() {
        subscriber.receive_each(|m| {
            if printed < count {
                println!("{m:?}");
                printed += 1;
            }
        })?;
        subscriber.wait(Duration::from_millis(100))?;
    }
    Ok(printed)
}

/// Prints up to `count` messages of `topic` (its name below the namespace, e.g.
/// `estimation/state`), waiting at most `timeout`. Returns how many were printed.
pub fn listener(bus: &Bus, topic: &str, count: usize, timeout: Duration) -> anyhow::Result<usize> {
    match topic {
        t if t == ifc::IMU.name => listen(bus, ifc::IMU, count, timeout),
        t if t == ifc::MOCAP.name => listen(bus, ifc::MOCAP, count, timeout),
        t if t == ifc::STATE_ESTIMATE.name => listen(bus, ifc::STATE_ESTIMATE, count, timeout),
        t if t == ifc::POSE_SETPOINT.name => listen(bus, ifc::POSE_SETPOINT, count, timeout),
        t if t == ifc::FORCE_SETPOINT.name => listen(bus, ifc::FORCE_SETPOINT, count, timeout),
        t if t == ifc::WRENCH_SETPOINT.name => listen(bus, ifc::WRENCH_SETPOINT, count, timeout),
        t if t == ifc::ACTUATOR_COMMAND.name => listen(bus, ifc::ACTUATOR_COMMAND, count, timeout),
        t if t == ifc::ACTUATOR_STATE.name => listen(bus, ifc::ACTUATOR_STATE, count, timeout),
        t if t == ifc::GROUND_TRUTH.name => listen(bus, ifc::GROUND_TRUTH, count, timeout),
        t if t == ifc::HEALTH.name => listen(bus, ifc::HEALTH, count, timeout),
        t if t == ifc::TILT_STATE.name => listen(bus, ifc::TILT_STATE, count, timeout),
        t if t == ifc::ESC_STATUS.name => listen(bus, ifc::ESC_STATUS, count, timeout),
        t if t == ifc::HANDOVER.name => listen(bus, ifc::HANDOVER, count, timeout),
        t if t == ifc::SUPERVISOR_REQUEST.name => {
            listen(bus, ifc::SUPERVISOR_REQUEST, count, timeout)
        }
        t if t == ifc::SUPERVISOR_EVENT.name => listen(bus, ifc::SUPERVISOR_EVENT, count, timeout),
        t if t == ifc::STACK_STATUS.name => listen(bus, ifc::STACK_STATUS, count, timeout),
        t if t == ifc::LOCKSTEP_CONTROL.name => listen(bus, ifc::LOCKSTEP_CONTROL, count, timeout),
        other => anyhow::bail!(
            "no topic `{other}`; the topics are: {}",
            ifc::ALL_TOPIC_NAMES.join(", ")
        ),
    }
}

/// Prints a table of every process instance's health once a second, for `duration`. Two
/// instances of one process (a hot-swap's replacement beside the active one) are two rows;
/// an instance that stopped reporting for 2 s is dropped.
pub fn top(bus: &Bus, duration: Duration) -> anyhow::Result<()> {
    let mut health: Subscriber<ifc::Health> = bus.waking_subscriber(ifc::HEALTH, 256)?;
    // Per instance: the newest report and when it came, and the cycles one refresh ago.
    type Key = (String, u32);
    let mut latest: BTreeMap<Key, (Instant, ifc::Health)> = BTreeMap::new();
    let mut previous: BTreeMap<Key, (Instant, u64)> = BTreeMap::new();
    let start = Instant::now();
    let mut next_print = Instant::now() + Duration::from_secs(1);
    while start.elapsed() < duration && !shutdown_requested() {
        health.receive_each(|h| {
            let key = (health_name(h), h.header.instance_id);
            latest.insert(key, (Instant::now(), *h));
        })?;
        if Instant::now() >= next_print {
            next_print += Duration::from_secs(1);
            latest.retain(|_, (seen, _)| seen.elapsed() < Duration::from_secs(2));
            println!(
                "{:<18} {:>9} {:>7} {:<9} {:<15} {:>10} {:>9} {:>8} {:>8} {:>6} {:>6} {:>9}",
                "process",
                "instance",
                "pid",
                "role",
                "state",
                "cycles",
                "rate/s",
                "late",
                "refused",
                "lost",
                "dupl.",
                "max µs"
            );
            let now = Instant::now();
            for (key, (_, h)) in &latest {
                let rate = previous.get(key).map_or(0.0, |(at, cycles)| {
                    (h.cycles.saturating_sub(*cycles)) as f64 / (now - *at).as_secs_f64()
                });
                previous.insert(key.clone(), (now, h.cycles));
                println!(
                    "{:<18} {:>9} {:>7} {:<9} {:<15} {:>10} {:>9.0} {:>8} {:>8} {:>6} {:>6} {:>9}",
                    key.0,
                    key.1,
                    h.pid,
                    format!("{:?}", h.role),
                    format!("{:?}", h.state),
                    h.cycles,
                    rate,
                    h.deadline_misses,
                    h.rejected_inputs,
                    h.lost_messages,
                    h.duplicate_inputs,
                    h.max_cycle_compute_us
                );
            }
            println!();
        }
        health.wait(Duration::from_millis(100))?;
    }
    Ok(())
}

/// Prints every iceoryx2 node, alive or dead, of every namespace.
pub fn nodes(config_dir: &Path) -> anyhow::Result<()> {
    println!("{:<40} {:>8} state", "node (process@namespace)", "pid");
    for node in list_nodes(config_dir)? {
        let state = match node.state {
            NodeLiveness::Alive => "alive",
            NodeLiveness::Dead => "dead (cleaned up by the next node created)",
            NodeLiveness::Unknown => "unknown",
        };
        let pid = node.pid.map_or("-".to_string(), |p| p.to_string());
        println!("{:<40} {:>8} {state}", node.name, pid);
    }
    Ok(())
}
