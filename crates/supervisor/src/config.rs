//! `config/stack.toml`: the one description of the stack. Which processes exist, what each
//! triggers on and publishes, and what operations need of each: its restart policy and limit,
//! whether it may be hot-swapped, how long it may be silent before it counts as hung, and what
//! the vehicle does while it is missing. `voliro sim`, `voliro launch` and the systemd units
//! are all made from it.

use serde::Deserialize;

/// The whole stack.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    #[serde(rename = "process")]
    pub processes: Vec<ProcessConfig>,
    /// Which CPUs the processes run on, in lockstep and in real time (`placement`).
    #[serde(default)]
    pub placement: crate::placement::PlacementConfig,
    /// How long a hot-swap's replacement may take (`swap`).
    pub swap: SwapLimits,
    /// The kept states, and the state keeper of the systemd units (`keeper`).
    pub keeper: KeeperConfig,
}

/// `voliro keeper`, the units' state keeper: a real-time process like the ones whose state it
/// keeps, so that a loaded machine does not delay taking a dead process's state out.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeeperConfig {
    /// `SCHED_FIFO` priority (1–99) of its unit.
    pub realtime_priority: u8,
    /// The oldest kept state a restarted process resumes from, s of stack time from the cycle
    /// it follows to the new instance's first cycle (`--kept-state-max-age-s`). A restart takes
    /// some 50 ms; an older state belongs to a vehicle that has moved on.
    pub max_state_age_s: f64,
}

/// How long a hot-swap's replacement may take before it is refused and stopped, wall clock.
/// The running instance keeps control meanwhile, and after.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapLimits {
    /// From its start to its first handover message (standing by), s: a replacement that
    /// hangs, names itself as another process, or was built for another interface version
    /// (whose messages go to other services) never gets there.
    pub ready_timeout_s: f64,
    /// From the request to the takeover, s: the shadow cycles and the handover.
    pub takeover_timeout_s: f64,
}

/// When a process that has ended is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never: its end ends the run (the simulated world).
    Never,
    /// When it exits non-zero or is killed (a crash, a hang the supervisor killed).
    OnFailure,
    /// Whenever it ends while the stack runs, even with exit 0.
    Always,
}

impl RestartPolicy {
    /// As systemd's `Restart=` spells it.
    pub fn systemd(self) -> &'static str {
        match self {
            Self::Never => "no",
            Self::OnFailure => "on-failure",
            Self::Always => "always",
        }
    }
}

/// At most `count` restarts within any `within_s` seconds; one more and the process stays down.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartLimit {
    pub count: u32,
    pub within_s: f64,
}

/// What the vehicle does while the process is missing (dead, hung, restarting). The reaction
/// is carried out by the processes that remain; this says what it is, for the operator, the
/// documentation and the tests.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WhenMissing {
    /// How long its last output is held, s.
    pub hold_s: f64,
    /// The failsafe after that, in words (ARCHITECTURE.md's table has the same).
    pub then: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// The binary's name, which is also the node's and the process's name.
    pub name: String,
    pub trigger: String,
    #[serde(default)]
    pub reads: Vec<String>,
    pub publishes: Vec<String>,
    /// A hardware driver: started only when there is hardware to drive (`--hardware emulated`
    /// or `real`, the vehicle), never in plain simulation.
    #[serde(default)]
    pub only_with_hardware: bool,
    /// Started only when asked for by name (`voliro sim|launch --with <name>`): the ground link.
    #[serde(default)]
    pub optional: bool,
    /// `SCHED_FIFO` priority (1–99) in real-time runs, passed as `VOLIRO_REALTIME_PRIORITY`
    /// (see `voliro_runtime::realtime`); none: normal scheduling. Lockstep runs ignore it.
    #[serde(default)]
    pub realtime_priority: Option<u8>,
    pub restart: RestartPolicy,
    /// Required unless `restart = "never"`.
    #[serde(default)]
    pub restart_limit: Option<RestartLimit>,
    /// Whether `voliro swap` may replace it while the vehicle flies (the runtime hands its
    /// state over; see `voliro_runtime::handover`).
    #[serde(default)]
    pub hot_swap: bool,
    /// Longest silence of its health in real time before the supervisor calls it hung, kills
    /// it and restarts it, s. It also gives systemd's `WatchdogSec=`.
    pub hang_timeout_s: f64,
    pub when_missing: WhenMissing,
}

/// A `stack.toml` that makes no sense: the message names the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct StackConfigError(pub String);

/// Longest time setting accepted, s: anything longer is a typo, not a choice.
const MAX_PERIOD_S: f64 = 3600.0;

impl StackConfig {
    pub fn process(&self, name: &str) -> Option<&ProcessConfig> {
        self.processes.iter().find(|p| p.name == name)
    }

    /// The `SCHED_FIFO` priority of process `name`, if the graph gives it one.
    pub fn realtime_priority(&self, name: &str) -> Option<u8> {
        self.process(name).and_then(|p| p.realtime_priority)
    }

    /// The process that publishes `topic`, if one does.
    pub fn producer_of(&self, topic: &str) -> Option<&ProcessConfig> {
        self.processes
            .iter()
            .find(|p| p.publishes.iter().any(|t| t == topic))
    }

    pub fn validate(&self) -> Result<(), StackConfigError> {
        let fail = |s: String| Err(StackConfigError(s));
        if !(self.keeper.max_state_age_s.is_finite() && self.keeper.max_state_age_s > 0.0) {
            return fail(format!(
                "`keeper.max_state_age_s` = {}: must be a positive number of seconds",
                self.keeper.max_state_age_s
            ));
        }
        if !(1..=99).contains(&self.keeper.realtime_priority) {
            return fail(format!(
                "`keeper.realtime_priority` = {}: must be a SCHED_FIFO priority, 1 to 99",
                self.keeper.realtime_priority
            ));
        }
        let SwapLimits {
            ready_timeout_s,
            takeover_timeout_s,
        } = self.swap;
        if !(ready_timeout_s.is_finite() && ready_timeout_s > 0.0 && ready_timeout_s <= 60.0) {
            return fail(format!(
                "`swap.ready_timeout_s` = {ready_timeout_s}: must be in (0, 60] s"
            ));
        }
        if !(takeover_timeout_s.is_finite()
            && takeover_timeout_s >= ready_timeout_s
            && takeover_timeout_s <= MAX_PERIOD_S)
        {
            return fail(format!(
                "`swap.takeover_timeout_s` = {takeover_timeout_s}: must be >= ready_timeout_s and at most {MAX_PERIOD_S} s"
            ));
        }
        if self.processes.is_empty() {
            return fail("`process`: the stack has no processes".into());
        }
        for (i, p) in self.processes.iter().enumerate() {
            let key = |k: &str| format!("`process[{i}].{k}` ({})", p.name);
            if self.processes[..i].iter().any(|q| q.name == p.name) {
                return fail(format!("`process[{i}].name` = {:?}: listed twice", p.name));
            }
            if let Some(priority) = p.realtime_priority.filter(|r| !(1..=99).contains(r)) {
                return fail(format!(
                    "{} = {priority}: must be 1..=99 (SCHED_FIFO)",
                    key("realtime_priority")
                ));
            }
            match (p.restart, p.restart_limit) {
                (RestartPolicy::Never, Some(_)) => {
                    return fail(format!(
                        "{}: a limit on restarts that never happen (restart = \"never\")",
                        key("restart_limit")
                    ))
                }
                (RestartPolicy::Never, None) => {}
                (_, None) => {
                    return fail(format!(
                        "{}: missing; a process that restarts needs a limit, or a crash loop \
                         never ends",
                        key("restart_limit")
                    ))
                }
                (_, Some(limit)) => {
                    if limit.count == 0 {
                        return fail(format!(
                            "{} = 0: allows no restart; use restart = \"never\"",
                            key("restart_limit.count")
                        ));
                    }
                    if !(limit.within_s.is_finite()
                        && limit.within_s > 0.0
                        && limit.within_s <= MAX_PERIOD_S)
                    {
                        return fail(format!(
                            "{} = {}: must be > 0 and <= {MAX_PERIOD_S} s",
                            key("restart_limit.within_s"),
                            limit.within_s
                        ));
                    }
                }
            }
            if p.hot_swap && !swappable(&p.name) {
                return fail(format!(
                    "{} = true: {} cannot hand its state over (the swappable processes are {})",
                    key("hot_swap"),
                    p.name,
                    voliro_interfaces::SWAPPABLE_PROCESSES
                        .iter()
                        .map(|(name, _)| *name)
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            for (k, v, min) in [
                ("hang_timeout_s", p.hang_timeout_s, 0.2),
                ("when_missing.hold_s", p.when_missing.hold_s, 0.0),
            ] {
                if !(v.is_finite() && v >= min && v <= MAX_PERIOD_S) {
                    return fail(format!(
                        "{} = {v}: must be within {min}..={MAX_PERIOD_S} s",
                        key(k)
                    ));
                }
            }
            if p.when_missing.then.trim().is_empty() {
                return fail(format!(
                    "{}: say what the vehicle does once the hold is over",
                    key("when_missing.then")
                ));
            }
        }
        Ok(())
    }
}

/// Whether the runtime can hand this process's state over.
pub fn swappable(name: &str) -> bool {
    voliro_interfaces::SWAPPABLE_PROCESSES
        .iter()
        .any(|(process, _)| *process == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ESTIMATOR: &str = "[[process]]\nname = \"estimator\"\ntrigger = \"sensors/imu\"\n\
        publishes = []\nhang_timeout_s = 1.0\nwhen_missing = { hold_s = 0.05, then = \"land\" }\n";

    const SWAP: &str = "[swap]\nready_timeout_s = 5.0\ntakeover_timeout_s = 30.0\n\
        [keeper]\nrealtime_priority = 45\nmax_state_age_s = 1.0\n";

    fn stack(extra: &str) -> Result<StackConfig, String> {
        let text = format!("{SWAP}{ESTIMATOR}{extra}");
        let config: StackConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
        config.validate().map(|()| config).map_err(|e| e.0)
    }

    const RESTARTS: &str =
        "restart = \"on-failure\"\nrestart_limit = { count = 3, within_s = 10.0 }\n";

    #[test]
    fn placement_defaults_to_one_cpu_in_lockstep_and_a_wrong_one_is_refused_by_name() {
        use crate::placement::Placement;
        let default = stack(RESTARTS).unwrap().placement;
        assert_eq!(
            (default.lockstep, default.realtime),
            (Placement::OneCpu, Placement::Any)
        );
        let placed = |table: &str| {
            let text = format!("{SWAP}{table}\n{ESTIMATOR}{RESTARTS}");
            toml::from_str::<StackConfig>(&text).map_err(|e| e.to_string())
        };
        let given = placed("[placement]\nlockstep = \"any\"\nrealtime = \"one-cpu\"")
            .unwrap()
            .placement;
        assert_eq!(
            (given.lockstep, given.realtime),
            (Placement::Any, Placement::OneCpu)
        );
        let e = placed("[placement]\nlockstep = \"fast\"").unwrap_err();
        assert!(
            e.contains("lockstep = \"fast\"") && e.contains("one-cpu"),
            "{e}"
        );
    }

    #[test]
    fn swap_limits_that_make_no_sense_are_refused_by_name() {
        let limits = |ready: &str, takeover: &str| {
            let text = format!(
                "[swap]\nready_timeout_s = {ready}\ntakeover_timeout_s = {takeover}\n[keeper]\nrealtime_priority = 45\nmax_state_age_s = 1.0\n{ESTIMATOR}{RESTARTS}"
            );
            let config: StackConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
            config.validate().map_err(|e| e.0)
        };
        assert!(limits("5.0", "30.0").is_ok());
        for (ready, takeover, key) in [
            ("0.0", "30.0", "swap.ready_timeout_s"),
            ("nan", "30.0", "swap.ready_timeout_s"),
            ("90.0", "120.0", "swap.ready_timeout_s"),
            ("5.0", "2.0", "swap.takeover_timeout_s"),
        ] {
            let e = limits(ready, takeover).unwrap_err();
            assert!(e.contains(key), "{ready}/{takeover}: {e}");
        }
    }

    #[test]
    fn a_realtime_priority_outside_sched_fifo_is_refused_by_name() {
        assert_eq!(
            stack(RESTARTS).unwrap().processes[0].realtime_priority,
            None
        );
        let with = |extra: &str| stack(&format!("{RESTARTS}{extra}"));
        assert_eq!(
            with("realtime_priority = 60").unwrap().processes[0].realtime_priority,
            Some(60)
        );
        for bad in ["0", "100"] {
            let e = with(&format!("realtime_priority = {bad}")).unwrap_err();
            assert!(e.contains("process[0].realtime_priority"), "{e}");
        }
        // Not a u8 at all: the TOML parse names the key.
        assert!(with("realtime_priority = -1")
            .unwrap_err()
            .contains("realtime_priority"));
    }

    #[test]
    fn restart_policies_that_make_no_sense_are_refused_by_name() {
        let e = stack("restart = \"sometimes\"").unwrap_err();
        assert!(e.contains("restart") && e.contains("sometimes"), "{e}");
        let e = stack("restart = \"on-failure\"").unwrap_err();
        assert!(
            e.contains("process[0].restart_limit") && e.contains("missing"),
            "{e}"
        );
        let e = stack("restart = \"always\"\nrestart_limit = { count = 0, within_s = 1.0 }")
            .unwrap_err();
        assert!(e.contains("restart_limit.count"), "{e}");
        let e = stack("restart = \"always\"\nrestart_limit = { count = -2, within_s = 1.0 }")
            .unwrap_err();
        assert!(e.contains("count"), "{e}");
        let e = stack("restart = \"always\"\nrestart_limit = { count = 2, within_s = -1.0 }")
            .unwrap_err();
        assert!(e.contains("restart_limit.within_s"), "{e}");
        let e = stack("restart = \"never\"\nrestart_limit = { count = 2, within_s = 1.0 }")
            .unwrap_err();
        assert!(e.contains("never"), "{e}");
        let e = stack(&format!("{RESTARTS}restart_after_s = 1")).unwrap_err();
        assert!(
            e.contains("restart_after_s"),
            "an unknown key must be named: {e}"
        );
    }

    #[test]
    fn only_a_process_that_can_hand_its_state_over_may_be_swapped() {
        assert!(stack(&format!("{RESTARTS}hot_swap = true")).is_ok());
        let text = ESTIMATOR.replace("\"estimator\"", "\"simulator\"");
        let config: StackConfig =
            toml::from_str(&format!("{SWAP}{text}restart = \"never\"\nhot_swap = true")).unwrap();
        let e = config.validate().unwrap_err().0;
        assert!(
            e.contains("process[0].hot_swap") && e.contains("simulator"),
            "{e}"
        );
    }

    #[test]
    fn the_shipped_stack_is_valid_and_orders_the_priorities_as_px4_does() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let text = std::fs::read_to_string(dir.join("stack.toml")).unwrap();
        let config: StackConfig = toml::from_str(&text).unwrap();
        config.validate().unwrap();
        let priority = |name: &str| {
            config
                .realtime_priority(name)
                .unwrap_or_else(|| panic!("{name} has no realtime_priority"))
        };
        for p in &config.processes {
            priority(&p.name);
        }
        assert!(priority("simulator") > priority("tilt-driver"));
        assert!(priority("tilt-driver") > priority("estimator"));
        assert!(priority("estimator") > priority("attitude-control"));
        // Every swappable control process is declared swappable, and the world never restarts.
        for name in [
            "position-control",
            "attitude-control",
            "allocator",
            "commander",
        ] {
            assert!(config.process(name).unwrap().hot_swap, "{name}");
        }
        assert_eq!(
            config.process("simulator").unwrap().restart,
            RestartPolicy::Never
        );
    }
}
