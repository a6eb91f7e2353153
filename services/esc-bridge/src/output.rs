//! What the ESCs are told, tick by tick: the arming gate and the command watchdog. There is no
//! ramp and no cut: no input, fault or missing process makes this bridge command zero thrust
//! while the flight controller reports armed. Landing and disarming are decisions of the
//! commander or of the flight controller, never of a timer here. (The table of faults and
//! reactions is in ARCHITECTURE.md, "The ESC bridge's failsafe".)
//!
//! A command's age is judged by **its own stamp** (`header.stamp_ns`, when the allocator
//! published it, on the stack clock), never by when it reached the bridge: a restarted bridge
//! is handed the last command ever published by the bus's history, and that command is as old
//! as its stamp says. (Not `cycle_stamp_ns`: that is the IMU sample's stamp, mapped through the
//! FC clock estimate, and the watchdog must not depend on the clock sync being right.) A stamp
//! from the future (beyond [`FUTURE_TOLERANCE_NS`]) is refused: its age would be negative, and a
//! command stamped far ahead would stay "fresh" for ever.
//!
//! - Never heard from the FC (no heartbeat yet): **nothing** is sent. Its arming state is
//!   unknown, and a bridge restarted in flight must not tell an armed FC "stopped" in the
//!   second before PX4's 1 Hz heartbeat arrives.
//! - Disarmed: every output is exactly 0 (stopped), at once.
//! - Armed, the bridge having seen the FC disarmed first (it saw the arming: the vehicle is on
//!   the ground), before the first fresh command since arming: still 0. Arming alone never
//!   spins a motor (nothing has flown it yet).
//! - Armed, the FC armed since the bridge first heard it (**JoinedArmed**: a restarted bridge,
//!   perhaps in flight), before the first fresh command: **nothing** is sent. A stopped output
//!   would cut the thrust of a flying vehicle; the last command on the bus is stale. PX4 has
//!   seen its setpoints stop when the old bridge died and flies its offboard-loss failsafe
//!   (it holds the last outputs for COM_OF_LOSS_T, then COM_OBL_RC_ACT), untouched by us.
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
    /// No heartbeat from the FC yet: nothing is sent.
    Unheard,
    Disarmed,
    /// Armed (the arming seen), waiting for the first fresh command: stopped.
    AwaitingCommand,
    /// Armed since the bridge first heard the FC, waiting for the first fresh command: no
    /// actuator setpoints go to the FC.
    JoinedArmed,
    Following,
    /// The newest command is stale: it is held unchanged.
    Holding,
    /// The command has been stale longer than the hold: no actuator setpoints go to the FC.
    Released,
}

impl OutputState {
    /// `EscStatus.failsafe`: 0 none, 1 holding the last command, 2 released to the FC's own
    /// failsafe (also while a bridge that joined an armed FC waits for a fresh command).
    pub fn failsafe_code(self) -> u32 {
        match self {
            OutputState::Holding => 1,
            OutputState::Released | OutputState::JoinedArmed => 2,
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
    /// Whether an actuator frame goes out this tick (not when released or joined armed).
    pub send: bool,
}

/// A command stamped later than this after the bridge's now is refused.
pub const FUTURE_TOLERANCE_NS: u64 = 1_000_000;

/// A command whose stamp is in the future.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("stamped {stamp_ns} ns, {ahead_ns} ns after now: a clock that cannot be the stack's")]
pub struct FutureStamp {
    pub stamp_ns: u64,
    pub ahead_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct Command {
    throttle: [f64; ROTOR_COUNT],
    stamp_ns: u64,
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
            state: OutputState::Unheard,
        }
    }

    /// A command stamped `stamp_ns` that passed the throttle curve arrived at `now_ns`. A
    /// command no newer than the one in force changes nothing (a reordered or repeated one).
    pub fn on_command(
        &mut self,
        now_ns: u64,
        stamp_ns: u64,
        throttle: [f64; ROTOR_COUNT],
    ) -> Result<(), FutureStamp> {
        if stamp_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            return Err(FutureStamp {
                stamp_ns,
                ahead_ns: stamp_ns - now_ns,
            });
        }
        if self.command.is_some_and(|c| c.stamp_ns > stamp_ns) {
            return Ok(());
        }
        self.command = Some(Command { throttle, stamp_ns });
        Ok(())
    }

    /// Whether a command stamped `stamp_ns` is fresh at `now_ns`.
    pub fn is_fresh(&self, now_ns: u64, stamp_ns: u64) -> bool {
        now_ns.saturating_sub(stamp_ns) <= self.timeout_ns
    }

    pub fn state(&self) -> OutputState {
        self.state
    }

    /// The outputs at `now_ns`, given what the heartbeat says.
    pub fn update(&mut self, now_ns: u64, link: LinkView) -> Output {
        if link.heartbeat_age_ns.is_none() {
            self.command = None;
            self.state = OutputState::Unheard;
            self.output = [0.0; ROTOR_COUNT];
            return self.snapshot();
        }
        if !link.armed {
            // A command from before this disarm must not be followed on the next arm.
            self.command = None;
            self.state = OutputState::Disarmed;
            self.output = [0.0; ROTOR_COUNT];
            return self.snapshot();
        }
        if matches!(self.state, OutputState::Disarmed | OutputState::Unheard) {
            self.state = if link.disarmed_seen {
                OutputState::AwaitingCommand
            } else {
                OutputState::JoinedArmed
            };
        }
        let Some(command) = self.command else {
            return self.snapshot();
        };
        let age_ns = now_ns.saturating_sub(command.stamp_ns);
        self.state = if age_ns <= self.timeout_ns {
            // A fresh command: followed, from whatever state (a command received while
            // AwaitingCommand is fresh by construction, since arming cleared the old one).
            self.output = command.throttle;
            OutputState::Following
        } else if matches!(
            self.state,
            OutputState::AwaitingCommand | OutputState::JoinedArmed
        ) {
            // Stale before it was ever followed (published before the arming was known, or
            // long before this bridge started): nothing of ours has flown, so nothing is held.
            self.state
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
            send: !matches!(
                self.state,
                OutputState::Released | OutputState::JoinedArmed | OutputState::Unheard
            ),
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
            disarmed_seen: true,
        }
    }

    /// Commands stamped when they are received (a live allocator).
    trait Fresh {
        fn command_at(&mut self, now_ns: u64, throttle: [f64; 6]);
    }

    impl Fresh for OutputStage {
        fn command_at(&mut self, now_ns: u64, throttle: [f64; 6]) {
            self.on_command(now_ns, now_ns, throttle).unwrap();
        }
    }

    const CMD: [f64; 6] = [0.6, 0.5, 0.4, 0.3, 0.2, 0.1];

    #[test]
    fn outputs_are_exactly_zero_while_disarmed_whatever_is_commanded() {
        let mut s = stage();
        for k in 0..100 {
            s.command_at(k * MS, [1.0; 6]);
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
        s.command_at(0, CMD);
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
        s.command_at(0, CMD);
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
        s.command_at(0, CMD);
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
        s.command_at(0, CMD);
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
        s.command_at(0, CMD);
        s.update(0, link(true, true));
        assert_eq!(
            s.update(100 * MS, link(true, true)).state,
            OutputState::Holding
        );
        s.command_at(110 * MS, [0.42; 6]);
        let out = s.update(110 * MS, link(true, true));
        assert_eq!(
            (out.state, out.throttle),
            (OutputState::Following, [0.42; 6])
        );
        assert_eq!(
            s.update(1_000 * MS, link(true, true)).state,
            OutputState::Released
        );
        s.command_at(1_001 * MS, [0.43; 6]);
        let out = s.update(1_002 * MS, link(true, true));
        assert_eq!(
            (out.state, out.throttle, out.send),
            (OutputState::Following, [0.43; 6], true)
        );
    }

    #[test]
    fn a_lost_link_while_armed_changes_no_output() {
        let mut s = stage();
        s.command_at(0, CMD);
        s.update(0, link(true, true));
        s.command_at(10 * MS, [0.9; 6]);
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
        s.command_at(0, CMD);
        s.update(0, link(true, true));
        assert_eq!(
            s.update(100 * MS, link(true, true)).state,
            OutputState::Holding
        );
        let out = s.update(101 * MS, link(true, false));
        assert_eq!((out.throttle, out.send), ([0.0; 6], true));
        s.command_at(200 * MS, CMD);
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
        s.on_command(100 * MS, 100 * MS, CMD).unwrap();
        assert_eq!(
            s.update(50 * MS, link(true, true)).state,
            OutputState::Following
        );
    }

    /// A restarted bridge is handed the last command ever published (the bus's history): it
    /// is as old as its stamp, not fresh because it just arrived.
    #[test]
    fn an_old_command_that_arrives_now_is_stale_by_its_stamp() {
        let mut s = stage();
        // Published 10 s ago, delivered now.
        s.on_command(10_000 * MS, 0, CMD).unwrap();
        let out = s.update(10_000 * MS, link(true, true));
        assert_eq!(out.state, OutputState::AwaitingCommand);
        assert_eq!(out.throttle, [0.0; 6]);
        assert!(s.is_fresh(10_000 * MS, 9_960 * MS) && !s.is_fresh(10_000 * MS, 9_940 * MS));
        // An old command does not replace a newer one either.
        s.on_command(10_001 * MS, 10_001 * MS, [0.3; 6]).unwrap();
        s.on_command(10_002 * MS, 1, CMD).unwrap();
        assert_eq!(s.update(10_002 * MS, link(true, true)).throttle, [0.3; 6]);
    }

    #[test]
    fn a_bridge_that_joins_an_armed_fc_sends_nothing_until_a_fresh_command() {
        let mut s = stage();
        let joined = LinkView {
            disarmed_seen: false,
            ..link(true, true)
        };
        // The stale history sample: nothing goes out, neither stopped nor the old command.
        s.on_command(5_000 * MS, 100 * MS, CMD).unwrap();
        for k in 0..100 {
            let out = s.update(5_000 * MS + k * MS, joined);
            assert_eq!(out.state, OutputState::JoinedArmed);
            assert!(
                !out.send,
                "a stopped output would cut a flying vehicle's thrust"
            );
            assert_eq!(out.state.failsafe_code(), 2);
        }
        // A fresh command is followed at once.
        s.on_command(5_200 * MS, 5_200 * MS, [0.45; 6]).unwrap();
        let out = s.update(5_201 * MS, joined);
        assert_eq!(
            (out.state, out.throttle, out.send),
            (OutputState::Following, [0.45; 6], true)
        );
        // A disarm and an arming seen after it are the ground case again.
        s.update(
            5_300 * MS,
            LinkView {
                armed: false,
                ..joined
            },
        );
        let out = s.update(5_301 * MS, link(true, true));
        assert_eq!((out.state, out.send), (OutputState::AwaitingCommand, true));
    }

    #[test]
    fn nothing_is_sent_before_the_first_heartbeat() {
        let mut s = stage();
        s.command_at(0, CMD);
        let unheard = LinkView {
            alive: false,
            armed: false,
            heartbeat_age_ns: None,
            frame_age_ns: None,
            disarmed_seen: false,
        };
        let out = s.update(MS, unheard);
        assert_eq!((out.state, out.send), (OutputState::Unheard, false));
        assert_eq!(out.state.failsafe_code(), 0);
        // The first heartbeat says armed: joined, still nothing until a fresh command.
        let out = s.update(
            2 * MS,
            LinkView {
                disarmed_seen: false,
                ..link(true, true)
            },
        );
        assert_eq!((out.state, out.send), (OutputState::JoinedArmed, false));
    }

    #[test]
    fn a_command_from_the_future_is_refused() {
        let mut s = stage();
        let e = s.on_command(MS, 3 * MS, CMD).unwrap_err();
        assert_eq!(e.ahead_ns, 2 * MS);
        s.on_command(MS, 2 * MS, CMD).expect("within the tolerance");
    }
}
