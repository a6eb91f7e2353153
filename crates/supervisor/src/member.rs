//! The stack's members and their instances, as the supervisor keeps them: one process, its
//! running instance, a replacement being swapped in, one retiring, an injected hang, and the
//! records of what was done on request. Data only; the supervisor (`supervisor.rs`, with its
//! `swap` and `faults` parts) acts on it.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::process::Child;
use std::time::Instant;

use voliro_interfaces::{Health, ProcessRunState};
pub(crate) use voliro_runtime::task::Runs;

use crate::child::{Ending, ProcessSpec, Start};
use crate::config::ProcessConfig;

/// One running instance of a process.
pub(crate) struct Instance {
    pub child: Child,
    pub pid: u32,
    pub instance_id: u32,
    pub log: std::path::PathBuf,
    pub started: Instant,
    pub last_health: Option<(Instant, Health)>,
    /// What the hang watch remembers of it.
    pub stall: crate::supervisor::StallWatch,
    pub ended: Option<Ending>,
}

impl Instance {
    pub(crate) fn spawn(
        spec: &ProcessSpec,
        instance_id: u32,
        start: Start,
        first: bool,
    ) -> anyhow::Result<Self> {
        let (child, log) = spec.spawn(instance_id, start, first)?;
        Ok(Self {
            pid: child.id(),
            child,
            instance_id,
            log,
            started: Instant::now(),
            last_health: None,
            stall: Default::default(),
            ended: None,
        })
    }

    /// Whether it has ended (reaped now if it just did).
    pub(crate) fn reap(&mut self) -> Option<Ending> {
        if self.ended.is_none() {
            if let Ok(Some(status)) = self.child.try_wait() {
                self.ended = Some(Ending::of(&status));
            }
        }
        self.ended
    }

    pub(crate) fn health(&self) -> Option<&Health> {
        self.last_health.as_ref().map(|(_, h)| h)
    }
}

/// A restart whose new instance has not yet published its first output.
pub(crate) struct Restarting {
    pub died_at: Instant,
    /// Index of the scheduled kill this restart answers, if any.
    pub record: Option<usize>,
}

/// One process of the stack.
pub(crate) struct Member {
    pub spec: ProcessSpec,
    pub config: ProcessConfig,
    pub active: Option<Instance>,
    pub swap: Option<Swap>,
    /// An instance that handed over to the active one and is on its way out, and the record of
    /// that swap.
    pub retiring: Option<Instance>,
    pub retiring_record: Option<usize>,
    pub run_state: ProcessRunState,
    pub restarts: u32,
    /// When the recent restarts happened, for the limit.
    pub recent_restarts: VecDeque<Instant>,
    pub restarting: Option<Restarting>,
    /// A kill that the owner asked for: its record, and that the death is expected.
    pub planned_kill: Option<usize>,
    /// Instances started so far (the first one's log keeps the plain name).
    pub started_instances: u32,
    /// The pid of its newest active instance, also once it has ended.
    pub last_pid: Option<u32>,
}

/// What was done on request, for the run's report (`swaps`, `kills`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct ActionRecord {
    /// A swap (else a kill).
    #[serde(skip)]
    pub is_swap: bool,
    pub process: String,
    /// The simulated time it was asked for, in lockstep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub at_s: Option<f64>,
    /// The cycle after which it happened (lockstep: the pause's cycle).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cycle_stamp_ns: Option<u64>,
    pub old_pid: u32,
    pub new_pid: Option<u32>,
    /// `done`, or why not.
    pub outcome: String,
    /// Swap: from the request to the new instance's first own cycle; kill: from the death to
    /// the new instance's first output (wall clock), ms.
    pub duration_ms: Option<f64>,
    /// Swap done: how the old instance ended (`exit code 0` when it stopped by itself after
    /// the handover), once it has; None while it runs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub old_ending: Option<String>,
}

/// Every instance of a member: the active one, a replacement, one retiring.
pub(crate) fn instances(m: &mut Member) -> impl Iterator<Item = &mut Instance> {
    m.active
        .iter_mut()
        .chain(m.swap.iter_mut().map(|s| &mut s.instance))
        .chain(m.retiring.iter_mut())
}

/// The last line of a log that reports an error, to quote in a failure.
pub fn last_error_line(log: &std::path::Path) -> Option<String> {
    std::fs::read_to_string(log).ok().and_then(|text| {
        text.lines()
            .rev()
            .find(|l| l.contains("ERROR"))
            .map(str::to_string)
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SwapPhase {
    /// Started; not yet standing by.
    Starting,
    /// Standing by, computing in shadow.
    Shadow,
}

/// A swap in progress.
pub(crate) struct Swap {
    pub record: usize,
    pub request_id: u64,
    pub instance: Instance,
    pub phase: SwapPhase,
    pub requested_at: Instant,
}

/// What a swap replaces the running instance with.
#[derive(Debug, Clone, Default)]
pub struct SwapTo {
    /// Another binary; None: the running one's.
    pub binary: Option<PathBuf>,
    /// Another config directory; None: the running one's.
    pub config_dir: Option<PathBuf>,
}

/// A hang in progress: when to let the process go on.
pub(crate) struct Hang {
    pub fault_id: u64,
    pub process: String,
    pub pid: u32,
    pub until: Option<Instant>,
}
