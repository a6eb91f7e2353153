//! The ground station's commands on their way to the commander and back: each is forwarded
//! once on `gcs/command`, answered with a COMMAND_ACK when the commander's status names it
//! (ACCEPTED or DENIED, with its reason as a STATUSTEXT), or FAILED when no answer came within
//! the command timeout. Commands the bridge answers itself ([`crate::requests`]) and those it
//! does not implement are answered here too, so that no command goes unanswered.

use std::collections::VecDeque;

use mavlink::dialects::common::{MavMessage, MavResult, MavSeverity};
use voliro_runtime::prelude::interfaces::{CommanderStatus, GcsCommand, GcsCommandResult};

use crate::inbound::{command_args, unsupported_reason, CommandRequest};
use crate::requests::Known;
use crate::retries::{Retries, Verdict as Retry};
use crate::telemetry;

struct Pending {
    command_id: u64,
    request: CommandRequest,
    deadline_ns: u64,
}

/// The commands forwarded and not yet answered, and those answered recently.
pub struct Commands {
    pending: VecDeque<Pending>,
    next_command_id: u64,
    timeout_ns: u64,
    retries: Retries,
    default_takeoff_m: f64,
}

/// At most this many commands wait for the commander at once: a ground station that floods
/// commands gets FAILED for the excess rather than costing unbounded memory.
const MOST_PENDING: usize = 16;

impl Commands {
    /// `timeout_ns`: the commander's time to answer; `default_takeoff_m`: the height of a
    /// take-off that names none.
    pub fn new(timeout_ns: u64, default_takeoff_m: f64) -> Self {
        Self {
            pending: VecDeque::new(),
            next_command_id: 1,
            timeout_ns,
            // A resend within the command timeout and a second after it is answered again,
            // not carried out again.
            retries: Retries::new(timeout_ns + 1_000_000_000),
            default_takeoff_m,
        }
    }

    /// One command that is not an injection: answered now (from what the bridge `known`s), or
    /// forwarded (`forward` publishes it to the commander).
    pub fn on_request<E>(
        &mut self,
        request: &CommandRequest,
        known: &Known,
        now_ns: u64,
        out: &mut Vec<MavMessage>,
        forward: impl FnOnce(GcsCommand) -> Result<(), E>,
    ) -> Result<(), E> {
        let Some(kind) = request.kind else {
            self.answer_here(request, known, now_ns, out);
            return Ok(());
        };
        match self.retries.judge(
            request,
            request.confirmation,
            self.pending.iter().map(|p| &p.request),
            now_ns,
        ) {
            Retry::New => {}
            Retry::Pending => {
                tracing::info!(command = ?request.command, confirmation = request.confirmation, "resent while pending: the first one's answer answers it");
                return Ok(());
            }
            Retry::Answered(result) => {
                tracing::info!(command = ?request.command, confirmation = request.confirmation, ?result, "resent after its answer: answered again, not carried out");
                out.push(ack(request, result));
                return Ok(());
            }
        }
        if self.pending.len() >= MOST_PENDING {
            tracing::warn!(command = ?request.command, pending = self.pending.len(), "too many commands waiting for the commander: answered FAILED");
            out.push(ack(request, MavResult::MAV_RESULT_FAILED));
            return Ok(());
        }
        let command_id = self.next_command_id;
        self.next_command_id += 1;
        let (altitude_m, force) = command_args(request, self.default_takeoff_m);
        forward(GcsCommand {
            command_id,
            kind,
            source_system_id: request.system_id.into(),
            altitude_m,
            force,
            ..Default::default()
        })?;
        tracing::info!(command_id, ?kind, command = ?request.command, "command forwarded to the commander");
        self.pending.push_back(Pending {
            command_id,
            request: *request,
            deadline_ns: now_ns + self.timeout_ns,
        });
        Ok(())
    }

    /// A command the commander does not take: a request the bridge serves, or UNSUPPORTED with
    /// its reason.
    fn answer_here(
        &mut self,
        request: &CommandRequest,
        known: &Known,
        now_ns: u64,
        out: &mut Vec<MavMessage>,
    ) {
        if let Some((result, messages, reason)) =
            crate::requests::answer(request, known, now_ns / 1000)
        {
            tracing::info!(command = ?request.command, ?result, "request answered by the bridge");
            out.push(ack(request, result));
            out.extend(messages);
            if let Some(reason) = reason {
                out.extend(telemetry::status_text(
                    MavSeverity::MAV_SEVERITY_INFO,
                    &reason,
                ));
            }
            return;
        }
        let reason = unsupported_reason(request);
        tracing::info!(command = ?request.command, %reason, "command answered UNSUPPORTED");
        out.push(ack(request, MavResult::MAV_RESULT_UNSUPPORTED));
        out.extend(telemetry::status_text(
            MavSeverity::MAV_SEVERITY_INFO,
            &reason,
        ));
    }

    /// The commander's newest status: answers the command it names, if it is one of this
    /// bridge instance's (`instance_id`).
    pub fn on_status(
        &mut self,
        status: &CommanderStatus,
        instance_id: u32,
        now_ns: u64,
        out: &mut Vec<MavMessage>,
    ) {
        if status.command_instance_id != instance_id {
            return;
        }
        let Some(i) = self
            .pending
            .iter()
            .position(|p| p.command_id == status.command_id)
        else {
            return;
        };
        let p = self.pending.remove(i).expect("found above");
        let (result, severity) = match status.command_result {
            GcsCommandResult::Accepted => (
                MavResult::MAV_RESULT_ACCEPTED,
                MavSeverity::MAV_SEVERITY_INFO,
            ),
            _ => (
                MavResult::MAV_RESULT_DENIED,
                MavSeverity::MAV_SEVERITY_WARNING,
            ),
        };
        // The reason goes with the answer: a refused arm names the failing check.
        let reason = voliro_runtime::text::text(&status.command_reason);
        if !reason.is_empty() {
            out.extend(telemetry::status_text(severity, &reason));
        }
        out.push(ack(&p.request, result));
        self.retries.answered(&p.request, result, now_ns);
    }

    /// Commands the commander has not answered in time get FAILED.
    pub fn expire(&mut self, now_ns: u64, out: &mut Vec<MavMessage>) {
        let retries = &mut self.retries;
        self.pending.retain(|p| {
            if now_ns < p.deadline_ns {
                return true;
            }
            tracing::warn!(
                command_id = p.command_id,
                "the commander did not answer a command"
            );
            out.push(ack(&p.request, MavResult::MAV_RESULT_FAILED));
            retries.answered(&p.request, MavResult::MAV_RESULT_FAILED, now_ns);
            false
        });
    }
}

/// The COMMAND_ACK of `request`.
pub fn ack(request: &CommandRequest, result: MavResult) -> MavMessage {
    telemetry::command_ack(
        request.command,
        result,
        request.system_id,
        request.component_id,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavCmd;
    use voliro_runtime::prelude::interfaces::GcsCommandKind;

    fn arm() -> CommandRequest {
        CommandRequest {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            kind: Some(GcsCommandKind::Arm),
            params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            system_id: 245,
            component_id: 190,
            confirmation: 0,
        }
    }

    fn acks(out: &[MavMessage]) -> Vec<MavResult> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.result),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_forwarded_command_is_answered_by_the_status_that_names_it_and_only_that() {
        let mut commands = Commands::new(1_000_000_000, 1.0);
        let mut out = Vec::new();
        let mut sent = Vec::new();
        commands
            .on_request(&arm(), &Known::default(), 0, &mut out, |c| {
                sent.push(c);
                Ok::<(), ()>(())
            })
            .unwrap();
        assert_eq!(sent.len(), 1);
        assert!(out.is_empty());
        let mut status = CommanderStatus {
            command_id: sent[0].command_id,
            command_result: GcsCommandResult::Denied,
            command_instance_id: 7,
            ..Default::default()
        };
        // Another bridge instance's answer is not ours.
        commands.on_status(&status, 8, 1, &mut out);
        assert!(out.is_empty());
        status.command_instance_id = 8;
        commands.on_status(&status, 8, 1, &mut out);
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_DENIED]);
        // Answered once: the same status again answers nothing.
        out.clear();
        commands.on_status(&status, 8, 2, &mut out);
        commands.expire(5_000_000_000, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn an_unanswered_command_fails_at_its_deadline_and_a_flood_is_bounded() {
        let mut commands = Commands::new(1_000_000_000, 1.0);
        let mut out = Vec::new();
        for _ in 0..MOST_PENDING + 3 {
            commands
                .on_request(&arm(), &Known::default(), 0, &mut out, |_| Ok::<(), ()>(()))
                .unwrap();
        }
        assert_eq!(acks(&out), vec![MavResult::MAV_RESULT_FAILED; 3]);
        out.clear();
        commands.expire(999_999_999, &mut out);
        assert!(out.is_empty());
        commands.expire(1_000_000_000, &mut out);
        assert_eq!(acks(&out), vec![MavResult::MAV_RESULT_FAILED; MOST_PENDING]);
    }

    #[test]
    fn a_command_without_a_kind_is_answered_unsupported_with_its_reason() {
        let mut commands = Commands::new(1_000_000_000, 1.0);
        let mut out = Vec::new();
        let request = CommandRequest {
            command: MavCmd::MAV_CMD_DO_FLIGHTTERMINATION,
            kind: None,
            ..arm()
        };
        commands
            .on_request(
                &request,
                &Known::default(),
                0,
                &mut out,
                |_| -> Result<(), ()> { panic!("not forwarded") },
            )
            .unwrap();
        assert_eq!(acks(&out), [MavResult::MAV_RESULT_UNSUPPORTED]);
        assert!(out.iter().any(|m| matches!(m, MavMessage::STATUSTEXT(_))));
    }
}
