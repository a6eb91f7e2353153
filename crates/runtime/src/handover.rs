//! Hot-swap and restart with state, for every swappable service: the handover protocol of
//! `voliro_interfaces::handover`, run by the runtime around the task's own cycles, so that no
//! service implements it.
//!
//! A [`Swappable`] task says what its state is; [`run_swappable`] then
//! - publishes that state after every cycle it answers (the supervisor keeps the newest, the
//!   replacement of a hot-swap reads it);
//! - on `--resume`, starts from the state the supervisor hands it (a restart after a death),
//!   and answers no cycle the dead instance answered;
//! - on `--standby`, runs as a replacement: each cycle it restores the active instance's state
//!   of the cycle before, computes the cycle with its outputs held back by the
//!   [`crate::ports::OutputGate`], and checks them; after its shadow cycles it asks for
//!   control, takes the state of the last cycle the active instance answered, and answers
//!   from the next one;
//! - as the active instance, releases control at a cycle boundary when its replacement asks,
//!   exits once the replacement has taken over, and takes control back if it dies first.
//!
//! In lockstep every wait is for a message that will come, so a swap happens at the same
//! cycle in every run: the active instance waits, before each cycle of the replacement's
//! shadow, for the replacement's verdict on the cycle before. In real time nothing waits for
//! the other instance longer than `--handover-timeout-s`.

use std::rc::Rc;
use std::time::{Duration, Instant};

use voliro_interfaces::{HandoverKind, HandoverMessage, InstanceRole, Topic, HANDOVER};

use crate::args::ServiceArgs;
use crate::bus::Bus;
use crate::fence::{process_alive, Fence, Holder};
use crate::message::Message;
use crate::ports::{OutputGate, Publisher, Subscriber};
use crate::task::{
    run_with_hook, CycleHook, CycleOutcome, Decision, HealthReporter, RunOptions, RunSummary, Task,
    TaskError,
};
use crate::text::{fixed, text};

/// A task whose internal state can be handed to another instance.
pub trait Swappable: Task {
    /// Everything the next instance needs to continue exactly where this one stopped. Its
    /// header's `cycle_stamp_ns` is set by the runtime to the cycle it follows.
    type State: Message + Default;

    /// Where the state goes (`voliro_interfaces::POSITION_CONTROL_STATE`, ...).
    fn state_topic() -> Topic<Self::State>;

    /// The state after the cycle just run.
    fn snapshot(&self) -> Self::State;

    /// Takes over `state`. An error means this instance cannot continue from it (another
    /// revision, a config that does not fit): a swap is then refused.
    fn restore(&mut self, state: &Self::State) -> Result<(), String>;

    /// Checks the outputs of the cycle just computed in shadow, beyond the finiteness every
    /// publisher checks (a range the task knows). Default: nothing more.
    fn check_shadow_output(&self) -> Result<(), String> {
        Ok(())
    }
}

/// Runs a swappable `task` per its handover arguments: fresh, resuming, or as a replacement.
pub fn run_swappable<T: Swappable>(
    bus: &Bus,
    trigger: &mut Subscriber<T::Trigger>,
    task: &mut T,
    options: RunOptions,
    args: &ServiceArgs,
) -> Result<RunSummary, TaskError> {
    let mut protocol = Protocol::<T::State>::new(bus, args, T::state_topic())?;
    run_with_hook(bus, trigger, task, options, &mut protocol)
}

/// The other instance of a swap.
#[derive(Debug, Clone, Copy)]
struct Peer {
    instance_id: u32,
    pid: u32,
    /// The active instance's view of a replacement: the first cycle after it announced
    /// itself (its shadow starts after it).
    first_cycle_ns: u64,
}

#[derive(Debug, Clone, Copy)]
enum Phase {
    /// Answering; perhaps with a replacement in shadow beside it.
    Active { standby: Option<Peer> },
    /// A replacement, shadowing; `validated` cycles have passed their checks.
    Shadow { validated: u32 },
}

struct Protocol<S: Message + Default> {
    process: [u8; 32],
    instance_id: u32,
    resume: bool,
    shadow_cycles: u32,
    /// In lockstep: the wait for the other instance's next message (it will come).
    lockstep_wait: Option<Duration>,
    handover_timeout: Duration,
    /// `--resume`: the kept state received at start, taken or refused at the first cycle,
    /// when its age on the stack clock is known.
    kept_state: Option<S>,
    kept_state_max_age_ns: u64,
    phase: Phase,
    /// The cycle of the last state this instance answered or restored.
    last_answered_ns: Option<u64>,
    state_out: Publisher<S>,
    state_in: Subscriber<S>,
    /// The newest states received, for a replacement that needs the one of a given cycle.
    recent_states: [Option<S>; 4],
    /// Replacement: the cycle of the trigger before the current one, whose state it needs.
    previous_trigger_ns: Option<u64>,
    control_out: Publisher<HandoverMessage>,
    control_in: Subscriber<HandoverMessage>,
    /// Handover messages received and not yet acted on.
    inbox: Vec<HandoverMessage>,
    /// The process's output gate: closed while in shadow; it stamps the epoch on each output.
    gate: Rc<OutputGate>,
    /// Which instance holds control (`crate::fence`): a reclaim and a takeover never both win.
    fence: Fence,
    /// Outputs held back before the current shadow cycle ran.
    held_before_cycle: u64,
    refusals: u64,
}

/// The cycle a state follows.
fn cycle_of<S: Message>(state: &S) -> u64 {
    state.header().cycle_stamp_ns
}

impl<S: Message + Default> Protocol<S> {
    fn new(bus: &Bus, args: &ServiceArgs, state_topic: Topic<S>) -> Result<Self, TaskError> {
        let gate = bus.output_gate_handle();
        gate.set_open(!args.handover.standby);
        Ok(Self {
            process: fixed(bus.process_name()),
            instance_id: bus.instance_id(),
            resume: args.handover.resume,
            shadow_cycles: args.handover.shadow_cycles.max(1),
            lockstep_wait: args.lockstep_wait(),
            handover_timeout: Duration::from_secs_f64(args.handover.handover_timeout_s.max(0.0)),
            kept_state: None,
            kept_state_max_age_ns: (args.handover.kept_state_max_age_s.max(0.0) * 1e9) as u64,
            phase: if args.handover.standby {
                Phase::Shadow { validated: 0 }
            } else {
                Phase::Active { standby: None }
            },
            last_answered_ns: None,
            state_out: bus.quiet_publisher(state_topic)?,
            state_in: bus.subscriber(state_topic, 4)?,
            recent_states: [None; 4],
            previous_trigger_ns: None,
            control_out: bus.status_publisher(HANDOVER)?,
            control_in: bus.waking_subscriber(HANDOVER, 64)?,
            inbox: Vec::new(),
            fence: Fence::open(
                &state_topic.service_name(bus.namespace()),
                bus.instance_id(),
            )
            .map_err(|e| TaskError::Fatal(format!("cannot open the control fence: {e}")))?,
            gate,
            held_before_cycle: 0,
            refusals: 0,
        })
    }

    /// How long to wait for the other instance: the lockstep timeout in lockstep (its
    /// message will come; only a dead peer or a stall ends the wait early), else the
    /// handover timeout.
    fn peer_timeout(&self) -> Duration {
        self.lockstep_wait.unwrap_or(self.handover_timeout)
    }

    fn send(&mut self, kind: HandoverKind, to: u32, cycle_ns: u64, reason: &str) {
        let message = HandoverMessage {
            process: self.process,
            kind,
            to_instance_id: to,
            sender_pid: std::process::id(),
            epoch: self.gate.epoch(),
            cycle_stamp_ns: cycle_ns,
            reason: fixed(reason),
            ..Default::default()
        };
        if let Err(e) = self.control_out.publish(message, cycle_ns, cycle_ns) {
            tracing::warn!(?kind, error = %e, "cannot send a handover message");
        }
    }

    /// Moves the handover messages for this instance, from another instance of this
    /// process, into the inbox. They stay there until a step of the protocol takes them, so
    /// that a wait for one message never loses another.
    fn pull(&mut self) -> Result<(), TaskError> {
        let (process, me) = (self.process, self.instance_id);
        let inbox = &mut self.inbox;
        self.control_in.receive_each(|m| {
            let for_me = m.to_instance_id == 0 || m.to_instance_id == me;
            if m.process == process && m.header.instance_id != me && for_me {
                inbox.push(*m);
            }
        })?;
        Ok(())
    }

    /// Takes the inbox's messages that `take` selects, in arrival order.
    fn take(&mut self, mut take: impl FnMut(&HandoverMessage) -> bool) -> Vec<HandoverMessage> {
        let (taken, kept) = std::mem::take(&mut self.inbox)
            .into_iter()
            .partition(|m| take(m));
        self.inbox = kept;
        taken
    }

    /// Drains the state topic into `recent_states`.
    fn receive_states(&mut self) -> Result<(), TaskError> {
        let recent = &mut self.recent_states;
        self.state_in.receive_each(|s| {
            if recent.iter().flatten().any(|r| cycle_of(r) == cycle_of(s)) {
                return;
            }
            recent.rotate_right(1);
            recent[0] = Some(*s);
        })?;
        Ok(())
    }

    fn state_of_cycle(&self, cycle_ns: u64) -> Option<S> {
        self.recent_states
            .iter()
            .flatten()
            .find(|s| cycle_of(*s) == cycle_ns)
            .copied()
    }

    fn newest_state(&self) -> Option<S> {
        self.recent_states
            .iter()
            .flatten()
            .max_by_key(|s| cycle_of(*s))
            .copied()
    }

    fn publish_state<T: Swappable<State = S>>(&mut self, task: &T, cycle_ns: u64) {
        if let Err(e) = self.state_out.publish(task.snapshot(), cycle_ns, cycle_ns) {
            // The next cycle's state supersedes it; a successor would resume one cycle back.
            tracing::warn!(cycle_stamp_ns = cycle_ns, error = %e, "cannot publish the handover state");
        }
        self.last_answered_ns = Some(cycle_ns);
    }

    /// Waits until the inbox holds a message for which `done` holds (it stays there),
    /// `peer_pid` dies, or `timeout` passes.
    fn wait_for_peer(
        &mut self,
        peer_pid: Option<u32>,
        timeout: Duration,
        mut done: impl FnMut(&HandoverMessage) -> bool,
    ) -> Result<PeerWait, TaskError> {
        let start = Instant::now();
        loop {
            self.pull()?;
            if let Some(m) = self.inbox.iter().find(|m| done(m)) {
                return Ok(PeerWait::Message(Box::new(*m)));
            }
            if peer_pid.is_some_and(|pid| !process_alive(pid)) {
                return Ok(PeerWait::PeerDied);
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout || crate::task::shutdown_requested() {
                return Ok(PeerWait::TimedOut);
            }
            self.control_in
                .wait((timeout - elapsed).min(Duration::from_millis(10)))?;
        }
    }

    /// `--resume`: waits for the state the supervisor (or the keeper) kept of the dead
    /// instance. It is taken at the first cycle ([`Self::take_kept_state`]), once its age is
    /// known.
    fn receive_kept_state(&mut self) -> Result<(), TaskError> {
        let start = Instant::now();
        while start.elapsed() < self.handover_timeout && !crate::task::shutdown_requested() {
            self.receive_states()?;
            if let Some(state) = self.newest_state() {
                tracing::debug!(
                    after_cycle_ns = cycle_of(&state),
                    from_instance = state.header().instance_id,
                    "a kept state arrived"
                );
                self.kept_state = Some(state);
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        // The state is lost (no supervisor kept it): the initial state is the only honest one.
        tracing::warn!(
            waited_s = self.handover_timeout.as_secs_f64(),
            "no kept state arrived: starting from the initial state"
        );
        Ok(())
    }

    /// At the first cycle `cycle_ns` of a resumed instance: takes the kept state if it is
    /// young enough on the stack clock, else starts from the initial state.
    fn take_kept_state<T: Swappable<State = S>>(
        &mut self,
        task: &mut T,
        cycle_ns: u64,
        health: &mut HealthReporter,
    ) -> Result<(), TaskError> {
        let Some(state) = self.kept_state.take() else {
            return Ok(());
        };
        let cycle = cycle_of(&state);
        let age_ns = cycle_ns.saturating_sub(cycle);
        if age_ns > self.kept_state_max_age_ns {
            tracing::warn!(
                kept_after_cycle_ns = cycle,
                first_cycle_ns = cycle_ns,
                age_s = age_ns as f64 * 1e-9,
                max_age_s = self.kept_state_max_age_ns as f64 * 1e-9,
                "the kept state is too old to resume from: starting from the initial state"
            );
            return Ok(());
        }
        task.restore(&state).map_err(|reason| {
            TaskError::Fatal(format!("cannot resume from the kept state: {reason}"))
        })?;
        self.last_answered_ns = Some(cycle);
        health.resumed_after_cycle_ns = cycle;
        tracing::info!(
            resumed_after_cycle_ns = cycle,
            age_s = age_ns as f64 * 1e-9,
            from_instance = state.header().instance_id,
            "resumed from the previous instance's state"
        );
        Ok(())
    }

    /// Active, at the top of cycle `cycle_ns`: what the replacement has said about the
    /// cycles before it; `true` if it asked for control. In lockstep a verdict on this cycle
    /// or a later one (the replacement can be a cycle ahead) waits in the inbox for the next
    /// cycle, so that the handover happens at the same boundary in every run.
    fn replacement_asks(&mut self, cycle_ns: u64) -> Result<bool, TaskError> {
        self.pull()?;
        self.await_verdict(cycle_ns)?;
        let lockstep = self.lockstep_wait.is_some();
        let messages = self.take(|m| match m.kind {
            HandoverKind::ShadowOk | HandoverKind::ShadowSkipped | HandoverKind::Request => {
                !lockstep || m.cycle_stamp_ns < cycle_ns
            }
            _ => true,
        });
        let Phase::Active { standby } = &mut self.phase else {
            return Ok(false);
        };
        let mut requested = false;
        for m in messages {
            let from_standby = standby.is_some_and(|p| p.instance_id == m.header.instance_id);
            match m.kind {
                HandoverKind::Standby if standby.is_none() => {
                    tracing::info!(
                        replacement = m.header.instance_id,
                        pid = m.sender_pid,
                        first_cycle_ns = cycle_ns,
                        "a replacement runs in shadow"
                    );
                    *standby = Some(Peer {
                        instance_id: m.header.instance_id,
                        pid: m.sender_pid,
                        first_cycle_ns: cycle_ns,
                    });
                }
                HandoverKind::Request if from_standby => requested = true,
                HandoverKind::Abort if from_standby => {
                    tracing::warn!(
                        replacement = m.header.instance_id,
                        reason = %text(&m.reason),
                        "the replacement gave up; keeping control"
                    );
                    *standby = None;
                }
                _ => {}
            }
        }
        Ok(requested)
    }

    /// Active, lockstep: the replacement's verdict on the cycle before `cycle_ns` must be in
    /// before `cycle_ns` runs (it computes that cycle from this instance's state of the cycle
    /// before, so it cannot be later than one cycle behind).
    fn await_verdict(&mut self, cycle_ns: u64) -> Result<(), TaskError> {
        let (
            Some(wait),
            Phase::Active {
                standby: Some(peer),
            },
        ) = (self.lockstep_wait, self.phase)
        else {
            return Ok(());
        };
        let Some(needed) = self
            .last_answered_ns
            .filter(|_| cycle_ns > peer.first_cycle_ns)
        else {
            return Ok(());
        };
        let replacement = peer.instance_id;
        let outcome = self.wait_for_peer(Some(peer.pid), wait, |m| {
            m.header.instance_id == replacement
                && match m.kind {
                    HandoverKind::ShadowOk
                    | HandoverKind::ShadowSkipped
                    | HandoverKind::Request => m.cycle_stamp_ns >= needed,
                    HandoverKind::Abort => true,
                    _ => false,
                }
        })?;
        if !matches!(outcome, PeerWait::Message(_)) {
            tracing::warn!(
                replacement,
                died = matches!(outcome, PeerWait::PeerDied),
                "the replacement stopped answering in shadow; keeping control"
            );
            self.phase = Phase::Active { standby: None };
        }
        Ok(())
    }

    /// Active: the replacement asked; hand over at this boundary. Returns whether this
    /// instance is done (the replacement took over) or keeps control.
    fn release(&mut self, health: &mut HealthReporter) -> Result<Decision, TaskError> {
        let Phase::Active {
            standby: Some(peer),
        } = self.phase
        else {
            return Ok(Decision::Run);
        };
        let last = self.last_answered_ns.unwrap_or(0);
        tracing::info!(
            replacement = peer.instance_id,
            last_answered_cycle_ns = last,
            "handing over: this instance answers no later cycle"
        );
        health.role = InstanceRole::Released;
        let _ = health.publish();
        self.send(HandoverKind::Released, peer.instance_id, last, "");
        let timeout = self.peer_timeout();
        let replacement = peer.instance_id;
        let outcome = self.wait_for_peer(Some(peer.pid), timeout, |m| {
            m.header.instance_id == replacement && m.kind == HandoverKind::TookOver
        })?;
        self.take(|m| m.header.instance_id == replacement);
        if let PeerWait::Message(_) = outcome {
            tracing::info!(
                replacement,
                "the replacement has taken over: this instance stops"
            );
            return Ok(Decision::Finish);
        }
        let reason = if matches!(outcome, PeerWait::PeerDied) {
            "the replacement died before taking over"
        } else {
            "the replacement did not take over in time"
        };
        // The replacement may be taking over at this very moment: the fence decides.
        match self.fence.reclaim(self.gate.epoch()) {
            Ok(epoch) => self.gate.set_epoch(epoch),
            Err(holder) => {
                tracing::warn!(
                    replacement,
                    holder = holder.instance_id,
                    epoch = holder.epoch,
                    "the replacement took over after all: this instance stops"
                );
                return Ok(Decision::Finish);
            }
        }
        tracing::warn!(
            replacement,
            reason,
            epoch = self.gate.epoch(),
            "taking control back"
        );
        self.send(HandoverKind::Reclaimed, replacement, last, reason);
        self.phase = Phase::Active { standby: None };
        health.role = InstanceRole::Active;
        let _ = health.publish();
        Ok(Decision::Run)
    }

    /// Replacement: the active instance's state after the trigger before `cycle_ns` (the
    /// state that cycle starts from). In lockstep it is waited for: it comes, at the latest
    /// with the active instance's next state. In real time the newest older state will do (the
    /// shadow is a check, not the handover). None: there is none to start from yet.
    fn leader_state_before(&mut self, cycle_ns: u64) -> Result<Option<S>, TaskError> {
        let Some(previous) = self.previous_trigger_ns.replace(cycle_ns) else {
            return Ok(None);
        };
        let start = Instant::now();
        loop {
            self.receive_states()?;
            if let Some(state) = self.state_of_cycle(previous) {
                return Ok(Some(state));
            }
            let Some(wait) = self.lockstep_wait else {
                return Ok(self
                    .recent_states
                    .iter()
                    .flatten()
                    .filter(|s| cycle_of(*s) < cycle_ns)
                    .max_by_key(|s| cycle_of(*s))
                    .copied());
            };
            if start.elapsed() >= wait || crate::task::shutdown_requested() {
                return Err(self.abort(&format!(
                    "the active instance's state of cycle {previous} ns never arrived"
                )));
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Replacement: after the shadow, ask for control and take it at the boundary the
    /// active instance names.
    fn take_over<T: Swappable<State = S>>(
        &mut self,
        task: &mut T,
        last_shadow_ns: u64,
        health: &mut HealthReporter,
    ) -> Result<(), TaskError> {
        self.send(HandoverKind::Request, 0, last_shadow_ns, "");
        let timeout = self.peer_timeout();
        let outcome = self.wait_for_peer(None, timeout, |m| m.kind == HandoverKind::Released)?;
        self.take(|m| m.kind == HandoverKind::Released);
        let PeerWait::Message(released) = outcome else {
            return Err(self.abort("the active instance did not release control in time"));
        };
        let last = released.cycle_stamp_ns;
        // Its state of that cycle went out before the release.
        let start = Instant::now();
        let state = loop {
            self.receive_states()?;
            if let Some(state) = self.state_of_cycle(last) {
                break state;
            }
            if start.elapsed() >= timeout {
                return Err(self.abort(&format!(
                    "the active instance's state of its last cycle ({last} ns) never arrived"
                )));
            }
            std::thread::sleep(Duration::from_micros(200));
        };
        if let Err(reason) = task.restore(&state) {
            return Err(self.abort(&format!("cannot take the released state: {reason}")));
        }
        // Only from the instance that released, in the epoch it released: if it has taken
        // control back meanwhile (this instance was late), the takeover fails here, before any
        // output of this instance exists.
        let released_by = Holder {
            epoch: released.epoch,
            instance_id: released.header.instance_id,
        };
        match self.fence.take_from(released_by) {
            Ok(epoch) => self.gate.set_epoch(epoch),
            Err(holder) => {
                return Err(self.abort(&format!(
                    "the active instance took control back before the takeover (instance {} holds epoch {})",
                    holder.instance_id, holder.epoch
                )));
            }
        }
        self.last_answered_ns = Some(last);
        self.gate.set_open(true);
        self.phase = Phase::Active { standby: None };
        health.role = InstanceRole::Active;
        health.resumed_after_cycle_ns = last;
        // Said before the first output, so that the old instance never takes control back
        // from an instance whose output a consumer may already have taken.
        self.send(
            HandoverKind::TookOver,
            released.header.instance_id,
            last,
            "",
        );
        let _ = health.publish();
        tracing::info!(
            after_cycle_ns = last,
            from_instance = released.header.instance_id,
            epoch = self.gate.epoch(),
            "took over"
        );
        Ok(())
    }

    /// Replacement: why the shadow cycle just run does not pass, if it does not.
    fn shadow_refusal<T: Swappable<State = S>>(&self, task: &T) -> Option<String> {
        if let Some(reason) = self.gate.take_refusal() {
            return Some(reason);
        }
        if let Err(reason) = task.check_shadow_output() {
            return Some(reason);
        }
        (self.gate.held() == self.held_before_cycle).then(|| "it produced no output".to_string())
    }

    /// Replacement: gives up, saying why; the process exits non-zero.
    fn abort(&mut self, reason: &str) -> TaskError {
        self.send(
            HandoverKind::Abort,
            0,
            self.last_answered_ns.unwrap_or(0),
            reason,
        );
        TaskError::Fatal(format!("hot-swap refused: {reason}"))
    }
}

enum PeerWait {
    Message(Box<HandoverMessage>),
    PeerDied,
    TimedOut,
}

impl<T: Swappable> CycleHook<T> for Protocol<T::State> {
    fn start(&mut self, _task: &mut T, health: &mut HealthReporter) -> Result<(), TaskError> {
        match self.phase {
            Phase::Shadow { .. } => {
                health.role = InstanceRole::Standby;
                // Set by run() before its first publish; the gate holds every output back.
                self.send(HandoverKind::Standby, 0, 0, "");
                tracing::info!(
                    shadow_cycles = self.shadow_cycles,
                    "standing by: computing in shadow beside the active instance"
                );
            }
            Phase::Active { .. } => {
                // A start or a restart takes control: the instance before it is dead. One
                // that still runs is not displaced by a second instance started beside it.
                let epoch = self.fence.claim().map_err(|holder| {
                    TaskError::Fatal(format!(
                        "another instance of this process holds control (instance {}, pid {}): \
                         this one does not start; replace it with `voliro swap`, or start it \
                         with --standby",
                        holder.holder.instance_id, holder.pid
                    ))
                })?;
                self.gate.set_epoch(epoch);
                tracing::info!(epoch, "holds control");
                if self.resume {
                    self.receive_kept_state()?;
                }
            }
        }
        Ok(())
    }

    fn before_cycle(
        &mut self,
        task: &mut T,
        sample: &T::Trigger,
        health: &mut HealthReporter,
    ) -> Result<Decision, TaskError> {
        let cycle_ns = sample.header().cycle_stamp_ns;
        self.take_kept_state(task, cycle_ns, health)?;
        if self.last_answered_ns >= Some(cycle_ns) {
            // Answered by the instance whose state this one took.
            return Ok(Decision::Skip);
        }
        match self.phase {
            Phase::Active { .. } => {
                if !self.fence.holds(self.gate.epoch()) {
                    let holder = self.fence.holder();
                    tracing::error!(
                        epoch = self.gate.epoch(),
                        holder = holder.instance_id,
                        holder_epoch = holder.epoch,
                        "another instance holds control: this one is fenced off and stops"
                    );
                    return Ok(Decision::Finish);
                }
                if self.replacement_asks(cycle_ns)? {
                    return self.release(health);
                }
                Ok(Decision::Run)
            }
            Phase::Shadow { .. } => {
                let Some(state) = self.leader_state_before(cycle_ns)? else {
                    self.send(HandoverKind::ShadowSkipped, 0, cycle_ns, "");
                    return Ok(Decision::Skip);
                };
                task.restore(&state)
                    .map_err(|reason| self.abort(&format!("cannot take the state: {reason}")))?;
                self.held_before_cycle = self.gate.held();
                Ok(Decision::Run)
            }
        }
    }

    fn after_cycle(
        &mut self,
        task: &mut T,
        sample: &T::Trigger,
        outcome: &CycleOutcome,
        health: &mut HealthReporter,
    ) -> Result<(), TaskError> {
        let cycle_ns = sample.header().cycle_stamp_ns;
        match self.phase {
            Phase::Active { .. } => {
                self.publish_state(task, cycle_ns);
                Ok(())
            }
            Phase::Shadow { validated } => {
                // A refused output makes the cycle fail too: look at the refusal first.
                let refused = self.gate.take_refusal();
                if let Some(reason) = refused.or_else(|| match outcome {
                    CycleOutcome::Ok => self.shadow_refusal(task),
                    CycleOutcome::Failed(_) => None,
                }) {
                    self.refusals += 1;
                    return Err(self.abort(&format!(
                        "shadow output of cycle {cycle_ns} ns refused: {reason}"
                    )));
                }
                if let CycleOutcome::Failed(reason) = outcome {
                    // The input's fault, not this instance's: the cycle proves nothing.
                    tracing::debug!(cycle_stamp_ns = cycle_ns, %reason, "shadow cycle failed");
                    return Ok(());
                }
                let validated = validated + 1;
                if validated < self.shadow_cycles {
                    self.phase = Phase::Shadow { validated };
                    self.send(HandoverKind::ShadowOk, 0, cycle_ns, "");
                    return Ok(());
                }
                tracing::info!(
                    validated,
                    last_shadow_cycle_ns = cycle_ns,
                    "shadow done: asking for control"
                );
                self.take_over(task, cycle_ns, health)
            }
        }
    }

    fn rejected(&self) -> u64 {
        self.refusals
    }
}
