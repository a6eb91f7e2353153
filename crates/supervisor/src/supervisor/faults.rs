//! The process faults the supervisor applies, because it owns the processes: `crash` (SIGKILL,
//! then a restart per the policy, as any crash) and `hang` (SIGSTOP for the fault's duration,
//! then SIGCONT; in real time the supervisor's own hang watch finds it first). It answers on
//! `system/fault/status` as every applier does.

use std::time::{Duration, Instant};

use voliro_interfaces::{FaultAction, FaultRequest, FaultState, FaultStatus};
use voliro_runtime::text::{fixed, text};

use super::Supervisor;
use crate::child::signal;
use crate::member::Hang;

impl Supervisor {
    /// Serves the fault requests the supervisor applies; ends hangs that are due.
    pub(crate) fn serve_faults(&mut self) -> anyhow::Result<()> {
        let mut requests = Vec::new();
        self.fault_requests.receive_each(|r| requests.push(*r))?;
        for request in requests {
            self.serve_fault(&request);
        }
        let now = Instant::now();
        let due: Vec<usize> = (0..self.hangs.len())
            .filter(|&i| self.hangs[i].until.is_some_and(|u| now >= u))
            .collect();
        for i in due.into_iter().rev() {
            let hang = self.hangs.remove(i);
            self.end_hang(hang);
        }
        Ok(())
    }

    fn serve_fault(&mut self, request: &FaultRequest) {
        let target = text(&request.target);
        let kind = text(&request.kind);
        // `<process>:<topic>` and `slow` are the process's own to apply.
        if target.contains(':') || !matches!(kind.as_str(), "crash" | "hang") {
            return;
        }
        if request.action == FaultAction::End {
            match self
                .hangs
                .iter()
                .position(|h| h.fault_id == request.fault_id)
            {
                Some(i) => {
                    let hang = self.hangs.remove(i);
                    self.end_hang(hang);
                }
                None => {
                    self.fault_status(request, FaultState::Refused, "no such fault is in effect")
                }
            }
            return;
        }
        let Some(pid) = self.active_pid_of(&target) else {
            let reason = format!("{target} is not running in this stack");
            self.fault_status(request, FaultState::Refused, &reason);
            return;
        };
        match kind.as_str() {
            "crash" => {
                tracing::warn!(process = %target, pid, fault = request.fault_id, "injected crash: SIGKILL");
                signal(pid, libc::SIGKILL);
                self.fault_status(request, FaultState::Applied, "");
            }
            _ => {
                tracing::warn!(process = %target, pid, fault = request.fault_id, "injected hang: SIGSTOP");
                signal(pid, libc::SIGSTOP);
                self.hangs.push(Hang {
                    fault_id: request.fault_id,
                    process: target.clone(),
                    pid,
                    until: (request.duration_ns > 0)
                        .then(|| Instant::now() + Duration::from_nanos(request.duration_ns)),
                });
                self.fault_status(request, FaultState::Applied, "");
            }
        }
    }

    fn end_hang(&mut self, hang: Hang) {
        // It may have been found hung and killed meanwhile: then only the report is left.
        if self.active_pid_of(&hang.process) == Some(hang.pid) {
            signal(hang.pid, libc::SIGCONT);
        }
        let status = FaultStatus {
            fault_id: hang.fault_id,
            state: FaultState::Ended,
            target: fixed(&hang.process),
            kind: fixed("hang"),
            ..Default::default()
        };
        self.send_fault_status(status);
    }

    fn fault_status(&mut self, request: &FaultRequest, state: FaultState, reason: &str) {
        let status = FaultStatus {
            fault_id: request.fault_id,
            state,
            target: request.target,
            kind: request.kind,
            reason: fixed(reason),
            ..Default::default()
        };
        self.send_fault_status(status);
    }

    fn send_fault_status(&mut self, status: FaultStatus) {
        let status = FaultStatus {
            applied_by_pid: std::process::id(),
            ..status
        };
        let stamp = voliro_runtime::clock::monotonic_ns();
        if let Err(e) = self.fault_status_out.publish(status, stamp, 0) {
            tracing::warn!(error = %e, "cannot report a fault");
        }
    }
}
