//! The requesting side of an operator's command, for the command line (`voliro arm`, `takeoff`,
//! `hold`, `land`, `disarm`, `kill`): it sends a [`GcsCommand`] on `gcs/command`, the topic the
//! ground link's commands take too, so that both reach the commander's one path; and it waits
//! for the commander's answer to that command in `gcs/commander_status`. Silence is no answer,
//! never a success.

use std::time::{Duration, Instant};

use voliro_interfaces::{
    CommanderStatus, GcsCommand, GcsCommandKind, GcsCommandResult, COMMANDER_STATUS, GCS_COMMAND,
};

use crate::bus::{Bus, BusError};
use crate::clock::monotonic_ns;
use crate::ports::{Publisher, Subscriber};
use crate::text::text;

/// How long the commander may take to answer: it answers at its next cycle (1 ms); this covers
/// a loaded machine and a stack that is still starting.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// The commander's answer.
#[derive(Debug, Clone, PartialEq)]
pub enum OperatorAnswer {
    Accepted {
        reason: String,
    },
    Denied {
        reason: String,
    },
    /// No answer within the timeout: nothing is known to have happened.
    Silent,
}

/// Sends operator commands and waits for their answers.
pub struct OperatorClient {
    commands: Publisher<GcsCommand>,
    answers: Subscriber<CommanderStatus>,
    instance_id: u32,
}

impl OperatorClient {
    /// Opens the ports; the answers' subscriber exists before any command is sent, so no
    /// answer can be missed.
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            answers: bus.waking_subscriber(COMMANDER_STATUS, 64)?,
            commands: bus.status_publisher(GCS_COMMAND)?,
            instance_id: bus.instance_id(),
        })
    }

    /// Sends `kind` (with `altitude_m` for a take-off, `force` for a kill) and waits up to
    /// `timeout` for the commander's answer to it.
    pub fn command(
        &mut self,
        kind: GcsCommandKind,
        altitude_m: f64,
        force: bool,
        timeout: Duration,
    ) -> Result<OperatorAnswer, BusError> {
        let command_id = crate::clock::unique_request_id();
        let now_ns = monotonic_ns();
        // The commander may not be connected to a fresh publisher yet: wait for its status
        // first (it publishes at 10 Hz), so the command is not sent into nothing.
        let start = Instant::now();
        let mut heard = false;
        while !heard && start.elapsed() < timeout {
            self.answers.receive_each(|_| heard = true)?;
            if !heard {
                self.answers.wait(Duration::from_millis(20))?;
            }
        }
        if !heard {
            return Ok(OperatorAnswer::Silent);
        }
        self.commands.update_connections()?;
        self.commands.publish(
            GcsCommand {
                command_id,
                kind,
                source_system_id: 0,
                altitude_m,
                force: force as u32,
                ..Default::default()
            },
            now_ns,
            now_ns,
        )?;
        while start.elapsed() < timeout {
            let mut answer = None;
            let instance_id = self.instance_id;
            self.answers.receive_each(|s| {
                if s.command_id == command_id && s.command_instance_id == instance_id {
                    let reason = text(&s.command_reason);
                    answer = Some(match s.command_result {
                        GcsCommandResult::Accepted => OperatorAnswer::Accepted { reason },
                        _ => OperatorAnswer::Denied { reason },
                    });
                }
            })?;
            if let Some(answer) = answer {
                return Ok(answer);
            }
            if crate::task::shutdown_requested() {
                break;
            }
            self.answers.wait(Duration::from_millis(20))?;
        }
        Ok(OperatorAnswer::Silent)
    }
}
