//! The requesting side of a live fault, for every tool and service that asks for one
//! (`voliro fault`, the gcs-bridge's MAV_CMD_INJECT_FAILURE): it builds the request, sends it on
//! `system/fault/request`, and matches the applier's answers on `system/fault/status`. A fault
//! is in effect only once the process that applies it says so ([`FaultAnswer::Applied`]);
//! silence is no answer ([`FaultAnswer::Silent`]), never a success.
//!
//! The client never blocks unless asked to ([`FaultClient::wait_for`]): a paced loop sends, then
//! polls once a cycle ([`FaultClient::poll`]).

use std::time::Duration;

use voliro_interfaces::{
    FaultAction, FaultParam, FaultRequest, FaultState, FaultStatus, FAULT_REQUEST, FAULT_STATUS,
};

use super::catalog::Kind;
use crate::bus::{Bus, BusError};
use crate::clock::monotonic_ns;
use crate::ports::{Publisher, Subscriber};
use crate::text::{fits, fixed};

/// How long the applier may take to answer: a simulator or a process applies a fault at its
/// next cycle (milliseconds); this covers a loaded machine, not a slow protocol.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// A fault id nobody else picks.
pub fn new_fault_id() -> u64 {
    crate::clock::unique_request_id()
}

/// The request to start fault `fault_id`: `kind` of `target` for `duration_ns` (0: until
/// ended), with `params` already checked against the kind (`spec::check_params`).
pub fn start_request(
    fault_id: u64,
    target: &str,
    kind: &'static Kind,
    duration_ns: u64,
    params: &[(&'static str, f64)],
) -> Result<FaultRequest, String> {
    if !fits::<48>(target) {
        return Err(format!("target {target:?}: longer than a request carries"));
    }
    if params.len() > voliro_interfaces::FAULT_PARAMS {
        return Err(format!(
            "`{}` has {} parameters; a request carries {}",
            kind.name,
            params.len(),
            voliro_interfaces::FAULT_PARAMS
        ));
    }
    let mut request = FaultRequest {
        fault_id,
        action: FaultAction::Start,
        target: fixed(target),
        kind: fixed(kind.name),
        duration_ns,
        param_count: params.len() as u32,
        ..Default::default()
    };
    for (slot, (key, value)) in request.params.iter_mut().zip(params) {
        *slot = FaultParam {
            key: fixed(key),
            value: *value,
        };
    }
    Ok(request)
}

/// The request to end fault `fault_id` (of `target`, so that its applier takes it).
pub fn end_request(fault_id: u64, target: &str, kind: &str) -> Result<FaultRequest, String> {
    if !fits::<48>(target) {
        return Err(format!("target {target:?}: longer than a request carries"));
    }
    Ok(FaultRequest {
        fault_id,
        action: FaultAction::End,
        target: fixed(target),
        kind: fixed(kind),
        ..Default::default()
    })
}

/// The final answer to one request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultAnswer {
    /// A start: in effect from `status.start_cycle_ns`, applied by `status.applied_by_pid`.
    Applied(FaultStatus),
    /// An end: over at `status.end_cycle_ns`.
    Ended(FaultStatus),
    /// The applier cannot (`status.reason`); nothing changed.
    Refused(FaultStatus),
    /// Nobody answered fault `fault_id` within [`ANSWER_TIMEOUT`]: not known to be in effect.
    Silent { fault_id: u64 },
}

impl FaultAnswer {
    pub fn fault_id(&self) -> u64 {
        match self {
            Self::Applied(s) | Self::Ended(s) | Self::Refused(s) => s.fault_id,
            Self::Silent { fault_id } => *fault_id,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    fault_id: u64,
    wanted: FaultState,
    deadline_ns: u64,
}

/// Sends fault requests and collects their final answers.
pub struct FaultClient {
    requests: Publisher<FaultRequest>,
    answers: Subscriber<FaultStatus>,
    pending: Vec<Pending>,
    timeout_ns: u64,
}

impl FaultClient {
    /// Opens the ports; the answers' subscriber exists before any request is sent, so no
    /// answer can be missed.
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            answers: bus.waking_subscriber(FAULT_STATUS, 256)?,
            requests: bus.status_publisher(FAULT_REQUEST)?,
            pending: Vec::new(),
            timeout_ns: ANSWER_TIMEOUT.as_nanos() as u64,
        })
    }

    /// Sends `request`; its answer comes from [`Self::poll`] or [`Self::wait_for`].
    pub fn send(&mut self, request: FaultRequest) -> Result<(), BusError> {
        let now_ns = monotonic_ns();
        self.pending.push(Pending {
            fault_id: request.fault_id,
            wanted: match request.action {
                FaultAction::Start => FaultState::Applied,
                FaultAction::End => FaultState::Ended,
            },
            deadline_ns: now_ns + self.timeout_ns,
        });
        self.requests.publish(request, now_ns, 0)
    }

    /// Requests still waiting for their answer.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The final answers that arrived (or timed out) since the last poll; never blocks.
    pub fn poll(&mut self) -> Result<Vec<FaultAnswer>, BusError> {
        let mut answers = Vec::new();
        let pending = &mut self.pending;
        self.answers.receive_each(|s| {
            let Some(i) = pending.iter().position(|p| p.fault_id == s.fault_id) else {
                return;
            };
            let answer = match s.state {
                FaultState::Refused => FaultAnswer::Refused(*s),
                state if state != pending[i].wanted => return,
                FaultState::Applied => FaultAnswer::Applied(*s),
                FaultState::Ended => FaultAnswer::Ended(*s),
            };
            pending.remove(i);
            answers.push(answer);
        })?;
        let now_ns = monotonic_ns();
        self.pending.retain(|p| {
            if now_ns < p.deadline_ns {
                return true;
            }
            answers.push(FaultAnswer::Silent {
                fault_id: p.fault_id,
            });
            false
        });
        Ok(answers)
    }

    /// Blocks until fault `fault_id`'s final answer (sent with [`Self::send`]), or shutdown
    /// (then it is [`FaultAnswer::Silent`]).
    pub fn wait_for(&mut self, fault_id: u64) -> Result<FaultAnswer, BusError> {
        loop {
            if let Some(answer) = self.poll()?.into_iter().find(|a| a.fault_id() == fault_id) {
                return Ok(answer);
            }
            if !self.pending.iter().any(|p| p.fault_id == fault_id)
                || crate::task::shutdown_requested()
            {
                self.pending.retain(|p| p.fault_id != fault_id);
                return Ok(FaultAnswer::Silent { fault_id });
            }
            self.answers.wait(Duration::from_millis(50))?;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::catalog;
    use crate::text::text;

    #[test]
    fn requests_carry_the_checked_fault_and_refuse_what_does_not_fit() {
        let (weak, _) = catalog::vehicle_kind("rotor-3", "weak").unwrap();
        let r = start_request(7, "rotor-3", weak, 1_500_000_000, &[("thrust_scale", 0.5)]).unwrap();
        assert_eq!(
            (r.fault_id, r.action, r.param_count),
            (7, FaultAction::Start, 1)
        );
        assert_eq!(
            (text(&r.target), text(&r.kind)),
            ("rotor-3".into(), "weak".into())
        );
        assert_eq!(
            (text(&r.params[0].key), r.params[0].value),
            ("thrust_scale".into(), 0.5)
        );
        assert_eq!(r.duration_ns, 1_500_000_000);
        let long = "x".repeat(49);
        assert!(start_request(1, &long, weak, 0, &[])
            .unwrap_err()
            .contains("longer"));
        let e = end_request(7, "rotor-3", "weak").unwrap();
        assert_eq!((e.fault_id, e.action), (7, FaultAction::End));
    }
}
