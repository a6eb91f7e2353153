//! Typed ports: publishers that stamp the header, subscribers that refuse bad samples and count
//! what was lost.

use std::cell::{Cell, RefCell};
use std::rc::Rc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use voliro_interfaces::Delivery;

use crate::bus::BusError;
use crate::doorbell::{Doorbell, Woke};
use crate::faults::{mix, unit, Effects, FaultTable};
use crate::message::Message;

type IoxPublisher<T> = iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>;
type IoxSubscriber<T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>;

/// How a publisher wakes the topic's sleepers (see [`crate::doorbell`]).
// One per port, never in a collection: the size of iceoryx2's variant costs nothing.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Waker {
    /// iceoryx2's event service: one datagram per listener.
    Event(Notifier<ipc::Service>),
    /// The futex doorbell: a syscall only while someone sleeps.
    Bell(Doorbell),
}

impl Waker {
    fn wake(&self) -> Result<(), String> {
        match self {
            Waker::Event(notifier) => {
                let listeners = notifier.notify().map_err(|e| format!("{e:?}"))? as u64;
                crate::wakeups::notified(listeners, listeners);
            }
            Waker::Bell(bell) => {
                let sleepers = bell.ring() as u64;
                crate::wakeups::notified(sleepers, (sleepers > 0) as u64);
            }
        }
        Ok(())
    }
}

/// How a subscriber sleeps until its topic is published.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Sleeper {
    /// iceoryx2's event service. With `VOLIRO_WAKEUP=iceoryx2` the listener is created at the
    /// first wait (`listener` None until then), so that an input that is only read, never
    /// waited on, has no listener for every publish to send a token to; `iceoryx2-eager`
    /// creates it with the subscriber, as the stack did before the doorbell.
    Event {
        factory: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
        listener: Option<Listener<ipc::Service>>,
    },
    /// The futex doorbell, and its sequence when the port last looked for data.
    Bell { bell: Doorbell, seen: u32 },
}

/// Publishes `T`, filling in the header and waking the topic's listeners.
pub struct Publisher<T: Message> {
    service: String,
    publisher: IoxPublisher<T>,
    /// None for a topic nobody sleeps on (handover state).
    notifier: Option<Waker>,
    /// The process's output gate (see [`OutputGate`]); None for status topics, which every
    /// instance publishes whatever its role.
    gate: Option<Rc<OutputGate>>,
    instance_id: u32,
    seq: u64,
    last_sent_cycle_ns: u64,
    /// Injected faults on this topic (see `crate::faults`).
    faults: PortFaults,
}

/// A port's view of the process's injected faults.
pub struct PortFaults {
    topic: &'static str,
    table: Rc<FaultTable>,
    lockstep: bool,
}

impl PortFaults {
    pub(crate) fn new(topic: &'static str, table: Rc<FaultTable>, lockstep: bool) -> Self {
        Self {
            topic,
            table,
            lockstep,
        }
    }

    fn effects(&self, cycle_ns: u64) -> Effects {
        if self.table.is_empty() {
            return Effects::default();
        }
        self.table.effects(self.topic, cycle_ns)
    }
}

/// Corruption on the wire: a NaN, or random bytes in every value (seeded on the cycle stamp).
fn corrupt<T: Message>(message: &mut T, effects: &Effects, cycle_ns: u64) {
    if effects.wrong {
        message.poison();
    }
    if effects.garbage {
        message.garble(&mut |i| mix(cycle_ns ^ mix(i as u64)));
    }
}

/// Whether this process instance's outputs go out. A replacement in shadow (hot-swap) computes
/// every cycle but must publish nothing: its gate is closed, and each output it would have
/// sent is checked and counted instead.
#[derive(Debug)]
pub struct OutputGate {
    open: Cell<bool>,
    /// The control epoch this instance holds (`crate::fence`), stamped on every output.
    epoch: Cell<u32>,
    /// Outputs held back while closed.
    held: Cell<u64>,
    /// The first output refused (non-finite) while closed, for the handover's verdict.
    refusal: RefCell<Option<String>>,
}

impl OutputGate {
    pub(crate) fn new() -> Self {
        Self {
            open: Cell::new(true),
            epoch: Cell::new(0),
            held: Cell::new(0),
            refusal: RefCell::new(None),
        }
    }

    pub fn is_open(&self) -> bool {
        self.open.get()
    }

    pub fn set_open(&self, open: bool) {
        self.open.set(open);
    }

    pub fn epoch(&self) -> u32 {
        self.epoch.get()
    }

    /// The epoch the outputs carry from now on.
    pub fn set_epoch(&self, epoch: u32) {
        self.epoch.set(epoch);
    }

    /// Outputs held back while the gate was closed.
    pub fn held(&self) -> u64 {
        self.held.get()
    }

    /// The first refusal since the last call, if any.
    pub fn take_refusal(&self) -> Option<String> {
        self.refusal.borrow_mut().take()
    }

    fn refuse(&self, reason: String) {
        self.refusal.borrow_mut().get_or_insert(reason);
    }
}

impl<T: Message> Publisher<T> {
    pub(crate) fn new(
        service: String,
        publisher: IoxPublisher<T>,
        notifier: Option<Waker>,
        gate: Option<Rc<OutputGate>>,
        instance_id: u32,
        faults: PortFaults,
    ) -> Self {
        Self {
            service,
            publisher,
            notifier,
            gate,
            instance_id,
            seq: 0,
            last_sent_cycle_ns: 0,
            faults,
        }
    }

    /// The cycle stamp of the newest sample actually sent (not held back by a closed gate or
    /// an injected `off`), 0 before the first.
    pub fn last_sent_cycle_ns(&self) -> u64 {
        self.last_sent_cycle_ns
    }

    /// Sends `message` stamped `stamp_ns`, as part of the cycle started by the IMU sample
    /// `cycle_stamp_ns`. A non-finite message is refused here, before anyone can act on it.
    pub fn publish(
        &mut self,
        mut message: T,
        stamp_ns: u64,
        cycle_stamp_ns: u64,
    ) -> Result<(), BusError> {
        let gate_closed = self.gate.as_ref().filter(|g| !g.is_open());
        if !message.is_finite() {
            let reason = format!("refused a non-finite message: {message:?}");
            if let Some(gate) = gate_closed {
                gate.refuse(format!("`{}`: {reason}", self.service));
            }
            return Err(BusError::Io {
                service: self.service.clone(),
                operation: "publish",
                reason,
            });
        }
        // Injected faults act after the publisher's own check, as corruption on the way would.
        let effects = self.faults.effects(cycle_stamp_ns);
        if effects.off {
            return Ok(());
        }
        corrupt(&mut message, &effects, cycle_stamp_ns);
        if let Some(gate) = gate_closed {
            // A replacement in shadow: its output is checked, never sent. It is still written
            // into a loaned sample, which is then dropped unsent: the first sends after the
            // takeover then find their shared memory mapped and warm, not page-faulting.
            if !message.is_finite() {
                gate.refuse(format!("`{}`: a non-finite output", self.service));
            }
            let sample = self
                .publisher
                .loan_uninit()
                .map_err(|e| self.io("loan", e))?;
            drop(sample.write_payload(message));
            gate.held.set(gate.held.get() + 1);
            return Ok(());
        }
        *message.header_mut() = voliro_interfaces::Header {
            stamp_ns,
            cycle_stamp_ns,
            seq: self.seq,
            instance_id: self.instance_id,
            epoch: self.gate.as_ref().map_or(0, |g| g.epoch()),
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.io("loan", e))?;
        sample
            .write_payload(message)
            .send()
            .map_err(|e| self.io("send", e))?;
        self.seq += 1;
        self.last_sent_cycle_ns = self.last_sent_cycle_ns.max(cycle_stamp_ns);
        if let Some(notifier) = &self.notifier {
            notifier.wake().map_err(|e| self.io("notify", e))?;
        }
        Ok(())
    }

    /// Delivers the history to subscribers that connected since the last send. iceoryx2 does
    /// this only inside the publishing process: a sample sent once and kept for a late
    /// subscriber (a restarted process's state) needs these calls until it is taken.
    pub fn update_connections(&self) -> Result<(), BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| self.io("update connections", e))
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    fn io(&self, operation: &'static str, e: impl core::fmt::Debug) -> BusError {
        BusError::Io {
            service: self.service.clone(),
            operation,
            reason: format!("{e:?}"),
        }
    }
}

/// What one receive produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReceiveOutcome {
    /// At least one valid sample arrived; the newest is now `latest()`.
    New,
    /// Nothing new.
    Nothing,
}

/// Sequence tracking for one publisher instance: hot-swap has two at once.
#[derive(Debug, Clone, Copy)]
struct SeqTrack {
    instance_id: u32,
    next_seq: u64,
}

const TRACKED_PUBLISHERS: usize = 4;

/// Receives `T`. Non-finite samples are refused and counted; sequence gaps are counted as lost.
/// On a [`Delivery::OnePerCycle`] topic it also arbitrates between the instances of the
/// producer: it takes the first sample of each cycle, refuses a repeated or older cycle, and,
/// once a newer instance has taken over, refuses the instance it superseded.
pub struct Subscriber<T: Message> {
    service: String,
    subscriber: IoxSubscriber<T>,
    /// None for a subscriber that is only read.
    sleeper: Option<Sleeper>,
    /// The last wait returned on a notification: the next receive tells whether it was empty.
    woken: bool,
    delivery: Delivery,
    latest: Option<T>,
    tracks: [Option<SeqTrack>; TRACKED_PUBLISHERS],
    /// OnePerCycle: the newest control epoch seen (older ones are fenced off), the instance
    /// whose samples are taken, and the ones it superseded within that epoch.
    epoch: u32,
    active_instance: Option<u32>,
    superseded: [Option<u32>; TRACKED_PUBLISHERS],
    rejected: u64,
    lost: u64,
    duplicates: u64,
    faults: PortFaults,
    /// Fault state: the sample a `stuck` fault repeats, the samples a `delayed` one holds back,
    /// and how many a `slow` one has counted.
    frozen: Option<T>,
    delayed: std::collections::VecDeque<T>,
    counted: u64,
    /// Samples an injected fault kept from the task.
    fault_dropped: u64,
}

impl<T: Message> Subscriber<T> {
    pub(crate) fn new(
        service: String,
        subscriber: IoxSubscriber<T>,
        sleeper: Option<Sleeper>,
        delivery: Delivery,
        faults: PortFaults,
    ) -> Self {
        Self {
            service,
            subscriber,
            sleeper,
            woken: false,
            delivery,
            latest: None,
            tracks: [None; TRACKED_PUBLISHERS],
            epoch: 0,
            active_instance: None,
            superseded: [None; TRACKED_PUBLISHERS],
            rejected: 0,
            lost: 0,
            duplicates: 0,
            faults,
            frozen: None,
            delayed: Default::default(),
            counted: 0,
            fault_dropped: 0,
        }
    }

    /// Samples an injected fault kept from the task (dropped, or replaced in lockstep).
    pub fn fault_dropped(&self) -> u64 {
        self.fault_dropped
    }

    /// What the active faults make of `sample`: None if it does not pass.
    fn apply_faults(&mut self, mut sample: T, effects: &Effects) -> Option<T> {
        let header = *sample.header();
        let cycle = header.cycle_stamp_ns;
        self.counted += 1;
        let dropped = effects.off
            || effects
                .keep_every
                .is_some_and(|n| !self.counted.is_multiple_of(n.max(1)))
            || effects
                .drop_probability
                .is_some_and(|p| unit(cycle ^ 0x5eed) < p);
        if dropped {
            return None;
        }
        if let Some(cycles) = effects.delay_cycles {
            self.delayed.push_back(sample);
            while self.delayed.len() > cycles + 1 {
                self.delayed.pop_front();
            }
            sample = *self.delayed.front().expect("just pushed");
        } else {
            self.delayed.clear();
        }
        if effects.stuck {
            sample = *self.frozen.get_or_insert(sample);
        } else {
            self.frozen = None;
        }
        // Old content goes out as this cycle's sample: the consumer cannot tell by the stamps.
        *sample.header_mut() = header;
        if let Some(skew) = effects.skew_ns {
            sample.skew_stamps(skew);
        }
        Some(sample)
    }

    /// Lockstep: a sample the port does not deliver is replaced by the last one that passed,
    /// stamped as the lost one, so that the chain still answers the cycle.
    fn stand_in(&self, lost: &voliro_interfaces::Header) -> Option<T> {
        if !self.faults.lockstep {
            return None;
        }
        let mut stand_in = self.latest?;
        *stand_in.header_mut() = *lost;
        Some(stand_in)
    }

    /// Samples refused because their cycle had been answered already (or was older), or
    /// because their instance had been superseded.
    pub fn duplicates(&self) -> u64 {
        self.duplicates
    }

    /// The instance whose samples this subscriber takes (OnePerCycle topics).
    pub fn active_instance(&self) -> Option<u32> {
        self.active_instance
    }

    /// OnePerCycle arbitration: whether `header`'s sample is the one to take for its cycle.
    fn take_for_cycle(&mut self, header: &voliro_interfaces::Header) -> bool {
        if self.delivery != Delivery::OnePerCycle {
            return true;
        }
        let instance = header.instance_id;
        // The fence's epoch first: an instance that lost control (a reclaim that came too late,
        // an instance fenced off by a restart) is never taken again, and the one that won is,
        // even if it was superseded before (a reclaim after a takeover that never published).
        if header.epoch < self.epoch {
            return false;
        }
        if header.epoch > self.epoch {
            if self.epoch != 0 || self.active_instance.is_some() {
                tracing::info!(
                    service = %self.service,
                    epoch = header.epoch,
                    previous_epoch = self.epoch,
                    instance,
                    "a newer control epoch answers this topic: older ones are fenced off"
                );
            }
            self.epoch = header.epoch;
            self.superseded.iter_mut().for_each(|s| {
                if *s == Some(instance) {
                    *s = None;
                }
            });
        } else if self.superseded.contains(&Some(instance)) {
            return false;
        }
        if let Some(latest) = &self.latest {
            if header.cycle_stamp_ns <= latest.header().cycle_stamp_ns {
                return false;
            }
        }
        if let Some(previous) = self.active_instance.filter(|&a| a != instance) {
            tracing::info!(
                service = %self.service,
                previous,
                instance,
                cycle_stamp_ns = header.cycle_stamp_ns,
                "a new instance answers this topic: the previous one is superseded"
            );
            self.superseded.rotate_right(1);
            self.superseded[0] = Some(previous);
        }
        self.active_instance = Some(instance);
        true
    }

    pub fn service(&self) -> &str {
        &self.service
    }

    /// The newest valid sample received so far.
    pub fn latest(&self) -> Option<&T> {
        self.latest.as_ref()
    }

    /// Samples refused as non-finite.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Samples missing from the sequence (overwritten in the buffer, or never delivered).
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Drains everything pending, calling `each` on every valid sample in arrival order.
    pub fn receive_each(&mut self, mut each: impl FnMut(&T)) -> Result<ReceiveOutcome, BusError> {
        let mut outcome = ReceiveOutcome::Nothing;
        // The bell's sequence before looking: a publish after this makes the next wait return.
        if let Some(Sleeper::Bell { bell, seen }) = &mut self.sleeper {
            *seen = bell.seq();
        }
        let woken = std::mem::take(&mut self.woken);
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(sample)) => *sample.payload(),
                Ok(None) => {
                    if woken && outcome == ReceiveOutcome::Nothing {
                        crate::wakeups::empty_wake();
                    }
                    return Ok(outcome);
                }
                Err(e) => {
                    return Err(BusError::Io {
                        service: self.service.clone(),
                        operation: "receive",
                        reason: format!("{e:?}"),
                    })
                }
            };
            self.track_sequence(sample.header());
            let mut sample = sample;
            let header = *sample.header();
            let effects = self.faults.effects(header.cycle_stamp_ns);
            corrupt(&mut sample, &effects, header.cycle_stamp_ns);
            let passed = if !sample.is_finite() {
                self.rejected += 1;
                tracing::warn!(
                    service = %self.service,
                    seq = header.seq,
                    publisher = header.instance_id,
                    "refused a non-finite sample"
                );
                None
            } else if effects.any() {
                let passed = self.apply_faults(sample, &effects);
                self.fault_dropped += passed.is_none() as u64;
                passed
            } else {
                Some(sample)
            };
            let Some(sample) = passed.or_else(|| self.stand_in(&header)) else {
                continue;
            };
            if !self.take_for_cycle(sample.header()) {
                self.duplicates += 1;
                tracing::debug!(
                    service = %self.service,
                    cycle_stamp_ns = sample.header().cycle_stamp_ns,
                    publisher = sample.header().instance_id,
                    "refused a sample of a cycle already answered, or of a superseded instance"
                );
                continue;
            }
            each(&sample);
            self.latest = Some(sample);
            outcome = ReceiveOutcome::New;
            if effects.duplicate {
                // The copy arrives as a second sample would: on the chain's topics it is of a
                // cycle already answered, refused and counted; on a stream it is delivered.
                if self.take_for_cycle(sample.header()) {
                    each(&sample);
                } else {
                    self.duplicates += 1;
                }
            }
        }
    }

    /// Drains everything pending and keeps only the newest valid sample.
    pub fn receive(&mut self) -> Result<ReceiveOutcome, BusError> {
        self.receive_each(|_| {})
    }

    /// Sleeps until the topic is published or `timeout` passes. Returns at once for a
    /// subscriber without a listener, and when the topic was published since the last
    /// receive. Call it after a receive that found nothing.
    pub fn wait(&mut self, timeout: Duration) -> Result<(), BusError> {
        let listener = match &mut self.sleeper {
            None => return Ok(()),
            Some(Sleeper::Bell { bell, seen }) => {
                let woke = bell.wait(*seen, timeout);
                let rang = matches!(woke, Woke::Rang { .. });
                crate::wakeups::waited(matches!(woke, Woke::Rang { slept: true }), rang);
                self.woken = rang;
                return Ok(());
            }
            Some(Sleeper::Event { factory, listener }) => match listener {
                Some(listener) => listener,
                None => {
                    // The first wait: from now on this port is notified. A sample published
                    // before the listener existed woke nobody, so return for the caller to
                    // look again before sleeping.
                    let created =
                        factory
                            .listener_builder()
                            .create()
                            .map_err(|e| BusError::Port {
                                service: self.service.clone(),
                                port: "listener",
                                reason: format!("{e:?}"),
                            })?;
                    *listener = Some(created);
                    return Ok(());
                }
            },
        };
        let mut tokens = 0u64;
        let result = listener.timed_wait(|_| tokens += 1, timeout);
        crate::wakeups::waited(true, tokens > 0);
        self.woken = tokens > 0;
        match result {
            Ok(_) => Ok(()),
            // A signal interrupts the wait; the loop then sees the shutdown request.
            Err(e) if format!("{e:?}").contains("Interrupt") => Ok(()),
            Err(e) => Err(BusError::Io {
                service: self.service.clone(),
                operation: "wait",
                reason: format!("{e:?}"),
            }),
        }
    }

    /// Lockstep: waits until a sample of the cycle `cycle_stamp_ns` (or a later one) has
    /// arrived, for at most `timeout`. Returns it, or `None` on timeout.
    pub fn wait_for_cycle(
        &mut self,
        cycle_stamp_ns: u64,
        timeout: Duration,
    ) -> Result<Option<T>, BusError> {
        let start = Instant::now();
        loop {
            self.receive()?;
            if let Some(latest) = self.latest {
                if latest.header().cycle_stamp_ns >= cycle_stamp_ns {
                    return Ok(Some(latest));
                }
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout || crate::task::shutdown_requested() {
                return Ok(None);
            }
            self.wait((timeout - elapsed).min(Duration::from_millis(100)))?;
        }
    }

    /// A secondary input of the cycle `cycle_stamp_ns`. In lockstep (`lockstep_timeout` set) it
    /// is that cycle's sample, waited for, and its absence stops the run naming the topic; in
    /// real time it is the newest sample, if any has arrived.
    pub fn cycle_input(
        &mut self,
        cycle_stamp_ns: u64,
        lockstep_timeout: Option<Duration>,
    ) -> Result<Option<T>, crate::task::TaskError> {
        match lockstep_timeout {
            Some(timeout) => match self.wait_for_cycle(cycle_stamp_ns, timeout)? {
                Some(sample) => Ok(Some(sample)),
                None => Err(crate::task::TaskError::Fatal(format!(
                    "lockstep: nothing on `{}` for cycle {cycle_stamp_ns} ns within {timeout:?}",
                    self.service
                ))),
            },
            None => {
                self.receive()?;
                Ok(self.latest)
            }
        }
    }

    fn track_sequence(&mut self, header: &voliro_interfaces::Header) {
        let slot = self
            .tracks
            .iter()
            .position(|t| matches!(t, Some(t) if t.instance_id == header.instance_id));
        match slot {
            Some(i) => {
                if let Some(track) = &mut self.tracks[i] {
                    if header.seq > track.next_seq {
                        self.lost += header.seq - track.next_seq;
                    }
                    track.next_seq = header.seq + 1;
                }
            }
            None => {
                // A new publisher instance: start tracking it, evicting the oldest slot.
                self.tracks.rotate_right(1);
                self.tracks[0] = Some(SeqTrack {
                    instance_id: header.instance_id,
                    next_seq: header.seq + 1,
                });
            }
        }
    }
}
