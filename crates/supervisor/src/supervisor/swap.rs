//! Hot-swap, the supervisor's side: start the replacement beside the running instance, follow
//! the handover (`voliro_runtime::handover` does the protocol between the two), and report the
//! outcome. A swap is refused, and the running instance keeps control, when the replacement
//! cannot start, cannot take the state, dies, or computes a bad output in shadow.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use voliro_interfaces::INTERFACE_VERSION;

use voliro_interfaces::{
    HandoverKind, InstanceRole, ProcessRunState, SupervisorEvent, SupervisorEventKind,
    SupervisorRequestKind,
};
use voliro_runtime::text::text;

use super::Supervisor;
use crate::child::{check_binary, signal, Start};
use crate::member::{last_error_line, ActionRecord, Instance, Runs, Swap, SwapPhase, SwapTo};

impl Supervisor {
    /// Starts a swap of `name`. Returns the index of its record, or why it is refused (then
    /// nothing changed). `at_s`/`cycle_ns`: the lockstep instant, for the report.
    pub fn begin_swap(
        &mut self,
        name: &str,
        to: &SwapTo,
        request_id: u64,
        at_s: Option<f64>,
        cycle_ns: Option<u64>,
    ) -> Result<usize, String> {
        let index = self
            .member_index(name)
            .ok_or_else(|| format!("{name} is not a process of this stack"))?;
        let member = &self.members[index];
        if !member.config.hot_swap {
            return Err(format!(
                "{name} may not be hot-swapped (stack.toml: hot_swap)"
            ));
        }
        if member.swap.is_some() {
            return Err(format!("a swap of {name} is already in progress"));
        }
        let Some(active) = member.active.as_ref() else {
            return Err(format!("{name} is not running"));
        };
        let running = active
            .health()
            .is_some_and(|h| h.state.runs() && h.role == InstanceRole::Active);
        if !running || member.run_state != ProcessRunState::Running {
            return Err(format!(
                "{name} is not running steadily (it is {:?}; its health says {:?})",
                member.run_state,
                active.health().map(|h| (h.state, h.role))
            ));
        }
        let mut spec = member.spec.clone();
        if let Some(binary) = &to.binary {
            check_binary(binary)?;
            spec.binary = binary.clone();
        }
        if let Some(dir) = &to.config_dir {
            if !dir.is_dir() {
                return Err(format!(
                    "config directory {}: not a directory",
                    dir.display()
                ));
            }
            spec.config_dir = dir.clone();
        }
        let old_pid = active.pid;
        let instance_id = self.new_instance_id();
        let member = &mut self.members[index];
        let instance = Instance::spawn(&spec, instance_id, Start::Standby, false)
            .map_err(|e| format!("cannot start the replacement: {e}"))?;
        member.started_instances += 1;
        tracing::info!(
            process = name,
            old_pid,
            new_pid = instance.pid,
            instance = instance_id,
            binary = %spec.binary.display(),
            config_dir = %spec.config_dir.display(),
            "hot-swap: the replacement starts beside the running instance"
        );
        self.records.push(ActionRecord {
            is_swap: true,
            process: name.into(),
            at_s,
            cycle_stamp_ns: cycle_ns,
            old_pid,
            new_pid: Some(instance.pid),
            outcome: "pending".into(),
            duration_ms: None,
            old_ending: None,
        });
        let record = self.records.len() - 1;
        member.swap = Some(Swap {
            record,
            request_id,
            instance,
            phase: SwapPhase::Starting,
            requested_at: Instant::now(),
        });
        Ok(record)
    }

    /// Reports a swap refused before it started (lockstep schedule).
    pub fn record_refused_swap(&mut self, name: &str, at_s: f64, cycle_ns: u64, reason: &str) {
        let old_pid = self
            .member_index(name)
            .and_then(|i| self.members[i].active.as_ref())
            .map_or(0, |a| a.pid);
        tracing::warn!(process = name, reason, "hot-swap refused");
        self.records.push(ActionRecord {
            is_swap: true,
            process: name.into(),
            at_s: Some(at_s),
            cycle_stamp_ns: Some(cycle_ns),
            old_pid,
            new_pid: None,
            outcome: reason.into(),
            duration_ms: None,
            old_ending: None,
        });
    }

    /// The swap of `name`, in lockstep: `None` while its replacement is still starting,
    /// `Some(Ok)` once it stands by (the flight may go on), `Some(Err)` if it was refused.
    pub fn swap_standing_by(&self, record: usize) -> Option<Result<(), String>> {
        let r = &self.records[record];
        if r.outcome != "pending" {
            return Some(if r.outcome == "done" {
                Ok(())
            } else {
                Err(r.outcome.clone())
            });
        }
        let standing_by = self.members.iter().any(|m| {
            m.swap
                .as_ref()
                .is_some_and(|s| s.record == record && s.phase == SwapPhase::Shadow)
        });
        standing_by.then_some(Ok(()))
    }

    /// The outcome of a swap so far: `pending`, `done`, or why it was refused.
    pub fn swap_outcome(&self, record: usize) -> &str {
        &self.records[record].outcome
    }

    /// Follows every swap in progress: handover messages, the replacement's life, the time.
    pub(crate) fn poll_swaps(&mut self) -> anyhow::Result<()> {
        let mut messages = Vec::new();
        self.handover_in.receive_each(|m| messages.push(*m))?;
        for m in &messages {
            let process = text(&m.process);
            // A replacement that speaks under another process's name is not the one started.
            let impostor = self.members.iter().position(|member| {
                member.spec.name != process
                    && member
                        .swap
                        .as_ref()
                        .is_some_and(|s| s.instance.instance_id == m.header.instance_id)
            });
            if let Some(index) = impostor {
                let reason = format!(
                    "the replacement names itself {process:?}, not {:?}",
                    self.members[index].spec.name
                );
                self.refuse_swap(index, &reason);
                continue;
            }
            let Some(index) = self.member_index(&process) else {
                continue;
            };
            let Some(swap) = self.members[index].swap.as_mut() else {
                continue;
            };
            let from_new = m.header.instance_id == swap.instance.instance_id;
            match m.kind {
                HandoverKind::Standby if from_new => swap.phase = SwapPhase::Shadow,
                HandoverKind::Abort if from_new => {
                    let reason = format!("the replacement gave up: {}", text(&m.reason));
                    self.refuse_swap(index, &reason);
                }
                HandoverKind::TookOver if from_new => self.complete_swap(index),
                HandoverKind::Reclaimed if !from_new => {
                    let reason = format!(
                        "the running instance took control back: {}",
                        text(&m.reason)
                    );
                    self.refuse_swap(index, &reason);
                }
                _ => {}
            }
        }
        let ready = Duration::from_secs_f64(self.swap_limits.ready_timeout_s);
        let takeover = Duration::from_secs_f64(self.swap_limits.takeover_timeout_s);
        for index in 0..self.members.len() {
            let Some(swap) = self.members[index].swap.as_mut() else {
                continue;
            };
            if let Some(ending) = swap.instance.reap() {
                let quote =
                    last_error_line(&swap.instance.log).map_or(String::new(), |l| format!(": {l}"));
                let reason = format!(
                    "the replacement exited before taking over ({}){quote}",
                    ending.describe()
                );
                self.refuse_swap(index, &reason);
            } else if swap.phase == SwapPhase::Starting && swap.requested_at.elapsed() > ready {
                let reason = format!(
                    "the replacement did not stand by within {} s (no handover message from instance {}: it hangs, or speaks another interface version than v{INTERFACE_VERSION})",
                    ready.as_secs_f64(),
                    swap.instance.instance_id
                );
                self.refuse_swap(index, &reason);
            } else if swap.requested_at.elapsed() > takeover {
                let reason = format!(
                    "the replacement did not take over within {} s",
                    takeover.as_secs_f64()
                );
                self.refuse_swap(index, &reason);
            }
        }
        // Old instances that handed over exit by themselves; reap them, and say how they went.
        for m in &mut self.members {
            if let Some(old) = m.retiring.as_mut() {
                if let Some(ending) = old.reap() {
                    if let Some(r) = m.retiring_record.take() {
                        self.records[r].old_ending = Some(ending.describe());
                    }
                    m.retiring = None;
                }
            }
        }
        Ok(())
    }

    /// The replacement took over: it is the process now; the old instance exits by itself.
    fn complete_swap(&mut self, index: usize) {
        let member = &mut self.members[index];
        let swap = member.swap.take().expect("a swap in progress");
        let old = member.active.replace(swap.instance);
        let new = member.active.as_ref().expect("just set");
        let (new_pid, new_id) = (new.pid, new.instance_id);
        let old_pid = old.as_ref().map_or(0, |o| o.pid);
        member.retiring = old;
        member.retiring_record = Some(swap.record);
        member.last_pid = Some(new_pid);
        let took = swap.requested_at.elapsed();
        let record = &mut self.records[swap.record];
        record.outcome = "done".into();
        record.new_pid = Some(new_pid);
        record.duration_ms = Some(took.as_secs_f64() * 1e3);
        let detail = format!(
            "swapped: instance {new_id} (pid {new_pid}) answers from the next cycle, {:.1} ms after the request",
            took.as_secs_f64() * 1e3
        );
        tracing::info!(process = %member.spec.name, old_pid, new_pid, %detail, "hot-swap done");
        let event = self.event_about(SupervisorEventKind::SwapDone, Some(index), &detail);
        self.publish_event(SupervisorEvent {
            request_id: swap.request_id,
            pid: new_pid,
            instance_id: new_id,
            previous_pid: old_pid,
            latency_us: took.as_micros() as u64,
            ..event
        });
    }

    /// Ends a swap without it: the replacement stops, the running instance keeps control.
    pub(crate) fn refuse_swap(&mut self, index: usize, reason: &str) {
        let Some(mut swap) = self.members[index].swap.take() else {
            return;
        };
        if swap.instance.reap().is_none() {
            signal(swap.instance.pid, libc::SIGKILL);
            let _ = swap.instance.child.wait();
        }
        let old_pid = self.members[index].active.as_ref().map_or(0, |a| a.pid);
        tracing::warn!(
            process = %self.members[index].spec.name,
            replacement_pid = swap.instance.pid,
            reason,
            "hot-swap refused; the running instance keeps control"
        );
        self.records[swap.record].outcome = reason.to_string();
        let event = self.event_about(SupervisorEventKind::SwapRefused, Some(index), reason);
        self.publish_event(SupervisorEvent {
            request_id: swap.request_id,
            pid: swap.instance.pid,
            previous_pid: old_pid,
            ..event
        });
    }

    /// `voliro swap` asks on `system/supervisor/request`.
    pub(crate) fn serve_requests(&mut self) -> anyhow::Result<()> {
        let mut requests = Vec::new();
        self.requests_in.receive_each(|r| requests.push(*r))?;
        for request in requests {
            match request.kind {
                SupervisorRequestKind::Swap => {
                    let process = text(&request.process);
                    let path = |field: &[u8]| {
                        let t = text(field);
                        (!t.is_empty()).then(|| PathBuf::from(t))
                    };
                    let to = SwapTo {
                        binary: path(&request.binary),
                        config_dir: path(&request.config_dir),
                    };
                    tracing::info!(process = %process, request = request.request_id, "swap requested");
                    if let Err(reason) =
                        self.begin_swap(&process, &to, request.request_id, None, None)
                    {
                        tracing::warn!(process = %process, %reason, "swap refused");
                        let index = self.member_index(&process);
                        let event =
                            self.event_about(SupervisorEventKind::SwapRefused, index, &reason);
                        self.publish_event(SupervisorEvent {
                            request_id: request.request_id,
                            ..event
                        });
                    }
                }
            }
        }
        Ok(())
    }
}
