//! The supervisor: starts the stack's processes, notices one that exits, is killed or hangs,
//! restarts it per its policy with the state the dead instance left, runs hot-swaps, and
//! reports all of it (tracing, `system/supervisor/event`, `system/stack_status`).
//!
//! It is driven by its owner (`voliro sim`, `voliro launch`), which calls [`Supervisor::poll`]
//! every few milliseconds and is told what ended for good.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use voliro_interfaces::{
    self as ifc, Health, HealthState, ProcessRunState, SupervisorEvent, SupervisorEventKind,
};
use voliro_runtime::prelude::*;
use voliro_runtime::text::{fixed, text};

mod faults;
mod hangs;
mod swap;

pub(crate) use hangs::StallWatch;

use crate::child::{signal, Ending, ProcessSpec, Start};
use crate::config::{ProcessConfig, RestartPolicy};
use crate::keeper::StateKeeper;
use crate::member::{
    instances, last_error_line, ActionRecord, Hang, Instance, Member, Restarting, Runs,
};

/// What ended and stays ended: the owner decides what that means for the run.
#[derive(Debug, Clone)]
pub struct Ended {
    pub name: String,
    pub ending: Ending,
    /// The last ERROR line of its log, if any.
    pub last_error: Option<String>,
    pub log: std::path::PathBuf,
    /// Whether the supervisor gave up on it (restart limit), rather than its policy being
    /// `never`.
    pub gave_up: bool,
}

pub struct Supervisor {
    bus: Bus,
    pub(crate) swap_limits: crate::config::SwapLimits,
    pub(crate) members: Vec<Member>,
    pub(crate) keeper: StateKeeper,
    health_in: Subscriber<Health>,
    pub(crate) handover_in: Subscriber<ifc::HandoverMessage>,
    events_out: Publisher<SupervisorEvent>,
    status_out: Publisher<ifc::StackStatus>,
    pub(crate) requests_in: Subscriber<ifc::SupervisorRequest>,
    pub(crate) fault_requests: Subscriber<ifc::FaultRequest>,
    pub(crate) fault_status_out: Publisher<ifc::FaultStatus>,
    /// Injected hangs in progress.
    pub(crate) hangs: Vec<Hang>,
    next_instance_id: u32,
    /// Lockstep: a stage may wait seconds for its input; silence is not a hang there (the
    /// simulator names a stalled stage).
    lockstep: bool,
    stopping: bool,
    last_status: Instant,
    status_changed: bool,
    pub(crate) records: Vec<ActionRecord>,
    /// Every restart done: process, new pid, death to first output.
    restarts: Vec<(String, u32, Duration)>,
    /// The events published, but `Started`, the first [`EVENTS_KEPT`] of them, for a run's
    /// summary; and how many more there were.
    events: Vec<SupervisorEvent>,
    events_not_kept: u64,
    started: Instant,
}

/// How many events a run keeps for its summary (memory stays bounded in a long run).
pub const EVENTS_KEPT: usize = 200;

impl Supervisor {
    /// A supervisor for the stack in `args.namespace`, running `specs` (each with its
    /// config). Nothing starts until [`Self::start`].
    pub fn new(
        args: &ServiceArgs,
        specs: Vec<(ProcessSpec, ProcessConfig)>,
        swap_limits: crate::config::SwapLimits,
    ) -> anyhow::Result<Self> {
        let bus = Bus::open("supervisor", args)?;
        let names: Vec<&str> = specs.iter().map(|(s, _)| s.name.as_str()).collect();
        let keeper = StateKeeper::open(&bus, &names)?;
        let members = specs
            .into_iter()
            .map(|(spec, config)| Member {
                spec,
                config,
                active: None,
                swap: None,
                retiring: None,
                retiring_record: None,
                run_state: ProcessRunState::Starting,
                restarts: 0,
                recent_restarts: VecDeque::new(),
                restarting: None,
                planned_kill: None,
                started_instances: 0,
                last_pid: None,
            })
            .collect();
        Ok(Self {
            health_in: bus.subscriber(ifc::HEALTH, 256)?,
            handover_in: bus.subscriber(ifc::HANDOVER, 256)?,
            events_out: bus.status_publisher(ifc::SUPERVISOR_EVENT)?,
            status_out: bus.status_publisher(ifc::STACK_STATUS)?,
            requests_in: bus.subscriber(ifc::SUPERVISOR_REQUEST, 16)?,
            fault_requests: bus.subscriber(ifc::FAULT_REQUEST, 16)?,
            fault_status_out: bus.status_publisher(ifc::FAULT_STATUS)?,
            hangs: Vec::new(),
            keeper,
            bus,
            swap_limits,
            members,
            next_instance_id: 1,
            lockstep: args.lockstep,
            stopping: false,
            last_status: Instant::now(),
            status_changed: true,
            records: Vec::new(),
            restarts: Vec::new(),
            events: Vec::new(),
            events_not_kept: 0,
            started: Instant::now(),
        })
    }

    pub(crate) fn new_instance_id(&mut self) -> u32 {
        let id = self.next_instance_id;
        self.next_instance_id += 1;
        id
    }

    pub(crate) fn member_index(&self, name: &str) -> Option<usize> {
        self.members.iter().position(|m| m.spec.name == name)
    }

    /// Starts `name` (its first instance).
    pub fn start(&mut self, name: &str) -> anyhow::Result<u32> {
        let index = self
            .member_index(name)
            .ok_or_else(|| anyhow::anyhow!("{name} is not part of this stack"))?;
        let instance_id = self.new_instance_id();
        let member = &mut self.members[index];
        let instance = Instance::spawn(&member.spec, instance_id, Start::Fresh, true)?;
        member.started_instances += 1;
        let pid = instance.pid;
        member.active = Some(instance);
        member.last_pid = Some(pid);
        member.run_state = ProcessRunState::Starting;
        self.status_changed = true;
        let event = self.event_about(SupervisorEventKind::Started, Some(index), "started");
        self.publish_event(SupervisorEvent {
            pid,
            instance_id,
            ..event
        });
        Ok(pid)
    }

    /// The `{name, pid}` of every process's newest active instance (also one that ended).
    pub fn processes(&self) -> Vec<(String, u32)> {
        self.members
            .iter()
            .filter_map(|m| m.last_pid.map(|pid| (m.spec.name.clone(), pid)))
            .collect()
    }

    /// The swaps and kills done on request.
    pub fn records(&self) -> &[ActionRecord] {
        &self.records
    }

    /// The events of the run but the starts, the first [`EVENTS_KEPT`]; and how many more
    /// there were.
    pub fn events(&self) -> (&[SupervisorEvent], u64) {
        (&self.events, self.events_not_kept)
    }

    /// Every restart done: process, new pid, and the time from the death to its first output.
    pub fn restarts(&self) -> &[(String, u32, Duration)] {
        &self.restarts
    }

    /// Whether `name`'s active instance runs: it reported Running (so it has resumed its
    /// state, if it had one to resume) and no restart or swap is half done.
    pub fn is_running(&self, name: &str) -> bool {
        self.member_index(name).is_some_and(|i| {
            let m = &self.members[i];
            m.restarting.is_none()
                && m.active
                    .as_ref()
                    .and_then(Instance::health)
                    .is_some_and(|h| h.state.runs())
        })
    }

    /// Whether `name` has an active instance other than `not_pid` that reports Running (a
    /// restarted instance does so once it has resumed its state; its first output needs a
    /// cycle, which a paused lockstep run cannot give it).
    pub fn is_up(&self, name: &str, not_pid: Option<u32>) -> bool {
        self.member_index(name).is_some_and(|i| {
            self.members[i].active.as_ref().is_some_and(|a| {
                Some(a.pid) != not_pid && a.health().is_some_and(|h| h.state.runs())
            })
        })
    }

    /// Stops `name` with SIGSTOP: it stays, holding its ports, and answers nothing, as a hung
    /// process would. In real time the supervisor then finds it hung; in lockstep the
    /// simulator names the stage that stopped answering.
    pub fn freeze(&mut self, name: &str) -> bool {
        let Some((_, pid)) = self.active_pid(name) else {
            return false;
        };
        tracing::warn!(
            process = name,
            pid,
            "stopping it with SIGSTOP, as a hang would"
        );
        signal(pid, libc::SIGSTOP);
        true
    }

    /// The active instance's pid of `name`, if it runs.
    pub(crate) fn active_pid_of(&self, name: &str) -> Option<u32> {
        self.active_pid(name).map(|(_, pid)| pid)
    }

    /// The member index and the active instance's pid of `name`, if it runs.
    fn active_pid(&self, name: &str) -> Option<(usize, u32)> {
        let index = self.member_index(name)?;
        Some((index, self.members[index].active.as_ref()?.pid))
    }

    /// Lets a frozen `name` go on (SIGCONT).
    pub fn thaw(&mut self, name: &str) -> bool {
        let Some((_, pid)) = self.active_pid(name) else {
            return false;
        };
        tracing::info!(process = name, pid, "letting it go on with SIGCONT");
        signal(pid, libc::SIGCONT);
        true
    }

    /// The cycle `name`'s newest handover state follows (it is kept from now on).
    pub fn kept_state_cycle(&mut self, name: &str) -> anyhow::Result<Option<u64>> {
        Ok(self.keeper.capture(name)?)
    }

    /// Kills `name` with SIGKILL, as a crash would; the supervisor then restarts it per its
    /// policy. `record`: report it under `kills` (lockstep: at `at_s`, after `cycle_ns`).
    pub fn kill(&mut self, name: &str, at_s: Option<f64>, cycle_ns: Option<u64>) -> bool {
        let Some((index, pid)) = self.active_pid(name) else {
            return false;
        };
        self.records.push(ActionRecord {
            is_swap: false,
            process: name.into(),
            at_s,
            cycle_stamp_ns: cycle_ns,
            old_pid: pid,
            new_pid: None,
            outcome: "pending".into(),
            duration_ms: None,
            old_ending: None,
        });
        self.members[index].planned_kill = Some(self.records.len() - 1);
        tracing::warn!(
            process = name,
            pid,
            "killing it with SIGKILL, as a crash would"
        );
        signal(pid, libc::SIGKILL);
        true
    }

    /// One round: health, handover messages, exits, hangs, restarts, swaps, requests, status.
    /// Returns the processes that ended and stay ended.
    pub fn poll(&mut self) -> anyhow::Result<Vec<Ended>> {
        self.keeper.capture_all()?;
        self.receive_health()?;
        self.poll_swaps()?;
        let ended = self.reap()?;
        if !self.lockstep {
            self.watch_hangs();
        }
        self.watch_first_outputs();
        self.serve_requests()?;
        self.serve_faults()?;
        if self.members.iter().any(|m| m.restarting.is_some()) {
            self.keeper.deliver()?;
        }
        self.publish_status()?;
        Ok(ended)
    }

    fn receive_health(&mut self) -> anyhow::Result<()> {
        let members = &mut self.members;
        let mut changed = false;
        self.health_in.receive_each(|h| {
            let name = text(&h.name);
            let Some(m) = members.iter_mut().find(|m| m.spec.name == name) else {
                return;
            };
            let now = Instant::now();
            let id = h.header.instance_id;
            if let Some(i) = m.active.as_mut().filter(|i| i.instance_id == id) {
                changed |= i.health().is_none_or(|old| old.state != h.state);
                i.last_health = Some((now, *h));
            } else if let Some(s) = m.swap.as_mut().filter(|s| s.instance.instance_id == id) {
                s.instance.last_health = Some((now, *h));
            }
        })?;
        for m in &mut self.members {
            let running = m
                .active
                .as_ref()
                .and_then(Instance::health)
                .is_some_and(|h| h.state.runs());
            if running && m.run_state == ProcessRunState::Starting {
                m.run_state = ProcessRunState::Running;
                changed = true;
            }
        }
        self.status_changed |= changed;
        Ok(())
    }

    /// Exits of active instances: a swap's planned end, a stop, or a death to answer.
    fn reap(&mut self) -> anyhow::Result<Vec<Ended>> {
        let mut ended = Vec::new();
        for index in 0..self.members.len() {
            let Some(ending) = self.members[index].active.as_mut().and_then(Instance::reap) else {
                continue;
            };
            if self.stopping {
                continue;
            }
            if let Some(e) = self.answer_death(index, ending, "exited")? {
                ended.push(e);
            }
        }
        Ok(ended)
    }

    /// A death: keep its state, stop a swap in progress, restart per policy or give up.
    pub(crate) fn answer_death(
        &mut self,
        index: usize,
        ending: Ending,
        how: &str,
    ) -> anyhow::Result<Option<Ended>> {
        let died_at = Instant::now();
        let name = self.members[index].spec.name.clone();
        let dead = self.members[index].active.take().expect("reaped");
        let kept = self.keeper.capture(&name)?;
        let detail = format!(
            "{how} ({}); its state kept after cycle {kept:?}",
            ending.describe()
        );
        tracing::warn!(process = %name, pid = dead.pid, instance = dead.instance_id, %detail, "process ended");
        let event = self.event_about(SupervisorEventKind::Exited, Some(index), &detail);
        self.publish_event(SupervisorEvent {
            pid: dead.pid,
            instance_id: dead.instance_id,
            exit_code: ending.code.unwrap_or(-1),
            signal: ending.signal.unwrap_or(0),
            ..event
        });
        if self.members[index].swap.is_some() {
            self.refuse_swap(index, "the running instance died during the handover");
        }
        let planned = self.members[index].planned_kill.take();
        let member = &mut self.members[index];
        let restart = match member.config.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !ending.success() || planned.is_some(),
            RestartPolicy::Always => true,
        };
        if !restart {
            member.run_state = ProcessRunState::Down;
            self.status_changed = true;
            if let Some(r) = planned {
                self.records[r].outcome =
                    format!("not restarted: restart = {:?}", member.config.restart);
            }
            return Ok(Some(self.ended(index, &dead, ending, false)));
        }
        let limit = member.config.restart_limit.expect("validated");
        let window = Duration::from_secs_f64(limit.within_s);
        member
            .recent_restarts
            .retain(|t| died_at.duration_since(*t) < window);
        if member.recent_restarts.len() >= limit.count as usize {
            member.run_state = ProcessRunState::Down;
            self.status_changed = true;
            let detail = format!(
                "died {} times within {} s: the restart limit; it stays down",
                limit.count + 1,
                limit.within_s
            );
            tracing::error!(process = %name, %detail, "giving up");
            let event = self.event_about(SupervisorEventKind::GaveUp, Some(index), &detail);
            self.publish_event(SupervisorEvent {
                pid: dead.pid,
                instance_id: dead.instance_id,
                ..event
            });
            if let Some(r) = planned {
                self.records[r].outcome = detail;
            }
            return Ok(Some(self.ended(index, &dead, ending, true)));
        }
        // The dead node's ports (its publishers' memory included) go only now, after the
        // state was taken out of them: this one's and any other dead one's, whose death may
        // not be reaped yet (two SIGKILLs at once), since the cleanup takes every dead node.
        self.keeper.capture_all()?;
        self.bus.clean_up_dead_nodes();
        let resume = self.keeper.keeps(&name) && self.keeper.offer(&name)?;
        let instance_id = self.new_instance_id();
        let member = &mut self.members[index];
        member.recent_restarts.push_back(died_at);
        member.restarts += 1;
        let start = if resume { Start::Resume } else { Start::Fresh };
        match Instance::spawn(&member.spec, instance_id, start, false) {
            Ok(instance) => {
                tracing::info!(
                    process = %name,
                    pid = instance.pid,
                    instance = instance_id,
                    resume,
                    "restarted"
                );
                if let Some(r) = planned {
                    self.records[r].new_pid = Some(instance.pid);
                }
                member.last_pid = Some(instance.pid);
                member.active = Some(instance);
                member.started_instances += 1;
                member.run_state = ProcessRunState::Restarting;
                member.restarting = Some(Restarting {
                    died_at,
                    record: planned,
                });
                self.status_changed = true;
                Ok(None)
            }
            Err(e) => {
                member.run_state = ProcessRunState::Down;
                tracing::error!(process = %name, error = %e, "cannot restart");
                if let Some(r) = planned {
                    self.records[r].outcome = format!("cannot restart: {e}");
                }
                Ok(Some(self.ended(index, &dead, ending, true)))
            }
        }
    }

    fn ended(&self, index: usize, dead: &Instance, ending: Ending, gave_up: bool) -> Ended {
        Ended {
            name: self.members[index].spec.name.clone(),
            ending,
            last_error: last_error_line(&dead.log),
            log: dead.log.clone(),
            gave_up,
        }
    }

    /// A restarted instance's first output (its first cycle's health) ends the restart.
    fn watch_first_outputs(&mut self) {
        for index in 0..self.members.len() {
            let member = &self.members[index];
            let (Some(restarting), Some(instance)) = (&member.restarting, &member.active) else {
                continue;
            };
            let Some((seen, health)) = &instance.last_health else {
                continue;
            };
            if health.cycles == 0 {
                continue;
            }
            let latency = seen.duration_since(restarting.died_at);
            let (pid, id, record) = (instance.pid, instance.instance_id, restarting.record);
            let detail = format!(
                "first output {:.1} ms after the death (resumed after cycle {} ns)",
                latency.as_secs_f64() * 1e3,
                health.resumed_after_cycle_ns
            );
            tracing::info!(process = %member.spec.name, pid, instance = id, %detail, "restart done");
            self.restarts.push((member.spec.name.clone(), pid, latency));
            self.members[index].restarting = None;
            self.members[index].run_state = ProcessRunState::Running;
            self.status_changed = true;
            if let Some(r) = record {
                self.records[r].outcome = "done".into();
                self.records[r].duration_ms = Some(latency.as_secs_f64() * 1e3);
            }
            let event = self.event_about(SupervisorEventKind::Restarted, Some(index), &detail);
            self.publish_event(SupervisorEvent {
                pid,
                instance_id: id,
                latency_us: latency.as_micros() as u64,
                ..event
            });
        }
    }

    /// Stops every process: SIGTERM (`last` only once the others have exited), up to `grace`
    /// in all, then SIGKILL. Returns each active instance's ending (None: it had to be killed).
    pub fn stop_all(
        &mut self,
        grace: Duration,
        last: Option<&str>,
    ) -> Vec<(String, Option<Ending>)> {
        self.stopping = true;
        let start = Instant::now();
        for stop_last in [false, true] {
            let group = |m: &Member| (Some(m.spec.name.as_str()) == last) == stop_last;
            for m in self.members.iter_mut().filter(|m| group(m)) {
                for i in instances(m) {
                    if i.reap().is_none() {
                        // A stopped (frozen) process handles SIGTERM only once it runs.
                        signal(i.pid, libc::SIGCONT);
                        signal(i.pid, libc::SIGTERM);
                    }
                }
            }
            while start.elapsed() < grace {
                let mut done = true;
                for m in self.members.iter_mut().filter(|m| group(m)) {
                    for i in instances(m) {
                        done &= i.reap().is_some();
                    }
                }
                if done {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        let mut endings = Vec::new();
        for m in &mut self.members {
            let name = m.spec.name.clone();
            for i in instances(m) {
                if i.reap().is_none() {
                    tracing::warn!(process = %name, pid = i.pid, "did not stop on SIGTERM: killing it");
                    let _ = i.child.kill();
                    let _ = i.child.wait();
                    i.ended = Some(Ending {
                        code: None,
                        signal: Some(libc::SIGKILL),
                    });
                    endings.push((name.clone(), None));
                } else {
                    endings.push((name.clone(), i.ended));
                }
            }
            m.run_state = ProcessRunState::Stopped;
        }
        let removed = voliro_runtime::doorbell::remove_namespace_bells(self.bus.namespace());
        tracing::debug!(removed, "doorbells of the stopped run removed");
        endings
    }

    /// An event about member `index` (None: no member, e.g. a request for an unknown one).
    pub(crate) fn event_about(
        &self,
        kind: SupervisorEventKind,
        index: Option<usize>,
        detail: &str,
    ) -> SupervisorEvent {
        SupervisorEvent {
            kind,
            process: index.map_or([0; 32], |i| fixed(&self.members[i].spec.name)),
            detail: fixed(detail),
            ..Default::default()
        }
    }

    pub(crate) fn publish_event(&mut self, event: SupervisorEvent) {
        let now = self.started.elapsed().as_nanos() as u64;
        if event.kind != SupervisorEventKind::Started {
            if self.events.len() < EVENTS_KEPT {
                self.events.push(event);
            } else {
                self.events_not_kept += 1;
            }
        }
        if let Err(e) = self.events_out.publish(event, now, 0) {
            tracing::warn!(error = %e, "cannot publish a supervisor event");
        }
        self.status_changed = true;
    }

    fn publish_status(&mut self) -> anyhow::Result<()> {
        if !self.status_changed && self.last_status.elapsed() < Duration::from_millis(500) {
            return Ok(());
        }
        self.status_changed = false;
        self.last_status = Instant::now();
        let mut status = ifc::StackStatus {
            supervisor_pid: std::process::id(),
            ..Default::default()
        };
        for (slot, m) in status.processes.iter_mut().zip(&self.members) {
            let active = m.active.as_ref();
            let health = active.and_then(Instance::health);
            *slot = ifc::ProcessStatus {
                name: fixed(&m.spec.name),
                pid: active.map_or(0, |i| i.pid),
                active_instance_id: active.map_or(0, |i| i.instance_id),
                restarts: m.restarts,
                state: if m.swap.is_some() && m.run_state == ProcessRunState::Running {
                    ProcessRunState::Swapping
                } else {
                    m.run_state
                },
                health: health.map_or(HealthState::Starting, |h| h.state),
                cycles: health.map_or(0, |h| h.cycles),
                ..Default::default()
            };
        }
        status.count = self.members.len().min(ifc::MAX_STACK_PROCESSES) as u32;
        let now = self.started.elapsed().as_nanos() as u64;
        self.status_out.publish(status, now, 0)?;
        Ok(())
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        let running = self
            .members
            .iter_mut()
            .any(|m| instances(m).any(|i| i.reap().is_none()));
        if running {
            self.stop_all(Duration::from_secs(3), None);
        }
    }
}
