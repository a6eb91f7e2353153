//! `voliro sim --swap <process>@<t_s>`, `--kill <process>@<t_s>` and `--hang <process>@<t_s>`:
//! supervisor actions at an exact simulated instant. The simulator pauses after applying the command of the first cycle
//! at or after t_s (every stage is then idle), the supervisor acts, and the flight resumes once
//! the new instance is up: in lockstep the result is a function of the seed and the schedule.

use std::time::{Duration, Instant};

use crate::{Ended, StackConfig, Supervisor, SwapTo};
use anyhow::{bail, Context};
use voliro_interfaces::{LockstepControl, LockstepPhase};
use voliro_runtime::prelude::*;

/// What to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionKind {
    Swap,
    Kill,
    /// SIGSTOP: the process stays, but answers nothing (a hang).
    Hang,
    /// SIGCONT: a hang ends (a scenario's hang fault with a duration).
    Continue,
}

impl ActionKind {
    fn flag(self) -> &'static str {
        match self {
            Self::Swap => "--swap",
            Self::Kill => "--kill",
            Self::Hang => "--hang",
            Self::Continue => "a hang's end",
        }
    }
}

/// One scheduled action.
#[derive(Debug, Clone, PartialEq)]
pub struct Scheduled {
    pub kind: ActionKind,
    pub process: String,
    pub at_s: f64,
}

/// Parses `process@t_s`.
pub fn parse(kind: ActionKind, text: &str) -> anyhow::Result<Scheduled> {
    let flag = kind.flag();
    let (process, at) = text
        .split_once('@')
        .with_context(|| format!("{flag} {text:?}: expected <process>@<t_s>, e.g. allocator@10"))?;
    let at_s: f64 = at
        .parse()
        .with_context(|| format!("{flag} {text:?}: {at:?} is not a time in seconds"))?;
    Ok(Scheduled {
        kind,
        process: process.into(),
        at_s,
    })
}

/// Checks the schedule against the stack and the scenario before anything starts.
pub fn validate(
    actions: &[Scheduled],
    stack: &StackConfig,
    running: &[&str],
    duration_s: f64,
) -> anyhow::Result<()> {
    for a in actions {
        let flag = a.kind.flag();
        let Some(process) = stack
            .process(&a.process)
            .filter(|p| running.contains(&p.name.as_str()))
        else {
            bail!(
                "{flag} {}@{}: no process {:?} in this run (its processes: {})",
                a.process,
                a.at_s,
                a.process,
                running.join(", ")
            );
        };
        if !(a.at_s.is_finite() && a.at_s > 0.0 && a.at_s < duration_s) {
            bail!(
                "{flag} {}@{}: the time must lie inside the flight (0, {duration_s}) s",
                a.process,
                a.at_s
            );
        }
        match a.kind {
            ActionKind::Swap if !process.hot_swap => bail!(
                "{flag} {}: stack.toml does not allow hot-swapping it (hot_swap)",
                a.process
            ),
            ActionKind::Kill if process.restart == crate::RestartPolicy::Never => {
                bail!(
                    "{flag} {}: its restart policy is \"never\": the run would just end",
                    a.process
                )
            }
            _ => {}
        }
    }
    Ok(())
}

/// The pause instants to give the simulator, s.
pub fn pause_times(actions: &[Scheduled]) -> Vec<f64> {
    let mut times: Vec<f64> = actions.iter().map(|a| a.at_s).collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    times
}

/// Carries out the schedule at the simulator's pauses.
pub struct Scheduler {
    pending: Vec<Scheduled>,
    swap_to: SwapTo,
    pauses: Subscriber<LockstepControl>,
    resume: Publisher<LockstepControl>,
}

/// How long one action may take at a pause (a process start, wall clock), beyond what the
/// supervisor allows the action itself: a swap's replacement is refused at its ready timeout
/// (stack.toml's `[swap]`), well before this, and the flight goes on without it.
const ACTION_TIMEOUT: Duration = Duration::from_secs(90);

impl Scheduler {
    pub fn new(bus: &Bus, actions: Vec<Scheduled>, swap_to: SwapTo) -> Result<Self, BusError> {
        Ok(Self {
            pending: actions,
            swap_to,
            pauses: bus.subscriber(voliro_interfaces::LOCKSTEP_CONTROL, 16)?,
            resume: bus.status_publisher(voliro_interfaces::LOCKSTEP_CONTROL)?,
        })
    }

    /// If the simulator has paused, does what is due and lets it go on. Returns what ended for
    /// good meanwhile (the run's owner decides what that means); the simulator then stays
    /// paused, to be stopped.
    pub fn serve(
        &mut self,
        supervisor: &mut Supervisor,
        while_waiting: &mut dyn FnMut() -> anyhow::Result<()>,
    ) -> anyhow::Result<Vec<Ended>> {
        let mut paused = Vec::new();
        self.pauses.receive_each(|m| {
            if m.phase == LockstepPhase::Paused {
                paused.push(m.cycle_stamp_ns);
            }
        })?;
        for cycle_ns in paused {
            let now_s = cycle_ns as f64 * 1e-9;
            let due: Vec<Scheduled> = self
                .pending
                .iter()
                .filter(|a| a.at_s <= now_s + 1e-12)
                .cloned()
                .collect();
            self.pending.retain(|a| a.at_s > now_s + 1e-12);
            for action in due {
                let ended = self.act(&action, cycle_ns, supervisor, while_waiting)?;
                if !ended.is_empty() {
                    return Ok(ended);
                }
            }
            let resume = LockstepControl {
                phase: LockstepPhase::Resume,
                cycle_stamp_ns: cycle_ns,
                ..Default::default()
            };
            self.resume.publish(resume, cycle_ns, cycle_ns)?;
        }
        Ok(Vec::new())
    }

    fn act(
        &mut self,
        action: &Scheduled,
        cycle_ns: u64,
        supervisor: &mut Supervisor,
        while_waiting: &mut dyn FnMut() -> anyhow::Result<()>,
    ) -> anyhow::Result<Vec<Ended>> {
        let name = &action.process;
        let started = Instant::now();
        // Until `done`, or something ends for good (returned).
        let mut wait = |what: &str,
                        supervisor: &mut Supervisor,
                        done: &mut dyn FnMut(&mut Supervisor) -> bool|
         -> anyhow::Result<Vec<Ended>> {
            while !done(supervisor) {
                if started.elapsed() > ACTION_TIMEOUT || shutdown_requested() {
                    bail!("{what} of {name} at {} s did not finish", action.at_s);
                }
                let ended = supervisor.poll()?;
                if !ended.is_empty() {
                    return Ok(ended);
                }
                while_waiting()?;
                std::thread::sleep(Duration::from_millis(1));
            }
            Ok(Vec::new())
        };
        match action.kind {
            ActionKind::Kill => {
                // The process answered this cycle; its state of it follows a few µs after its
                // output. The kill lands once that state is kept, at the cycle boundary.
                if crate::config::swappable(name) {
                    let ended = wait("kept state", supervisor, &mut |s| {
                        s.kept_state_cycle(name).ok().flatten() >= Some(cycle_ns)
                    })?;
                    if !ended.is_empty() {
                        return Ok(ended);
                    }
                }
                let old_pid = supervisor
                    .processes()
                    .into_iter()
                    .find(|(n, _)| n == name)
                    .map(|(_, pid)| pid);
                supervisor.kill(name, Some(action.at_s), Some(cycle_ns));
                wait("restart", supervisor, &mut |s| s.is_up(name, old_pid))
            }
            ActionKind::Hang => {
                supervisor.freeze(name);
                Ok(Vec::new())
            }
            ActionKind::Continue => {
                supervisor.thaw(name);
                Ok(Vec::new())
            }
            ActionKind::Swap => {
                match supervisor.begin_swap(
                    name,
                    &self.swap_to,
                    0,
                    Some(action.at_s),
                    Some(cycle_ns),
                ) {
                    Ok(record) => wait("swap", supervisor, &mut |s| {
                        s.swap_standing_by(record).is_some()
                    }),
                    Err(reason) => {
                        supervisor.record_refused_swap(name, action.at_s, cycle_ns, &reason);
                        Ok(Vec::new())
                    }
                }
            }
        }
    }
}
