//! What the ESCs are told, tick by tick: the arming gate and the command watchdog. There is no
//! ramp and no cut: no input, fault or missing process makes this bridge command zero thrust
//! while the flight controller reports armed. Landing and disarming are decisions of the
//! commander or of the flight controller, never of a timer here. (The table of faults and
//! reactions is in ARCHITECTURE.md, "The ESC bridge's failsafe".)
//!
//! - Disarmed (or never heard from the FC): every output is exactly 0, at once.
//! - Armed, before the first fresh command since arming: still 0. Arming alone never spins
//!   a motor (the vehicle is on the ground: nothing has flown it yet).
//! - Armed, the newest command at most `command_timeout_s` old: **Following** its throttles.
//! - Older than that: **Holding** the last command, unchanged. A dead allocator is restarted
//!   in about 50 ms and a hot-swap leaves no gap, so the next command normally ends the hold:
//!   the vehicle flies its last command open loop for that long, which at hover is harmless.
//! - Older than `command_hold_s`: **Released**. The stack has not recovered in the time a
//!   restart takes, and an open-loop command held longer only drifts further. The bridge then
//!   stops sending SET_ACTUATOR_CONTROL_TARGET (its heartbeat goes on), so that PX4 sees its
//!   offboard setpoints stop: it keeps the last outputs for COM_OF_LOSS_T and then flies its
//!   own offboard-loss failsafe (COM_OBL_RC_ACT), the one controller left that closes a loop.
//!   Sending the held value forever would hide the loss from PX4 and fly open loop until the
//!   vehicle drifts into something.
//! - A fresh command, in Holding or Released, is followed again at once.
//!
//! The FC's link is watched ([`crate::link`]) and reported, but a lost heartbeat changes no
//! output: the FC may well still hear the bridge, and the arming state stays the last known.
//! Frames the FC sends that cannot be trusted are dropped before they reach here.

use crate::link::LinkView;
use crate::ROTOR_COUNT;

/// What the outputs are doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputState {
    Disarmed,
    /// Armed, waiting for the first fresh command.
    AwaitingCommand,
    Following,
    /// The newest command is stale: it is held unchanged.
    Holding,
    /// The command has been stale longer than the hold: no actuator setpoints go to the FC.
    Released,
}

impl OutputState {
    /// `EscStatus.failsafe`: 0 none, 1 holding the last command, 2 released to the FC's own
    /// failsafe.
    pub fn failsafe_code(self) -> u32 {
        match self {
            OutputState::Holding => 1,
            OutputState::Released => 2,
            _ => 0,
        }
    }
}

/// The settings of the output stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputParams {
    /// Age of the newest command after which it is held rather than followed, s.
    pub command_timeout_s: f64,
    /// Age after which the hold ends and the setpoints stop, s (> `command_timeout_s`).
    pub command_hold_s: f64,
}

/// The output of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    /// Normalised throttle per rotor, 0..1, rotor order 1..6: what goes on the wire, or, when
    /// released, what went on the wire last.
    pub throttle: [f64; ROTOR_COUNT],
    pub state: OutputState,
    /// Whether an actuator frame goes out this tick (not when released).
    pub send: bool,
}

#[derive(Debug, Clone, Copy)]
struct Command {
    throttle: [f64; ROTOR_COUNT],
    received_ns: u64,
}

/// The arming gate and the command watchdog.
#[derive(Debug, Clone)]
pub struct OutputStage {
    timeout_ns: u64,
    hold_ns: u64,
    command: Option<Command>,
    output: [f64; ROTOR_COUNT],
    state: OutputState,
}

impl OutputStage {
    /// `params` must come from a validated config (finite, positive, hold > timeout).
    pub fn new(params: OutputParams) -> Self {
        Self {
            timeout_ns: (params.command_timeout_s * 1e9) as u64,
            hold_ns: (params.command_hold_s * 1e9) as u64,
            command: None,
            output: [0.0; ROTOR_COUNT],
            state: OutputState::Disarmed,
        }
    }

    /// A command that passed the throttle curve arrived at `now_ns`.
    pub fn on_command(&mut self, now_ns: u64, throttle: [f64; ROTOR_COUNT]) {
        self.command = Some(Command {
            throttle,
            received_ns: now_ns,
        });
    }

    pub fn state(&self) -> OutputState {
        self.state
    }

    /// The outputs at `now_ns`, given what the heartbeat says.
    pub fn update(&mut self, now_ns: u64, link: LinkView) -> Output {
        if !link.armed {
            // A command from before this disarm must not be followed on the next arm.
            self.command = None;
            self.state = OutputState::Disarmed;
            self.output = [0.0; ROTOR_COUNT];
            return self.snapshot();
        }
        if self.state == OutputState::Disarmed {
            self.state = OutputState::AwaitingCommand;
        }
        let Some(command) = self.command else {
            return self.snapshot();
        };
        let age_ns = now_ns.saturating_sub(command.received_ns);
        self.state = if age_ns <= self.timeout_ns {
            // A fresh command: followed, from whatever state (a command received while
            // AwaitingCommand is fresh by construction, since arming cleared the old one).
            self.output = command.throttle;
            OutputState::Following
        } else if self.state == OutputState::AwaitingCommand {
            // Stale before it was ever followed (it arrived before the arming was known):
            // nothing has flown yet, so nothing is held.
            OutputState::AwaitingCommand
        } else if age_ns <= self.hold_ns {
            OutputState::Holding
        } else {
            OutputState::Released
        };
        self.snapshot()
    }

    fn snapshot(&self) -> Output {
        Output {
            throttle: self.output,
            state: self.state,
            send: self.state != OutputState::Released,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn stage() -> OutputStage {
        OutputStage::new(OutputParams {
            command_timeout_s: 0.05,
            command_hold_s: 0.2,
        })
    }

    fn link(alive: bool, armed: bool) -> LinkView {
        LinkView {
            alive,
            armed,
            heartbeat_age_ns: Some(0),
            frame_age_ns: Some(0),
        }
    }

    const CMD: [f64; 6] = [0.6, 0.5, 0.4, 0.3, 0.2, 0.1];

    #[test]
    fn outputs_are_exactly_zero_while_disarmed_whatever_is_commanded() {
        let mut s = stage();
        for k in 0..100 {
            s.on_command(k * MS, [1.0; 6]);
            let out = s.update(k * MS, link(true, false));
            assert_eq!(out.throttle, [0.0; 6]);
            assert_eq!(out.state, OutputState::Disarmed);
            assert!(out.send, "a disarmed FC is told zero, not nothing");
        }
        // No heartbeat at all is disarmed too.
        let out = s.update(200 * MS, link(false, false));
        assert_eq!(out.throttle, [0.0; 6]);
    }

    #[test]
    fn armed_outputs_follow_fresh_commands() {
        let mut s = stage();
        s.on_command(0, CMD);
        let out = s.update(MS, link(true, true));
        assert_eq!(out.state, OutputState::Following);
        assert_eq!(out.throttle, CMD);
        // Exactly at the timeout the command is still fresh.
        assert_eq!(
            s.update(50 * MS, link(true, true)).state,
            OutputState::Following
        );
    }

    #[test]
    fn arming_without_a_fresh_command_keeps_the_motors_stopped() {
        let mut s = stage();
        s.on_command(0, CMD);
        let out = s.update(100 * MS, link(true, true));
        assert_eq!(out.state, OutputState::AwaitingCommand);
        assert_eq!(out.throttle, [0.0; 6]);
        // However long it waits: nothing is held or released that never flew.
        let out = s.update(10_000 * MS, link(true, true));
        assert_eq!(out.state, OutputState::AwaitingCommand);
        assert_eq!(out.throttle, [0.0; 6]);
        assert!(out.send);
    }

    #[test]
    fn a_disarm_forgets_the_command() {
        let mut s = stage();
        s.on_command(0, CMD);
        assert_eq!(s.update(MS, link(true, true)).throttle, CMD);
        assert_eq!(s.update(2 * MS, link(true, false)).throttle, [0.0; 6]);
        let out = s.update(3 * MS, link(true, true));
        assert_eq!(out.state, OutputState::AwaitingCommand);
        assert_eq!(out.throttle, [0.0; 6]);
    }

    /// The whole watchdog, tick by tick at 400 Hz: follow up to the timeout, hold the last
    /// command unchanged up to the hold, then release; never an output below the command.
    #[test]
    fn a_stale_command_is_held_unchanged_then_released_never_ramped_or_cut() {
        let mut s = stage();
        s.on_command(0, CMD);
        for k in 0..=400u64 {
            let t = k * 2_500_000;
            let out = s.update(t, link(true, true));
            let expected = if t <= 50 * MS {
                OutputState::Following
            } else if t <= 200 * MS {
                OutputState::Holding
            } else {
                OutputState::Released
            };
            assert_eq!(out.state, expected, "at {t} ns");
            assert_eq!(out.throttle, CMD, "the last command, unchanged, at {t} ns");
            assert_eq!(out.send, expected != OutputState::Released, "at {t} ns");
        }
        assert_eq!(OutputState::Holding.failsafe_code(), 1);
        assert_eq!(OutputState::Released.failsafe_code(), 2);
        assert_eq!(OutputState::Following.failsafe_code(), 0);
    }

    #[test]
    fn a_fresh_command_ends_the_hold_and_the_release() {
        let mut s = stage();
        s.on_command(0, CMD);
        s.update(0, link(true, true));
        assert_eq!(
            s.update(100 * MS, link(true, true)).state,
            OutputState::Holding
        );
        s.on_command(110 * MS, [0.42; 6]);
        let out = s.update(110 * MS, link(true, true));
        assert_eq!(
            (out.state, out.throttle),
            (OutputState::Following, [0.42; 6])
        );
        assert_eq!(
            s.update(1_000 * MS, link(true, true)).state,
            OutputState::Released
        );
        s.on_command(1_001 * MS, [0.43; 6]);
        let out = s.update(1_002 * MS, link(true, true));
        assert_eq!(
            (out.state, out.throttle, out.send),
            (OutputState::Following, [0.43; 6], true)
        );
    }

    #[test]
    fn a_lost_link_while_armed_changes_no_output() {
        let mut s = stage();
        s.on_command(0, CMD);
        s.update(0, link(true, true));
        s.on_command(10 * MS, [0.9; 6]);
        let out = s.update(20 * MS, link(false, true));
        assert_eq!(
            (out.state, out.throttle),
            (OutputState::Following, [0.9; 6])
        );
        // Without commands it holds and releases exactly as on a live link.
        assert_eq!(
            s.update(100 * MS, link(false, true)).state,
            OutputState::Holding
        );
        assert_eq!(
            s.update(300 * MS, link(false, true)).state,
            OutputState::Released
        );
    }

    #[test]
    fn a_disarm_while_holding_or_released_stops_at_once() {
        let mut s = stage();
        s.on_command(0, CMD);
        s.update(0, link(true, true));
        assert_eq!(
            s.update(100 * MS, link(true, true)).state,
            OutputState::Holding
        );
        let out = s.update(101 * MS, link(true, false));
        assert_eq!((out.throttle, out.send), ([0.0; 6], true));
        s.on_command(200 * MS, CMD);
        s.update(200 * MS, link(true, true));
        assert_eq!(
            s.update(900 * MS, link(true, true)).state,
            OutputState::Released
        );
        let out = s.update(901 * MS, link(true, false));
        assert_eq!(
            (out.throttle, out.send),
            ([0.0; 6], true),
            "the FC is told zero again"
        );
    }

    #[test]
    fn a_clock_that_steps_back_keeps_following() {
        let mut s = stage();
        s.on_command(100 * MS, CMD);
        assert_eq!(
            s.update(50 * MS, link(true, true)).state,
            OutputState::Following
        );
    }
}
