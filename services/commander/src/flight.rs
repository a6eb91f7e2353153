//! The flight state machine (after PX4's commander, navigator and land detector): disarmed →
//! mission or take-off → land → disarmed, with a hold between. Its parts each have a file:
//! - here: the state, the phases and the step that runs them each cycle;
//! - [`failsafe`]: the policy, what the vehicle does about each thing that goes wrong;
//! - [`ground_contact`]: the touchdown and the crash seen on the IMU and the rotors alone, where
//!   the estimate cannot see them;
//! - [`operator`]: the operator's commands (the ground station's and the command line's);
//! - [`prearm`]: the checks an arm must pass, each with its reason;
//! - [`profiles`]: the landing's and the take-off's setpoint profiles.
//!
//! The machine sees the world only through an [`Observation`] per cycle: the newest state
//! estimate (in lockstep, the previous cycle's), whether the allocation has given up an
//! actuator, whether a process it depends on is unhealthy, and what the pre-arm checks need.
//! From it and the mission it produces the cycle's pose setpoint, phase and flags. It never
//! commands zero force in the air: only `Disarmed` means idle rotors, and it is entered only on
//! the ground (after a touchdown, or before lift-off), or in the air by the operator's
//! emergency stop (`kill --force`).
//!
//! Who arms: an operator's command ([`Arming::Operator`], the default: `voliro launch`, the
//! systemd units), or the scenario at its `arm_at_s` ([`Arming::Scenario`]: `voliro sim`, whose
//! simulated operator arms at the scenario's time). Either arm goes through the same checks.
//!
//! Times: the scenario's keyframes and scored window are on the mission clock, which starts
//! at arming and stops while the vehicle holds; `arm_at_s` and faults are on the stack clock,
//! from the first cycle.

mod failsafe;
pub mod ground_contact;
mod operator;
pub mod prearm;
pub mod profiles;
#[cfg(test)]
mod tests;

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::offboard::Offboard;
use crate::trajectory::{PoseSample, Trajectory};
pub use ground_contact::{Contact, GroundContact, GroundContactConfig, InertialView};
pub use operator::{Answer, OperatorCommand};
pub use prearm::{ArmSource, PrearmConfig, StackFacts};
pub use profiles::{climb_sample, descent_profile, landing_sample, level_attitude, line_sample};

/// The failsafe policy's numbers: `config/commander.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightConfig {
    /// Descent speed of a landing, m/s.
    pub land_speed_m_s: f64,
    /// The descent speed is reached over this time on a smooth ramp, s.
    pub land_ramp_s: f64,
    /// Below this height above where the vehicle armed, m, the descent slows...
    pub land_slow_height_m: f64,
    /// ...to this speed, m/s, for the touchdown.
    pub land_slow_speed_m_s: f64,
    /// Mean rate at which a landing first levels the attitude, rad/s.
    pub level_rate_rad_s: f64,
    /// Touchdown: the landing setpoint is this far below the estimate (the vehicle stopped
    /// following it)...
    pub touchdown_gap_m: f64,
    /// ...while the estimated vertical speed is below this...
    pub touchdown_speed_m_s: f64,
    /// ...for this long, s, and only within this height above where the vehicle armed, m: a
    /// vehicle that does not follow the descent up in the air (its forces refused, a stuck
    /// actuator) has not touched down.
    pub touchdown_s: f64,
    pub touchdown_max_height_m: f64,
    /// A landing's setpoint leads the estimate down by at most this, m: while the vehicle does
    /// not follow (held up in the air), the descent's clock stops.
    pub land_max_lead_m: f64,
    /// Lift-off: the estimate is this far above where the vehicle armed, m.
    pub liftoff_height_m: f64,
    /// Dead reckoning (no mocap) is held for this long before landing, s.
    pub mocap_loss_hold_s: f64,
    /// A failed actuator is held on for this long before landing, s.
    pub actuator_failure_hold_s: f64,
    /// An unhealthy process is waited for this long before landing, s.
    pub unhealthy_hold_s: f64,
    /// An estimate older than this is stale: the vehicle holds until a fresh one comes, s.
    pub estimate_max_age_s: f64,
    /// An estimate older than this is lost: it is treated as unusable, s.
    pub estimate_lost_s: f64,
    /// A commander that starts in the air without a state to resume holds this long, s, then
    /// lands.
    pub state_lost_hold_s: f64,
    /// The operator's take-off: the climb's peak speed, m/s.
    pub takeoff_speed_m_s: f64,
    /// The operator's take-off: the highest it climbs to above where the vehicle armed, m.
    pub takeoff_max_altitude_m: f64,
    /// The operator's return to launch: the peak speed on the way back, m/s.
    pub return_speed_m_s: f64,
    /// Crash: after lift-off, outside a landing, the vehicle within `touchdown_max_height_m` of
    /// where it armed, slower than `touchdown_speed_m_s`, and tilted beyond this, degrees...
    pub crash_tilt_deg: f64,
    /// ...or this far below its setpoint, m...
    pub crash_setpoint_gap_m: f64,
    /// ...for this long, s: disarmed.
    pub crash_detect_s: f64,
}

/// A key of `commander.toml` whose value cannot be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}` = {value}: {expected}")]
pub struct FlightConfigError {
    pub key: &'static str,
    pub value: f64,
    pub expected: &'static str,
}

impl FlightConfig {
    pub fn validate(&self) -> Result<(), FlightConfigError> {
        let positive = [
            ("land_speed_m_s", self.land_speed_m_s),
            ("land_ramp_s", self.land_ramp_s),
            ("land_slow_height_m", self.land_slow_height_m),
            ("land_slow_speed_m_s", self.land_slow_speed_m_s),
            ("level_rate_rad_s", self.level_rate_rad_s),
            ("touchdown_gap_m", self.touchdown_gap_m),
            ("touchdown_speed_m_s", self.touchdown_speed_m_s),
            ("touchdown_s", self.touchdown_s),
            ("touchdown_max_height_m", self.touchdown_max_height_m),
            ("land_max_lead_m", self.land_max_lead_m),
            ("liftoff_height_m", self.liftoff_height_m),
            ("estimate_max_age_s", self.estimate_max_age_s),
            ("estimate_lost_s", self.estimate_lost_s),
            ("takeoff_speed_m_s", self.takeoff_speed_m_s),
            ("takeoff_max_altitude_m", self.takeoff_max_altitude_m),
            ("return_speed_m_s", self.return_speed_m_s),
            ("crash_tilt_deg", self.crash_tilt_deg),
            ("crash_setpoint_gap_m", self.crash_setpoint_gap_m),
            ("crash_detect_s", self.crash_detect_s),
        ];
        let non_negative = [
            ("mocap_loss_hold_s", self.mocap_loss_hold_s),
            ("actuator_failure_hold_s", self.actuator_failure_hold_s),
            ("unhealthy_hold_s", self.unhealthy_hold_s),
            ("state_lost_hold_s", self.state_lost_hold_s),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(FlightConfigError {
                    key,
                    value,
                    expected: "must be finite and > 0",
                });
            }
        }
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(FlightConfigError {
                    key,
                    value,
                    expected: "must be finite and >= 0",
                });
            }
        }
        if self.estimate_lost_s < self.estimate_max_age_s {
            return Err(FlightConfigError {
                key: "estimate_lost_s",
                value: self.estimate_lost_s,
                expected: "must be >= estimate_max_age_s",
            });
        }
        Ok(())
    }

    /// The longest a landing from `height_m` above the ground can take once it has begun
    /// (levelling from any attitude, the descent, the touchdown), s: the bound on how long a
    /// flight runs after its mission.
    pub fn landing_time_limit_s(&self, height_m: f64) -> f64 {
        let level_s = std::f64::consts::PI / self.level_rate_rad_s;
        let descent_s = height_m.max(0.0) / self.land_speed_m_s
            + self.land_slow_height_m / self.land_slow_speed_m_s
            + 2.0 * self.land_ramp_s;
        level_s + descent_s + self.touchdown_s + 1.0
    }
}

/// What the estimate is good for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateQuality {
    /// Fused with mocap (or carried over a short IMU gap): fly on it.
    Usable,
    /// On the IMU alone: fly on it for a while.
    DeadReckoning,
    /// The newest is older than `estimate_max_age_s`: the estimator (or the machine) stalled.
    /// Nothing new is known; hold until it is fresh again.
    Stale,
    /// Not propagated, not fused, faulted, or older than `estimate_lost_s`: do not fly on it.
    Unusable,
}

/// The newest estimate, as the commander needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateView {
    /// The cycle it belongs to, ns.
    pub cycle_stamp_ns: u64,
    pub quality: EstimateQuality,
    /// The estimator says Tracking (mocap fused, no IMU stand-in): what an arm needs.
    pub tracking: bool,
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// One cycle's view of the world.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observation {
    /// None: no estimate has arrived yet.
    pub estimate: Option<EstimateView>,
    /// The allocation flies without an actuator it has found failed: what.
    pub actuator_failed: Option<String>,
    /// A process the commander depends on is unhealthy: which, and why.
    pub unhealthy: Option<String>,
    /// What the pre-arm checks need of the rest of the stack.
    pub stack: StackFacts,
    /// The newest actuator command has a rotor turning: the vehicle may be flying.
    pub rotors_turning: bool,
    /// This cycle's IMU sample with the rotors' newest measured force; None without one.
    pub inertial: Option<InertialView>,
}

/// The commander's phase.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Phase {
    #[default]
    Disarmed,
    Mission,
    Hold,
    Land,
    /// Flying the ground station's setpoints (`offboard`).
    Offboard,
    /// The operator's take-off: climbing to a height, then a hold.
    Takeoff,
    /// The operator's return to launch: at its height to above where it armed, then a landing.
    Return,
}

/// Why the mission was left, most urgent last (a landing for one cause takes a more urgent
/// cause over, never the reverse).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum Cause {
    #[default]
    None,
    /// The operator's command (a hold, a landing).
    Commanded,
    /// Offboard: the setpoint stream stopped.
    OffboardLost,
    MissionFinished,
    /// The newest estimate is stale: the estimator or the machine stalled.
    EstimateStale,
    ProcessUnhealthy,
    /// Started in the air with no state to resume.
    StateLost,
    ActuatorFailed,
    MocapLost,
    EstimateUnusable,
    /// Lying on the ground after a fall: disarmed.
    Crashed,
    /// The operator's emergency stop.
    Killed,
}

/// How the vehicle gets armed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Arming {
    /// Only by an operator's command.
    #[default]
    Operator,
    /// Also by the scenario, at its `arm_at_s` (the simulated operator of `voliro sim`).
    Scenario,
}

/// A pose held at rest, or where a landing began.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position_m: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// Everything the machine carries between cycles: what a successor needs to continue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightState {
    pub phase: Phase,
    pub cause: Cause,
    pub armed: bool,
    pub in_air: bool,
    /// The vehicle has left the ground since it armed.
    pub flown: bool,
    /// The flight has ended: landed and disarmed after a mission that left the ground. The
    /// scenario does not arm again; an operator may.
    pub finished: bool,
    /// Stack time of the first cycle, ns.
    pub stack_start_ns: Option<u64>,
    /// Stack time at which mission time 0 lies, ns (moved on by every hold).
    pub mission_origin_ns: u64,
    /// Mission time at which a hold began, s (the mission resumes from there).
    pub held_mission_s: f64,
    /// When the current phase began, ns.
    pub phase_start_ns: u64,
    /// The pose held (Hold, Disarmed), the landing's start (Land) or the take-off's (Takeoff).
    pub pose: Pose,
    /// Where the vehicle armed, for lift-off.
    pub armed_position_m: Vector3<f64>,
    /// Since when the touchdown conditions have held, ns.
    pub touchdown_since_ns: Option<u64>,
    /// Takeoff: the W (NED) z the climb ends at, m.
    pub takeoff_target_z_m: f64,
}

impl FlightState {
    fn initial(pose: Pose) -> Self {
        Self {
            phase: Phase::Disarmed,
            cause: Cause::None,
            armed: false,
            in_air: false,
            flown: false,
            finished: false,
            stack_start_ns: None,
            mission_origin_ns: 0,
            held_mission_s: 0.0,
            phase_start_ns: 0,
            pose,
            armed_position_m: pose.position_m,
            touchdown_since_ns: None,
            takeoff_target_z_m: pose.position_m.z,
        }
    }
}

/// One cycle's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightOutput {
    /// The pose setpoint, with `scored` and `finished` for this cycle.
    pub sample: PoseSample,
    pub phase: Phase,
    pub cause: Cause,
    pub armed: bool,
    pub in_air: bool,
}

/// A change of phase, for the log.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub from: Phase,
    pub to: Phase,
    pub cause: Cause,
    pub why: String,
}

/// The state machine over a mission.
#[derive(Debug, Clone)]
pub struct Flight {
    config: FlightConfig,
    prearm: PrearmConfig,
    trajectory: Trajectory,
    arming: Arming,
    /// Stack time after the first cycle at which the scenario arms, ns.
    arm_after_ns: u64,
    state: FlightState,
    /// The state came from another instance (a restart or a swap), not from the start.
    restored: bool,
    /// Since when the estimate has been Tracking without a break, ns.
    tracking_since_ns: Option<u64>,
    /// Since when the vehicle has lain on the ground like a crashed one (not handed over: a
    /// successor starts the count again).
    lying_since_ns: Option<u64>,
    /// The IMU's and the rotors' view of ground contact; None: not configured.
    ground_contact: Option<GroundContact>,
    /// Since when the inertial view has shown the vehicle resting on something, with no
    /// estimate to judge it by, ns (not handed over either).
    resting_since_ns: Option<u64>,
    /// The first pre-arm check that failed at the last look, for the status and the log.
    prearm_failure: Option<String>,
    /// The previous cycle's stack time, ns.
    last_step_ns: Option<u64>,
    /// The ground station's setpoints; None: offboard is not configured.
    offboard: Option<Offboard>,
    /// The operator has flown the vehicle this flight (offboard, a take-off), or it started in
    /// the air: a failsafe hold that clears goes on holding rather than jump back to the
    /// mission.
    operator_flown: bool,
    /// Before the first arm, where the vehicle would arm: the newest Tracking estimate on the
    /// ground (not handed over: a successor finds it again within a cycle, or has armed).
    ground_fix_m: Option<Vector3<f64>>,
    /// Actuator failures this instance has seen clear in a failsafe hold and resumed from (not
    /// handed over: a successor counts again). Beyond `MAX_ACTUATOR_RESUMES` it lands.
    actuator_resumes: u32,
}

/// The pre-arm verdict while armed.
const ALREADY_ARMED: &str = "already armed";

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl Flight {
    /// Both must have been validated.
    pub fn new(
        config: FlightConfig,
        prearm: PrearmConfig,
        trajectory: Trajectory,
        arming: Arming,
    ) -> Self {
        let first = trajectory.sample(0.0);
        let arm_after_ns = (trajectory.scenario().arm_at_s * 1e9).round() as u64;
        Self {
            config,
            prearm,
            trajectory,
            arming,
            arm_after_ns,
            state: FlightState::initial(Pose {
                position_m: first.position_m,
                attitude: first.attitude,
            }),
            restored: false,
            tracking_since_ns: None,
            lying_since_ns: None,
            ground_contact: None,
            resting_since_ns: None,
            prearm_failure: Some("no cycle has run yet".into()),
            last_step_ns: None,
            offboard: None,
            operator_flown: false,
            actuator_resumes: 0,
            ground_fix_m: None,
        }
    }

    /// Lets the IMU and the rotors see a touchdown or a crash where the estimate cannot.
    pub fn with_ground_contact(mut self, ground_contact: GroundContact) -> Self {
        self.ground_contact = Some(ground_contact);
        self
    }

    /// The mass the ground-contact detector has learned, kg (None: not configured).
    pub fn effective_mass_kg(&self) -> Option<f64> {
        self.ground_contact.as_ref().map(|g| g.effective_mass_kg())
    }

    /// Lets the ground station fly the vehicle (`offboard`).
    pub fn with_offboard(mut self, offboard: Offboard) -> Self {
        self.offboard = Some(offboard);
        self
    }

    pub fn offboard(&self) -> Option<&Offboard> {
        self.offboard.as_ref()
    }

    pub fn offboard_mut(&mut self) -> Option<&mut Offboard> {
        self.offboard.as_mut()
    }

    pub fn state(&self) -> &FlightState {
        &self.state
    }

    /// Home, in W (NED), m: where the vehicle armed; disarmed, where it would arm now (the
    /// newest Tracking estimate); None before either is known. A return to launch lands there.
    pub fn home_m(&self) -> Option<Vector3<f64>> {
        if self.state.armed {
            Some(self.state.armed_position_m)
        } else {
            self.ground_fix_m
        }
    }

    /// The first pre-arm check that failed at the last cycle; None while an arm would pass.
    pub fn prearm_failure(&self) -> Option<&str> {
        self.prearm_failure.as_deref()
    }

    /// Continues from another instance's state (a hot-swap, a restart). The offboard
    /// reference is not handed over: a successor of an instance in offboard holds there.
    pub fn restore(&mut self, mut state: FlightState) {
        if state.phase == Phase::Offboard {
            state.phase = Phase::Hold;
            state.cause = Cause::Commanded;
        }
        self.operator_flown |=
            matches!(state.phase, Phase::Hold | Phase::Takeoff) && state.cause == Cause::Commanded;
        self.state = state;
        self.restored = true;
    }

    fn mission_time_s(&self, now_ns: u64) -> f64 {
        seconds(now_ns.saturating_sub(self.state.mission_origin_ns))
    }

    fn enter(&mut self, now_ns: u64, phase: Phase, cause: Cause, why: String) -> Transition {
        let from = self.state.phase;
        self.state.phase = phase;
        self.state.cause = cause;
        self.state.phase_start_ns = now_ns;
        self.state.touchdown_since_ns = None;
        self.resting_since_ns = None;
        Transition {
            from,
            to: phase,
            cause,
            why,
        }
    }

    /// The setpoint the vehicle flies now, at rest: what a hold or a landing starts from.
    fn current_pose(&self, now_ns: u64) -> Pose {
        let sample = self.sample(now_ns);
        Pose {
            position_m: sample.position_m,
            attitude: sample.attitude,
        }
    }

    fn hold(&mut self, now_ns: u64, cause: Cause, why: String) -> Transition {
        self.state.pose = self.current_pose(now_ns);
        if self.state.phase == Phase::Mission {
            self.state.held_mission_s = self.mission_time_s(now_ns);
        }
        self.leave_offboard();
        self.enter(now_ns, Phase::Hold, cause, why)
    }

    fn leave_offboard(&mut self) {
        if let Some(o) = self.offboard.as_mut() {
            o.stop();
        }
    }

    fn land(&mut self, now_ns: u64, cause: Cause, why: String) -> Transition {
        if self.state.phase == Phase::Land {
            // Already landing: only the cause (how urgent) changes; the descent goes on.
            let from = self.state.phase;
            self.state.cause = cause;
            return Transition {
                from,
                to: Phase::Land,
                cause,
                why,
            };
        }
        self.state.pose = self.current_pose(now_ns);
        self.leave_offboard();
        self.enter(now_ns, Phase::Land, cause, why)
    }

    /// Stops the rotors. Only on the ground, or for the operator's emergency stop (`cause`
    /// Killed). A flight that never left the ground is not finished: it can arm again.
    fn disarm(&mut self, now_ns: u64, cause: Cause, why: String) -> Transition {
        self.state.pose = self.current_pose(now_ns);
        let after_flight = self.state.phase != Phase::Disarmed && self.state.flown;
        self.state.armed = false;
        self.state.in_air = false;
        self.state.flown = false;
        self.leave_offboard();
        let transition = self.enter(now_ns, Phase::Disarmed, cause, why);
        self.state.finished |= after_flight || cause == Cause::Killed;
        transition
    }

    /// Arms into `phase` at the estimate's position (the pre-arm checks have passed).
    fn arm(&mut self, now_ns: u64, at: &EstimateView, phase: Phase, why: String) -> Transition {
        self.state.armed = true;
        self.state.in_air = false;
        self.state.flown = false;
        self.state.finished = false;
        self.state.armed_position_m = at.position_m;
        self.state.mission_origin_ns = now_ns;
        self.state.held_mission_s = 0.0;
        self.operator_flown = false;
        self.enter(now_ns, phase, Cause::None, why)
    }

    /// The newest estimate at `now_ns`, if it is not older than `estimate_max_age_s`, and
    /// what it is good for (Stale, then Unusable, as it ages).
    fn judge_estimate(
        &self,
        now_ns: u64,
        estimate: Option<&EstimateView>,
    ) -> (Option<EstimateView>, EstimateQuality) {
        let Some(e) = estimate else {
            return (None, EstimateQuality::Unusable);
        };
        let age_s = seconds(now_ns.saturating_sub(e.cycle_stamp_ns));
        if age_s > self.config.estimate_lost_s {
            (None, EstimateQuality::Unusable)
        } else if age_s > self.config.estimate_max_age_s {
            (None, EstimateQuality::Stale)
        } else {
            (Some(*e), e.quality)
        }
    }

    /// Advances the machine to cycle `now_ns` and gives its output, with the transitions it
    /// made (at most a few, for the log).
    pub fn step(&mut self, now_ns: u64, seen: &Observation) -> (FlightOutput, Vec<Transition>) {
        let mut transitions = Vec::new();
        let first_cycle = self.state.stack_start_ns.is_none();
        let start_ns = *self.state.stack_start_ns.get_or_insert(now_ns);
        let (estimate, quality) = self.judge_estimate(now_ns, seen.estimate.as_ref());
        self.tracking_since_ns = match estimate.filter(|e| e.tracking) {
            Some(_) => Some(self.tracking_since_ns.unwrap_or(now_ns)),
            None => None,
        };
        if let Some(e) = estimate.filter(|e| e.tracking && !self.state.armed) {
            self.ground_fix_m = Some(e.position_m);
        }

        if first_cycle && !self.restored {
            if let Some(t) = self.start_in_the_air(now_ns, seen) {
                transitions.push(t);
            }
        }

        // The scenario's arm: the simulated operator presses at `arm_at_s` and goes on
        // pressing until the checks pass; never again after a flight.
        let e = estimate.as_ref();
        // Armed, the answer is always the same: no check, and no allocation, in flight.
        if !self.state.armed {
            self.prearm_failure = self
                .prearm_check(ArmSource::Operator, now_ns, e, quality, seen)
                .err();
        } else if self.prearm_failure.as_deref() != Some(ALREADY_ARMED) {
            self.prearm_failure = Some(ALREADY_ARMED.into());
        }
        if self.arming == Arming::Scenario
            && self.state.phase == Phase::Disarmed
            && !self.state.finished
            && now_ns.saturating_sub(start_ns) >= self.arm_after_ns
            && self
                .prearm_check(ArmSource::Scenario, now_ns, e, quality, seen)
                .is_ok()
        {
            if let Some(e) = estimate {
                transitions.push(self.arm(
                    now_ns,
                    &e,
                    Phase::Mission,
                    "armed: the mission clock starts".into(),
                ));
            }
        }

        // Lift-off, seen on the estimate.
        if self.state.armed && !self.state.in_air {
            if let Some(e) = estimate.filter(|_| quality != EstimateQuality::Unusable) {
                let climbed_m = self.state.armed_position_m.z - e.position_m.z;
                if climbed_m > self.config.liftoff_height_m {
                    self.state.in_air = true;
                    self.state.flown = true;
                }
            }
        }

        if self.state.armed {
            self.fly_offboard(now_ns, &mut transitions);
            self.fly_takeoff(now_ns, &mut transitions);
            self.fly_return(now_ns, &mut transitions);
            self.failsafe(now_ns, quality, seen, &mut transitions);
        }
        let contact = self.observe_contact(now_ns, estimate.as_ref(), quality, seen);
        if self.state.phase == Phase::Land {
            self.wait_for_the_vehicle(now_ns, estimate.as_ref());
            self.watch_touchdown(now_ns, estimate, quality, &mut transitions);
            self.watch_blind_touchdown(now_ns, quality, contact, &mut transitions);
        } else {
            self.watch_for_a_crash(now_ns, estimate, quality, &mut transitions);
            self.watch_for_a_blind_crash(now_ns, quality, contact, &mut transitions);
        }
        self.last_step_ns = Some(now_ns);

        let mut sample = self.sample(now_ns);
        // The run ends with the scenario's flight (`voliro sim`); an operated vehicle that
        // landed stays up, disarmed, for the next arm.
        sample.finished = self.state.finished && self.arming == Arming::Scenario;
        let output = FlightOutput {
            sample,
            phase: self.state.phase,
            cause: self.state.cause,
            armed: self.state.armed,
            in_air: self.state.in_air,
        };
        (output, transitions)
    }

    /// A fresh instance's first cycle (no state was handed to it) while the vehicle may be
    /// flying: the rotors turn, or the estimate is off the ground. Then it must neither stop
    /// the rotors nor arm into the mission from its first keyframe: it holds where the
    /// vehicle is, and the failsafe policy goes on from there.
    fn start_in_the_air(&mut self, now_ns: u64, seen: &Observation) -> Option<Transition> {
        let ground_z_m = self.trajectory.sample(0.0).position_m.z;
        let e = seen.estimate.as_ref();
        let off_the_ground = e.is_some_and(|e| {
            e.quality != EstimateQuality::Unusable
                && ground_z_m - e.position_m.z > self.config.liftoff_height_m
        });
        if !(seen.rotors_turning || off_the_ground) {
            return None;
        }
        let pose = match e {
            Some(e) => Pose {
                position_m: e.position_m,
                attitude: e.attitude,
            },
            None => self.state.pose,
        };
        self.state.armed = true;
        self.state.in_air = true;
        self.state.flown = true;
        self.state.armed_position_m =
            Vector3::new(pose.position_m.x, pose.position_m.y, ground_z_m);
        self.state.pose = pose;
        self.operator_flown = true;
        Some(self.enter(
            now_ns,
            Phase::Hold,
            Cause::StateLost,
            format!(
                "started in the air without a state to resume (rotors turning: {}, {:.2} m above the ground): holding where the vehicle is",
                seen.rotors_turning,
                e.map_or(f64::NAN, |e| ground_z_m - e.position_m.z)
            ),
        ))
    }

    /// Offboard: the reference moves on while the stream is fresh; a stream that stopped is a
    /// hold, and the hold a landing after `loss_hold_s`.
    fn fly_offboard(&mut self, now_ns: u64, transitions: &mut Vec<Transition>) {
        let Some(offboard) = self.offboard.as_mut() else {
            return;
        };
        match self.state.phase {
            Phase::Offboard if offboard.fresh(now_ns) => {
                offboard.advance(now_ns);
                // A successor restored from this state holds where the reference is.
                if let Some(s) = offboard.sample() {
                    self.state.pose = Pose {
                        position_m: s.position_m,
                        attitude: s.attitude,
                    };
                }
            }
            Phase::Offboard => {
                let timeout_s = offboard.config().setpoint_timeout_s;
                transitions.push(self.hold(
                    now_ns,
                    Cause::OffboardLost,
                    format!("no offboard setpoint for {timeout_s} s: holding"),
                ));
            }
            Phase::Hold if self.state.cause == Cause::OffboardLost => {
                let held_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
                if held_s >= offboard.config().loss_hold_s {
                    transitions.push(self.land(
                        now_ns,
                        Cause::OffboardLost,
                        format!("offboard lost for {held_s:.2} s: landing"),
                    ));
                }
            }
            _ => {}
        }
    }

    /// The take-off's end: a hold at the height reached.
    fn fly_takeoff(&mut self, now_ns: u64, transitions: &mut Vec<Transition>) {
        if self.state.phase != Phase::Takeoff {
            return;
        }
        let t_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        let (_, done) = climb_sample(
            self.state.pose,
            self.state.takeoff_target_z_m,
            self.config.takeoff_speed_m_s,
            t_s,
        );
        if done {
            let height_m = self.state.armed_position_m.z - self.state.takeoff_target_z_m;
            transitions.push(self.hold(
                now_ns,
                Cause::Commanded,
                format!("take-off done: holding {height_m:.2} m above where it armed"),
            ));
        }
    }

    /// Where a return to launch from `pose` goes: above where the vehicle armed, at the height
    /// it flies.
    fn return_target(&self, pose: &Pose) -> Vector3<f64> {
        let home = self.state.armed_position_m;
        Vector3::new(home.x, home.y, pose.position_m.z)
    }

    /// The return's end: a landing above home.
    fn fly_return(&mut self, now_ns: u64, transitions: &mut Vec<Transition>) {
        if self.state.phase != Phase::Return {
            return;
        }
        let t_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        let target_m = self.return_target(&self.state.pose);
        let (_, done) = line_sample(self.state.pose, target_m, self.config.return_speed_m_s, t_s);
        if done {
            transitions.push(self.land(
                now_ns,
                Cause::Commanded,
                "returned above where it armed: landing".into(),
            ));
        }
    }

    /// The setpoint of the current phase at `now_ns`.
    fn sample(&self, now_ns: u64) -> PoseSample {
        let at_rest = |pose: Pose, scored: bool| PoseSample {
            position_m: pose.position_m,
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
            attitude: pose.attitude,
            body_rate_rad_s: Vector3::zeros(),
            scored,
            finished: false,
            // A hold or a landing flies position only: whatever pushed stops pushing.
            contact: None,
        };
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        match self.state.phase {
            Phase::Disarmed => at_rest(self.state.pose, false),
            Phase::Mission => self.trajectory.sample(self.mission_time_s(now_ns)),
            Phase::Hold => {
                let scored = self.trajectory.sample(self.state.held_mission_s).scored;
                at_rest(
                    self.state.pose,
                    scored && self.state.cause != Cause::StateLost,
                )
            }
            Phase::Offboard => self
                .offboard
                .as_ref()
                .and_then(Offboard::sample)
                .unwrap_or_else(|| at_rest(self.state.pose, false)),
            Phase::Land => landing_sample(
                &self.config,
                self.state.pose,
                self.state.armed_position_m.z,
                in_phase_s,
            ),
            Phase::Takeoff => {
                climb_sample(
                    self.state.pose,
                    self.state.takeoff_target_z_m,
                    self.config.takeoff_speed_m_s,
                    in_phase_s,
                )
                .0
            }
            Phase::Return => {
                line_sample(
                    self.state.pose,
                    self.return_target(&self.state.pose),
                    self.config.return_speed_m_s,
                    in_phase_s,
                )
                .0
            }
        }
    }
}
