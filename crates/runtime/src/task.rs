//! The loop every service runs: sleep until the trigger input arrives, run one cycle, watch the
//! deadline, report health, stop cleanly on SIGINT/SIGTERM.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2_bb_posix::signal::SignalHandler;
use voliro_interfaces::{Health, HealthState, InstanceRole, HEALTH};

use crate::bus::{Bus, BusError};
use crate::faults::desk::FaultDesk;
use crate::message::Message;
use crate::ports::{Publisher, Subscriber};
use crate::systemd::SystemdNotifier;

/// A failure inside one cycle. The runtime logs it with context and goes on with the next
/// cycle: a bad input must not stop a flying vehicle's process.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The input could not be used (the message says why); nothing was published.
    #[error("input refused: {0}")]
    Input(String),
    /// The middleware failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The task cannot go on (lockstep stalled, the scenario is over with an error): the
    /// runtime stops and the process exits non-zero.
    #[error("fatal: {0}")]
    Fatal(String),
}

/// What the loop does after a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    /// Stop cleanly; the process exits 0.
    Finish,
}

/// A service: the runtime calls it when its trigger input arrives.
pub trait Task {
    /// The input whose arrival runs a cycle.
    type Trigger: Message;

    /// Called once, after the ports exist and before the first wait.
    fn on_start(&mut self) -> Result<(), TaskError> {
        Ok(())
    }

    /// One cycle, on a trigger sample (the newest, or each in turn: [`TriggerPolicy`]).
    fn on_trigger(&mut self, input: &Self::Trigger) -> Result<Flow, TaskError>;

    /// The trigger input has been silent longer than the deadline.
    fn on_deadline_missed(&mut self, _silent_for: Duration) -> Result<Flow, TaskError> {
        Ok(Flow::Continue)
    }

    /// The trigger's wait ended with nothing to do (at least every health period). A task whose
    /// output a restarted peer waits for from the topic's history delivers it here
    /// ([`crate::ports::Publisher::update_connections`]).
    fn on_idle(&mut self) -> Result<(), TaskError> {
        Ok(())
    }

    /// Inputs the task refused on its other ports, for the health report.
    fn rejected_inputs(&self) -> u64 {
        0
    }

    /// Messages lost on the task's other ports, for the health report.
    fn lost_messages(&self) -> u64 {
        0
    }

    /// What the task is working around, if anything: a sensor or an actuator it has given up,
    /// a fallback it flies on. While this is `Some`, health reports `Degraded` with the
    /// reason (its first 32 bytes), which the commander reacts to. Asked after every cycle.
    fn degraded(&self) -> Option<String> {
        None
    }

    /// An input the task has refused for longer than it can hold over, if any: which, and why.
    /// While this is `Some` (and nothing is [`Task::degraded`]), health reports `InputRefused`:
    /// the commander then blames the input's producer, not an actuator. Asked after every
    /// cycle.
    fn refusing_input(&self) -> Option<String> {
        None
    }
}

/// What a task works around this cycle, as its health says it: `Degraded` before
/// `InputRefused` (an actuator given up outlasts a refusal).
fn condition(task: &impl Task) -> Option<(HealthState, String)> {
    task.degraded()
        .map(|reason| (HealthState::Degraded, reason))
        .or_else(|| {
            task.refusing_input()
                .map(|reason| (HealthState::InputRefused, reason))
        })
}

/// Which trigger samples run a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TriggerPolicy {
    /// Only the newest of the samples that arrived since the last cycle; the older ones are
    /// counted as skipped. For a stage whose output is about now (a controller).
    Newest,
    /// Every sample, in order: for a stage that integrates its input (the estimator, as
    /// PX4's EKF2 integrates every IMU sample). A sample lost in the buffer is still counted.
    EverySample,
}

/// How the loop runs.
#[derive(Debug, Clone, Copy)]
pub struct RunOptions {
    /// Longest silence of the trigger input before it counts as a missed deadline. Armed by
    /// the first trigger sample.
    pub deadline: Duration,
    /// How often health is published when nothing changes.
    pub health_period: Duration,
    /// Arm the deadline when the loop starts rather than at the first trigger sample: for a
    /// task that has itself asked for its trigger (the lockstep simulator).
    pub deadline_from_start: bool,
    pub trigger_policy: TriggerPolicy,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            deadline: Duration::from_millis(50),
            health_period: Duration::from_millis(100),
            deadline_from_start: false,
            trigger_policy: TriggerPolicy::Newest,
        }
    }
}

/// What a finished run did.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunSummary {
    pub cycles: u64,
    pub deadline_misses: u64,
    pub failed_cycles: u64,
    pub skipped_triggers: u64,
}

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// True once SIGINT or SIGTERM has arrived (latched).
pub fn shutdown_requested() -> bool {
    latch_termination_signals();
    if SHUTDOWN.load(Ordering::Relaxed) {
        return true;
    }
    // A signal that came before the latch was installed went to iceoryx2's handler.
    if SignalHandler::termination_requested() {
        SHUTDOWN.store(true, Ordering::Relaxed);
        return true;
    }
    false
}

extern "C" fn latch_shutdown(_signal: libc::c_int) {
    // An atomic store is async-signal-safe.
    SHUTDOWN.store(true, Ordering::Relaxed);
}

/// SIGINT and SIGTERM latch [`shutdown_requested`] in a handler of their own. iceoryx2's
/// handler keeps one slot, the last signal of a dozen it captures, SIGCONT among them; a
/// supervisor and systemd both send SIGCONT right after SIGTERM (so that a stopped process can
/// handle it), and the two pending together are delivered SIGTERM first: SIGCONT then
/// overwrote the request, and the process ran on until it was killed (the simulator of an
/// emulated-hardware run, 5 of 10 times). iceoryx2 installs its handlers the first time it is
/// used, so it is made to now, and these two are taken over after it. Called by
/// [`crate::service_main`]; idempotent.
pub fn latch_termination_signals() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if SignalHandler::termination_requested() {
            SHUTDOWN.store(true, Ordering::Relaxed);
        }
        for signal in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: a zeroed sigaction with a handler that only stores an atomic; flags 0, as
            // iceoryx2 registers its own (no SA_RESTART: a blocking call returns EINTR).
            unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = latch_shutdown as *const () as usize;
                libc::sigemptyset(&mut action.sa_mask);
                if libc::sigaction(signal, &action, std::ptr::null_mut()) != 0 {
                    tracing::warn!(
                        signal,
                        error = %std::io::Error::last_os_error(),
                        "cannot install the termination latch: iceoryx2's handler stays"
                    );
                }
            }
        }
    });
}

/// What a [`CycleHook`] decides about one trigger sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Decision {
    Run,
    /// Another instance answers (or answered) this cycle.
    Skip,
    /// This instance is done (it handed over): stop cleanly.
    Finish,
}

/// What the loop lets the handover protocol (`crate::handover`) decide. A plain task runs
/// every cycle it is given.
pub(crate) trait CycleHook<T: Task> {
    fn start(&mut self, _task: &mut T, _health: &mut HealthReporter) -> Result<(), TaskError> {
        Ok(())
    }
    fn before_cycle(
        &mut self,
        _task: &mut T,
        _sample: &T::Trigger,
        _health: &mut HealthReporter,
    ) -> Result<Decision, TaskError> {
        Ok(Decision::Run)
    }
    fn after_cycle(
        &mut self,
        _task: &mut T,
        _sample: &T::Trigger,
        _outcome: &CycleOutcome,
        _health: &mut HealthReporter,
    ) -> Result<(), TaskError> {
        Ok(())
    }
    fn rejected(&self) -> u64 {
        0
    }
}

/// How one cycle went, for the hook.
#[derive(Debug)]
pub(crate) enum CycleOutcome {
    Ok,
    /// `on_trigger` failed (not fatally); the message says why.
    Failed(String),
}

struct PlainTask;
impl<T: Task> CycleHook<T> for PlainTask {}

/// Runs `task` on `trigger` until a signal, [`Flow::Finish`] or a fatal error.
pub fn run<T: Task>(
    bus: &Bus,
    trigger: &mut Subscriber<T::Trigger>,
    task: &mut T,
    options: RunOptions,
) -> Result<RunSummary, TaskError> {
    run_with_hook(bus, trigger, task, options, &mut PlainTask)
}

pub(crate) fn run_with_hook<T: Task, H: CycleHook<T>>(
    bus: &Bus,
    trigger: &mut Subscriber<T::Trigger>,
    task: &mut T,
    options: RunOptions,
    hook: &mut H,
) -> Result<RunSummary, TaskError> {
    let mut health = HealthReporter::new(bus)?;
    let mut systemd = SystemdNotifier::from_env();
    let mut faults = FaultDesk::new(bus)?;
    let fault_table = bus.fault_table();
    // The signal handler must exist before the first wait, or an early SIGTERM kills us
    // without cleanup.
    shutdown_requested();
    task.on_start()?;
    hook.start(task, &mut health)?;
    if crate::realtime::granted() {
        // The start-up work is done (ports open, state taken): no page fault from here on.
        match crate::realtime::lock_memory() {
            Ok(bytes) => tracing::info!(
                locked_mib = bytes as f64 / (1024.0 * 1024.0),
                "memory locked before the first cycle"
            ),
            Err(e) => tracing::warn!(
                error = %e,
                "cannot lock the memory (RLIMIT_MEMLOCK, CAP_IPC_LOCK): a page fault may stall a cycle"
            ),
        }
    }
    health.state = HealthState::Running;
    health.publish()?;
    systemd.ready();

    let mut summary = RunSummary::default();
    // In lockstep a trigger is silent whenever another stage, the machine's load or the
    // supervisor's pause (a swap, a kill) holds the chain: that says nothing about this
    // process, and reporting it would make health, and what the supervisor decides from it,
    // depend on the load. Only as long a silence as the lockstep timeout is a missed deadline.
    let options = RunOptions {
        deadline: bus
            .lockstep_wait()
            .map_or(options.deadline, |wait| options.deadline.max(wait)),
        ..options
    };
    let mut last_trigger = options.deadline_from_start.then(Instant::now);
    let mut deadline_reported = false;
    let mut last_health = Instant::now();
    let poll = options.health_period.min(options.deadline);
    // Reused every cycle, so that the loop does not allocate.
    let mut fresh: Vec<T::Trigger> = Vec::with_capacity(16);

    let result = 'run: loop {
        if shutdown_requested() {
            tracing::info!("termination requested: stopping");
            break Ok(());
        }
        trigger.wait(poll)?;
        fresh.clear();
        let arrived = receive_triggers(trigger, options.trigger_policy, &mut fresh)?;
        let skipped = arrived - fresh.len() as u64;
        if skipped > 0 {
            summary.skipped_triggers += skipped;
            health.skipped_triggers += skipped;
            tracing::debug!(
                service = trigger.service(),
                skipped,
                "trigger samples skipped: only the newest runs a cycle"
            );
        }
        if fresh.is_empty() {
            match task.on_idle() {
                Ok(()) => {}
                Err(TaskError::Fatal(reason)) => break Err(TaskError::Fatal(reason)),
                Err(e) => tracing::warn!(error = %e, "idle handler failed"),
            }
            if let Some(last) = last_trigger {
                let silent_for = last.elapsed();
                if silent_for > options.deadline && !deadline_reported {
                    deadline_reported = true;
                    summary.deadline_misses += 1;
                    health.deadline_misses += 1;
                    health.state = HealthState::DeadlineMissed;
                    tracing::warn!(
                        service = trigger.service(),
                        silent_ms = silent_for.as_secs_f64() * 1e3,
                        deadline_ms = options.deadline.as_secs_f64() * 1e3,
                        "trigger input missed its deadline"
                    );
                    health.publish()?;
                    let flow = match task.on_deadline_missed(silent_for) {
                        Ok(flow) => flow,
                        Err(TaskError::Fatal(reason)) => break Err(TaskError::Fatal(reason)),
                        Err(e) => {
                            tracing::warn!(error = %e, "deadline handler failed");
                            Flow::Continue
                        }
                    };
                    if flow == Flow::Finish {
                        break Ok(());
                    }
                }
            }
        }
        for sample in &fresh {
            last_trigger = Some(Instant::now());
            if deadline_reported {
                deadline_reported = false;
                health.state = health.running_state();
                tracing::info!(service = trigger.service(), "trigger input is back");
                health.publish()?;
            }
            let cycle_ns = sample.header().cycle_stamp_ns;
            faults.tick(cycle_ns);
            match hook.before_cycle(task, sample, &mut health)? {
                Decision::Run => {}
                Decision::Skip => {
                    summary.skipped_triggers += 1;
                    health.skipped_triggers += 1;
                    continue;
                }
                Decision::Finish => break 'run Ok(()),
            }
            let started = Instant::now();
            summary.cycles += 1;
            let (flow, outcome) = match task.on_trigger(sample) {
                Ok(flow) => (flow, CycleOutcome::Ok),
                Err(TaskError::Fatal(reason)) => break 'run Err(TaskError::Fatal(reason)),
                Err(e) => {
                    summary.failed_cycles += 1;
                    tracing::warn!(
                        cycle_stamp_ns = sample.header().cycle_stamp_ns,
                        error = %e,
                        "cycle failed; continuing"
                    );
                    (Flow::Continue, CycleOutcome::Failed(e.to_string()))
                }
            };
            hook.after_cycle(task, sample, &outcome, &mut health)?;
            health.last_cycle_ns = cycle_ns;
            let condition = condition(task);
            if health.set_condition(condition.as_ref().map(|(s, r)| (*s, r.as_str()))) {
                match &condition {
                    Some((HealthState::InputRefused, reason)) => {
                        tracing::warn!(cycle_stamp_ns = cycle_ns, %reason, "input refused")
                    }
                    Some((_, reason)) => {
                        tracing::warn!(cycle_stamp_ns = cycle_ns, %reason, "degraded")
                    }
                    None => tracing::info!(cycle_stamp_ns = cycle_ns, "no longer degraded"),
                }
                health.publish()?;
            }
            // An injected `slow` fault: compute that takes longer, as a busy wait would.
            let extra_s = fault_table.extra_compute_s(cycle_ns);
            if extra_s > 0.0 {
                let until = started + Duration::from_secs_f64(extra_s);
                while Instant::now() < until {
                    std::hint::spin_loop();
                }
            }
            let first = health.cycles == 0;
            health.record_cycle(started.elapsed());
            if first {
                // The supervisor times a restart to the first output: say so at once.
                health.publish()?;
            }
            if flow == Flow::Finish {
                break 'run Ok(());
            }
        }
        systemd.alive();
        if last_health.elapsed() >= options.health_period {
            last_health = Instant::now();
            health.rejected_inputs = trigger.rejected() + task.rejected_inputs() + hook.rejected();
            health.lost_messages = trigger.lost() + task.lost_messages();
            health.duplicate_inputs = trigger.duplicates();
            health.publish()?;
        }
    };
    systemd.stopping();
    health.state = HealthState::Stopping;
    health.publish()?;
    result.map(|()| summary)
}

/// Drains the trigger into `fresh` per `policy`; returns how many new samples arrived
/// (counting those the buffer lost before they could be read).
fn receive_triggers<S: Message>(
    trigger: &mut Subscriber<S>,
    policy: TriggerPolicy,
    fresh: &mut Vec<S>,
) -> Result<u64, BusError> {
    let lost_before = trigger.lost();
    let mut arrived = 0u64;
    match policy {
        TriggerPolicy::EverySample => {
            trigger.receive_each(|s| {
                arrived += 1;
                fresh.push(*s);
            })?;
        }
        TriggerPolicy::Newest => {
            trigger.receive_each(|_| arrived += 1)?;
            if arrived > 0 {
                fresh.extend(trigger.latest().copied());
            }
        }
    }
    let lost = trigger.lost() - lost_before;
    if lost > 0 && policy == TriggerPolicy::EverySample {
        tracing::warn!(
            service = trigger.service(),
            lost,
            "trigger samples were overwritten before they could be read: never integrated"
        );
    }
    Ok(arrived + lost)
}

/// Runs `tick` every `period` of wall time until a signal, [`Flow::Finish`] or a fatal error:
/// the real-time mode of a source such as the simulator. A late tick runs at once; ticks are
/// not made up for.
pub fn run_paced(
    bus: &Bus,
    period: Duration,
    tick: impl FnMut() -> Result<Flow, TaskError>,
) -> Result<RunSummary, TaskError> {
    paced(bus, period, sleeping_between(tick), || None)
}

/// What [`run_paced_waking`] asks of its closure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Paced {
    /// The period is up: run the tick.
    Tick,
    /// Time is left before the next tick: wait for at most this long (e.g. on an input, to
    /// take it the moment it arrives), then return.
    Idle(Duration),
}

/// [`run_paced_reporting`], with the time between ticks given to the closure (`Paced::Idle`)
/// instead of slept away: a source that wants to see its answers as they arrive (the
/// simulator stamping the actuator command's arrival) waits on that input there. It is called
/// again until the tick is due.
pub fn run_paced_waking(
    bus: &Bus,
    period: Duration,
    step: impl FnMut(Paced) -> Result<Flow, TaskError>,
    mut report: impl FnMut() -> PacedReport,
) -> Result<RunSummary, TaskError> {
    paced(bus, period, step, move || Some(report()))
}

/// What a paced task says in its health report beyond its ticks; asked before each report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PacedReport {
    /// Inputs read and refused (malformed, unauthenticated, ...): `Health::rejected_inputs`.
    pub rejected: u64,
    /// Inputs dropped unread (a full queue): `Health::lost_messages`.
    pub lost: u64,
    /// The cycle stamp of the newest sample it published that starts a cycle downstream (an
    /// IMU sample), 0 before the first: the report's `cycle_stamp_ns`, as a triggered task's
    /// is its last cycle. It is how the supervisor tells a consumer that stopped answering its
    /// trigger from one whose trigger stopped coming (a source that ticks on without
    /// publishing, as the ESC bridge does while the flight controller is silent).
    pub last_cycle_ns: u64,
}

/// [`run_paced`] for a task that reports more than its ticks: `report` is asked before each
/// health report (see [`PacedReport`]).
pub fn run_paced_reporting(
    bus: &Bus,
    period: Duration,
    tick: impl FnMut() -> Result<Flow, TaskError>,
    mut report: impl FnMut() -> PacedReport,
) -> Result<RunSummary, TaskError> {
    paced(bus, period, sleeping_between(tick), move || Some(report()))
}

/// A paced step that runs `tick` when it is due and sleeps in between.
fn sleeping_between(
    mut tick: impl FnMut() -> Result<Flow, TaskError>,
) -> impl FnMut(Paced) -> Result<Flow, TaskError> {
    move |phase| match phase {
        Paced::Tick => tick(),
        Paced::Idle(for_at_most) => {
            std::thread::sleep(for_at_most);
            Ok(Flow::Continue)
        }
    }
}

fn paced(
    bus: &Bus,
    period: Duration,
    mut step: impl FnMut(Paced) -> Result<Flow, TaskError>,
    mut report: impl FnMut() -> Option<PacedReport>,
) -> Result<RunSummary, TaskError> {
    let mut health = HealthReporter::new(bus)?;
    let mut systemd = SystemdNotifier::from_env();
    shutdown_requested();
    health.state = HealthState::Running;
    health.publish()?;
    systemd.ready();
    let mut summary = RunSummary::default();
    let mut next = Instant::now();
    let mut last_health = Instant::now();
    let result = loop {
        if shutdown_requested() {
            break Ok(());
        }
        let mut now = Instant::now();
        let mut finished = false;
        while now < next {
            match step(Paced::Idle(next - now)) {
                Ok(Flow::Continue) => {}
                Ok(Flow::Finish) => finished = true,
                Err(TaskError::Fatal(reason)) => return Err(TaskError::Fatal(reason)),
                Err(e) => tracing::warn!(error = %e, "waiting between ticks failed; continuing"),
            }
            if finished || shutdown_requested() {
                break;
            }
            now = Instant::now();
        }
        if finished {
            break Ok(());
        }
        if now >= next && now - next > period {
            summary.deadline_misses += 1;
            health.deadline_misses += 1;
            next = now;
        }
        next += period;
        let started = Instant::now();
        summary.cycles += 1;
        match step(Paced::Tick) {
            Ok(Flow::Continue) => {}
            Ok(Flow::Finish) => break Ok(()),
            Err(TaskError::Fatal(reason)) => break Err(TaskError::Fatal(reason)),
            Err(e) => {
                summary.failed_cycles += 1;
                tracing::warn!(error = %e, "tick failed; continuing");
            }
        }
        health.record_cycle(started.elapsed());
        systemd.alive();
        if last_health.elapsed() >= Duration::from_millis(100) {
            last_health = Instant::now();
            if let Some(r) = report() {
                health.rejected_inputs = r.rejected;
                health.lost_messages = r.lost;
                health.last_cycle_ns = r.last_cycle_ns;
            }
            health.publish()?;
        }
    };
    systemd.stopping();
    health.state = HealthState::Stopping;
    health.publish()?;
    result.map(|()| summary)
}

/// Whether an instance that reports this state runs its cycles: `Running`, or running while
/// it works around something (`Degraded`, `InputRefused`): an allocator flying without a
/// failed rotor is up, may be swapped, and a restart of it has come up.
pub trait Runs {
    fn runs(&self) -> bool;
}

impl Runs for HealthState {
    fn runs(&self) -> bool {
        matches!(
            self,
            HealthState::Running | HealthState::Degraded | HealthState::InputRefused
        )
    }
}

/// Publishes this process's [`Health`].
pub struct HealthReporter {
    publisher: Publisher<Health>,
    name: [u8; 32],
    pub state: HealthState,
    pub role: InstanceRole,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub rejected_inputs: u64,
    pub lost_messages: u64,
    pub skipped_triggers: u64,
    pub duplicate_inputs: u64,
    pub resumed_after_cycle_ns: u64,
    /// Why the task is degraded or refusing an input (NUL-padded); all zero while it is not.
    detail: [u8; 32],
    /// Which of the two `detail` is: `Degraded` or `InputRefused`.
    condition: HealthState,
    /// The cycle the report is as of: its `cycle_stamp_ns`. In lockstep a report of cycle k
    /// is out before anything of cycle k + 2 runs, so a reader can act on it deterministically.
    pub last_cycle_ns: u64,
    max_cycle_compute: Duration,
    started: Instant,
}

impl HealthReporter {
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            publisher: bus.status_publisher(HEALTH)?,
            name: crate::text::fixed(bus.process_name()),
            state: HealthState::Starting,
            role: InstanceRole::Active,
            cycles: 0,
            deadline_misses: 0,
            rejected_inputs: 0,
            lost_messages: 0,
            skipped_triggers: 0,
            duplicate_inputs: 0,
            resumed_after_cycle_ns: 0,
            detail: [0; 32],
            condition: HealthState::Degraded,
            last_cycle_ns: 0,
            max_cycle_compute: Duration::ZERO,
            started: Instant::now(),
        })
    }

    /// `Running`, or `Degraded` / `InputRefused` while the task says it works around
    /// something.
    pub fn running_state(&self) -> HealthState {
        if self.detail == [0; 32] {
            HealthState::Running
        } else {
            self.condition
        }
    }

    /// Records what the task works around (`Degraded` or `InputRefused`, and why); true if
    /// that changed what health reports. A missed deadline keeps precedence until the trigger
    /// is back.
    pub fn set_condition(&mut self, condition: Option<(HealthState, &str)>) -> bool {
        let (state, detail) = match condition {
            // A reason that is empty still means degraded.
            Some((state, "")) => (state, crate::text::fixed("degraded")),
            Some((state, reason)) => (state, crate::text::fixed(reason)),
            None => (HealthState::Degraded, [0; 32]),
        };
        if detail == self.detail && (detail == [0; 32] || state == self.condition) {
            return false;
        }
        self.detail = detail;
        self.condition = state;
        if self.state.runs() {
            self.state = self.running_state();
        }
        true
    }

    /// Counts a cycle that took `compute`.
    pub fn record_cycle(&mut self, compute: Duration) {
        self.cycles += 1;
        self.max_cycle_compute = self.max_cycle_compute.max(compute);
    }

    pub fn publish(&mut self) -> Result<(), BusError> {
        let message = Health {
            name: self.name,
            pid: std::process::id(),
            state: self.state,
            cycles: self.cycles,
            deadline_misses: self.deadline_misses,
            rejected_inputs: self.rejected_inputs,
            lost_messages: self.lost_messages,
            max_cycle_compute_us: self.max_cycle_compute.as_micros().min(u32::MAX as u128) as u32,
            role: self.role,
            skipped_triggers: self.skipped_triggers,
            duplicate_inputs: self.duplicate_inputs,
            resumed_after_cycle_ns: self.resumed_after_cycle_ns,
            detail: self.detail,
            ..Default::default()
        };
        // Health is stamped with the process's own uptime: it is about the process. Its cycle
        // stamp says which cycle it is as of.
        let uptime_ns = self.started.elapsed().as_nanos() as u64;
        self.publisher
            .publish(message, uptime_ns, self.last_cycle_ns)
    }
}
