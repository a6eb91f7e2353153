//! The simulator binary's emulated-hardware mode (part of the binary, not the library): the
//! physics stepped at 1 kHz on the wall clock behind the emulated flight controller and drives
//! of `voliro_simulator::hardware`, with the bus carrying only what no driver provides.
//!
//! Each step: the newest ESC outputs and the drives' targets become the command; the physics
//! advances 1 ms; the drives' shafts are set and HIGHRES_IMU goes to the bridge; ground truth
//! (for scoring) and mocap (a separate system on the vehicle too) are published on the bus,
//! stamped on the true stack clock (`hardware::clock`), against which the bridge's IMU stamps
//! (through its TIMESYNC estimate of the FC's drifting clock) are measured. Ground truth goes
//! out in the chain's cycle, the bridge's stamp of that step's IMU sample (`hardware::truth`),
//! so that the scorer pairs it with the setpoint of that step. The simulator publishes neither
//! IMU nor actuator state: the esc-bridge and the tilt-driver do. The fault desk runs before
//! each step, as in the other modes, with the emulated hardware's own faults (`fc-link`).

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use voliro_hardware_config::esc_bridge::EscBridgeConfig;
use voliro_hardware_config::tilt_driver::TiltDriverConfig;
use voliro_runtime::convert::{array, wxyz};
use voliro_runtime::prelude::*;
use voliro_simulator::fault_desk::VehicleFaultDesk;
use voliro_simulator::hardware::{
    parse_mixer_file, EmulatedHardware, EmulatedHardwareConfig, EmulatedVehicle, HardwareReport,
    HardwareSetup, Observation, TruthAwaitingCycle,
};
use voliro_simulator::latency::LatencyHistogram;
use voliro_simulator::{SimConfig, Simulator};
use voliro_vehicle::VehicleParams;

use interfaces::{ActuatorCommand, GroundTruth, ImuSample, MocapPose};

use crate::{Args, MissionEnd};

/// What the run did, for the report.
pub struct HardwareRun {
    pub steps: u64,
    pub wall_time_s: f64,
    pub latency: LatencyHistogram,
    pub hardware: HardwareReport,
    /// The emulated devices, still up: see [`keep_powered_until_stopped`].
    pub devices: EmulatedHardware,
}

/// How long the devices stay up after the flight when nobody stops the simulator.
const POWER_DOWN_AFTER: Duration = Duration::from_secs(10);

/// After the flight the emulated devices stay up, as a vehicle's would, until the simulator is
/// stopped (at most [`POWER_DOWN_AFTER`]): `voliro` stops the drivers first, so they never see
/// their ports vanish under them at the end of a run.
pub fn keep_powered_until_stopped(devices: EmulatedHardware) {
    let since = Instant::now();
    while !voliro_runtime::task::shutdown_requested() && since.elapsed() < POWER_DOWN_AFTER {
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(devices);
}

/// How long the bridge may take to send its first frame once it reports Running.
const BRIDGE_TIMEOUT: Duration = Duration::from_secs(10);

/// Writes `endpoint.json` (the flight controller's address, the drives' ports) atomically, so
/// that a reader never sees half a file.
fn write_endpoint(dir: &Path, hw: &EmulatedHardware) -> anyhow::Result<()> {
    let ports: Vec<serde_json::Value> = hw
        .drives()
        .line_paths()
        .into_iter()
        .map(|(line, path)| serde_json::json!({"line": line, "path": path}))
        .collect();
    let endpoint = serde_json::json!({
        "fc_udp": hw.fc().local_addr().to_string(),
        "drive_lines": ports,
    });
    let tmp = dir.join("endpoint.json.partial");
    std::fs::write(&tmp, serde_json::to_string_pretty(&endpoint)?)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, dir.join("endpoint.json"))
        .with_context(|| format!("cannot publish {}", dir.join("endpoint.json").display()))
}

struct BusSide {
    mocap: Publisher<MocapPose>,
    truth: Publisher<GroundTruth>,
    /// Each step's ground truth, until the bridge's stamp of that step's IMU sample is seen:
    /// truth is published in the chain's cycle (the bridge's stamp), at its true instant
    /// (`hardware::truth`).
    pending_truth: TruthAwaitingCycle<GroundTruth>,
    truth_published: u64,
    imu: Subscriber<ImuSample>,
    commands: Subscriber<ActuatorCommand>,
    mission_end: MissionEnd,
}

impl BusSide {
    /// Truth and the mocap poses that have arrived, on the stack clock; nothing (and the mocap
    /// poses wait in the simulator's queue) until the clock is known.
    fn publish(&mut self, sim: &mut Simulator, hw: &EmulatedHardware) -> Result<(), TaskError> {
        let clock = hw.clock();
        let Some(t) = clock.to_stack(sim.time_ns()) else {
            return Ok(());
        };
        while let Some(pose) = sim.take_mocap() {
            let (Some(capture), Some(arrival)) = (
                clock.to_stack(pose.capture_stamp_ns),
                clock.to_stack(pose.arrival_stamp_ns),
            ) else {
                continue;
            };
            self.mocap.publish(
                MocapPose {
                    capture_stamp_ns: capture,
                    position_m: array(&pose.position_m),
                    attitude_q_wxyz: wxyz(&pose.attitude),
                    ..Default::default()
                },
                arrival,
                t,
            )?;
        }
        self.pending_truth
            .push(sim.time_ns(), t, crate::ground_truth(sim));
        Ok(())
    }

    /// The bridge published the IMU sample of simulated time `sim_ns` stamped `cycle_ns`: that
    /// step's truth goes out in the cycle the sample starts.
    fn publish_truth(&mut self, sim_ns: u64, cycle_ns: u64) -> Result<(), TaskError> {
        if let Some(t) = self.pending_truth.matched(sim_ns, cycle_ns) {
            self.truth.publish(t.truth, t.stamp_ns, t.cycle_stamp_ns)?;
            self.truth_published += 1;
        }
        Ok(())
    }
}

pub fn run(
    args: &Args,
    vehicle: &VehicleParams,
    config: &SimConfig,
    mut sim: Simulator,
    end_ns: Option<u64>,
) -> anyhow::Result<HardwareRun> {
    if args.service.lockstep {
        bail!("--hardware emulated runs in real time only: serial byte timing and UDP cannot be stepped in lockstep");
    }
    let dir = args
        .hardware_dir
        .as_deref()
        .context("--hardware emulated needs --hardware-dir")?;
    let config_dir = &args.service.config_dir;
    let bridge: EscBridgeConfig =
        load_config(config_dir, "esc-bridge.toml", EscBridgeConfig::validate)?;
    let tilt: TiltDriverConfig =
        load_config(config_dir, "tilt-driver.toml", TiltDriverConfig::validate)?;
    let emulated: EmulatedHardwareConfig = load_config(
        config_dir,
        "emulated-hardware.toml",
        EmulatedHardwareConfig::validate,
    )?;
    let mixer_file = config_dir.join(&emulated.fc_mixer_file);
    let fc_mixers = std::fs::read_to_string(&mixer_file)
        .with_context(|| format!("cannot read the FC's mixer file {}", mixer_file.display()))
        .and_then(|text| {
            parse_mixer_file(&text).with_context(|| format!("{}", mixer_file.display()))
        })?;
    let mut hw = EmulatedHardware::start(&HardwareSetup {
        vehicle,
        bridge: &bridge,
        tilt: &tilt,
        emulated: &emulated,
        dir,
        imu_period_ns: config.imu_period_ns(),
        fc_mixers: &fc_mixers,
    })
    .context("starting the emulated hardware")?;
    write_endpoint(dir, &hw)?;
    tracing::info!(fc = %hw.fc().local_addr(), dir = %dir.display(), "emulated hardware up");

    let bus = Bus::open("simulator", &args.service)?;
    let mut side = BusSide {
        mocap: bus.publisher(interfaces::MOCAP)?,
        truth: bus.publisher(interfaces::GROUND_TRUTH)?,
        pending_truth: TruthAwaitingCycle::new(),
        truth_published: 0,
        imu: bus.subscriber(interfaces::IMU, 64)?,
        commands: bus.subscriber(interfaces::ACTUATOR_COMMAND, 64)?,
        mission_end: MissionEnd::new(&bus, args.end_after_landing)?,
    };
    let mut faults = VehicleFaultDesk::new(&bus, args.vehicle_faults.clone())?;
    wait_until_running(&bus, &args.wait_for, Duration::from_secs(30))?;
    if !hw.wait_for_bridge(BRIDGE_TIMEOUT) {
        bail!("the esc-bridge reports Running but sent nothing to the flight controller within {BRIDGE_TIMEOUT:?}");
    }
    tracing::info!(seed = ?args.seed, "all peers running, bridge heard: flying on emulated hardware");

    let flight_start = Instant::now();
    let period = Duration::from_nanos(config.imu_period_ns());
    // When each recent sample left for the flight controller, to measure the chain's latency.
    let mut sent: VecDeque<(u64, Instant)> = VecDeque::new();
    let mut latency = LatencyHistogram::new(config.imu_period_ns() as f64 * 1e-3);
    let mut refused_commands = 0u64;
    let mut first_tick = true;
    run_paced(&bus, period, || {
        if first_tick {
            // The first sample goes out on the first paced tick, not before the loop has set
            // up: it fixes the true clock (this simulated instant is now), and every later
            // sample must follow it by exactly the simulated spacing in real time too.
            first_tick = false;
            hw.after_step(sim.time_ns(), &sim.actuators(), &sim.imu());
            sent.push_back((sim.time_ns(), Instant::now()));
            return Ok(Flow::Continue);
        }
        let mut matched = Vec::new();
        side.imu.receive_each(|m| {
            if let Observation::Matched { sim_ns, .. } =
                hw.observe_bus_imu(m.sample_stamp_ns, m.gyro_rad_s, m.accel_m_s2)
            {
                matched.push((sim_ns, m.sample_stamp_ns));
            }
        })?;
        for (sim_ns, cycle_ns) in matched {
            side.publish_truth(sim_ns, cycle_ns)?;
        }
        side.commands.receive_each(|c| {
            // The bridge's stamp is the true instant up to its clock residual: the nearest
            // sample within half a period is the cycle's.
            let cycle = hw.clock().to_sim(c.header.cycle_stamp_ns);
            let half_period = config.imu_period_ns() / 2;
            if let Some((_, at)) = sent
                .iter()
                .find(|(t, _)| cycle.is_some_and(|c| c.abs_diff(*t) < half_period))
            {
                latency.record(at.elapsed().as_secs_f64() * 1e6);
            }
        })?;
        let input = hw.command(&sim.actuators(), Instant::now());
        if let Err(e) = sim.set_command(&input) {
            refused_commands += 1;
            if refused_commands <= 5 {
                tracing::warn!(error = %e, "refused the actuator input; the previous one stays");
            }
        }
        // The commander's flag that the flight has ended (landed, disarmed) ends it here too.
        // The bridge's clock is not the simulator's: every setpoint so far counts.
        let ended = side.mission_end.reached(u64::MAX)?;
        if ended || end_ns.is_some_and(|end| sim.time_ns() >= end) {
            return Ok(Flow::Finish);
        }
        let now_ns = sim.time_ns();
        faults.tick(
            &mut EmulatedVehicle {
                sim: &mut sim,
                hardware: &hw,
            },
            now_ns,
        );
        sim.step();
        hw.after_step(sim.time_ns(), &sim.actuators(), &sim.imu());
        sent.push_back((sim.time_ns(), Instant::now()));
        if sent.len() > 64 {
            sent.pop_front();
        }
        side.publish(&mut sim, &hw)?;
        Ok(Flow::Continue)
    })
    .context("emulated-hardware loop")?;
    tracing::info!(
        truth_published = side.truth_published,
        truth_without_cycle = side.pending_truth.dropped(),
        "ground truth published in the bridge's cycles (a step whose IMU sample was not seen on the bus has none)"
    );
    let report = hw.report();
    tracing::info!(?report, refused_commands, "emulated hardware: done");
    Ok(HardwareRun {
        steps: sim.time_ns() / config.imu_period_ns(),
        wall_time_s: flight_start.elapsed().as_secs_f64(),
        latency,
        hardware: report,
        devices: hw,
    })
}
