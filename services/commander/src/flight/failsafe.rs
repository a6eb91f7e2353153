//! The failsafe policy: what the armed vehicle does about its estimate, its actuators, the
//! processes it depends on, a lost state and the mission's end; and the touchdown that ends a
//! landing. ARCHITECTURE.md ("Failing safe") has it as a table.
//!
//! Every reaction is a hold or a landing: none stops the rotors in the air. The one disarm
//! here is on the ground, where the vehicle rests.

use super::{
    seconds, Cause, Contact, EstimateQuality, EstimateView, Flight, Observation, Phase, Transition,
};

/// How many times in a flight an actuator failure that cleared in its failsafe hold resumes
/// the mission; the next one lands, as one that does not clear within `actuator_failure_hold_s`.
pub(super) const MAX_ACTUATOR_RESUMES: u32 = 3;

/// The phases in which the vehicle follows a reference that a failsafe interrupts with a hold.
fn flying_a_reference(phase: Phase) -> bool {
    matches!(
        phase,
        Phase::Mission | Phase::Offboard | Phase::Takeoff | Phase::Return
    )
}

impl Flight {
    pub(super) fn failsafe(
        &mut self,
        now_ns: u64,
        quality: EstimateQuality,
        seen: &Observation,
        transitions: &mut Vec<Transition>,
    ) {
        let phase = self.state.phase;
        let cause = self.state.cause;
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));

        // Nothing to fly on.
        if quality == EstimateQuality::Unusable {
            if !self.state.in_air {
                let why = "the estimate is not usable and the vehicle is on the ground: disarmed";
                transitions.push(self.disarm(now_ns, cause, why.into()));
            } else if cause < Cause::EstimateUnusable || phase != Phase::Land {
                transitions.push(self.land(
                    now_ns,
                    Cause::EstimateUnusable,
                    "the estimate is not usable: blind landing".into(),
                ));
            }
            return;
        }

        // A stall (the estimator's, or the machine's): nothing new is known, so nothing else
        // can be judged. Hold what is flown until a fresh estimate comes; if none comes
        // within `estimate_lost_s` the estimate is unusable (above).
        if quality == EstimateQuality::Stale {
            if flying_a_reference(phase) {
                let max_age_s = self.config.estimate_max_age_s;
                transitions.push(self.hold(
                    now_ns,
                    Cause::EstimateStale,
                    format!("no estimate newer than {max_age_s} s: holding"),
                ));
            }
            return;
        }
        if phase == Phase::Hold && cause == Cause::EstimateStale {
            transitions.push(self.resume(now_ns, "the estimate is fresh again".into()));
        }

        // Started in the air with no state: hold where it is, then land.
        if self.state.phase == Phase::Hold
            && self.state.cause == Cause::StateLost
            && in_phase_s >= self.config.state_lost_hold_s
        {
            transitions.push(self.land(
                now_ns,
                Cause::StateLost,
                format!("no state to resume for {in_phase_s:.2} s: landing"),
            ));
        }

        self.react_to_dead_reckoning(now_ns, quality, transitions);
        self.react_to_actuators(now_ns, seen, transitions);
        self.react_to_processes(now_ns, seen, transitions);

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

    /// Dead reckoning: hold, then land; mocap back during the hold resumes the mission.
    fn react_to_dead_reckoning(
        &mut self,
        now_ns: u64,
        quality: EstimateQuality,
        transitions: &mut Vec<Transition>,
    ) {
        let (phase, cause) = (self.state.phase, self.state.cause);
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        if quality == EstimateQuality::DeadReckoning {
            match phase {
                p if flying_a_reference(p) => transitions.push(self.hold(
                    now_ns,
                    Cause::MocapLost,
                    "mocap lost: holding on dead reckoning".into(),
                )),
                Phase::Hold
                    if cause <= Cause::MocapLost && in_phase_s >= self.config.mocap_loss_hold_s =>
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
    }

    fn react_to_actuators(
        &mut self,
        now_ns: u64,
        seen: &Observation,
        transitions: &mut Vec<Transition>,
    ) {
        let (phase, cause) = (self.state.phase, self.state.cause);
        let Some(what) = &seen.actuator_failed else {
            // The allocator uses an actuator again only after it has been healthy for its
            // readmission time (a tilt drive that lost one answer to a latency spike, a rotor
            // whose speed came back). Holding on for ever after that ended the flight in a
            // hold: every emulated-hardware hover that lost one serial answer. A vehicle whose
            // actuators keep failing lands instead.
            if phase == Phase::Hold && cause == Cause::ActuatorFailed {
                if self.actuator_resumes < MAX_ACTUATOR_RESUMES {
                    self.actuator_resumes += 1;
                    transitions.push(self.resume(
                        now_ns,
                        "the actuators are healthy again: the mission resumes".into(),
                    ));
                } else {
                    transitions.push(self.land(
                        now_ns,
                        Cause::ActuatorFailed,
                        format!(
                            "the actuators failed and recovered {MAX_ACTUATOR_RESUMES} times: landing"
                        ),
                    ));
                }
            }
            return;
        };
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        match phase {
            p if flying_a_reference(p) => transitions.push(self.hold(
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

    fn react_to_processes(
        &mut self,
        now_ns: u64,
        seen: &Observation,
        transitions: &mut Vec<Transition>,
    ) {
        let (phase, cause) = (self.state.phase, self.state.cause);
        let in_phase_s = seconds(now_ns.saturating_sub(self.state.phase_start_ns));
        match &seen.unhealthy {
            Some(what) => match phase {
                p if flying_a_reference(p) => transitions.push(self.hold(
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
    }

    /// A failsafe hold that cleared: back to the mission where it held, unless the mission
    /// was left for the operator's flying (offboard, a take-off): then it goes on holding.
    pub(super) fn resume(&mut self, now_ns: u64, why: String) -> Transition {
        if self.operator_flown {
            return self.enter(
                now_ns,
                Phase::Hold,
                Cause::Commanded,
                format!("{why}; after the operator's flying: holding"),
            );
        }
        let held_ns = (self.state.held_mission_s * 1e9).round() as u64;
        self.state.mission_origin_ns = now_ns.saturating_sub(held_ns);
        self.enter(now_ns, Phase::Mission, Cause::None, why)
    }

    /// A landing whose setpoint has got `land_max_lead_m` below a vehicle that does not
    /// follow (its forces refused and the weight carried instead, up in the air) waits for it:
    /// the descent's clock stops this cycle. Otherwise the setpoint runs down to the ground
    /// alone, and the position loop, given back, answers metres of error with a dive (the rotors
    /// stopped for 30 ms in the air after 5 s of garbage forces). Near the ground it never
    /// waits: the touchdown is seen by the setpoint passing the estimate.
    pub(super) fn wait_for_the_vehicle(&mut self, now_ns: u64, estimate: Option<&EstimateView>) {
        let (Some(e), Some(last_ns)) = (estimate, self.last_step_ns) else {
            return;
        };
        let lead_m = self.sample(now_ns).position_m.z - e.position_m.z;
        let height_m = self.state.armed_position_m.z - e.position_m.z;
        if lead_m > self.config.land_max_lead_m && height_m > self.config.touchdown_max_height_m {
            self.state.phase_start_ns += now_ns.saturating_sub(last_ns);
        }
    }

    /// Touchdown (PX4's land detector, in three conditions): the setpoint has descended past the
    /// estimate, which no longer falls, near the ground it armed on. Blind, it cannot be seen, and the commander does not
    /// guess: a disarm in the air would drop the vehicle. The blind descent goes on until the
    /// estimate is usable again or the operator (or the flight controller's own land detector)
    /// disarms.
    pub(super) fn watch_touchdown(
        &mut self,
        now_ns: u64,
        estimate: Option<EstimateView>,
        quality: EstimateQuality,
        transitions: &mut Vec<Transition>,
    ) {
        if matches!(quality, EstimateQuality::Unusable | EstimateQuality::Stale) {
            return;
        }
        let Some(e) = estimate else { return };
        let setpoint_z_m = self.sample(now_ns).position_m.z;
        let height_m = self.state.armed_position_m.z - e.position_m.z;
        let stopped = setpoint_z_m - e.position_m.z > self.config.touchdown_gap_m
            && e.velocity_m_s.z.abs() < self.config.touchdown_speed_m_s
            && height_m < self.config.touchdown_max_height_m;
        if !stopped {
            self.state.touchdown_since_ns = None;
            return;
        }
        let since_ns = *self.state.touchdown_since_ns.get_or_insert(now_ns);
        if seconds(now_ns - since_ns) >= self.config.touchdown_s {
            let cause = self.state.cause;
            transitions.push(self.disarm(now_ns, cause, "touchdown: disarmed".into()));
        }
    }

    /// A vehicle that fell lies on the ground with its rotors fighting it: position control
    /// asks for the setpoint far above, or the attitude controller for the attitude it lost.
    /// After lift-off, outside a landing (which has its own touchdown), lying there (within
    /// `touchdown_max_height_m` of where it armed, stopped) tilted over or far below its
    /// setpoint for `crash_detect_s` is a crash: it is disarmed, as PX4 does. Voliro flies at
    /// any attitude, but not tilted over a few centimetres above the ground.
    pub(super) fn watch_for_a_crash(
        &mut self,
        now_ns: u64,
        estimate: Option<EstimateView>,
        quality: EstimateQuality,
        transitions: &mut Vec<Transition>,
    ) {
        // Only on a mocap-fused estimate: a dead-reckoned one drifts, and a drift to the ground
        // with the vehicle still 1.5 m up (mocap lost, then a stall) would disarm it in the air.
        let judged = self.state.armed
            && self.state.in_air
            && self.state.phase != Phase::Takeoff
            && quality == EstimateQuality::Usable;
        let Some(e) = estimate.filter(|_| judged) else {
            self.lying_since_ns = None;
            return;
        };
        let height_m = self.state.armed_position_m.z - e.position_m.z;
        let below_setpoint_m = e.position_m.z - self.sample(now_ns).position_m.z;
        let body_up = e.attitude * nalgebra::Vector3::new(0.0, 0.0, -1.0);
        let tilt_deg = (-body_up.z).clamp(-1.0, 1.0).acos().to_degrees();
        let lying = height_m < self.config.touchdown_max_height_m
            && e.velocity_m_s.norm() < self.config.touchdown_speed_m_s
            && (tilt_deg > self.config.crash_tilt_deg
                || below_setpoint_m > self.config.crash_setpoint_gap_m);
        if !lying {
            self.lying_since_ns = None;
            return;
        }
        let since_ns = *self.lying_since_ns.get_or_insert(now_ns);
        if seconds(now_ns - since_ns) >= self.config.crash_detect_s {
            self.lying_since_ns = None;
            let why = format!(
                "crashed: on the ground ({height_m:.2} m up, tilted {tilt_deg:.0}°, {below_setpoint_m:.2} m below its setpoint) for {:.1} s: disarmed",
                self.config.crash_detect_s
            );
            tracing::error!(%why, "crash detected");
            transitions.push(self.disarm(now_ns, Cause::Crashed, why));
        }
    }

    /// This cycle's inertial view of ground contact ([`super::ground_contact`]). The mass is
    /// learned only in free flight: armed, clear of the ground on a usable estimate, not
    /// landing, and flying no contact task.
    pub(super) fn observe_contact(
        &mut self,
        now_ns: u64,
        estimate: Option<&EstimateView>,
        quality: EstimateQuality,
        seen: &Observation,
    ) -> Option<Contact> {
        self.ground_contact.as_ref()?;
        let clear_of_the_ground = estimate.is_some_and(|e| {
            self.state.armed_position_m.z - e.position_m.z > self.config.touchdown_max_height_m
        });
        let free_flight = self.state.armed
            && self.state.in_air
            && quality == EstimateQuality::Usable
            && clear_of_the_ground
            && !matches!(self.state.phase, Phase::Land | Phase::Disarmed)
            && self.sample(now_ns).contact.is_none();
        self.ground_contact
            .as_mut()?
            .observe(seen.inertial.as_ref(), free_flight)
    }

    /// While `judged`, how long the inertial view has shown the vehicle at rest with at least
    /// `threshold` of its weight carried by something, s; None, and the count restarts,
    /// otherwise. One count serves the blind touchdown and the blind crash: a step watches
    /// one or the other (Land or not).
    fn resting_for(
        &mut self,
        now_ns: u64,
        judged: bool,
        contact: Option<Contact>,
        threshold: f64,
    ) -> Option<(Contact, f64)> {
        let resting = contact.filter(|c| judged && c.at_rest && c.support_fraction >= threshold);
        let Some(c) = resting else {
            self.resting_since_ns = None;
            return None;
        };
        let since_ns = *self.resting_since_ns.get_or_insert(now_ns);
        Some((c, seconds(now_ns - since_ns)))
    }

    /// A landing the estimate cannot judge (dead reckoning, a stall, no estimate: the blind
    /// descent) has touched down when the IMU and the rotors show the vehicle at rest with
    /// something carrying `touchdown_support_fraction` of its weight, for `touchdown_s`. Before,
    /// a blind landing never ended: the rotors ran on the ground until the operator disarmed.
    pub(super) fn watch_blind_touchdown(
        &mut self,
        now_ns: u64,
        quality: EstimateQuality,
        contact: Option<Contact>,
        transitions: &mut Vec<Transition>,
    ) {
        let Some(threshold) = self
            .ground_contact
            .as_ref()
            .map(|g| g.config().touchdown_support_fraction)
        else {
            return;
        };
        let judged = self.state.armed && quality != EstimateQuality::Usable;
        let Some((c, resting_s)) = self.resting_for(now_ns, judged, contact, threshold) else {
            return;
        };
        if resting_s >= self.config.touchdown_s {
            self.resting_since_ns = None;
            let why = format!(
                "touchdown seen on the IMU and the rotors ({quality:?} estimate): at rest, the ground carrying {:.0} % of the weight for {resting_s:.1} s: disarmed",
                100.0 * c.support_fraction
            );
            let cause = self.state.cause;
            transitions.push(self.disarm(now_ns, cause, why));
        }
    }

    /// Outside a landing, with no estimate to judge it by ([`Self::watch_for_a_crash`] needs a
    /// mocap-fused one): lying at rest with `crash_support_fraction` of the weight carried by the
    /// ground for `crash_detect_s` is a crash, and it is disarmed. Before, a fall on dead
    /// reckoning left the rotors at 600-1050 rad/s on the ground for 30 s. A quarter of the
    /// weight is more than one rotor's share (a sixth), so one actuator misread in flight does
    /// not make a hover look supported.
    pub(super) fn watch_for_a_blind_crash(
        &mut self,
        now_ns: u64,
        quality: EstimateQuality,
        contact: Option<Contact>,
        transitions: &mut Vec<Transition>,
    ) {
        let Some(threshold) = self
            .ground_contact
            .as_ref()
            .map(|g| g.config().crash_support_fraction)
        else {
            return;
        };
        let judged = self.state.armed
            && self.state.in_air
            && self.state.phase != Phase::Takeoff
            && quality != EstimateQuality::Usable;
        let Some((c, lying_s)) = self.resting_for(now_ns, judged, contact, threshold) else {
            return;
        };
        if lying_s >= self.config.crash_detect_s {
            self.resting_since_ns = None;
            let why = format!(
                "crashed, seen on the IMU and the rotors ({quality:?} estimate): at rest, the ground carrying {:.0} % of the weight for {lying_s:.1} s: disarmed",
                100.0 * c.support_fraction
            );
            tracing::error!(%why, "crash detected");
            transitions.push(self.disarm(now_ns, Cause::Crashed, why));
        }
    }
}
