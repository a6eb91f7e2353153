//! The flight state machine and its failsafe policy (after PX4's commander, navigator and land
//! detector): disarmed → mission → land → disarmed, with a hold between, and the reasons to
//! leave the mission.
//!
//! The machine sees the world only through an [`Observation`] per cycle: the newest state
//! estimate (in lockstep, the previous cycle's), whether the allocation has given up an
//! actuator, and whether a process it depends on is unhealthy. From it and the mission it
//! produces the cycle's pose setpoint, phase and flags. It never commands zero force in the
//! air: only `Disarmed` means idle rotors, and it is entered only on the ground (after a
//! touchdown, or before lift-off).
//!
//! Times: the scenario's keyframes and scored window are on the mission clock, which starts
//! at arming and stops while the vehicle holds; `arm_at_s` and faults are on the stack clock,
//! from the first cycle.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::offboard::Offboard;
use crate::trajectory::{PoseSample, Trajectory};
use voliro_runtime::prelude::interfaces::{GcsCommandKind, GcsCommandResult};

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
    /// ...for this long, s.
    pub touchdown_s: f64,
    /// Lift-off: the estimate is this far above where the vehicle armed, m.
    pub liftoff_height_m: f64,
    /// Dead reckoning (no mocap) is held for this long before landing, s.
    pub mocap_loss_hold_s: f64,
    /// A failed actuator is held on for this long before landing, s.
    pub actuator_failure_hold_s: f64,
    /// An unhealthy process is waited for this long before landing, s.
    pub unhealthy_hold_s: f64,
    /// An estimate older than this is not used: it is treated as unusable, s.
    pub estimate_max_age_s: f64,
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
            ("liftoff_height_m", self.liftoff_height_m),
            ("estimate_max_age_s", self.estimate_max_age_s),
        ];
        let non_negative = [
            ("mocap_loss_hold_s", self.mocap_loss_hold_s),
            ("actuator_failure_hold_s", self.actuator_failure_hold_s),
            ("unhealthy_hold_s", self.unhealthy_hold_s),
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
    /// Not propagated, not fused, or faulted: do not fly on it.
    Unusable,
}

/// The newest estimate, as the commander needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateView {
    /// The cycle it belongs to, ns.
    pub cycle_stamp_ns: u64,
    pub quality: EstimateQuality,
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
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
    ProcessUnhealthy,
    ActuatorFailed,
    MocapLost,
    EstimateUnusable,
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
    /// The flight has ended: landed and disarmed after a mission.
    pub finished: bool,
    /// Stack time of the first cycle, ns.
    pub stack_start_ns: Option<u64>,
    /// Stack time at which mission time 0 lies, ns (moved on by every hold).
    pub mission_origin_ns: u64,
    /// Mission time at which a hold began, s (the mission resumes from there).
    pub held_mission_s: f64,
    /// When the current phase began, ns.
    pub phase_start_ns: u64,
    /// The pose held (Hold, Disarmed) or the landing's start (Land).
    pub pose: Pose,
    /// Where the vehicle armed, for lift-off.
    pub armed_position_m: Vector3<f64>,
    /// Since when the touchdown conditions have held, ns.
    pub touchdown_since_ns: Option<u64>,
}

impl FlightState {
    fn initial(pose: Pose) -> Self {
        Self {
            phase: Phase::Disarmed,
            cause: Cause::None,
            armed: false,
            in_air: false,
            finished: false,
            stack_start_ns: None,
            mission_origin_ns: 0,
            held_mission_s: 0.0,
            phase_start_ns: 0,
            pose,
            armed_position_m: pose.position_m,
            touchdown_since_ns: None,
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
    trajectory: Trajectory,
    /// Stack time after the first cycle at which to arm, ns.
    arm_after_ns: u64,
    state: FlightState,
    /// The ground station's setpoints; None: offboard is not configured.
    offboard: Option<Offboard>,
    /// Offboard has been flown this flight: a failsafe hold that clears goes on holding rather
    /// than jump back to the mission.
    offboard_flown: bool,
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl Flight {
    /// Both must have been validated.
    pub fn new(config: FlightConfig, trajectory: Trajectory) -> Self {
        let first = trajectory.sample(0.0);
        let arm_after_ns = (trajectory.scenario().arm_at_s * 1e9).round() as u64;
        Self {
            config,
            trajectory,
            arm_after_ns,
            state: FlightState::initial(Pose {
                position_m: first.position_m,
                attitude: first.attitude,
            }),
            offboard: None,
            offboard_flown: false,
        }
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

    /// Continues from another instance's state (a hot-swap, a restart). The offboard
    /// reference is not handed over: a successor of an instance in offboard holds there.
    pub fn restore(&mut self, mut state: FlightState) {
        if state.phase == Phase::Offboard {
            state.phase = Phase::Hold;
            state.cause = Cause::Commanded;
            self.offboard_flown = true;
        }
        self.state = state;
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

    fn disarm(&mut self, now_ns: u64, why: String) -> Transition {
        self.state.pose = self.current_pose(now_ns);
        self.state.armed = false;
        self.state.in_air = false;
        let cause = self.state.cause;
        let after_flight = self.state.phase != Phase::Disarmed;
        let transition = self.enter(now_ns, Phase::Disarmed, cause, why);
        self.state.finished |= after_flight;
        transition
    }

    /// Advances the machine to cycle `now_ns` and gives its output, with the transitions it
    /// made (at most a few, for the log).
    pub fn step(&mut self, now_ns: u64, seen: &Observation) -> (FlightOutput, Vec<Transition>) {
        let mut transitions = Vec::new();
        let start_ns = *self.state.stack_start_ns.get_or_insert(now_ns);
        let config = self.config.clone();
        let estimate = seen.estimate.filter(|e| {
            seconds(now_ns.saturating_sub(e.cycle_stamp_ns)) <= config.estimate_max_age_s
        });
        let quality = estimate.map_or(EstimateQuality::Unusable, |e| e.quality);

        // Arming: at its time, once the estimate can be flown on (a pre-arm check), and never
        // again after a flight.
        if self.state.phase == Phase::Disarmed
            && !self.state.finished
            && now_ns.saturating_sub(start_ns) >= self.arm_after_ns
        {
            if let (Some(e), EstimateQuality::Usable) = (estimate, quality) {
                self.state.armed = true;
                self.state.armed_position_m = e.position_m;
                self.state.mission_origin_ns = now_ns;
                transitions.push(self.enter(
                    now_ns,
                    Phase::Mission,
                    Cause::None,
                    "armed: the mission clock starts".into(),
                ));
            }
        }

        // Lift-off, seen on the estimate.
        if self.state.armed && !self.state.in_air {
            if let Some(e) = estimate.filter(|_| quality != EstimateQuality::Unusable) {
                let climbed_m = self.state.armed_position_m.z - e.position_m.z;
                if climbed_m > config.liftoff_height_m {
                    self.state.in_air = true;
                }
            }
        }

        if self.state.armed {
            self.fly_offboard(now_ns, &mut transitions);
            self.failsafe(now_ns, quality, seen, &mut transitions);
        }
        if self.state.phase == Phase::Land {
            self.watch_touchdown(now_ns, estimate, quality, &mut transitions);
        }

        let mut sample = self.sample(now_ns);
        sample.finished = self.state.finished;
        let output = FlightOutput {
            sample,
            phase: self.state.phase,
            cause: self.state.cause,
            armed: self.state.armed,
            in_air: self.state.in_air,
        };
        (output, transitions)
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

    /// The ground station's command, at `now_ns`: whether it was carried out, and the
    /// transitions. Nothing here may drop the vehicle: a disarm is refused in the air.
    pub fn command(
        &mut self,
        now_ns: u64,
        kind: GcsCommandKind,
        estimate: Option<&EstimateView>,
    ) -> (GcsCommandResult, Vec<Transition>) {
        let max_age_s = self.config.estimate_max_age_s;
        let usable = estimate.filter(|e| {
            e.quality == EstimateQuality::Usable
                && seconds(now_ns.saturating_sub(e.cycle_stamp_ns)) <= max_age_s
        });
        let estimate_usable = usable.is_some();
        let phase = self.state.phase;
        let in_air = self.state.in_air;
        let mut transitions = Vec::new();
        let accepted = match kind {
            GcsCommandKind::Arm => {
                if let (Phase::Disarmed, false, Some(e)) = (phase, self.state.finished, usable) {
                    self.state.armed = true;
                    self.state.armed_position_m = e.position_m;
                    self.state.mission_origin_ns = now_ns;
                    transitions.push(self.enter(
                        now_ns,
                        Phase::Mission,
                        Cause::None,
                        "armed by the ground station: the mission clock starts".into(),
                    ));
                    true
                } else {
                    self.state.armed
                }
            }
            GcsCommandKind::Disarm => {
                if !in_air && phase != Phase::Disarmed {
                    transitions.push(self.disarm(now_ns, "disarmed by the ground station".into()));
                }
                !in_air
            }
            GcsCommandKind::Hold | GcsCommandKind::OffboardStop => match phase {
                Phase::Mission | Phase::Offboard => {
                    transitions.push(self.hold(
                        now_ns,
                        Cause::Commanded,
                        format!("{kind:?} from the ground station"),
                    ));
                    true
                }
                Phase::Hold => true,
                _ => false,
            },
            GcsCommandKind::Land => match phase {
                Phase::Mission | Phase::Hold | Phase::Offboard if in_air => {
                    transitions.push(self.land(
                        now_ns,
                        Cause::Commanded,
                        "landing on the ground station's command".into(),
                    ));
                    true
                }
                Phase::Land => true,
                _ => false,
            },
            GcsCommandKind::OffboardStart => {
                let can = in_air
                    && estimate_usable
                    && matches!(phase, Phase::Mission | Phase::Hold | Phase::Offboard)
                    && self.offboard.as_ref().is_some_and(|o| o.fresh(now_ns));
                if can && phase != Phase::Offboard {
                    let from = self.sample(now_ns);
                    if phase == Phase::Mission {
                        self.state.held_mission_s = self.mission_time_s(now_ns);
                    }
                    if let Some(o) = self.offboard.as_mut() {
                        o.start(now_ns, &from);
                    }
                    self.offboard_flown = true;
                    transitions.push(self.enter(
                        now_ns,
                        Phase::Offboard,
                        Cause::None,
                        "offboard: flying the ground station's setpoints".into(),
                    ));
                }
                can
            }
            GcsCommandKind::None => false,
        };
        let result = if accepted {
            GcsCommandResult::Accepted
        } else {
            GcsCommandResult::Denied
        };
        (result, transitions)
    }

    /// The failsafe policy: what to do about the estimate, the actuators, the processes and
    /// the mission's end. ARCHITECTURE.md has it as a table.
    fn failsafe(
        &mut self,
        now_ns: u64,
        quality: EstimateQuality,
        seen: &Observation,
        transitions: &mut Vec<Transition>,
    ) {
        let config = &self.config;
        let phase = self.state.phase;
        let cause = self.state.cause;
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));

        // Nothing to fly on.
        if quality == EstimateQuality::Unusable {
            if !self.state.in_air {
                transitions.push(self.disarm(
                    now_ns,
                    "the estimate is not usable and the vehicle is on the ground: disarmed".into(),
                ));
            } else if cause < Cause::EstimateUnusable || phase != Phase::Land {
                transitions.push(self.land(
                    now_ns,
                    Cause::EstimateUnusable,
                    "the estimate is not usable: blind landing".into(),
                ));
            }
            return;
        }

        // Dead reckoning: hold, then land; mocap back during the hold resumes the mission.
        if quality == EstimateQuality::DeadReckoning {
            match phase {
                Phase::Mission | Phase::Offboard => transitions.push(self.hold(
                    now_ns,
                    Cause::MocapLost,
                    "mocap lost: holding on dead reckoning".into(),
                )),
                Phase::Hold
                    if cause <= Cause::MocapLost && in_phase_s >= config.mocap_loss_hold_s =>
                {
                    transitions.push(self.land(
                        now_ns,
                        Cause::MocapLost,
                        format!("mocap lost for {in_phase_s:.2} s: landing"),
                    ))
                }
                _ => {}
            }
        } else if phase == Phase::Hold && cause == Cause::MocapLost {
            transitions.push(self.resume(now_ns, "mocap is back: the mission resumes".into()));
        }

        if let Some(what) = &seen.actuator_failed {
            let phase = self.state.phase;
            let cause = self.state.cause;
            let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
            match phase {
                Phase::Mission | Phase::Offboard => transitions.push(self.hold(
                    now_ns,
                    Cause::ActuatorFailed,
                    format!("{what}: holding"),
                )),
                Phase::Hold
                    if cause <= Cause::ActuatorFailed
                        && in_phase_s >= self.config.actuator_failure_hold_s =>
                {
                    transitions.push(self.land(
                        now_ns,
                        Cause::ActuatorFailed,
                        format!("{what}: landing"),
                    ))
                }
                _ => {}
            }
        }

        let phase = self.state.phase;
        let cause = self.state.cause;
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        match &seen.unhealthy {
            Some(what) => match phase {
                Phase::Mission | Phase::Offboard => transitions.push(self.hold(
                    now_ns,
                    Cause::ProcessUnhealthy,
                    format!("{what}: holding"),
                )),
                Phase::Hold
                    if cause == Cause::ProcessUnhealthy
                        && in_phase_s >= self.config.unhealthy_hold_s =>
                {
                    transitions.push(self.land(
                        now_ns,
                        Cause::ProcessUnhealthy,
                        format!("{what} for {in_phase_s:.2} s: landing"),
                    ))
                }
                _ => {}
            },
            None if phase == Phase::Hold && cause == Cause::ProcessUnhealthy => {
                transitions.push(self.resume(now_ns, "healthy again: the mission resumes".into()))
            }
            None => {}
        }

        // The mission's end.
        let scenario = self.trajectory.scenario();
        if self.state.phase == Phase::Mission
            && !scenario.endless
            && self.mission_time_s(now_ns) >= scenario.duration_s()
        {
            transitions.push(self.land(
                now_ns,
                Cause::MissionFinished,
                "the mission's last keyframe is flown: landing".into(),
            ));
        }
    }

    fn resume(&mut self, now_ns: u64, why: String) -> Transition {
        if self.offboard_flown {
            // The mission was left for offboard: jumping back to it is nobody's wish.
            return self.enter(
                now_ns,
                Phase::Hold,
                Cause::Commanded,
                format!("{why}; after offboard: holding"),
            );
        }
        let held_ns = (self.state.held_mission_s * 1e9).round() as u64;
        self.state.mission_origin_ns = now_ns.saturating_sub(held_ns);
        self.enter(now_ns, Phase::Mission, Cause::None, why)
    }

    /// Touchdown (PX4's land detector, in two conditions): the setpoint has descended past the
    /// estimate, which no longer falls. Blind, it cannot be seen, and the commander does not
    /// guess: a disarm in the air would drop the vehicle. The blind descent goes on until the
    /// estimate is usable again or the operator (or the flight controller's own land detector)
    /// disarms.
    fn watch_touchdown(
        &mut self,
        now_ns: u64,
        estimate: Option<EstimateView>,
        quality: EstimateQuality,
        transitions: &mut Vec<Transition>,
    ) {
        if quality == EstimateQuality::Unusable {
            return;
        }
        let Some(e) = estimate else { return };
        let setpoint_z_m = self.sample(now_ns).position_m.z;
        let stopped = setpoint_z_m - e.position_m.z > self.config.touchdown_gap_m
            && e.velocity_m_s.z.abs() < self.config.touchdown_speed_m_s;
        if !stopped {
            self.state.touchdown_since_ns = None;
            return;
        }
        let since_ns = *self.state.touchdown_since_ns.get_or_insert(now_ns);
        if seconds(now_ns - since_ns) >= self.config.touchdown_s {
            transitions.push(self.disarm(now_ns, "touchdown: disarmed".into()));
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
        match self.state.phase {
            Phase::Disarmed => at_rest(self.state.pose, false),
            Phase::Mission => self.trajectory.sample(self.mission_time_s(now_ns)),
            Phase::Hold => {
                let scored = self.trajectory.sample(self.state.held_mission_s).scored;
                at_rest(self.state.pose, scored)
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
                seconds(now_ns.saturating_sub(self.state.phase_start_ns)),
            ),
        }
    }
}

/// The level attitude with the same heading: for the paper's zxy angles, the yaw is read off
/// the body y axis, which no pitch moves; at 90° roll, off the body x axis.
pub fn level_attitude(attitude: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let y_w = attitude * Vector3::y();
    let yaw_rad = if y_w.xy().norm() > 1e-3 {
        (-y_w.x).atan2(y_w.y)
    } else {
        let x_w = attitude * Vector3::x();
        x_w.y.atan2(x_w.x)
    };
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad)
}

/// A landing `t_s` after it began from `start`: first the attitude levels on a minimum-jerk
/// slerp at the mean rate `level_rate_rad_s`, holding the position; then the setpoint descends,
/// its speed rising to `land_speed_m_s` on a smoothstep ramp (so the acceleration feed-forward
/// starts at zero), and on for as long as the landing lasts.
///
/// The descent is fast down to `land_slow_height_m` above `ground_z_m` (where the vehicle
/// armed) and slow from there, as PX4's MPC_LAND_ALT: the touchdown at `land_slow_speed_m_s`
/// is an impulse the IMU must see within its range (0.1 m/s in a 1 ms sample is 100 m/s², the
/// accelerometer reads up to 157).
pub fn landing_sample(config: &FlightConfig, start: Pose, ground_z_m: f64, t_s: f64) -> PoseSample {
    let level = level_attitude(&start.attitude);
    let delta = start.attitude.inverse() * level;
    let angle_rad = delta.angle();
    let level_s = angle_rad / config.level_rate_rad_s;
    let (attitude, body_rate_rad_s) = if t_s < level_s {
        let tau = t_s / level_s;
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let ds = 30.0 * tau * tau * (1.0 - 2.0 * tau + tau * tau) / level_s;
        let axis = delta.axis().unwrap_or(Vector3::z_axis());
        // The slerp turns about one body axis: its body rate is that axis times the angle's
        // rate.
        (
            start.attitude * UnitQuaternion::from_axis_angle(&axis, s * angle_rad),
            axis.into_inner() * angle_rad * ds,
        )
    } else {
        (level, Vector3::zeros())
    };
    let descent_s = (t_s - level_s).max(0.0);
    // NED: the slow-down height above the ground the vehicle armed on.
    let fast_m = ((ground_z_m - config.land_slow_height_m) - start.position_m.z).max(0.0);
    let (down_m, speed_m_s, accel_m_s2) = descent_profile(config, fast_m, descent_s);
    PoseSample {
        position_m: start.position_m + Vector3::new(0.0, 0.0, down_m),
        velocity_m_s: Vector3::new(0.0, 0.0, speed_m_s),
        acceleration_m_s2: Vector3::new(0.0, 0.0, accel_m_s2),
        attitude,
        body_rate_rad_s,
        scored: false,
        finished: false,
        contact: None,
    }
}

/// A smoothstep change of speed from `from` to `to` over `ramp_s`, then `to` on: `t_s` into
/// it, the distance covered, the speed and the acceleration.
fn speed_ramp(from: f64, to: f64, ramp_s: f64, t_s: f64) -> (f64, f64, f64) {
    let x = (t_s / ramp_s).clamp(0.0, 1.0);
    let dv = to - from;
    // ∫₀ˣ (3u² − 2u³) du = x³ − x⁴/2.
    let distance = from * t_s.min(ramp_s)
        + dv * ramp_s * (x * x * x - 0.5 * x * x * x * x)
        + to * (t_s - ramp_s).max(0.0);
    (
        distance,
        from + dv * x * x * (3.0 - 2.0 * x),
        dv * 6.0 * x * (1.0 - x) / ramp_s,
    )
}

/// The descent `t_s` after it began: the distance down, the speed and the acceleration. The
/// speed ramps up to `land_speed_m_s`, cruises, and ramps down to `land_slow_speed_m_s` so
/// that the slow part begins after `fast_m`; a descent too short for the fast speed ramps to
/// a lower one.
pub fn descent_profile(config: &FlightConfig, fast_m: f64, t_s: f64) -> (f64, f64, f64) {
    let (slow, ramp_s) = (config.land_slow_speed_m_s, config.land_ramp_s);
    // Ramping up to v and down to the slow speed covers v r / 2 + (v + slow) r / 2.
    let peak = config
        .land_speed_m_s
        .min(fast_m / ramp_s - 0.5 * slow)
        .max(slow);
    let ramps_m = 0.5 * peak * ramp_s + 0.5 * (peak + slow) * ramp_s;
    let cruise_s = ((fast_m - ramps_m) / peak).max(0.0);
    if peak <= slow {
        return speed_ramp(0.0, slow, ramp_s, t_s);
    }
    if t_s < ramp_s {
        return speed_ramp(0.0, peak, ramp_s, t_s);
    }
    let up_m = 0.5 * peak * ramp_s;
    if t_s < ramp_s + cruise_s {
        return (up_m + peak * (t_s - ramp_s), peak, 0.0);
    }
    let (d, v, a) = speed_ramp(peak, slow, ramp_s, t_s - ramp_s - cruise_s);
    (up_m + peak * cruise_s + d, v, a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Keyframe, Scenario};
    use crate::trajectory::euler_zxy_to_quaternion;

    const MS: u64 = 1_000_000;

    fn config() -> FlightConfig {
        toml::from_str::<crate::CommanderConfig>(include_str!("../../../config/commander.toml"))
            .expect("the shipped commander.toml parses")
            .flight
    }

    /// Ground at z = −0.15, climb to −1.5 by 5 s, hold to 10 s.
    fn flight(arm_at_s: f64) -> Flight {
        let k = |t_s, z| Keyframe {
            t_s,
            position_m: [0.0, 0.0, z],
            yaw_roll_pitch_deg: [0.0, 0.0, 0.0],
            push_direction_w: None,
            push_force_n: 0.0,
        };
        let scenario = Scenario {
            description: String::new(),
            scored_from_s: 6.0,
            scored_until_s: 10.0,
            keyframes: vec![k(0.0, -0.15), k(2.0, -0.15), k(5.0, -1.5), k(10.0, -1.5)],
            endless: false,
            arm_at_s,
            faults: vec![],
            contact: None,
        };
        scenario.validate().unwrap();
        Flight::new(config(), Trajectory::new(scenario))
    }

    /// An estimate exactly on the setpoint of the previous cycle, at rest.
    fn on_track(at: Vector3<f64>, cycle_ns: u64, quality: EstimateQuality) -> Observation {
        Observation {
            estimate: Some(EstimateView {
                cycle_stamp_ns: cycle_ns,
                quality,
                position_m: at,
                velocity_m_s: Vector3::zeros(),
            }),
            ..Default::default()
        }
    }

    /// Flies from `from_ns` to `to_ns` in 1 ms cycles with an estimate that follows the
    /// setpoint (stopping at the ground, z = −0.15), returning the last output.
    fn fly(
        f: &mut Flight,
        from_ns: u64,
        to_ns: u64,
        quality: impl Fn(u64) -> EstimateQuality,
    ) -> FlightOutput {
        let mut at = f.sample(from_ns).position_m;
        let mut last = None;
        let mut now = from_ns;
        while now <= to_ns {
            let seen = on_track(at, now.saturating_sub(MS), quality(now));
            let (out, _) = f.step(now, &seen);
            at = out.sample.position_m;
            at.z = at.z.min(-0.15);
            last = Some(out);
            now += MS;
        }
        last.unwrap()
    }

    #[test]
    fn it_waits_disarmed_and_the_mission_clock_starts_at_arming() {
        let mut f = flight(3.0);
        let out = fly(&mut f, 0, 2_999 * MS, |_| EstimateQuality::Usable);
        assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
        fly(&mut f, 3_000 * MS, 3_000 * MS, |_| EstimateQuality::Usable);
        assert_eq!(f.state().phase, Phase::Mission);
        // 4 s of mission time later the setpoint is the trajectory's at 4 s, not at 7 s.
        let out = fly(&mut f, 3_001 * MS, 7_000 * MS, |_| EstimateQuality::Usable);
        let expected = Trajectory::new(f.trajectory.scenario().clone()).sample(4.0);
        assert!((out.sample.position_m - expected.position_m).norm() < 1e-9);
        assert!(out.in_air, "it lifted off during the climb");
    }

    #[test]
    fn it_does_not_arm_on_an_estimate_it_cannot_fly_on() {
        let mut f = flight(0.0);
        let out = fly(&mut f, 0, 1_000 * MS, |_| EstimateQuality::Unusable);
        assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
        let out = fly(&mut f, 1_001 * MS, 1_001 * MS, |_| EstimateQuality::Usable);
        assert_eq!((out.phase, out.armed), (Phase::Mission, true));
    }

    #[test]
    fn the_end_of_the_mission_lands_and_disarms_on_the_ground_and_only_there() {
        let mut f = flight(0.0);
        let out = fly(&mut f, 0, 10_000 * MS, |_| EstimateQuality::Usable);
        assert_eq!(
            (out.phase, out.cause),
            (Phase::Land, Cause::MissionFinished)
        );
        let mut now = 10_001 * MS;
        let mut at = out.sample.position_m;
        let mut previous_z = at.z;
        loop {
            let (out, _) = f.step(now, &on_track(at, now - MS, EstimateQuality::Usable));
            if out.phase == Phase::Disarmed {
                assert!(out.sample.finished && !out.armed && !out.in_air);
                // Disarmed only once the setpoint has gone past the ground.
                assert!(at.z >= -0.15 - 1e-9 && out.sample.position_m.z > -0.15);
                break;
            }
            assert!(out.armed, "armed in the air");
            assert!(
                out.sample.position_m.z >= previous_z - 1e-12,
                "it only descends"
            );
            previous_z = out.sample.position_m.z;
            at = out.sample.position_m;
            at.z = at.z.min(-0.15);
            now += MS;
            assert!(now < 30_000 * MS, "no touchdown");
        }
        // 1.35 m: 1.05 m fast (0.4 m/s with its ramps) and 0.3 m slow at 0.1 m/s, then the
        // touchdown's 0.1 m gap at 0.1 m/s plus 0.5 s.
        let landing_s = (now - 10_000 * MS) as f64 * 1e-9;
        assert!((6.0..8.5).contains(&landing_s), "{landing_s} s");
    }

    #[test]
    fn mocap_lost_holds_then_lands_and_mocap_back_in_time_resumes_where_it_held() {
        let mut f = flight(0.0);
        fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
        let held = f.sample(6_000 * MS).position_m;
        let out = fly(&mut f, 6_001 * MS, 8_000 * MS, |_| {
            EstimateQuality::DeadReckoning
        });
        assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::MocapLost));
        assert!((out.sample.position_m - held).norm() < 1e-12);
        // Back after 2 s (< 3 s): the mission goes on from 6 s of mission time.
        let out = fly(&mut f, 8_001 * MS, 8_001 * MS, |_| EstimateQuality::Usable);
        assert_eq!(out.phase, Phase::Mission);
        let out = fly(&mut f, 8_002 * MS, 11_990 * MS, |_| EstimateQuality::Usable);
        assert_eq!(
            out.phase,
            Phase::Mission,
            "about 4 s after resuming at 6 s: not yet 10 s of mission"
        );
        let out = fly(&mut f, 11_991 * MS, 12_010 * MS, |_| {
            EstimateQuality::Usable
        });
        assert_eq!(
            (out.phase, out.cause),
            (Phase::Land, Cause::MissionFinished)
        );

        let mut f = flight(0.0);
        fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
        let out = fly(&mut f, 6_001 * MS, 9_002 * MS, |_| {
            EstimateQuality::DeadReckoning
        });
        assert_eq!((out.phase, out.cause), (Phase::Land, Cause::MocapLost));
        let out = fly(&mut f, 9_003 * MS, 9_100 * MS, |_| EstimateQuality::Usable);
        assert_eq!(out.phase, Phase::Land, "a landing is not taken back");
    }

    #[test]
    fn an_unusable_estimate_lands_blind_in_the_air_and_disarms_on_the_ground() {
        let mut f = flight(0.0);
        fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
        let out = fly(&mut f, 6_001 * MS, 6_001 * MS, |_| {
            EstimateQuality::Unusable
        });
        assert_eq!(
            (out.phase, out.cause, out.armed),
            (Phase::Land, Cause::EstimateUnusable, true)
        );
        // Blind, the touchdown cannot be seen: it never disarms on a guess.
        let out = fly(&mut f, 6_002 * MS, 66_000 * MS, |_| {
            EstimateQuality::Unusable
        });
        assert!(out.armed && out.phase == Phase::Land);
        // The estimate back: the landing goes on to a touchdown it can see.
        let out = fly(&mut f, 66_001 * MS, 90_000 * MS, |_| {
            EstimateQuality::Usable
        });
        assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));

        // Before lift-off an unusable estimate just disarms.
        let mut f = flight(0.0);
        fly(&mut f, 0, 500 * MS, |_| EstimateQuality::Usable);
        let out = fly(&mut f, 501 * MS, 501 * MS, |_| EstimateQuality::Unusable);
        assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    }

    #[test]
    fn an_estimate_too_old_is_unusable() {
        let mut f = flight(0.0);
        fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
        let stale = on_track(
            Vector3::new(0.0, 0.0, -1.5),
            6_000 * MS,
            EstimateQuality::Usable,
        );
        let (out, _) = f.step(6_000 * MS + 51 * MS, &stale);
        assert_eq!(out.cause, Cause::EstimateUnusable);
    }

    #[test]
    fn an_actuator_failure_holds_then_lands() {
        let mut f = flight(0.0);
        fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
        let mut seen = on_track(
            f.sample(6_000 * MS).position_m,
            6_000 * MS,
            EstimateQuality::Usable,
        );
        seen.actuator_failed = Some("allocator: rotor 1 failed".into());
        let (out, _) = f.step(6_001 * MS, &seen);
        assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::ActuatorFailed));
        seen.estimate.as_mut().unwrap().cycle_stamp_ns = 11_000 * MS;
        let (out, _) = f.step(11_001 * MS, &seen);
        assert_eq!((out.phase, out.cause), (Phase::Land, Cause::ActuatorFailed));
    }

    #[test]
    fn the_descent_is_smooth_and_slows_where_it_should() {
        let c = config();
        let fast_m = 1.05;
        let dt = 1e-4;
        let mut slow_from_m = None;
        let mut previous = descent_profile(&c, fast_m, 0.0);
        assert_eq!(previous, (0.0, 0.0, 0.0));
        for k in 1..200_000 {
            let t = k as f64 * dt;
            let now = descent_profile(&c, fast_m, t);
            // Speed is the distance's derivative, acceleration the speed's.
            assert!(((now.0 - previous.0) / dt - 0.5 * (now.1 + previous.1)).abs() < 1e-6);
            assert!(((now.1 - previous.1) / dt - 0.5 * (now.2 + previous.2)).abs() < 1e-3);
            assert!(now.1 <= c.land_speed_m_s + 1e-12);
            if slow_from_m.is_none() && (now.1 - c.land_slow_speed_m_s).abs() < 1e-12 && t > 1.5 {
                slow_from_m = Some(now.0);
            }
            previous = now;
        }
        let slow_from_m = slow_from_m.expect("it reaches the slow speed");
        assert!((slow_from_m - fast_m).abs() < 1e-3, "{slow_from_m}");
        // A descent shorter than the ramps: never faster than it can slow from.
        let short = descent_profile(&c, 0.05, 10.0);
        assert!((short.1 - c.land_slow_speed_m_s).abs() < 1e-12);
    }

    #[test]
    fn levelling_keeps_the_heading() {
        for (yaw, roll, pitch) in [(0.7, 0.4, 1.2), (-2.0, -0.3, 3.0), (1.0, 0.0, -1.5)] {
            let q = euler_zxy_to_quaternion(yaw, roll, pitch);
            let level = level_attitude(&q);
            let expected = euler_zxy_to_quaternion(yaw, 0.0, 0.0);
            assert!(level.angle_to(&expected) < 1e-9, "{yaw} {roll} {pitch}");
        }
    }
}
