//! What the commander makes of the health reports of the processes it depends on.
//!
//! - The allocator reporting `Degraded` flies without an actuator it has found failed: that is
//!   an actuator failure (hold, then land).
//! - Another watched process reporting `Degraded`, or any reporting `InputRefused` (the
//!   allocator refusing its wrenches among them: the fault is their producer's, not an
//!   actuator's), is unhealthy (hold, then land, unless it recovers).
//! - The estimator's degradations are not read here: the estimate's own status carries them
//!   to the commander a cycle earlier.
//! - In real time, a process whose reports stop for `silent_after_s` after it has been heard
//!   is unhealthy too. In lockstep a missing process stops time itself, so silence means
//!   nothing there.
//!
//! Determinism: a report carries the cycle it is as of, and in lockstep a report of cycle k
//! has reached every reader before cycle k + 2 starts. So in lockstep the watch applies only
//! reports up to two cycles back, whatever else has arrived: two runs decide alike.

use std::collections::{BTreeMap, VecDeque};

use serde::Deserialize;

/// `config/commander.toml`'s `[health]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HealthWatchConfig {
    /// The processes whose health the commander acts on (those not running are ignored
    /// until they are first heard).
    pub watched: Vec<String>,
    /// Real time: a watched process not heard for this long is unhealthy, s.
    pub silent_after_s: f64,
}

/// The process whose `Degraded` means an actuator was given up.
pub const ALLOCATOR: &str = "allocator";
/// The process whose degradations the estimate's status carries.
pub const ESTIMATOR: &str = "estimator";

/// One report, as the watch needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub process: String,
    /// Whether it comes from the instance whose outputs count (not a swap's standby).
    pub active: bool,
    /// The reason while the process is `Degraded` or `InputRefused`.
    pub degraded: Option<String>,
    /// The reason is an input refused (`InputRefused`), not something of its own.
    pub input_refused: bool,
    /// What it reports itself as (`Running`, `Starting`, ...), for the pre-arm checks.
    pub state: String,
    /// The cycle the report is as of, ns.
    pub cycle_stamp_ns: u64,
}

#[derive(Debug, Clone, Default)]
struct Watched {
    /// Reports not yet applied (lockstep: too recent), in arrival order.
    pending: VecDeque<Report>,
    degraded: Option<String>,
    input_refused: bool,
    /// The state of the newest report applied.
    state: Option<String>,
    /// Stack time the commander last heard it, ns.
    heard_at_ns: Option<u64>,
}

/// The verdict for one cycle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Verdict {
    pub actuator_failed: Option<String>,
    pub unhealthy: Option<String>,
}

#[derive(Debug, Clone)]
pub struct HealthWatch {
    config: HealthWatchConfig,
    processes: BTreeMap<String, Watched>,
}

impl HealthWatch {
    pub fn new(config: HealthWatchConfig) -> Self {
        Self {
            config,
            processes: BTreeMap::new(),
        }
    }

    /// Takes a report heard at stack time `heard_at_ns`. Reports of processes not watched
    /// and of standby instances are dropped.
    pub fn hear(&mut self, report: Report, heard_at_ns: u64) {
        if !report.active || !self.config.watched.contains(&report.process) {
            return;
        }
        let entry = self.processes.entry(report.process.clone()).or_default();
        entry.heard_at_ns = Some(heard_at_ns);
        entry.pending.push_back(report);
    }

    /// The verdict at stack time `now_ns`. `applied_up_to_ns`: in lockstep, the cycle two
    /// back (reports after it wait); in real time `None` (every report counts, and so does
    /// silence).
    pub fn verdict(&mut self, now_ns: u64, applied_up_to_ns: Option<u64>) -> Verdict {
        let silent_after_ns = (self.config.silent_after_s * 1e9) as u64;
        let mut verdict = Verdict::default();
        for (name, entry) in &mut self.processes {
            while let Some(report) = entry.pending.front() {
                if applied_up_to_ns.is_some_and(|up_to| report.cycle_stamp_ns > up_to) {
                    break;
                }
                entry.degraded = report.degraded.clone();
                entry.input_refused = report.input_refused;
                entry.state = Some(report.state.clone());
                entry.pending.pop_front();
            }
            if name == ESTIMATOR {
                continue;
            }
            let silent_s = entry
                .heard_at_ns
                .filter(|_| applied_up_to_ns.is_none())
                .map(|at| now_ns.saturating_sub(at))
                .filter(|&ns| ns > silent_after_ns)
                .map(|ns| ns as f64 * 1e-9);
            if let Some(silent_s) = silent_s {
                verdict
                    .unhealthy
                    .get_or_insert_with(|| format!("{name}: no health for {silent_s:.1} s"));
            } else if let Some(reason) = &entry.degraded {
                let slot = if name == ALLOCATOR && !entry.input_refused {
                    &mut verdict.actuator_failed
                } else {
                    &mut verdict.unhealthy
                };
                slot.get_or_insert_with(|| format!("{name}: {reason}"));
            }
        }
        verdict
    }

    /// The pre-arm check of `required` (as of the last [`Self::verdict`]): the first that has
    /// not reported, or whose newest report is not `Running`. The estimator is judged by its
    /// estimate's status instead, as in the verdict.
    pub fn not_running(&self, required: &[String]) -> Option<String> {
        required
            .iter()
            .filter(|n| *n != ESTIMATOR)
            .find_map(
                |name| match self.processes.get(name).and_then(|e| e.state.as_deref()) {
                    None => Some(format!("{name} has not reported its health")),
                    Some("Running") => None,
                    Some(state) => Some(format!("{name} is {state}")),
                },
            )
    }

    /// Whether `name` is among the processes the watch acts on.
    pub fn watches(&self, name: &str) -> bool {
        self.config.watched.iter().any(|w| w == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn watch() -> HealthWatch {
        HealthWatch::new(HealthWatchConfig {
            watched: vec![
                "allocator".into(),
                "attitude-control".into(),
                "estimator".into(),
            ],
            silent_after_s: 0.5,
        })
    }

    fn report(process: &str, degraded: Option<&str>, cycle_ms: u64) -> Report {
        Report {
            process: process.into(),
            active: true,
            degraded: degraded.map(str::to_string),
            input_refused: false,
            state: if degraded.is_some() {
                "Degraded"
            } else {
                "Running"
            }
            .into(),
            cycle_stamp_ns: cycle_ms * 1_000_000,
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_degraded_allocator_is_an_actuator_failure_and_others_are_unhealthy() {
        let mut w = watch();
        w.hear(report("allocator", Some("rotor 1 failed"), 10), 10 * MS);
        w.hear(
            report("attitude-control", Some("estimate stale"), 10),
            10 * MS,
        );
        let v = w.verdict(12 * MS, None);
        assert_eq!(
            v.actuator_failed.as_deref(),
            Some("allocator: rotor 1 failed")
        );
        assert_eq!(
            v.unhealthy.as_deref(),
            Some("attitude-control: estimate stale")
        );
    }

    #[test]
    fn an_allocator_refusing_its_wrenches_is_unhealthy_not_an_actuator_failure() {
        let mut w = watch();
        let mut refusing = report("allocator", Some("wrench setpoints refused"), 10);
        refusing.input_refused = true;
        refusing.state = "InputRefused".into();
        w.hear(refusing, 10 * MS);
        let v = w.verdict(12 * MS, None);
        assert_eq!(v.actuator_failed, None);
        assert_eq!(
            v.unhealthy.as_deref(),
            Some("allocator: wrench setpoints refused")
        );
        // An arm waits for it to run again.
        assert_eq!(
            w.not_running(&["allocator".to_string()]).as_deref(),
            Some("allocator is InputRefused")
        );
    }

    #[test]
    fn the_estimator_and_standby_instances_and_unwatched_processes_decide_nothing() {
        let mut w = watch();
        w.hear(report("estimator", Some("dead reckoning"), 10), 10 * MS);
        let mut standby = report("allocator", Some("rotor 2 failed"), 10);
        standby.active = false;
        w.hear(standby, 10 * MS);
        w.hear(report("commander", Some("x"), 10), 10 * MS);
        assert_eq!(w.verdict(12 * MS, None), Verdict::default());
    }

    #[test]
    fn in_lockstep_only_reports_two_cycles_back_count() {
        let mut w = watch();
        w.hear(report("allocator", Some("rotor 1 failed"), 11), 11 * MS);
        // At cycle 12 only cycle 10 and before count: the report of 11 waits.
        assert_eq!(w.verdict(12 * MS, Some(10 * MS)), Verdict::default());
        assert!(w.verdict(13 * MS, Some(11 * MS)).actuator_failed.is_some());
        w.hear(report("allocator", None, 12), 13 * MS);
        assert!(w.verdict(13 * MS, Some(11 * MS)).actuator_failed.is_some());
        assert_eq!(w.verdict(14 * MS, Some(12 * MS)), Verdict::default());
    }

    #[test]
    fn silence_counts_in_real_time_only_and_only_after_a_process_was_heard() {
        let mut w = watch();
        assert_eq!(w.verdict(10_000 * MS, None), Verdict::default());
        w.hear(report("attitude-control", None, 10), 10 * MS);
        assert_eq!(w.verdict(500 * MS, None), Verdict::default());
        let v = w.verdict(600 * MS, None);
        assert_eq!(
            v.unhealthy.as_deref(),
            Some("attitude-control: no health for 0.6 s")
        );
        assert_eq!(w.verdict(600 * MS, Some(500 * MS)), Verdict::default());
    }

    #[test]
    fn an_arm_needs_every_required_process_running_as_of_the_applied_reports() {
        let mut w = watch();
        let required: Vec<String> = ["estimator", "allocator", "attitude-control"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            w.not_running(&required).as_deref(),
            Some("allocator has not reported its health")
        );
        let mut starting = report("allocator", None, 1);
        starting.state = "Starting".into();
        w.hear(starting, MS);
        w.hear(report("attitude-control", None, 1), MS);
        w.verdict(3 * MS, Some(MS));
        assert_eq!(
            w.not_running(&required).as_deref(),
            Some("allocator is Starting")
        );
        w.hear(report("allocator", None, 2), 2 * MS);
        w.verdict(3 * MS, Some(MS));
        assert!(
            w.not_running(&required).is_some(),
            "cycle 2 is not applied yet"
        );
        w.verdict(4 * MS, Some(2 * MS));
        assert_eq!(
            w.not_running(&required),
            None,
            "the estimator is not judged here"
        );
    }
}
