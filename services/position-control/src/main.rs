//! The position-control process: on each state estimate, the PID force for the newest pose
//! setpoint (in lockstep: the setpoint of the same cycle).

use std::time::Duration;

use anyhow::Context;
use voliro_position_control::{
    contact_reference, reference_for_age, ObserverState, PositionControlConfig, PositionController,
    PositionReference, PositionState, SetpointEnvelope,
};
use voliro_runtime::convert::array;
use voliro_runtime::convert::{is_unit_quaternion, quaternion, vector, wxyz};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{
    EstimatorStatus, FailsafeCause, ForceSetpoint, PoseSetpoint, PositionControlState,
    StateEstimate, Topic, WrenchSetpoint,
};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

struct PositionControl {
    controller: PositionController,
    /// Oldest setpoint flown, ns (older: hold).
    setpoint_max_age_ns: u64,
    /// Whether the last cycle held (for the log only).
    holding: bool,
    /// Whether the last cycle descended blind (for the log and health).
    blind: bool,
    /// The last attitude of a usable estimate.
    known_attitude: Option<nalgebra::UnitQuaternion<f64>>,
    /// The last force published, held for a cycle whose inputs are refused.
    last_force_body_n: Option<[f64; 3]>,
    /// Cycles whose inputs or result were refused.
    refused_cycles: u64,
    /// The largest contact force a setpoint may ask for, N.
    max_contact_force_n: f64,
    /// Pose setpoints outside it are refused (`SetpointEnvelope`), and the last good one flown.
    envelope: SetpointEnvelope,
    last_good_setpoint: Option<PoseSetpoint>,
    refused_setpoints: u64,
    /// Whether the last cycle held the observer's estimate at its limit (for the log).
    observer_limited: bool,
    setpoints: Subscriber<PoseSetpoint>,
    force: Publisher<ForceSetpoint>,
    lockstep_timeout: Option<Duration>,
    /// The wrench attitude-control flew, to learn when it replaced the force commanded.
    flown: Subscriber<WrenchSetpoint>,
    /// The last force the controller commanded: its cycle, in B, and the attitude it was
    /// turned into B with.
    last_commanded: Option<(u64, [f64; 3], nalgebra::UnitQuaternion<f64>)>,
}

impl PositionControl {
    fn publish(
        &mut self,
        force_body_n: [f64; 3],
        estimate: &StateEstimate,
        cycle: u64,
    ) -> Result<Flow, TaskError> {
        self.force.publish(
            ForceSetpoint {
                force_body_n,
                ..Default::default()
            },
            estimate.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }

    /// A cycle whose inputs or result are refused: the last force goes out again (so that the
    /// chain still answers the cycle), and the refusal is counted. Without one yet: the blind
    /// descent in the air, else nothing.
    /// A pose setpoint that is malformed (no unit quaternion) or outside the envelope is
    /// refused, and the last good one is flown instead: closed loop, and held at rest once it is
    /// `setpoint_max_age_s` old. None: none good yet.
    fn judge_setpoint(
        &mut self,
        sp: PoseSetpoint,
        estimate: &StateEstimate,
        cycle: u64,
    ) -> Option<PoseSetpoint> {
        let refusal = if !is_unit_quaternion(&sp.attitude_q_wxyz) {
            Some("no unit quaternion")
        } else {
            self.envelope.refusal(
                &vector(&sp.position_m),
                &vector(&sp.velocity_m_s),
                &vector(&sp.acceleration_m_s2),
                &vector(&estimate.position_m),
            )
        };
        let Some(why) = refusal else {
            self.last_good_setpoint = Some(sp);
            return Some(sp);
        };
        self.refused_setpoints += 1;
        // A burst of garbage is a thousand a second: the 1st, 2nd, 4th ... are logged.
        if self.refused_setpoints.is_power_of_two() {
            tracing::warn!(
                cycle_ns = cycle,
                reason = why,
                refused_so_far = self.refused_setpoints,
                "pose setpoint refused: flying the last good one"
            );
        }
        self.last_good_setpoint
    }

    fn hold_last(
        &mut self,
        estimate: &StateEstimate,
        cycle: u64,
        what: &str,
    ) -> Result<Flow, TaskError> {
        self.refused_cycles += 1;
        tracing::warn!(
            cycle_ns = cycle,
            refused = self.refused_cycles,
            "refused {what}: the last force holds for this cycle"
        );
        let force_body_n = match (self.last_force_body_n, self.known_attitude) {
            (Some(last), _) => last,
            (None, Some(attitude)) => array(&self.controller.blind_descent(&attitude)),
            (None, None) => [0.0; 3],
        };
        self.publish(force_body_n, estimate, cycle)
    }

    /// What attitude-control flew for the last cycle this controller commanded (in lockstep
    /// it was published before this cycle's estimate): if it replaced the force, the observer
    /// learns the force that acted.
    fn learn_flown_force(&mut self) -> Result<(), TaskError> {
        let Some((cycle, commanded, attitude)) = self.last_commanded.take() else {
            return Ok(());
        };
        let mut flown = None;
        self.flown.receive_each(|w| {
            if w.header.cycle_stamp_ns == cycle {
                flown = Some(w.force_body_n);
            }
        })?;
        if let Some(flown) = flown.filter(|f| *f != commanded) {
            self.controller
                .correct_flown_force(&(attitude * vector(&flown)));
        }
        Ok(())
    }

    fn report_blind(&mut self, blind: bool, cycle_ns: u64, status: EstimatorStatus) {
        if blind != std::mem::replace(&mut self.blind, blind) {
            if blind {
                tracing::error!(
                    cycle_ns,
                    ?status,
                    "no usable estimate in the air: blind descent, level in the last known attitude"
                );
            } else {
                tracing::info!(cycle_ns, "the estimate is usable again");
            }
        }
    }
}

/// Zero force, on purpose: disarmed on the ground, or killed.
fn stops_the_rotors(sp: &PoseSetpoint) -> bool {
    sp.armed == 0 && (sp.in_air == 0 || sp.failsafe == FailsafeCause::Killed)
}

impl Task for PositionControl {
    type Trigger = StateEstimate;

    fn on_trigger(&mut self, estimate: &StateEstimate) -> Result<Flow, TaskError> {
        let cycle = estimate.header.cycle_stamp_ns;
        self.learn_flown_force()?;
        let setpoint = self.setpoints.cycle_input(cycle, self.lockstep_timeout)?;
        // Finite is not enough: garbage in every value is finite too. The estimator publishes
        // unit quaternions; anything else is malformed, and so is an output that is not finite.
        if !is_unit_quaternion(&estimate.attitude_q_wxyz) {
            return self.hold_last(estimate, cycle, "a malformed estimate");
        }
        let setpoint = setpoint.and_then(|sp| self.judge_setpoint(sp, estimate, cycle));
        let contact = match setpoint
            .map(|sp| {
                contact_reference(
                    sp.contact_normal_w,
                    sp.contact_force_n,
                    self.max_contact_force_n,
                )
            })
            .transpose()
        {
            Ok(contact) => contact.flatten(),
            Err(e) => {
                tracing::warn!(
                    cycle_ns = cycle,
                    "refused the setpoint's contact request: {e}"
                );
                return self.hold_last(estimate, cycle, "a setpoint's contact request");
            }
        };
        let usable = matches!(
            estimate.status,
            EstimatorStatus::Tracking
                | EstimatorStatus::MocapTimeout
                | EstimatorStatus::ImuDegraded
        );
        if usable {
            self.known_attitude = Some(quaternion(&estimate.attitude_q_wxyz));
        }
        let force_body_n = match (setpoint, usable) {
            // No commander yet (at boot, on the ground): the rotors stay stopped.
            (None, _) => {
                self.controller.reset();
                [0.0; 3]
            }
            // Disarmed on the ground, or the operator's emergency stop: the rotors stop. A
            // setpoint that says disarmed but in the air is no reason to drop the vehicle: it
            // is flown as any other (the commander never sends one; garbage might).
            (Some(sp), _) if stops_the_rotors(&sp) => {
                self.controller.reset();
                [0.0; 3]
            }
            (Some(sp), false) => {
                self.report_blind(sp.in_air != 0, cycle, estimate.status);
                match (sp.in_air != 0, self.known_attitude) {
                    (true, Some(attitude)) => array(&self.controller.blind_descent(&attitude)),
                    // On the ground, or never known: nothing to lift in; the commander
                    // disarms.
                    _ => {
                        self.controller.reset();
                        [0.0; 3]
                    }
                }
            }
            (Some(sp), true) => {
                self.report_blind(false, cycle, estimate.status);
                let state = PositionState {
                    // The integrator's time is the estimate's cycle, not a publication stamp
                    // that a skewed clock could move.
                    stamp_ns: estimate.header.cycle_stamp_ns,
                    position_m: vector(&estimate.position_m),
                    velocity_m_s: vector(&estimate.velocity_m_s),
                    attitude: quaternion(&estimate.attitude_q_wxyz),
                };
                let commanded = PositionReference {
                    position_m: vector(&sp.position_m),
                    velocity_m_s: vector(&sp.velocity_m_s),
                    acceleration_m_s2: vector(&sp.acceleration_m_s2),
                };
                let age_ns = cycle.saturating_sub(sp.header.cycle_stamp_ns);
                let (reference, holding) =
                    reference_for_age(commanded, age_ns, self.setpoint_max_age_ns);
                if holding != std::mem::replace(&mut self.holding, holding) {
                    if holding {
                        tracing::warn!(
                            setpoint_cycle_ns = sp.header.cycle_stamp_ns,
                            cycle_ns = cycle,
                            position_m = ?reference.position_m,
                            "pose setpoints stopped: holding the last one's position, at rest"
                        );
                    } else {
                        tracing::info!(cycle_ns = cycle, "pose setpoints are back");
                    }
                }
                // A stale setpoint's contact request is not flown either: hold at rest.
                let contact = contact.filter(|_| !holding);
                let out = self.controller.update_with_contact(
                    &state,
                    &reference,
                    contact.as_ref(),
                    sp.in_air != 0,
                );
                let limited = self.controller.observer_limited();
                if limited != std::mem::replace(&mut self.observer_limited, limited) {
                    if limited {
                        tracing::warn!(
                            cycle_ns = cycle,
                            external_force_w_n = ?out.external_force_w_n,
                            "the external force estimate is beyond its limit: compensating only up to it"
                        );
                    } else {
                        tracing::info!(
                            cycle_ns = cycle,
                            "the external force estimate is within its limit again"
                        );
                    }
                }
                self.last_commanded = Some((cycle, array(&out.force_body_n), state.attitude));
                array(&out.force_body_n)
            }
        };
        if !force_body_n.iter().all(|f| f.is_finite()) {
            return self.hold_last(estimate, cycle, "a force that is not finite");
        }
        self.last_force_body_n = Some(force_body_n);
        self.publish(force_body_n, estimate, cycle)
    }

    fn rejected_inputs(&self) -> u64 {
        self.setpoints.rejected() + self.refused_cycles + self.refused_setpoints
    }

    fn degraded(&self) -> Option<String> {
        self.blind.then(|| "blind descent".to_string())
    }
}

impl Swappable for PositionControl {
    type State = PositionControlState;

    fn state_topic() -> Topic<PositionControlState> {
        interfaces::POSITION_CONTROL_STATE
    }

    fn snapshot(&self) -> PositionControlState {
        let (observer, contact_disturbance) = self.controller.observer_state();
        PositionControlState {
            integral_m_s2: array(&self.controller.integral_m_s2()),
            last_stamp_ns: self.controller.last_stamp_ns().unwrap_or(0),
            has_last_stamp: self.controller.last_stamp_ns().is_some() as u32,
            known_attitude_q_wxyz: self
                .known_attitude
                .map_or([1.0, 0.0, 0.0, 0.0], |q| wxyz(&q)),
            has_known_attitude: self.known_attitude.is_some() as u32,
            observer_integral_n_s: observer.map_or([0.0; 3], |o| array(&o.integral)),
            external_force_w_n: observer.map_or([0.0; 3], |o| array(&o.estimate)),
            last_force_w_n: observer.map_or([0.0; 3], |o| array(&o.last_command)),
            has_observer: observer.is_some() as u32,
            contact_disturbance_n: contact_disturbance.unwrap_or(0.0),
            has_contact_disturbance: contact_disturbance.is_some() as u32,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &PositionControlState) -> Result<(), String> {
        let last_stamp_ns = (state.has_last_stamp != 0).then_some(state.last_stamp_ns);
        if state.has_known_attitude != 0 {
            let q = state.known_attitude_q_wxyz;
            let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6) {
                return Err(format!("the known attitude {q:?} is not a unit quaternion"));
            }
            self.known_attitude = Some(quaternion(&q));
        }
        let observer = (state.has_observer != 0).then(|| ObserverState {
            integral: vector(&state.observer_integral_n_s),
            estimate: vector(&state.external_force_w_n),
            last_command: vector(&state.last_force_w_n),
        });
        let contact_disturbance =
            (state.has_contact_disturbance != 0).then_some(state.contact_disturbance_n);
        self.controller
            .restore_observer(observer, contact_disturbance)
            .map_err(|e| e.to_string())?;
        self.controller
            .restore(vector(&state.integral_m_s2), last_stamp_ns)
            .map_err(|e| e.to_string())
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: PositionControlConfig = load_config(
        dir,
        "position-control.toml",
        PositionControlConfig::validate,
    )?;
    let bus = Bus::open("position-control", &args.service)?;
    let deadline = Duration::from_secs_f64(config.estimate_deadline_s);
    let mut estimates = bus.waking_subscriber(interfaces::STATE_ESTIMATE, 4)?;
    let mut task = PositionControl {
        setpoint_max_age_ns: (config.setpoint_max_age_s * 1e9).round() as u64,
        holding: false,
        blind: false,
        known_attitude: None,
        last_force_body_n: None,
        refused_cycles: 0,
        max_contact_force_n: config.max_contact_force_n,
        envelope: SetpointEnvelope::of(&config),
        last_good_setpoint: None,
        refused_setpoints: 0,
        observer_limited: false,
        controller: PositionController::new(config, vehicle.mass_kg),
        setpoints: bus.waking_subscriber(interfaces::POSE_SETPOINT, 4)?,
        force: bus.publisher(interfaces::FORCE_SETPOINT)?,
        lockstep_timeout: args.service.lockstep_wait(),
        flown: bus.subscriber(interfaces::WRENCH_SETPOINT, 8)?,
        last_commanded: None,
    };
    let options = RunOptions {
        deadline,
        ..Default::default()
    };
    run_swappable(&bus, &mut estimates, &mut task, options, &args.service)
        .context("position-control loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("position-control", run_service)
}
