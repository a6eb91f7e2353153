//! A command that a ground station sends again, because no COMMAND_ACK reached it, is answered
//! once and not executed twice.
//!
//! MAVLink marks such a resend with a `confirmation` above 0. A resend of a command still
//! waiting for the commander gets no second execution: the first one's COMMAND_ACK answers both,
//! since the ACK names the command, not the transmission. A resend of one already answered
//! within `window_ns` gets that same answer again; the ACK was lost on the way, not the command.
//! A first transmission (`confirmation` 0) is always a new command: an operator who presses
//! "arm" twice asks twice.

use std::collections::VecDeque;

use mavlink::dialects::common::MavResult;

use crate::inbound::CommandRequest;

/// What to do with a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Carry it out.
    New,
    /// A resend of one still waiting for its answer: nothing to send now.
    Pending,
    /// A resend of one answered `MavResult` recently: send that answer again.
    Answered(MavResult),
}

/// The answers given recently.
#[derive(Debug, Clone)]
pub struct Retries {
    window_ns: u64,
    answered: VecDeque<(CommandRequest, MavResult, u64)>,
}

/// At most this many answers are remembered (a flood of commands costs bounded memory).
const REMEMBERED: usize = 32;

/// Whether `a` and `b` are one command sent twice: the same sender, command and parameters
/// (bit for bit: a NaN parameter equals itself).
fn same(a: &CommandRequest, b: &CommandRequest) -> bool {
    a.command == b.command
        && a.system_id == b.system_id
        && a.component_id == b.component_id
        && a.params.map(f32::to_bits) == b.params.map(f32::to_bits)
}

impl Retries {
    pub fn new(window_ns: u64) -> Self {
        Self {
            window_ns,
            answered: VecDeque::new(),
        }
    }

    /// The verdict on `request`, sent with `confirmation`, given the commands still `pending`.
    pub fn judge<'a>(
        &self,
        request: &CommandRequest,
        confirmation: u8,
        mut pending: impl Iterator<Item = &'a CommandRequest>,
        now_ns: u64,
    ) -> Verdict {
        if confirmation == 0 {
            return Verdict::New;
        }
        if pending.any(|p| same(p, request)) {
            return Verdict::Pending;
        }
        self.answered
            .iter()
            .rev()
            .find(|(r, _, at_ns)| {
                same(r, request) && now_ns.saturating_sub(*at_ns) <= self.window_ns
            })
            .map_or(Verdict::New, |(_, result, _)| Verdict::Answered(*result))
    }

    /// `request` was answered `result` at `now_ns`.
    pub fn answered(&mut self, request: &CommandRequest, result: MavResult, now_ns: u64) {
        if self.answered.len() == REMEMBERED {
            self.answered.pop_front();
        }
        self.answered.push_back((*request, result, now_ns));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavCmd;

    const S: u64 = 1_000_000_000;

    fn arm() -> CommandRequest {
        CommandRequest {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            kind: None,
            params: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, f32::NAN],
            system_id: 245,
            component_id: 190,
            confirmation: 0,
        }
    }

    #[test]
    fn a_resend_of_a_pending_command_waits_for_the_first_answer() {
        let r = Retries::new(3 * S);
        let pending = [arm()];
        assert_eq!(r.judge(&arm(), 1, pending.iter(), 0), Verdict::Pending);
        // A first transmission is a new command, pending or not.
        assert_eq!(r.judge(&arm(), 0, pending.iter(), 0), Verdict::New);
    }

    #[test]
    fn a_resend_of_an_answered_command_gets_the_same_answer_within_the_window() {
        let mut r = Retries::new(3 * S);
        r.answered(&arm(), MavResult::MAV_RESULT_DENIED, S);
        let none: [CommandRequest; 0] = [];
        assert_eq!(
            r.judge(&arm(), 2, none.iter(), 2 * S),
            Verdict::Answered(MavResult::MAV_RESULT_DENIED)
        );
        assert_eq!(r.judge(&arm(), 2, none.iter(), 5 * S), Verdict::New);
        // Another command, or another sender, is not the same one.
        let mut disarm = arm();
        disarm.params[0] = 0.0;
        assert_eq!(r.judge(&disarm, 1, none.iter(), 2 * S), Verdict::New);
        let mut other = arm();
        other.system_id = 255;
        assert_eq!(r.judge(&other, 1, none.iter(), 2 * S), Verdict::New);
    }

    #[test]
    fn memory_is_bounded() {
        let mut r = Retries::new(3 * S);
        for i in 0..1000 {
            r.answered(&arm(), MavResult::MAV_RESULT_ACCEPTED, i);
        }
        assert_eq!(r.answered.len(), REMEMBERED);
    }
}
