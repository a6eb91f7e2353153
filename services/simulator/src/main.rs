//! The simulator process. In lockstep it owns time: it publishes the sensor data of step k and
//! advances only when the actuator command answering that IMU sample has come back through the
//! chain. In real time it steps on the wall clock and uses the newest command. With
//! `--hardware emulated` it steps on the wall clock behind emulated devices (see
//! `hardware_loop.rs` and the library's `hardware` module).

mod hardware_loop;

use std::time::{Duration, Instant};

use anyhow::Context;
use voliro_runtime::convert::{array, wxyz};
use voliro_runtime::prelude::*;
use voliro_simulator::fault_desk::{ScheduledFault, VehicleFaultDesk};
use voliro_simulator::latency::LatencyHistogram;
use voliro_simulator::{ActuatorInput, SimConfig, Simulator};
use voliro_vehicle::VehicleParams;

use interfaces::{
    ActuatorCommand, ActuatorState, GroundTruth, ImuSample, LockstepControl, LockstepPhase,
    MocapPose, PoseSetpoint,
};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Seed of the sensor noise (default: simulator.toml's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this much simulated time, s (default: run until stopped).
    #[arg(long)]
    duration_s: Option<f64>,
    /// End at the first disarm on the ground after the vehicle flew (`voliro sim
    /// --operator-arms`), not only at the commander's `finished`.
    #[arg(long)]
    end_after_landing: bool,
    /// Processes (comma-separated) that must report Running before the first step.
    #[arg(long, value_delimiter = ',')]
    wait_for: Vec<String>,
    /// Lockstep: pause after the command of the first cycle at or after each of these
    /// simulated times (s, comma-separated) until the supervisor says to resume, so that it
    /// can kill or swap a process at an exact instant.
    #[arg(long, value_delimiter = ',')]
    pause_at_s: Vec<f64>,
    /// A fault of the simulated vehicle at simulated instants,
    /// `<kind>:<target>@<from_s>..<until_s>[,<key>=<value>...]` (`voliro fault --list`).
    /// Repeatable.
    #[arg(long = "vehicle-fault", value_name = "SPEC")]
    vehicle_faults: Vec<ScheduledFault>,
    /// Write the run's report (steps, chain latency) here as JSON when it ends.
    #[arg(long)]
    report: Option<std::path::PathBuf>,
    /// `simulated`: the simulator is the sensors and actuators on the bus. `emulated`: it sits
    /// behind an emulated flight controller (MAVLink over UDP) and emulated MCBL drives (on
    /// pseudo-terminals), for the real esc-bridge and tilt-driver; real time only.
    #[arg(long, value_enum, default_value_t = Hardware::Simulated)]
    hardware: Hardware,
    /// With `--hardware emulated`: the directory of the drives' pseudo-terminal links (every
    /// port of tilt-driver.toml must be inside it) and of `endpoint.json`, which names the
    /// flight controller's UDP address once it is listening.
    #[arg(long)]
    hardware_dir: Option<std::path::PathBuf>,
    /// The scenario flown (`<config-dir>/scenarios/<name>.toml`): its `[contact]` table, if
    /// any, puts a wall in the world (services/simulator/src/contact.rs).
    #[arg(long)]
    scenario: Option<String>,
}

/// The wall of the scenario's `[contact]` table for this seed, if it has an enabled one.
fn scenario_wall(
    args: &Args,
    seed: u64,
) -> anyhow::Result<Option<voliro_simulator::contact::ContactModel>> {
    let Some(name) = &args.scenario else {
        return Ok(None);
    };
    let scenarios = args.service.config_dir.join("scenarios");
    let scenario: voliro_simulator::contact::ScenarioContact = load_config(
        &scenarios,
        &format!("{name}.toml"),
        |s: &voliro_simulator::contact::ScenarioContact| {
            s.contact.as_ref().map_or(Ok(()), |c| c.validate())
        },
    )?;
    let Some(contact) = scenario.contact else {
        return Ok(None);
    };
    let wall = contact.model(seed);
    if let Some(w) = &wall {
        tracing::info!(
            stiffness_n_m = w.stiffness_n_m,
            friction_coefficient = w.friction_coefficient,
            "a wall at {:?}, normal {:?}",
            w.plane_point_w_m,
            w.normal_w
        );
    }
    Ok(wall)
}

/// Who plays the sensors and actuators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Hardware {
    /// The simulator publishes IMU and actuator state on the bus and takes the commands.
    Simulated,
    /// Emulated devices in front of the real drivers.
    Emulated,
}

struct Outputs {
    imu: Publisher<ImuSample>,
    /// None with `external_mocap`: someone else publishes the mocap.
    mocap: Option<Publisher<MocapPose>>,
    actuator_state: Publisher<ActuatorState>,
    truth: Publisher<GroundTruth>,
}

impl Outputs {
    /// Publishes everything of the current step; the IMU sample last, since it starts the
    /// chain and every other topic of the step must already be there when it does.
    fn publish(&mut self, sim: &mut Simulator) -> Result<(), TaskError> {
        let t = sim.time_ns();
        while let Some(pose) = sim.take_mocap() {
            let Some(mocap) = self.mocap.as_mut() else {
                continue;
            };
            mocap.publish(
                MocapPose {
                    capture_stamp_ns: pose.capture_stamp_ns,
                    position_m: array(&pose.position_m),
                    attitude_q_wxyz: wxyz(&pose.attitude),
                    ..Default::default()
                },
                pose.arrival_stamp_ns,
                t,
            )?;
        }
        let actuators = sim.actuators();
        self.actuator_state.publish(
            ActuatorState {
                measured_stamp_ns: t,
                rotor_speed_rad_s: actuators.rotor_speed_rad_s,
                tilt_rad: actuators.tilt_rad,
                tilt_rate_rad_s: actuators.tilt_rate_rad_s,
                ..Default::default()
            },
            t,
            t,
        )?;
        self.truth.publish(ground_truth(sim), t, t)?;
        let imu = sim.imu();
        self.imu.publish(
            ImuSample {
                sample_stamp_ns: imu.sample_stamp_ns,
                gyro_rad_s: array(&imu.gyro_rad_s),
                accel_m_s2: array(&imu.accel_m_s2),
                ..Default::default()
            },
            t,
            t,
        )?;
        Ok(())
    }
}

/// The simulator's true state as a bus message, in every mode.
fn ground_truth(sim: &Simulator) -> GroundTruth {
    let truth = sim.truth();
    let actuators = sim.actuators();
    GroundTruth {
        position_m: array(&truth.position_m),
        velocity_m_s: array(&truth.velocity_m_s),
        attitude_q_wxyz: wxyz(&truth.attitude),
        body_rate_rad_s: array(&truth.body_rate_rad_s),
        rotor_speed_rad_s: actuators.rotor_speed_rad_s,
        tilt_rad: actuators.tilt_rad,
        on_ground: truth.on_ground as u32,
        crashed: truth.crashed as u32,
        contact_force_w_n: sim
            .contact_force()
            .map_or([0.0; 3], |c| array(&c.force_w_n)),
        in_contact: sim.contact_force().is_some() as u32,
        ..Default::default()
    }
}

fn command_input(command: &ActuatorCommand) -> ActuatorInput {
    ActuatorInput {
        rotor_speed_rad_s: command.rotor_speed_rad_s,
        tilt_rad: command.tilt_rad,
    }
}

/// Names the stage that stops answering, from the processes' health reports: each says the
/// cycle it last ran (`last_cycle_ns`) at least every 100 ms, idle or not. The chain's own
/// topics are not watched: a subscriber on each, read only when a run stalls, had its queue
/// overflow on every step.
struct ChainWatch {
    health: Subscriber<interfaces::Health>,
    last_cycle_ns: std::collections::HashMap<String, u64>,
}

impl ChainWatch {
    /// The chain's stages in the order a cycle passes them.
    const STAGES: [&'static str; 5] = [
        "estimator",
        "commander",
        "position-control",
        "attitude-control",
        "allocator",
    ];

    fn stalled_stage(&mut self, cycle_ns: u64) -> Result<&'static str, TaskError> {
        let seen = &mut self.last_cycle_ns;
        self.health.receive_each(|h| {
            let cycle = seen.entry(voliro_runtime::text::text(&h.name)).or_insert(0);
            *cycle = (*cycle).max(h.header.cycle_stamp_ns);
        })?;
        Ok(Self::STAGES
            .into_iter()
            .find(|stage| seen.get(*stage).is_none_or(|&c| c < cycle_ns))
            .unwrap_or("allocator"))
    }
}

/// Lockstep pauses for the supervisor (`--pause-at-s`).
struct Pauses {
    /// Pause instants still ahead, ns, ascending.
    at_ns: std::collections::VecDeque<u64>,
    control: Subscriber<LockstepControl>,
    announce: Publisher<LockstepControl>,
}

impl Pauses {
    /// Longest a pause may last before the run is given up, wall clock.
    const LIMIT: Duration = Duration::from_secs(120);

    /// After the command of cycle `now_ns`: if a pause is due, says so and waits for the
    /// supervisor's resume. Every stage is idle meanwhile (lockstep).
    fn hold_if_due(&mut self, now_ns: u64) -> Result<(), TaskError> {
        if self.at_ns.front().is_none_or(|&at| at > now_ns) {
            return Ok(());
        }
        while self.at_ns.front().is_some_and(|&at| at <= now_ns) {
            self.at_ns.pop_front();
        }
        let paused = LockstepControl {
            phase: LockstepPhase::Paused,
            cycle_stamp_ns: now_ns,
            ..Default::default()
        };
        self.announce.publish(paused, now_ns, now_ns)?;
        tracing::info!(
            t_s = now_ns as f64 * 1e-9,
            "lockstep paused for the supervisor"
        );
        let start = Instant::now();
        loop {
            let mut resumed = false;
            self.control.receive_each(|m| {
                resumed |= m.phase == LockstepPhase::Resume && m.cycle_stamp_ns == now_ns;
            })?;
            if resumed {
                return Ok(());
            }
            if start.elapsed() > Self::LIMIT || shutdown_requested() {
                return Err(TaskError::Fatal(format!(
                    "lockstep paused at t = {:.3} s: no resume from the supervisor",
                    now_ns as f64 * 1e-9
                )));
            }
            self.control.wait(Duration::from_millis(20))?;
        }
    }
}

/// The commander's setpoints, read for the end of the flight: its `finished` flag (landed and
/// disarmed after the scenario's mission), or with `--end-after-landing` the first disarm on
/// the ground after the vehicle was in the air (an operator's flight, which a commander never
/// calls finished: on the vehicle it may arm again).
pub struct MissionEnd {
    setpoints: Subscriber<PoseSetpoint>,
    after_landing: bool,
    flown: bool,
}

impl MissionEnd {
    pub fn new(bus: &Bus, after_landing: bool) -> Result<Self, TaskError> {
        Ok(Self {
            setpoints: bus.subscriber(interfaces::POSE_SETPOINT, 16)?,
            after_landing,
            flown: false,
        })
    }

    /// Whether the commander's setpoint of cycle `cycle_ns` (or before) says the flight has
    /// ended. In lockstep that setpoint is out before the cycle's actuator command.
    pub fn reached(&mut self, cycle_ns: u64) -> Result<bool, TaskError> {
        let mut ended = false;
        let (after_landing, flown) = (self.after_landing, &mut self.flown);
        self.setpoints.receive_each(|sp| {
            if sp.header.cycle_stamp_ns > cycle_ns {
                return;
            }
            *flown |= sp.in_air != 0;
            let landed = after_landing && *flown && sp.armed == 0 && sp.in_air == 0;
            ended |= sp.finished != 0 || landed;
        })?;
        Ok(ended)
    }
}

struct Lockstep {
    sim: Simulator,
    mission_end: MissionEnd,
    outputs: Outputs,
    watch: ChainWatch,
    faults: VehicleFaultDesk,
    pauses: Pauses,
    end_ns: Option<u64>,
    published_at: Instant,
    first_publish: Option<Instant>,
    latency: LatencyHistogram,
    refused_commands: u64,
}

impl Task for Lockstep {
    type Trigger = ActuatorCommand;

    fn on_start(&mut self) -> Result<(), TaskError> {
        self.first_publish = Some(Instant::now());
        self.published_at = Instant::now();
        self.outputs.publish(&mut self.sim)
    }

    fn on_trigger(&mut self, command: &ActuatorCommand) -> Result<Flow, TaskError> {
        let now_ns = self.sim.time_ns();
        if command.header.cycle_stamp_ns != now_ns {
            tracing::warn!(
                answered_cycle_ns = command.header.cycle_stamp_ns,
                current_cycle_ns = now_ns,
                publisher = command.header.instance_id,
                "ignored an actuator command for another cycle"
            );
            return Ok(Flow::Continue);
        }
        self.latency
            .record(self.published_at.elapsed().as_secs_f64() * 1e6);
        if let Err(e) = self.sim.set_command(&command_input(command)) {
            self.refused_commands += 1;
            tracing::warn!(cycle_ns = now_ns, error = %e, "refused the actuator command; the previous one stays");
        }
        if self.end_ns.is_some_and(|end| now_ns >= end) {
            tracing::warn!(
                t_s = now_ns as f64 * 1e-9,
                "the flight's time limit is reached before the commander reported its end"
            );
            return Ok(Flow::Finish);
        }
        if self.mission_end.reached(now_ns)? {
            tracing::info!(
                t_s = now_ns as f64 * 1e-9,
                "the flight has ended: landed and disarmed"
            );
            return Ok(Flow::Finish);
        }
        self.pauses.hold_if_due(now_ns)?;
        self.faults.tick(&mut self.sim, now_ns);
        self.sim.step();
        self.published_at = Instant::now();
        self.outputs.publish(&mut self.sim)?;
        Ok(Flow::Continue)
    }

    fn on_deadline_missed(&mut self, silent_for: Duration) -> Result<Flow, TaskError> {
        let cycle_ns = self.sim.time_ns();
        let stage = self.watch.stalled_stage(cycle_ns)?;
        Err(TaskError::Fatal(format!(
            "lockstep stalled at t = {:.3} s: `{stage}` has not answered the IMU sample for {:.1} s",
            cycle_ns as f64 * 1e-9,
            silent_for.as_secs_f64()
        )))
    }
}

fn pause_times_ns(times_s: &[f64]) -> anyhow::Result<std::collections::VecDeque<u64>> {
    let mut ns = Vec::new();
    for &t in times_s {
        if !(t.is_finite() && t >= 0.0) {
            anyhow::bail!("--pause-at-s {t}: must be a finite time >= 0");
        }
        ns.push((t * 1e9).round() as u64);
    }
    ns.sort_unstable();
    Ok(ns.into())
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: SimConfig = load_config(dir, "simulator.toml", SimConfig::validate)?;
    let seed = args.seed.unwrap_or(config.seed);
    let mut sim = Simulator::new(&vehicle, &config, seed)?;
    sim.set_contact(scenario_wall(&args, seed)?);
    let end_ns = args.duration_s.map(|s| (s * 1e9).round() as u64);
    if args.hardware == Hardware::Emulated {
        let run = hardware_loop::run(&args, &vehicle, &config, sim, end_ns)?;
        if let Some(path) = &args.report {
            let mut report = report_json(seed, run.steps, &config, run.wall_time_s, &run.latency);
            report["stack_clock_offset_ns"] = serde_json::json!(run.hardware.stack_clock_offset_ns);
            report["hardware"] = serde_json::to_value(run.hardware)?;
            write_report(path, &report)?;
        }
        hardware_loop::keep_powered_until_stopped(run.devices);
        return Ok(());
    }
    let bus = Bus::open("simulator", &args.service)?;
    let mut outputs = Outputs {
        imu: bus.publisher(interfaces::IMU)?,
        mocap: if config.external_mocap {
            tracing::info!("external_mocap: the simulator's mocap poses are not published");
            None
        } else {
            Some(bus.publisher(interfaces::MOCAP)?)
        },
        actuator_state: bus.publisher(interfaces::ACTUATOR_STATE)?,
        truth: bus.publisher(interfaces::GROUND_TRUTH)?,
    };
    let mut commands = bus.waking_subscriber(interfaces::ACTUATOR_COMMAND, 4)?;
    wait_until_running(&bus, &args.wait_for, Duration::from_secs(30))?;
    tracing::info!(
        seed,
        lockstep = args.service.lockstep,
        "all peers running: flying"
    );

    let flight_start = Instant::now();
    let period_us = config.imu_period_ns() as f64 * 1e-3;
    let (steps, latency) = if args.service.lockstep {
        let mut task = Lockstep {
            sim,
            mission_end: MissionEnd::new(&bus, args.end_after_landing)?,
            outputs,
            watch: ChainWatch {
                health: bus.subscriber(interfaces::HEALTH, 256)?,
                last_cycle_ns: Default::default(),
            },
            faults: VehicleFaultDesk::new(&bus, args.vehicle_faults.clone())?,
            pauses: Pauses {
                at_ns: pause_times_ns(&args.pause_at_s)?,
                control: bus.waking_subscriber(interfaces::LOCKSTEP_CONTROL, 16)?,
                announce: bus.status_publisher(interfaces::LOCKSTEP_CONTROL)?,
            },
            end_ns,
            published_at: Instant::now(),
            first_publish: None,
            latency: LatencyHistogram::new(period_us),
            refused_commands: 0,
        };
        let options = RunOptions {
            deadline: args.service.lockstep_timeout(),
            deadline_from_start: true,
            ..Default::default()
        };
        run(&bus, &mut commands, &mut task, options).context("lockstep loop")?;
        (task.sim.time_ns() / config.imu_period_ns(), task.latency)
    } else {
        let period = Duration::from_nanos(config.imu_period_ns());
        // When each recent cycle's IMU sample went out, to measure the chain's latency.
        let mut published: std::collections::VecDeque<(u64, Instant)> = Default::default();
        let mut latency = LatencyHistogram::new(period_us);
        outputs.publish(&mut sim)?;
        published.push_back((sim.time_ns(), Instant::now()));
        let mut faults = VehicleFaultDesk::new(&bus, args.vehicle_faults.clone())?;
        let mut mission_end = MissionEnd::new(&bus, args.end_after_landing)?;
        // Between ticks the simulator sleeps on the command topic, so that each command's
        // arrival is stamped when it happens, not at the next tick.
        // For the health report: the IMU sample last sent (see `PacedReport::last_cycle_ns`).
        let imu_sent_ns = std::cell::Cell::new(outputs.imu.last_sent_cycle_ns());
        let step = |phase| {
            let mut stamp_arrivals = |commands: &mut Subscriber<ActuatorCommand>| {
                commands.receive_each(|command| {
                    let cycle = command.header.cycle_stamp_ns;
                    if let Some((_, at)) = published.iter().find(|(c, _)| *c == cycle) {
                        latency.record(at.elapsed().as_secs_f64() * 1e6);
                    }
                })
            };
            if let Paced::Idle(for_at_most) = phase {
                commands.wait(for_at_most)?;
                stamp_arrivals(&mut commands)?;
                return Ok(Flow::Continue);
            }
            stamp_arrivals(&mut commands)?;
            if let Some(command) = commands.latest() {
                if let Err(e) = sim.set_command(&command_input(command)) {
                    tracing::warn!(error = %e, "refused the actuator command; the previous one stays");
                }
            }
            if end_ns.is_some_and(|end| sim.time_ns() >= end)
                || mission_end.reached(sim.time_ns())?
            {
                return Ok(Flow::Finish);
            }
            let now_ns = sim.time_ns();
            faults.tick(&mut sim, now_ns);
            sim.step();
            outputs.publish(&mut sim)?;
            imu_sent_ns.set(outputs.imu.last_sent_cycle_ns());
            published.push_back((sim.time_ns(), Instant::now()));
            if published.len() > 64 {
                published.pop_front();
            }
            Ok(Flow::Continue)
        };
        run_paced_waking(&bus, period, step, || PacedReport {
            last_cycle_ns: imu_sent_ns.get(),
            ..Default::default()
        })
        .context("real-time loop")?;
        (sim.time_ns() / config.imu_period_ns(), latency)
    };
    let flight_wall_time_s = flight_start.elapsed().as_secs_f64();

    if let Some(path) = &args.report {
        let report = report_json(seed, steps, &config, flight_wall_time_s, &latency);
        write_report(path, &report)?;
    }
    Ok(())
}

/// The run's report: steps, simulated and wall time, chain latency percentiles.
fn report_json(
    seed: u64,
    steps: u64,
    config: &SimConfig,
    flight_wall_time_s: f64,
    latency: &LatencyHistogram,
) -> serde_json::Value {
    serde_json::json!({
        "seed": seed,
        "steps": steps,
        "sim_time_s": steps as f64 * config.imu_period_ns() as f64 * 1e-9,
        "flight_wall_time_s": flight_wall_time_s,
        "chain_latency_us": {
            "p50": latency.percentile_us(50.0),
            "p99": latency.percentile_us(99.0),
            "p999": latency.percentile_us(99.9),
            "max": latency.max_us(),
            "answered": latency.answered(),
            "later_than_period": latency.later_than_period(),
        },
    })
}

/// Written whole or not at all (a reader that polls for it never sees half a file).
fn write_report(path: &std::path::Path, report: &serde_json::Value) -> anyhow::Result<()> {
    let partial = path.with_extension("partial");
    std::fs::write(&partial, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("cannot write the report {}", partial.display()))?;
    std::fs::rename(&partial, path)
        .with_context(|| format!("cannot publish the report {}", path.display()))
}

fn main() -> std::process::ExitCode {
    service_main("simulator", run_service)
}
