//! A scenario's `[[fault]]` table in a `voliro sim` run: each fault checked against the
//! catalog and the stack before anything starts, then given to whoever applies it, keyed on
//! simulated time so that the run stays a function of its seed: the ports of a process
//! (`--fault`), the simulator (`--vehicle-fault`), or the supervisor at a lockstep pause (crash,
//! hang). The run's JSON lists each under `faults`, with the applier's acknowledgement.

use std::collections::BTreeMap;

use crate::StackConfig;
use anyhow::bail;
use serde::Serialize;
use voliro_commander::Scenario;
use voliro_interfaces::{FaultState, FaultStatus};
use voliro_runtime::faults::catalog;
use voliro_runtime::text::text;

use crate::schedule::{ActionKind, Scheduled};

/// What the run does with the scenario's faults.
#[derive(Debug, Default)]
pub struct FaultPlan {
    /// Extra command-line arguments per process.
    pub args: BTreeMap<String, Vec<String>>,
    /// The supervisor's part (crash, hang and its end).
    pub actions: Vec<Scheduled>,
    pub faults: Vec<PlannedFault>,
}

#[derive(Debug, Clone)]
pub struct PlannedFault {
    pub id: u64,
    pub target: String,
    pub kind: String,
    pub at_s: f64,
    pub end_s: Option<f64>,
    /// Applied by the supervisor (its acknowledgement is the schedule's record).
    pub by_supervisor: bool,
}

/// One fault in `voliro sim --json`: a scheduled one, or one injected live with `voliro fault`.
#[derive(Debug, Clone, Serialize)]
pub struct FaultReport {
    pub id: u64,
    pub target: String,
    pub kind: String,
    pub start_s: f64,
    pub end_s: Option<f64>,
    /// The applier said it was in effect.
    pub acknowledged: bool,
    /// From its start until the stack first showed it noticed, s; none: it showed nothing.
    pub detected_after_s: Option<f64>,
    /// What the stack did, in words.
    pub reaction: String,
}

fn spec_text(
    kind: &str,
    target: &str,
    at_s: f64,
    end_s: Option<f64>,
    params: &BTreeMap<String, f64>,
    id: u64,
) -> String {
    let until = end_s.map_or("inf".to_string(), |e| e.to_string());
    let mut text = format!("{kind}:{target}@{at_s}..{until}");
    for (key, value) in params {
        text.push_str(&format!(",{key}={value}"));
    }
    text.push_str(&format!(",id={id}"));
    text
}

pub fn plan(
    scenario: &Scenario,
    stack: &StackConfig,
    running: &[&str],
) -> anyhow::Result<FaultPlan> {
    let mut plan = FaultPlan::default();
    for (index, f) in scenario.faults.iter().enumerate() {
        let id = index as u64 + 1;
        let end_s = f.for_s.map(|d| f.at_s + d);
        let key = format!("scenario `fault[{index}]` ({} {})", f.target, f.kind);
        let given: Vec<(String, f64)> = f.params.iter().map(|(k, v)| (k.clone(), *v)).collect();
        let mut by_supervisor = false;
        if catalog::vehicle_target(&f.target).is_some() {
            let kind = crate::fault_target::resolve(stack, &f.target, &f.kind)
                .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
            voliro_runtime::faults::spec::check_params(kind, &given)
                .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
            if !running.contains(&"simulator") {
                bail!("{key}: there is no simulated vehicle in this run");
            }
            let spec = spec_text(&f.kind, &f.target, f.at_s, end_s, &f.params, id);
            plan.args
                .entry("simulator".into())
                .or_default()
                .extend(["--vehicle-fault".into(), spec]);
        } else {
            let (process, topic) = match f.target.split_once(':') {
                Some((p, t)) => (p, Some(t)),
                None => (f.target.as_str(), None),
            };
            if !running.contains(&process) {
                bail!(
                    "{key}: no process {process:?} in this run (its processes: {})",
                    running.join(", ")
                );
            }
            let kind = crate::fault_target::resolve(stack, &f.target, &f.kind)
                .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
            voliro_runtime::faults::spec::check_params(kind, &given)
                .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
            match (topic, f.kind.as_str()) {
                (None, "crash") => {
                    by_supervisor = true;
                    plan.actions.push(Scheduled {
                        kind: ActionKind::Kill,
                        process: process.into(),
                        at_s: f.at_s,
                    });
                }
                (None, "hang") => {
                    by_supervisor = true;
                    plan.actions.push(Scheduled {
                        kind: ActionKind::Hang,
                        process: process.into(),
                        at_s: f.at_s,
                    });
                    if let Some(end) = end_s.filter(|&e| e < scenario.flight_end_s()) {
                        plan.actions.push(Scheduled {
                            kind: ActionKind::Continue,
                            process: process.into(),
                            at_s: end,
                        });
                    }
                }
                (topic, kind) => {
                    let spec = spec_text(
                        kind,
                        topic.unwrap_or("process"),
                        f.at_s,
                        end_s,
                        &f.params,
                        id,
                    );
                    plan.args
                        .entry(process.into())
                        .or_default()
                        .extend(["--fault".into(), spec]);
                }
            }
        }
        plan.faults.push(PlannedFault {
            id,
            target: f.target.clone(),
            kind: f.kind.clone(),
            at_s: f.at_s,
            end_s,
            by_supervisor,
        });
    }
    Ok(plan)
}

/// What the run reports of each planned fault: the appliers' answers (`statuses`, on the stack
/// clock, `offset_ns` ahead of simulated time) and, for the supervisor's, its schedule's
/// outcome; `detected` gives the first sign of it in the flight.
pub fn report(
    plan: &FaultPlan,
    statuses: &[FaultStatus],
    supervisor_outcome: impl Fn(&PlannedFault) -> Option<String>,
    detected: impl Fn(&PlannedFault) -> Option<(f64, String)>,
) -> Vec<FaultReport> {
    // Live faults (`voliro fault` on a running `voliro sim --realtime`) are reported too: the
    // statuses of ids no plan holds.
    let mut live: Vec<PlannedFault> = Vec::new();
    for s in statuses {
        let planned = plan.faults.iter().any(|f| f.id == s.fault_id);
        if planned || live.iter().any(|f| f.id == s.fault_id) {
            continue;
        }
        live.push(PlannedFault {
            id: s.fault_id,
            target: text(&s.target),
            kind: text(&s.kind),
            at_s: s.start_cycle_ns as f64 * 1e-9,
            end_s: None,
            by_supervisor: false,
        });
    }
    plan.faults
        .iter()
        .chain(live.iter())
        .map(|f| {
            let applied = statuses
                .iter()
                .find(|s| s.fault_id == f.id && s.state == FaultState::Applied);
            let ended = statuses
                .iter()
                .find(|s| s.fault_id == f.id && s.state == FaultState::Ended);
            let refused = statuses
                .iter()
                .find(|s| s.fault_id == f.id && s.state == FaultState::Refused);
            let (acknowledged, start_s) = match (applied, f.by_supervisor) {
                (Some(s), _) => (true, s.start_cycle_ns as f64 * 1e-9),
                (None, true) => (supervisor_outcome(f).is_some_and(|o| o == "done"), f.at_s),
                (None, false) => (false, f.at_s),
            };
            let (detected_after_s, reaction) = match (refused, detected(f)) {
                (Some(r), _) => (None, format!("refused by its applier: {}", text(&r.reason))),
                (None, Some((at_s, what))) => (Some((at_s - start_s).max(0.0)), what),
                (None, None) => (None, "none: the stack showed no sign of it".into()),
            };
            FaultReport {
                id: f.id,
                target: f.target.clone(),
                kind: f.kind.clone(),
                start_s,
                end_s: ended.map(|s| s.end_cycle_ns as f64 * 1e-9).or(f.end_s),
                acknowledged,
                detected_after_s,
                reaction,
            }
        })
        .collect()
}
