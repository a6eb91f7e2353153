//! The commander process: on each IMU sample (the stack's clock), the scenario's pose setpoint
//! for that instant.

use anyhow::Context;
use voliro_commander::{Scenario, Trajectory};
use voliro_runtime::convert::{array, wxyz};
use voliro_runtime::prelude::*;

use interfaces::{CommanderState, ImuSample, PoseSetpoint, Topic};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Scenario name: `<config-dir>/scenarios/<name>.toml`.
    #[arg(long)]
    scenario: String,
}

struct Commander {
    trajectory: Trajectory,
    setpoint: Publisher<PoseSetpoint>,
    /// The stack clock at the first sample: the scenario starts there.
    start_ns: Option<u64>,
}

impl Task for Commander {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        let start_ns = *self.start_ns.get_or_insert(imu.sample_stamp_ns);
        let t_s = imu.sample_stamp_ns.saturating_sub(start_ns) as f64 * 1e-9;
        let sample = self.trajectory.sample(t_s);
        self.setpoint.publish(
            PoseSetpoint {
                position_m: array(&sample.position_m),
                velocity_m_s: array(&sample.velocity_m_s),
                acceleration_m_s2: array(&sample.acceleration_m_s2),
                attitude_q_wxyz: wxyz(&sample.attitude),
                body_rate_rad_s: array(&sample.body_rate_rad_s),
                scored: sample.scored as u32,
                finished: sample.finished as u32,
                ..Default::default()
            },
            imu.header.stamp_ns,
            imu.header.cycle_stamp_ns,
        )?;
        Ok(Flow::Continue)
    }
}

/// The mission clock carries over: a successor does not restart the scenario from the ground.
impl Swappable for Commander {
    type State = CommanderState;

    fn state_topic() -> Topic<CommanderState> {
        interfaces::COMMANDER_STATE
    }

    fn snapshot(&self) -> CommanderState {
        CommanderState {
            mission_start_ns: self.start_ns.unwrap_or(0),
            started: self.start_ns.is_some() as u32,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &CommanderState) -> Result<(), String> {
        self.start_ns = (state.started != 0).then_some(state.mission_start_ns);
        Ok(())
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let file = format!("scenarios/{}.toml", args.scenario);
    let scenario: Scenario = load_config(&args.service.config_dir, &file, Scenario::validate)?;
    tracing::info!(
        scenario = %args.scenario,
        duration_s = scenario.duration_s(),
        "{}",
        scenario.description
    );
    let bus = Bus::open("commander", &args.service)?;
    let mut imu = bus.waking_subscriber(interfaces::IMU, 4)?;
    let mut task = Commander {
        trajectory: Trajectory::new(scenario),
        setpoint: bus.publisher(interfaces::POSE_SETPOINT)?,
        start_ns: None,
    };
    run_swappable(
        &bus,
        &mut imu,
        &mut task,
        RunOptions::default(),
        &args.service,
    )
    .context("commander loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("commander", run_service)
}
