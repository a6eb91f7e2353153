//! A process's fault desk: it takes the live requests addressed to it (`voliro fault`), checks
//! that it can apply them (its ports, the kind's side), adds them to its fault table from the
//! next cycle, and reports on `system/fault/status` when each fault of its table (scheduled or
//! requested) takes effect and when it ends. Nothing else acknowledges a fault.

use std::rc::Rc;

use voliro_interfaces::{
    FaultAction, FaultRequest, FaultState, FaultStatus, FAULT_REQUEST, FAULT_STATUS,
};

use super::catalog;
use super::spec::{check_params, FaultSpec};
use super::FaultTable;
use crate::bus::{Bus, BusError, PortSide};
use crate::ports::{Publisher, Subscriber};
use crate::text::{fixed, text};

/// The kinds a publisher can apply to its own output: a broken build sends these.
const OUTPUT_KINDS: [&str; 3] = ["wrong", "garbage", "off"];

pub struct FaultDesk {
    process: String,
    table: Rc<FaultTable>,
    ports: Rc<std::cell::RefCell<Vec<(String, PortSide)>>>,
    requests: Subscriber<FaultRequest>,
    status: Publisher<FaultStatus>,
    /// Per fault id: whether its start and its end have been reported.
    reported: Vec<(u64, bool, bool)>,
}

impl FaultDesk {
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            process: bus.process_name().to_string(),
            table: bus.fault_table(),
            ports: bus.port_registry(),
            requests: bus.subscriber(FAULT_REQUEST, 16)?,
            status: bus.status_publisher(FAULT_STATUS)?,
            reported: Vec::new(),
        })
    }

    /// Before the cycle `cycle_ns`: new requests, then the reports due.
    pub fn tick(&mut self, cycle_ns: u64) {
        let mut requests = Vec::new();
        if let Err(e) = self.requests.receive_each(|r| requests.push(*r)) {
            tracing::warn!(error = %e, "cannot read fault requests");
        }
        for request in requests {
            self.serve(&request, cycle_ns);
        }
        let mut due = Vec::new();
        self.table.each(|f| {
            let entry = self.reported.iter().find(|(id, _, _)| *id == f.id);
            let (started, ended) = entry.map_or((false, false), |(_, s, e)| (*s, *e));
            if !started && f.active_at(cycle_ns) {
                due.push((f.clone(), FaultState::Applied));
            } else if started && !ended && cycle_ns >= f.until_ns {
                due.push((f.clone(), FaultState::Ended));
            }
        });
        for (f, state) in due {
            match self.reported.iter_mut().find(|(id, _, _)| *id == f.id) {
                Some(entry) if state == FaultState::Ended => entry.2 = true,
                Some(entry) => entry.1 = true,
                None => self.reported.push((f.id, true, false)),
            }
            let target = if f.topic.is_empty() {
                self.process.clone()
            } else {
                format!("{}:{}", self.process, f.topic)
            };
            tracing::warn!(
                fault = f.id,
                target = %target,
                kind = f.kind.name,
                cycle_ns,
                ?state,
                "injected fault"
            );
            self.send(FaultStatus {
                fault_id: f.id,
                state,
                target: fixed(&target),
                kind: fixed(f.kind.name),
                start_cycle_ns: if state == FaultState::Applied {
                    cycle_ns
                } else {
                    f.from_ns
                },
                end_cycle_ns: if state == FaultState::Ended {
                    cycle_ns
                } else {
                    0
                },
                ..Default::default()
            });
        }
    }

    fn serve(&mut self, request: &FaultRequest, cycle_ns: u64) {
        let target = text(&request.target);
        let (process, topic) = match target.split_once(':') {
            Some((p, t)) => (p, t),
            None => (target.as_str(), ""),
        };
        let kind_name = text(&request.kind);
        // Not ours: another process's, or the supervisor's to apply (it owns the process).
        let supervisors = topic.is_empty() && matches!(kind_name.as_str(), "crash" | "hang");
        if process != self.process || supervisors {
            return;
        }
        if request.action == FaultAction::End {
            if !self.table.end(request.fault_id, cycle_ns + 1) {
                self.refuse(
                    request,
                    &target,
                    &kind_name,
                    "no such fault is in effect here",
                );
            }
            return;
        }
        match self.check(topic, &kind_name, request) {
            Ok(mut spec) => {
                spec.id = request.fault_id;
                spec.from_ns = cycle_ns + 1;
                spec.until_ns = match request.duration_ns {
                    0 => u64::MAX,
                    d => spec.from_ns.saturating_add(d),
                };
                self.table.add(spec);
            }
            Err(reason) => self.refuse(request, &target, &kind_name, &reason),
        }
    }

    fn check(
        &self,
        topic: &str,
        kind_name: &str,
        request: &FaultRequest,
    ) -> Result<FaultSpec, String> {
        let kind = if topic.is_empty() {
            catalog::loop_kind(kind_name).ok_or_else(|| {
                format!("this process's runtime applies no `{kind_name}` to its loop")
            })?
        } else {
            let side = self
                .ports
                .borrow()
                .iter()
                .find(|(t, _)| t == topic)
                .map(|(_, side)| *side);
            let side = side.ok_or_else(|| {
                let ports: Vec<String> =
                    self.ports.borrow().iter().map(|(t, _)| t.clone()).collect();
                format!(
                    "{} has no port on `{topic}` (its ports: {})",
                    self.process,
                    ports.join(", ")
                )
            })?;
            let kind = catalog::message_kind(kind_name)
                .ok_or_else(|| format!("no kind `{kind_name}` of a message"))?;
            if side == PortSide::Publisher && !OUTPUT_KINDS.contains(&kind_name) {
                return Err(format!(
                    "{} publishes `{topic}`: `{kind_name}` acts on an input; apply it at a process that receives it",
                    self.process
                ));
            }
            kind
        };
        let given: Vec<(String, f64)> = request.params
            [..(request.param_count as usize).min(request.params.len())]
            .iter()
            .map(|p| (text(&p.key), p.value))
            .collect();
        let params = check_params(kind, &given)?;
        Ok(FaultSpec {
            id: 0,
            kind,
            topic: topic.to_string(),
            from_ns: 0,
            until_ns: u64::MAX,
            params,
        })
    }

    fn refuse(&mut self, request: &FaultRequest, target: &str, kind: &str, reason: &str) {
        tracing::warn!(
            fault = request.fault_id,
            target,
            kind,
            reason,
            "fault request refused"
        );
        self.send(FaultStatus {
            fault_id: request.fault_id,
            state: FaultState::Refused,
            target: fixed(target),
            kind: fixed(kind),
            reason: fixed(reason),
            ..Default::default()
        });
    }

    fn send(&mut self, status: FaultStatus) {
        let status = FaultStatus {
            applied_by_pid: std::process::id(),
            ..status
        };
        let stamp = crate::clock::monotonic_ns();
        if let Err(e) = self.status.publish(status, stamp, 0) {
            tracing::warn!(error = %e, "cannot report a fault");
        }
    }
}
