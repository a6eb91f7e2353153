//! `voliro fault <target> <kind> [--for S] [--param KEY=VALUE ...]`: break a running stack on
//! purpose, and get an honest answer. The target and kind are checked against the catalog
//! and the stack's description before anything is sent; a fault is reported applied only when
//! the process that applies it says it is in effect. `voliro fault --list` prints the catalog.

use anyhow::{bail, Context};
use serde::Serialize;

use voliro_runtime::faults::catalog;
use voliro_runtime::faults::client::{self, FaultAnswer, FaultClient, ANSWER_TIMEOUT};
use voliro_runtime::faults::spec::{check_params, parse_param};
use voliro_runtime::prelude::*;
use voliro_runtime::text::{fits, text};
use voliro_supervisor::fault_target::resolve;
use voliro_supervisor::StackConfig;

/// What was asked.
pub struct FaultArgs {
    pub target: String,
    pub kind: String,
    pub for_s: Option<f64>,
    pub params: Vec<String>,
    /// End the fault with this id instead of starting one.
    pub end: Option<u64>,
}

/// The answer, as `--json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct FaultOutcome {
    pub fault_id: u64,
    pub target: String,
    pub kind: String,
    pub state: String,
    pub applied_by_pid: u32,
    pub start_cycle_ns: u64,
    pub reason: String,
}

/// Checks, sends, waits for the applier's answer.
pub fn run(bus: &Bus, stack: &StackConfig, args: &FaultArgs) -> anyhow::Result<FaultOutcome> {
    if !fits::<48>(&args.target) {
        bail!("target {:?}: longer than a request carries", args.target);
    }
    let (kind, given) = if args.end.is_some() {
        (None, Vec::new())
    } else {
        let kind = resolve(stack, &args.target, &args.kind)?;
        let given: Vec<(String, f64)> = args
            .params
            .iter()
            .map(|p| parse_param(p))
            .collect::<Result<_, _>>()
            .map_err(anyhow::Error::msg)?;
        let checked = check_params(kind, &given).map_err(anyhow::Error::msg)?;
        (Some(kind), checked)
    };
    if let Some(for_s) = args.for_s {
        if !(for_s.is_finite() && for_s > 0.0) {
            bail!("--for {for_s}: must be a positive time in seconds");
        }
    }
    // A stack must be running: its supervisor's status says so. A fault of the simulated
    // vehicle needs the simulator in it.
    let status = crate::ops::stack_status(bus)?;
    let simulated = crate::ops::status_lines(&status)
        .iter()
        .any(|p| p.name == "simulator" && p.state == "Running");
    if catalog::vehicle_target(&args.target).is_some() && !simulated {
        bail!(
            "{} is part of the simulated vehicle, and no simulator runs in this stack",
            args.target
        );
    }
    let fault_id = args.end.unwrap_or_else(client::new_fault_id);
    let request = match kind {
        None => client::end_request(fault_id, &args.target, &args.kind),
        Some(kind) => client::start_request(
            fault_id,
            &args.target,
            kind,
            args.for_s.map_or(0, |s| (s * 1e9).round() as u64),
            &given,
        ),
    }
    .map_err(anyhow::Error::msg)?;
    let mut faults = FaultClient::new(bus)?;
    faults.send(request)?;
    let status = match faults.wait_for(fault_id)? {
        FaultAnswer::Applied(s) | FaultAnswer::Ended(s) => s,
        FaultAnswer::Refused(s) => bail!(
            "fault refused by pid {}: {}",
            s.applied_by_pid,
            text(&s.reason)
        ),
        FaultAnswer::Silent { .. } => bail!(
            "no process acknowledged fault {fault_id} within {ANSWER_TIMEOUT:?}: it is not known to be in effect"
        ),
    };
    Ok(FaultOutcome {
        fault_id,
        target: text(&status.target),
        kind: text(&status.kind),
        state: format!("{:?}", status.state),
        applied_by_pid: status.applied_by_pid,
        start_cycle_ns: status.start_cycle_ns,
        reason: text(&status.reason),
    })
}

/// `voliro fault --list`.
pub fn list() -> String {
    catalog::describe()
}

/// The targets named in a `voliro fault` error are the stack's: checked with its description.
pub fn load_stack(config_dir: &std::path::Path) -> anyhow::Result<StackConfig> {
    load_config(config_dir, "stack.toml", StackConfig::validate).context("the stack's description")
}
