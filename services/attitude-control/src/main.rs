//! The attitude-control process: on each force setpoint, the cascade's moment, published with
//! the force as the full wrench.

use std::time::Duration;

use anyhow::Context;
use voliro_attitude_control::setpoint_guard::{Judged, SetpointGuard};
use voliro_attitude_control::{
    force_guard, reference_for_age, AttitudeControlConfig, AttitudeController, AttitudeReference,
    AttitudeState, ForceGuard, ForceLimits, Guarded, MeasuredWrench, MomentObserverState,
    MomentSource,
};
use voliro_runtime::convert::{array, is_unit_quaternion, quaternion, vector};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{
    ActuatorCommand, AttitudeControlState, EstimatorStatus, ForceSetpoint, PoseSetpoint,
    StateEstimate, Topic, WrenchSetpoint,
};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

struct AttitudeControl {
    controller: AttitudeController,
    /// Force setpoints judged by physics before they are flown.
    force_guard: ForceGuard,
    force_limits: ForceLimits,
    /// Oldest setpoint flown, ns (older: hold).
    setpoint_max_age_ns: u64,
    /// Whether the last cycle held (for the log only).
    holding: bool,
    /// Oldest estimate flown on, ns.
    estimate_max_age_ns: u64,
    /// Whether the last cycle had no estimate to fly on (for the log and health).
    without_estimate: bool,
    /// The last moment published, held for a cycle whose result is refused.
    last_moment_body_n_m: [f64; 3],
    /// Cycles whose result was refused.
    refused_cycles: u64,
    /// A pose setpoint turning faster than this is implausible, rad/s.
    setpoint_max_rate_rad_s: f64,
    /// Pose setpoints judged by physics before they are flown.
    setpoint_guard: SetpointGuard,
    /// Whether the last cycle held the observer's estimate at its limit (for the log).
    observer_limited: bool,
    estimates: Subscriber<StateEstimate>,
    setpoints: Subscriber<PoseSetpoint>,
    /// The allocator's commands, for the wrench the actuators were measured to produce (with
    /// `external_moment_source = "measured"`; else None).
    commands: Option<Subscriber<ActuatorCommand>>,
    /// A measured wrench older than this is not current, ns.
    measured_max_age_ns: u64,
    /// Whether a step without a current measured wrench has been reported and not yet ended.
    without_measured: bool,
    /// Observer steps not integrated for want of a current measured wrench, and the cycle
    /// that was last reported (for the log).
    held_observer_steps: u64,
    held_reported_at_ns: u64,
    wrench: Publisher<WrenchSetpoint>,
    lockstep_timeout: Option<Duration>,
}

impl Task for AttitudeControl {
    type Trigger = ForceSetpoint;

    fn on_trigger(&mut self, force: &ForceSetpoint) -> Result<Flow, TaskError> {
        let cycle = force.header.cycle_stamp_ns;
        let estimate = self.estimates.cycle_input(cycle, self.lockstep_timeout)?;
        let setpoint = self.setpoints.cycle_input(cycle, self.lockstep_timeout)?;
        let (setpoint, setpoint_refused) = self.judge_setpoint(cycle, setpoint);
        // Only a current, usable estimate is flown on: without one the moment is zero (the
        // position loop then descends blind, level in the last attitude known).
        let estimate = estimate.filter(|e| {
            let usable = matches!(
                e.status,
                EstimatorStatus::Tracking
                    | EstimatorStatus::MocapTimeout
                    | EstimatorStatus::ImuDegraded
            );
            let age_ns = cycle.saturating_sub(e.header.cycle_stamp_ns);
            usable && age_ns <= self.estimate_max_age_ns
        });
        let force_body_n = self.guard_force(cycle, force, estimate.as_ref(), setpoint.as_ref());
        // Only a missing estimate in flight matters: disarmed, no moment is wanted anyway.
        let without = estimate.is_none() && force_body_n.norm() > 0.0;
        if without != std::mem::replace(&mut self.without_estimate, without) {
            if without {
                tracing::warn!(cycle_ns = cycle, "no current, usable estimate: zero moment");
            } else {
                tracing::info!(cycle_ns = cycle, "a current, usable estimate again");
            }
        }
        // Garbage in every value is finite: a malformed estimate or setpoint is refused before
        // it reaches the controller (its observer would carry the garbage on for many cycles),
        // and the last moment holds for this cycle (the allocator refuses what is finite but
        // absurd).
        let malformed =
            estimate.is_some_and(|e| !is_unit_quaternion(&e.attitude_q_wxyz)) || setpoint_refused;
        let moment_body_n_m = match (estimate, setpoint) {
            _ if malformed => [f64::NAN; 3],
            // Zero force means the position loop wants the rotors idle: no moment either.
            (Some(estimate), Some(setpoint)) if force_body_n.norm() > 0.0 => {
                let state = AttitudeState {
                    attitude: quaternion(&estimate.attitude_q_wxyz),
                    body_rate_rad_s: vector(&estimate.body_rate_rad_s),
                };
                let commanded = AttitudeReference {
                    attitude: quaternion(&setpoint.attitude_q_wxyz),
                    body_rate_rad_s: vector(&setpoint.body_rate_rad_s),
                };
                let age_ns = cycle.saturating_sub(setpoint.header.cycle_stamp_ns);
                let (reference, holding) =
                    reference_for_age(commanded, age_ns, self.setpoint_max_age_ns);
                if holding != std::mem::replace(&mut self.holding, holding) {
                    if holding {
                        tracing::warn!(
                            setpoint_cycle_ns = setpoint.header.cycle_stamp_ns,
                            cycle_ns = cycle,
                            "pose setpoints stopped: holding the last attitude, at rest"
                        );
                    } else {
                        tracing::info!(cycle_ns = cycle, "pose setpoints are back");
                    }
                }
                // The observer runs in the air only (on the ground the ground's reaction
                // holds the attitude, and is no moment to push against at lift-off).
                // The observer's time is the estimate's cycle (its IMU sample's instant), not a
                // publication stamp a skewed clock could move: a step 1 s into the future once
                // made it wait for an actuator command of that cycle, and the lockstep stalled.
                let observe = (setpoint.in_air != 0).then_some(estimate.header.cycle_stamp_ns);
                let measured = match observe {
                    Some(stamp_ns) => self.measured_wrench(cycle, stamp_ns)?,
                    None => None,
                };
                let out = self.controller.update_observed(
                    &state,
                    &reference,
                    &force_body_n,
                    observe,
                    measured.as_ref(),
                );
                let limited = out.observer_limited;
                if limited != std::mem::replace(&mut self.observer_limited, limited) {
                    if limited {
                        tracing::warn!(
                            cycle_ns = cycle,
                            external_moment_n_m = ?out.external_moment_n_m,
                            "the external moment estimate is beyond its limit: compensating only up to it"
                        );
                    } else {
                        tracing::info!(
                            cycle_ns = cycle,
                            "the external moment estimate is within its limit again"
                        );
                    }
                }
                array(&out.moment_n_m)
            }
            _ => {
                self.controller.reset();
                [0.0; 3]
            }
        };
        // A moment that is not finite is refused too.
        let moment_body_n_m = if !malformed && moment_body_n_m.iter().all(|m| m.is_finite()) {
            self.last_moment_body_n_m = moment_body_n_m;
            moment_body_n_m
        } else {
            self.refused_cycles += 1;
            tracing::warn!(
                cycle_ns = cycle,
                refused = self.refused_cycles,
                "refused a malformed estimate or setpoint, or a moment that is not finite: the last moment holds for this cycle"
            );
            self.last_moment_body_n_m
        };
        self.wrench.publish(
            WrenchSetpoint {
                force_body_n: array(&force_body_n),
                moment_body_n_m,
                ..Default::default()
            },
            force.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }

    fn rejected_inputs(&self) -> u64 {
        self.estimates.rejected()
            + self.setpoints.rejected()
            + self.commands.as_ref().map_or(0, |c| c.rejected())
            + self.refused_cycles
            + self.setpoint_guard.refused
            + self.force_guard.streak.refused
    }

    fn degraded(&self) -> Option<String> {
        self.without_estimate
            .then(|| "no usable estimate".to_string())
    }

    fn refusing_input(&self) -> Option<String> {
        self.force_guard.degraded().map(str::to_string)
    }
}

impl AttitudeControl {
    /// The pose setpoint this cycle flies (`setpoint_guard`), and whether it is refused with
    /// nothing to stand in for it.
    fn judge_setpoint(
        &mut self,
        cycle: u64,
        setpoint: Option<PoseSetpoint>,
    ) -> (Option<PoseSetpoint>, bool) {
        let Some(sp) = setpoint else {
            return (None, false);
        };
        let (judged, changed) = self.setpoint_guard.judge(&sp, self.setpoint_max_rate_rad_s);
        if changed && self.setpoint_guard.refusing {
            tracing::warn!(
                cycle_ns = cycle,
                attitude_q_wxyz = ?sp.attitude_q_wxyz,
                body_rate_rad_s = ?sp.body_rate_rad_s,
                max_rate_rad_s = self.setpoint_max_rate_rad_s,
                "pose setpoint refused (not a unit quaternion, or turning faster than the envelope): flying the last plausible one"
            );
        } else if changed {
            tracing::info!(
                cycle_ns = cycle,
                refused = self.setpoint_guard.refused,
                "pose setpoints plausible again"
            );
        }
        match judged {
            Judged::Fly(sp) | Judged::StandIn(sp) => (Some(sp), false),
            Judged::Refused => (Some(sp), true),
        }
    }

    /// The force of this cycle as it is flown: position-control's, unless physics refuses it
    /// (`force_guard`); said once when refusals begin and once when they end.
    fn guard_force(
        &mut self,
        cycle: u64,
        force: &ForceSetpoint,
        estimate: Option<&StateEstimate>,
        setpoint: Option<&PoseSetpoint>,
    ) -> nalgebra::Vector3<f64> {
        let attitude = estimate
            .filter(|e| is_unit_quaternion(&e.attitude_q_wxyz))
            .map(|e| quaternion(&e.attitude_q_wxyz));
        let carrying = setpoint.is_some_and(|sp| sp.in_air != 0 && sp.armed != 0);
        let was_refusing = self.force_guard.refusing();
        let guarded = self.force_guard.check(
            &self.force_limits,
            cycle,
            vector(&force.force_body_n),
            attitude.as_ref(),
            carrying,
        );
        match (&guarded, was_refusing) {
            (Guarded::Flown(_), true) => {
                tracing::info!(
                    cycle_ns = cycle,
                    refused = self.force_guard.streak.refused,
                    "force setpoints plausible again: flown"
                );
            }
            (Guarded::Flown(_), false) => {}
            (_, false) => tracing::warn!(
                cycle_ns = cycle,
                force_body_n = ?force.force_body_n,
                reason = self.force_guard.streak.last_refusal.unwrap_or(""),
                "force setpoint refused by physics"
            ),
            (_, true) => {}
        }
        guarded.force_body_n()
    }

    /// The wrench measured at the start of the step that ends with the estimate stamped
    /// `estimate_stamp_ns`: the last cycle's allocator command carries it. In lockstep that
    /// command is waited for whenever the observer has a step to integrate (it is there
    /// already, except just after a restart, when it comes from the topic's history), so that
    /// a restarted instance computes what the old one would have.
    fn measured_wrench(
        &mut self,
        cycle_ns: u64,
        estimate_stamp_ns: u64,
    ) -> Result<Option<MeasuredWrench>, TaskError> {
        let Some(commands) = self.commands.as_mut() else {
            return Ok(None);
        };
        let command = match self.controller.observer_state() {
            Some(previous) => {
                commands.cycle_input(previous.last_stamp_ns, self.lockstep_timeout)?
            }
            None => {
                commands.receive()?;
                commands.latest().copied()
            }
        };
        let current = command.filter(|c| {
            c.measured_wrench_stamp_ns != 0
                && c.measured_wrench_stamp_ns <= estimate_stamp_ns
                && estimate_stamp_ns - c.measured_wrench_stamp_ns <= self.measured_max_age_ns
        });
        // Reported once a second at most: on the vehicle the ESC telemetry's rate may make
        // the measurement current only every few steps.
        if current.is_none() {
            self.held_observer_steps += 1;
            let quiet = cycle_ns.saturating_sub(self.held_reported_at_ns) >= 1_000_000_000;
            if !self.without_measured && quiet {
                tracing::warn!(
                    cycle_ns,
                    measured_stamp_ns = command.map(|c| c.measured_wrench_stamp_ns),
                    held_steps = self.held_observer_steps,
                    "no current measured wrench: the moment observer holds its estimate"
                );
                self.without_measured = true;
                self.held_reported_at_ns = cycle_ns;
            }
        } else if std::mem::replace(&mut self.without_measured, false) {
            tracing::info!(
                cycle_ns,
                held_steps = self.held_observer_steps,
                "the moment observer integrates the measured wrench again"
            );
        }
        Ok(current.map(|c| MeasuredWrench {
            force_body_n: vector(&c.measured_force_body_n),
            moment_body_n_m: vector(&c.measured_moment_body_n_m),
        }))
    }
}

/// The observer's state carries over (without the observer: nothing but the cycle).
impl Swappable for AttitudeControl {
    type State = AttitudeControlState;

    fn state_topic() -> Topic<AttitudeControlState> {
        interfaces::ATTITUDE_CONTROL_STATE
    }

    fn snapshot(&self) -> AttitudeControlState {
        match self.controller.observer_state() {
            None => AttitudeControlState::default(),
            Some(s) => AttitudeControlState {
                observer_integral_n_m_s: array(&s.integral_n_m_s),
                external_moment_n_m: array(&s.estimate_n_m),
                last_moment_n_m: array(&s.last_moment_n_m),
                last_body_rate_rad_s: array(&s.last_body_rate_rad_s),
                last_stamp_ns: s.last_stamp_ns,
                has_observer: 1,
                ..Default::default()
            },
        }
    }

    fn restore(&mut self, state: &AttitudeControlState) -> Result<(), String> {
        let observer = (state.has_observer != 0).then(|| MomentObserverState {
            integral_n_m_s: vector(&state.observer_integral_n_m_s),
            estimate_n_m: vector(&state.external_moment_n_m),
            last_moment_n_m: vector(&state.last_moment_n_m),
            last_body_rate_rad_s: vector(&state.last_body_rate_rad_s),
            last_stamp_ns: state.last_stamp_ns,
        });
        self.controller.restore_observer(observer);
        Ok(())
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: AttitudeControlConfig = load_config(
        dir,
        "attitude-control.toml",
        AttitudeControlConfig::validate,
    )?;
    let bus = Bus::open("attitude-control", &args.service)?;
    let deadline = Duration::from_secs_f64(config.force_deadline_s);
    let mut forces = bus.waking_subscriber(interfaces::FORCE_SETPOINT, 4)?;
    let measured_source =
        config.external_moment_observer && config.external_moment_source == MomentSource::Measured;
    let commands = if measured_source {
        Some(bus.waking_subscriber(interfaces::ACTUATOR_COMMAND, 4)?)
    } else {
        None
    };
    let force_limits = force_guard::limits(
        vehicle.mass_kg,
        vehicle.max_thrust_per_rotor_n,
        interfaces::ROTOR_COUNT,
        config.max_force_reach_factor,
        config.min_force_weight_fraction,
        config.refused_force_hold_s,
    );
    let mut task = AttitudeControl {
        force_guard: ForceGuard::default(),
        force_limits,
        commands,
        measured_max_age_ns: (config.external_moment_measured_max_age_s * 1e9).round() as u64,
        without_measured: false,
        held_observer_steps: 0,
        held_reported_at_ns: 0,
        setpoint_max_age_ns: (config.setpoint_max_age_s * 1e9).round() as u64,
        estimate_max_age_ns: (config.estimate_max_age_s * 1e9).round() as u64,
        without_estimate: false,
        last_moment_body_n_m: [0.0; 3],
        refused_cycles: 0,
        setpoint_max_rate_rad_s: config.setpoint_max_rate_rad_s,
        setpoint_guard: SetpointGuard::default(),
        observer_limited: false,
        holding: false,
        controller: AttitudeController::new(
            config,
            vehicle.inertia(),
            vector(&vehicle.com_offset_m),
        ),
        estimates: bus.waking_subscriber(interfaces::STATE_ESTIMATE, 4)?,
        setpoints: bus.waking_subscriber(interfaces::POSE_SETPOINT, 4)?,
        wrench: bus.publisher(interfaces::WRENCH_SETPOINT)?,
        lockstep_timeout: args.service.lockstep_wait(),
    };
    let options = RunOptions {
        deadline,
        ..Default::default()
    };
    run_swappable(&bus, &mut forces, &mut task, options, &args.service)
        .context("attitude-control loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("attitude-control", run_service)
}
