//! What a fault may name: a target (`<process>`, `<process>:<topic>`, or a vehicle part such
//! as `rotor-3`) and one of its kinds, checked against the catalog and the stack's description
//! before anything is sent or scheduled (`voliro fault`, a scenario's `[[faults]]`).

use anyhow::bail;
use voliro_interfaces as ifc;
use voliro_runtime::faults::catalog::{self, Kind};

use crate::StackConfig;

/// The kind `kind` of `target`, checked against the catalog and the stack's description.
pub fn resolve(stack: &StackConfig, target: &str, kind: &str) -> anyhow::Result<&'static Kind> {
    if let Some((class, _)) = catalog::vehicle_target(target) {
        let kinds: Vec<&str> = class.kinds.iter().map(|k| k.name).collect();
        return catalog::vehicle_kind(target, kind)
            .map(|(k, _)| k)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "nothing implements `{kind}` of {target}; its kinds: {}",
                    kinds.join(", ")
                )
            });
    }
    let processes: Vec<&str> = stack.processes.iter().map(|p| p.name.as_str()).collect();
    let (process, topic) = match target.split_once(':') {
        Some((p, t)) => (p, Some(t)),
        None => (target, None),
    };
    let Some(config) = stack.process(process) else {
        bail!(
            "no target {target:?}: the targets are <process>, <process>:<topic>, rotor-<1..6>, tilt-<1..6>, mocap, imu, wind, payload and fc-link (emulated hardware); the processes {} (see `voliro fault --list`)",
            processes.join(", ")
        );
    };
    let Some(topic) = topic else {
        let kinds = ["crash", "hang", "slow"];
        let found = catalog::CATALOG
            .iter()
            .filter(|c| c.pattern == "<process>")
            .flat_map(|c| c.kinds.iter())
            .find(|k| k.name == kind);
        return found.ok_or_else(|| {
            anyhow::anyhow!(
                "nothing implements `{kind}` of a process; its kinds: {}",
                kinds.join(", ")
            )
        });
    };
    if !ifc::ALL_TOPIC_NAMES.contains(&topic) {
        bail!(
            "no topic {topic:?}; the topics are {}",
            ifc::ALL_TOPIC_NAMES.join(", ")
        );
    }
    let publishes = config.publishes.iter().any(|t| t == topic);
    let receives = config.trigger == topic || config.reads.iter().any(|t| t == topic);
    if !publishes && !receives {
        bail!("{process} neither publishes nor receives {topic} (stack.toml)");
    }
    let kind = catalog::message_kind(kind).ok_or_else(|| {
        let kinds: Vec<&str> = catalog::MESSAGE_KINDS.iter().map(|k| k.name).collect();
        anyhow::anyhow!(
            "nothing implements `{kind}` of a message; the kinds: {}",
            kinds.join(", ")
        )
    })?;
    if publishes && !["wrong", "garbage", "off"].contains(&kind.name) {
        bail!(
            "{process} publishes {topic}: `{}` acts on an input; give the process that receives it",
            kind.name
        );
    }
    Ok(kind)
}
