//! The position-control process: on each state estimate, the PID force for the newest pose
//! setpoint (in lockstep: the setpoint of the same cycle).

use std::time::Duration;

use anyhow::Context;
use voliro_position_control::{
    reference_for_age, PositionControlConfig, PositionController, PositionReference, PositionState,
};
use voliro_runtime::convert::array;
use voliro_runtime::convert::{quaternion, vector, wxyz};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{
    EstimatorStatus, ForceSetpoint, PoseSetpoint, PositionControlState, StateEstimate, Topic,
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
    setpoints: Subscriber<PoseSetpoint>,
    force: Publisher<ForceSetpoint>,
    lockstep_timeout: Option<Duration>,
}

impl PositionControl {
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

impl Task for PositionControl {
    type Trigger = StateEstimate;

    fn on_trigger(&mut self, estimate: &StateEstimate) -> Result<Flow, TaskError> {
        let cycle = estimate.header.cycle_stamp_ns;
        let setpoint = self.setpoints.cycle_input(cycle, self.lockstep_timeout)?;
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
            // Disarmed (or no commander yet): the rotors stop. The commander disarms only on
            // the ground.
            (None, _) => {
                self.controller.reset();
                [0.0; 3]
            }
            (Some(sp), _) if sp.armed == 0 => {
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
                    stamp_ns: estimate.header.stamp_ns,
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
                array(&self.controller.update(&state, &reference, sp.in_air != 0))
            }
        };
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

    fn rejected_inputs(&self) -> u64 {
        self.setpoints.rejected()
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
        PositionControlState {
            integral_m_s2: array(&self.controller.integral_m_s2()),
            last_stamp_ns: self.controller.last_stamp_ns().unwrap_or(0),
            has_last_stamp: self.controller.last_stamp_ns().is_some() as u32,
            known_attitude_q_wxyz: self
                .known_attitude
                .map_or([1.0, 0.0, 0.0, 0.0], |q| wxyz(&q)),
            has_known_attitude: self.known_attitude.is_some() as u32,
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
        controller: PositionController::new(config, vehicle.mass_kg),
        setpoints: bus.waking_subscriber(interfaces::POSE_SETPOINT, 4)?,
        force: bus.publisher(interfaces::FORCE_SETPOINT)?,
        lockstep_timeout: args.service.lockstep_wait(),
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
