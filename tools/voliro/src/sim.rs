//! `voliro sim`: start the whole stack as separate processes, fly a scenario in lockstep (or in
//! real time, or in real time on emulated hardware), stop everything cleanly, and score the
//! flight.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use voliro_commander::Scenario;
use voliro_runtime::prelude::*;
use voliro_runtime::task::HealthReporter;

use crate::flight_log::FlightLog;
use crate::metrics::{self, FlightMetrics};
use crate::recorder::Recorder;
use voliro_supervisor::hardware::HardwareMode;
use voliro_supervisor::schedule::{self, Scheduled, Scheduler};
use voliro_supervisor::scheduled_faults;
use voliro_supervisor::stack_plan::{self, PlanOptions};
use voliro_supervisor::{ActionRecord, CpuClaim, Ended, StackConfig, Supervisor, SwapTo};

/// What the simulator reports at the end of a lockstep run (written by the simulator as JSON).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SimulatorReport {
    pub seed: u64,
    pub steps: u64,
    pub sim_time_s: f64,
    /// Wall time from the first IMU sample to the last command, s.
    pub flight_wall_time_s: f64,
    pub chain_latency_us: LatencySummary,
    /// Emulated hardware: stack clock minus simulated time, ns (the log is rebased by it).
    #[serde(default)]
    pub stack_clock_offset_ns: Option<i64>,
    /// Emulated hardware: what the emulated devices counted.
    #[serde(default)]
    pub hardware: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LatencySummary {
    pub p50: f64,
    pub p99: f64,
    #[serde(default)]
    pub p999: f64,
    pub max: f64,
    /// Cycles whose actuator command came back.
    #[serde(default)]
    pub answered: u64,
    /// Of those, the ones answered later than one IMU period (a missed deadline).
    #[serde(default)]
    pub later_than_period: u64,
}

/// The JSON object `voliro sim --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct SimResult {
    pub scenario: String,
    pub seed: u64,
    pub sim_time_s: f64,
    /// Wall time of the lockstep flight itself (first IMU sample to last command).
    pub wall_time_s: f64,
    /// Wall time of the whole command, process start-up and shut-down included.
    pub total_wall_time_s: f64,
    pub real_time_factor: f64,
    /// `lockstep` (deterministic) or `realtime` (the simulator paced by the wall clock).
    pub mode: &'static str,
    /// `simulated` (the simulator is the sensors and actuators) or `emulated` (emulated
    /// devices in front of the real esc-bridge and tilt-driver; always real time).
    pub hardware: &'static str,
    /// Emulated hardware: what the emulated flight controller and drives counted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hardware_counters: Option<serde_json::Value>,
    /// Emulated hardware: the tilt-driver's faults, reading ages and command rate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tilt_drives: Option<crate::drive_monitor::DriveSummary>,
    /// Cycles left out of the log and the metrics because a stream had no row for them
    /// (always 0 in lockstep).
    pub incomplete_cycles: usize,
    #[serde(flatten)]
    pub metrics: FlightMetrics,
    #[serde(flatten)]
    pub safety: crate::metrics::safety::SafetyMetrics,
    pub chain_latency_us: LatencySummary,
    /// The active instance of every process at the end of the flight.
    pub processes: Vec<ProcessInfo>,
    /// `placement` (stack.toml, `--placement`) of the run: `one-cpu` or `any`.
    pub placement: voliro_supervisor::Placement,
    /// The CPU every process ran on (`one-cpu`); None: any.
    pub cpu: Option<usize>,
    /// `--swap`: each swap, its instant, the instances and the outcome (`done` or why not).
    pub swaps: Vec<ActionRecord>,
    /// `--kill`: each kill, its instant, the dead and the restarted instance, the outcome and
    /// the time from the death to the restarted instance's first output.
    pub kills: Vec<ActionRecord>,
    /// The scenario's `[[fault]]`s: when each started and ended, whether its applier
    /// acknowledged it, and the stack's first sign of it.
    pub faults: Vec<scheduled_faults::FaultReport>,
    /// What the supervisor reported during the flight, but the starts: every death, hang it
    /// killed, restart, swap and refusal (the first `EVENTS_KEPT`), and how many more there
    /// were. Empty in a flight where nothing went wrong and nothing was swapped.
    pub supervisor_events: Vec<SupervisorEventRecord>,
    pub supervisor_events_not_listed: u64,
    pub log_dir: Option<PathBuf>,
}

/// One supervisor event, for the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct SupervisorEventRecord {
    pub kind: String,
    pub process: String,
    pub pid: u32,
    pub detail: String,
}

/// A started process, for the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessInfo {
    pub name: String,
    pub pid: u32,
}

pub struct SimOptions {
    pub scenario: String,
    pub seed: Option<u64>,
    pub log_dir: Option<PathBuf>,
    pub config_dir: PathBuf,
    pub bin_dir: PathBuf,
    pub namespace: String,
    pub lockstep_timeout_s: f64,
    pub realtime: bool,
    /// No simulated operator: an operator's command arms (real time only).
    pub operator_arms: bool,
    /// Emulated hardware implies real time.
    pub hardware: HardwareMode,
    /// Swaps and kills at simulated instants (lockstep only).
    pub schedule: Vec<Scheduled>,
    /// What a scheduled swap swaps to.
    pub swap_to: SwapTo,
    /// Optional processes to start as well (`--with gcs-bridge`).
    pub with: Vec<String>,
    /// Where the processes run; None: stack.toml's `[placement]` for the mode.
    pub placement: Option<voliro_supervisor::Placement>,
}

/// The longest a flight of `scenario` may run, on the stack clock, s: the mission from its
/// arming, one hold of each kind the failsafe policy has, and the longest landing. A flight
/// ends before, when the commander reports it has landed and disarmed.
pub fn flight_time_limit_s(scenario: &Scenario, flight: &voliro_commander::FlightConfig) -> f64 {
    let holds_s =
        flight.mocap_loss_hold_s + flight.actuator_failure_hold_s + flight.unhealthy_hold_s;
    scenario.flight_end_s() + holds_s + flight.landing_time_limit_s(scenario.max_height_m())
}

/// An operator's flight has no scored window of the scenario's (its mission clock stops at the
/// first take-off or offboard command): it is scored where the vehicle holds what the
/// operator set, in Hold and in Offboard, or, if it never held, wherever it was armed.
fn score_the_operators_holds(log: &mut FlightLog) {
    let held = [
        interfaces::FlightPhase::Hold as u32,
        interfaces::FlightPhase::Offboard as u32,
    ];
    let disarmed = interfaces::FlightPhase::Disarmed as u32;
    let ever_held = log.setpoint.iter().any(|r| held.contains(&r.phase));
    for row in &mut log.setpoint {
        row.scored = if ever_held {
            held.contains(&row.phase)
        } else {
            row.phase != disarmed
        };
    }
}

/// `--operator-arms`: how much longer than the mission a run may wait for the operator's arm,
/// s. A ground station connects, waits for the pre-arm checks and sends its commands within it.
pub const OPERATOR_ARM_ALLOWANCE_S: f64 = 60.0;

/// Without `--log`, the processes' logs (and the recording) go to a scratch directory of this
/// run, which a run that succeeds removes: a Monte-Carlo set would otherwise leave tens of
/// megabytes per run behind. A failed run keeps it, and says where.
fn scratch_dir(options: &SimOptions) -> PathBuf {
    std::env::temp_dir().join(format!("voliro-{}", options.namespace))
}

pub fn run(options: &SimOptions) -> anyhow::Result<SimResult> {
    let result = run_flight(options);
    if options.log_dir.is_none() {
        let scratch = scratch_dir(options);
        match &result {
            Ok(_) => {
                if let Err(e) = std::fs::remove_dir_all(&scratch) {
                    tracing::warn!(dir = %scratch.display(), error = %e, "cannot remove the run's scratch directory");
                }
            }
            Err(_) => tracing::warn!(
                dir = %scratch.display(),
                "the run failed: its processes' logs are kept there"
            ),
        }
    }
    result
}

fn run_flight(options: &SimOptions) -> anyhow::Result<SimResult> {
    let started = Instant::now();
    let emulated = options.hardware == HardwareMode::Emulated;
    let realtime = options.realtime || emulated;
    let scenario: Scenario = load_config(
        &options.config_dir,
        &format!("scenarios/{}.toml", options.scenario),
        Scenario::validate,
    )?;
    let stack: StackConfig = load_config(&options.config_dir, "stack.toml", StackConfig::validate)?;
    let vehicle: voliro_vehicle::VehicleParams = load_config(
        &options.config_dir,
        "vehicle.toml",
        voliro_vehicle::VehicleParams::validate,
    )?;
    let names: Vec<String> = stack_plan::selected(&stack, options.hardware, &options.with)
        .iter()
        .map(|p| p.name.clone())
        .collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let fault_plan = scheduled_faults::plan(&scenario, &stack, &names)?;
    // The simulator applies the faults of the vehicle (and of its emulated hardware) at its own
    // simulated instants in every mode; a process's faults are keyed on cycle stamps, which
    // emulated hardware puts on the bridge's clock.
    if emulated
        && fault_plan
            .faults
            .iter()
            .any(|f| voliro_runtime::faults::catalog::vehicle_target(&f.target).is_none())
    {
        bail!("the scenario's process faults act at simulated instants: emulated hardware runs on the bridge's clock (use `voliro fault` on it); the simulator's own faults (rotor, tilt, mocap, imu, wind, payload, fc-link) are scheduled in every mode");
    }
    let mut actions = options.schedule.clone();
    actions.extend(fault_plan.actions.iter().cloned());
    if !actions.is_empty() && realtime {
        bail!("--swap, --kill and a scenario's crash or hang act at a simulated instant: lockstep only (on a running stack, use `voliro swap` or `voliro fault`)");
    }
    schedule::validate(&actions, &stack, &names, scenario.flight_end_s())?;
    let commander: voliro_commander::CommanderConfig = load_config(
        &options.config_dir,
        "commander.toml",
        voliro_commander::CommanderConfig::validate,
    )?;
    if options.operator_arms && !realtime {
        bail!("--operator-arms waits for an operator's command, which a lockstep run cannot take: add --realtime");
    }
    let time_limit_s = flight_time_limit_s(&scenario, &commander.flight)
        + if options.operator_arms {
            OPERATOR_ARM_ALLOWANCE_S
        } else {
            0.0
        };

    // Process logs go to the log directory, or to a scratch directory of this run.
    let work_dir = match &options.log_dir {
        Some(dir) => dir.clone(),
        None => scratch_dir(options),
    };
    std::fs::create_dir_all(&work_dir)
        .with_context(|| format!("cannot create {}", work_dir.display()))?;
    let report_path = work_dir.join("simulator-report.json");
    let _ = std::fs::remove_file(&report_path);
    let pauses = schedule::pause_times(&actions);
    let placement = options.placement.unwrap_or(if realtime {
        stack.placement.realtime
    } else {
        stack.placement.lockstep
    });
    // Held until the run ends: other runs then see this CPU taken.
    let cpu_claim = stack_plan::claim_cpu(placement);
    let plan = stack_plan::plan(
        &stack,
        &PlanOptions {
            scenario: &options.scenario,
            seed: options.seed,
            bin_dir: &options.bin_dir,
            config_dir: &options.config_dir,
            work_dir: &work_dir,
            namespace: &options.namespace,
            lockstep_timeout_s: (!realtime).then_some(options.lockstep_timeout_s),
            hardware: options.hardware,
            duration_s: Some(time_limit_s),
            report: Some(&report_path),
            pauses: &pauses,
            extra_peers: &["voliro"],
            extra_args: &fault_plan.args,
            with: &options.with,
            cpu: cpu_claim.as_ref().map(CpuClaim::cpu),
            scenario_arms: !options.operator_arms,
            end_after_landing: options.operator_arms,
        },
    )?;

    let service_args = ServiceArgs {
        lockstep: !realtime,
        lockstep_timeout_s: options.lockstep_timeout_s,
        ..ServiceArgs::new(plan.config_dir.clone(), options.namespace.clone())
    };
    let bus = Bus::open("voliro", &service_args)?;
    // Subscribe before anything publishes, so that the log starts at the first cycle.
    let mut recorder = Recorder::new(&bus)?;
    // `--log`: the bus topics also go live into DIR/flight.mcap, from queues of their own.
    let mcap = crate::mcap_log::live::for_sim(&service_args, options, &plan.config_dir)?;
    let progress =
        crate::summary::Progress::new(&options.scenario, scenario.flight_end_s(), !emulated);
    let mut health = HealthReporter::new(&bus)?;
    let mut scheduler = Scheduler::new(&bus, actions, options.swap_to.clone())?;
    let mut fault_status = bus.subscriber(voliro_interfaces::FAULT_STATUS, 256)?;
    let mut statuses: Vec<voliro_interfaces::FaultStatus> = Vec::new();
    let mut supervisor = Supervisor::new(&service_args, plan.specs.clone(), stack.swap)?;
    stack_plan::start(&plan, &mut supervisor, |e| process_failure(e, "exited"))?;
    health.state = voliro_interfaces::HealthState::Running;

    let mut last_health = Instant::now() - Duration::from_secs(1);
    let outcome = loop {
        if shutdown_requested() {
            break Err(anyhow::anyhow!("interrupted"));
        }
        recorder.drain_when_due()?;
        if let Some(cycle_ns) = recorder.last_command_cycle_ns() {
            progress.update(cycle_ns as f64 * 1e-9);
        }
        fault_status.receive_each(|s| statuses.push(*s))?;
        if last_health.elapsed() >= Duration::from_millis(100) {
            health.publish()?;
            last_health = Instant::now();
        }
        let mut ended = supervisor.poll()?;
        ended.extend(scheduler.serve(&mut supervisor, &mut || Ok(recorder.drain()?))?);
        if let Some(e) = ended.iter().find(|e| e.name != "simulator") {
            break Err(process_failure(e, "ended during the flight"));
        }
        if let Some(e) = ended.iter().find(|e| e.name == "simulator") {
            if e.ending.success() {
                break Ok(());
            }
            break Err(process_failure(e, "failed"));
        }
        // Emulated hardware: the report marks the end of the flight; the simulator keeps its
        // devices up until it is stopped, after the drivers.
        if emulated && report_path.is_file() {
            break Ok(());
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    recorder.drain()?;
    progress.finish();
    if let Some(mcap) = mcap {
        mcap.finish()?;
    }
    fault_status.receive_each(|s| statuses.push(*s))?;
    let processes = supervisor.processes();
    let records = supervisor.records().to_vec();
    let (events, supervisor_events_not_listed) = supervisor.events();
    let supervisor_events: Vec<SupervisorEventRecord> = events
        .iter()
        // The simulator's own end is the flight's end, not an event.
        .filter(|e| {
            let clean_exit = e.kind == voliro_interfaces::SupervisorEventKind::Exited
                && e.exit_code == 0
                && e.signal == 0;
            !(clean_exit && voliro_runtime::text::text(&e.process) == "simulator")
        })
        .map(|e| SupervisorEventRecord {
            kind: format!("{:?}", e.kind),
            process: voliro_runtime::text::text(&e.process),
            pid: e.pid,
            detail: voliro_runtime::text::text(&e.detail),
        })
        .collect();
    // The emulated devices live in the simulator: it stops last, so that no driver sees its
    // port vanish.
    let last = emulated.then_some("simulator");
    let stopped = supervisor.stop_all(Duration::from_secs(5), last);
    outcome?;
    for (name, ending) in &stopped {
        match ending {
            Some(e) if e.success() => {}
            other => tracing::warn!(process = %name, ending = ?other, "did not stop cleanly"),
        }
    }
    let losses = recorder.losses();
    if !losses.is_empty() {
        bail!("the recording is incomplete: {losses:?}");
    }

    let report: SimulatorReport =
        serde_json::from_str(&std::fs::read_to_string(&report_path).with_context(|| {
            format!("the simulator wrote no report at {}", report_path.display())
        })?)
        .context("the simulator's report is malformed")?;
    let tilt_drives = recorder.drive_summary();
    let (mut log, incomplete_cycles) = recorder.into_complete_log();
    if !realtime && incomplete_cycles > 0 {
        bail!("lockstep lost {incomplete_cycles} cycles: a stage skipped an input");
    }
    if let Some(offset_ns) = report.stack_clock_offset_ns {
        rebase(&mut log, offset_ns);
    }
    if options.operator_arms {
        score_the_operators_holds(&mut log);
    }
    let flight_metrics = metrics::compute(&log).context("scoring the flight")?;
    let safety = metrics::safety::compute(&log).context("judging the flight's safety")?;
    if let Some(dir) = &options.log_dir {
        crate::flight_log::write_csv_dir(&log, dir)?;
        crate::plots::write_all(&log, dir, vehicle.max_rotor_speed_rad_s())?;
    }
    let faults = scheduled_faults::report(
        &fault_plan,
        &statuses,
        |f| {
            records
                .iter()
                .find(|r| !r.is_swap && r.process == f.target && r.at_s == Some(f.at_s))
                .map(|r| r.outcome.clone())
                .or_else(|| (f.kind == "hang").then(|| "done".to_string()))
        },
        |f| first_sign(&log, f.at_s),
    );
    let (swaps, kills): (Vec<_>, Vec<_>) = records.into_iter().partition(|r| r.is_swap);
    Ok(SimResult {
        scenario: options.scenario.clone(),
        seed: report.seed,
        sim_time_s: report.sim_time_s,
        wall_time_s: report.flight_wall_time_s,
        total_wall_time_s: started.elapsed().as_secs_f64(),
        real_time_factor: report.sim_time_s / report.flight_wall_time_s.max(1e-9),
        mode: if realtime { "realtime" } else { "lockstep" },
        hardware: options.hardware.name(),
        hardware_counters: report.hardware,
        tilt_drives,
        incomplete_cycles,
        metrics: flight_metrics,
        safety,
        chain_latency_us: report.chain_latency_us,
        processes: processes
            .into_iter()
            .map(|(name, pid)| ProcessInfo { name, pid })
            .collect(),
        placement,
        cpu: cpu_claim.as_ref().map(CpuClaim::cpu),
        swaps,
        kills,
        faults,
        supervisor_events,
        supervisor_events_not_listed,
        log_dir: options.log_dir.clone(),
    })
}

/// The first sign in the flight that the stack noticed something after `from_s` (the
/// allocator giving up a rotor or fixing a tilt, the estimator leaving Tracking, the commander
/// leaving its phase), and the reaction: what the allocator did, and the commander's phases
/// from then on, with their causes.
fn first_sign(log: &FlightLog, from_s: f64) -> Option<(f64, String)> {
    let masks_before = log
        .actuators
        .iter()
        .rev()
        .find(|r| r.t_s < from_s)
        .map_or((0, 0), |r| (r.failed_rotor_mask, r.fixed_tilt_mask));
    let allocator = log
        .actuators
        .iter()
        .find(|r| r.t_s >= from_s && (r.failed_rotor_mask, r.fixed_tilt_mask) != masks_before)
        .map(|r| {
            let list = |mask: u32| {
                (0..6)
                    .filter(|i| mask & (1 << i) != 0)
                    .map(|i| (i + 1).to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            };
            let mut what = Vec::new();
            if r.failed_rotor_mask != 0 {
                what.push(format!(
                    "allocates without rotor {}",
                    list(r.failed_rotor_mask)
                ));
            }
            if r.fixed_tilt_mask != 0 {
                what.push(format!("treats tilt {} as fixed", list(r.fixed_tilt_mask)));
            }
            if what.is_empty() {
                what.push("uses every actuator again".into());
            }
            (r.t_s, format!("the allocator {}", what.join(" and ")))
        });
    let others = estimator_and_commander_sign(log, from_s);
    match (allocator, others) {
        (Some(a), Some(o)) => Some((a.0.min(o.0), format!("{}; {}", a.1, o.1))),
        (a, o) => a.or(o),
    }
}

fn estimator_and_commander_sign(log: &FlightLog, from_s: f64) -> Option<(f64, String)> {
    let was_tracking = log
        .estimate
        .iter()
        .rev()
        .find(|r| r.t_s < from_s)
        .is_some_and(|r| r.tracking);
    let estimator_s = log
        .estimate
        .iter()
        .find(|r| was_tracking && r.t_s >= from_s && !r.tracking)
        .map(|r| r.t_s);
    let before = log.setpoint.iter().rev().find(|r| r.t_s < from_s);
    let mut phase = before.map(|r| (r.phase, r.failsafe));
    let mut changes: Vec<(f64, u32, u32)> = Vec::new();
    for r in log.setpoint.iter().filter(|r| r.t_s >= from_s) {
        if phase != Some((r.phase, r.failsafe)) {
            phase = Some((r.phase, r.failsafe));
            changes.push((r.t_s, r.phase, r.failsafe));
        }
    }
    // A mission's normal end is no reaction to the fault.
    let reacted: Vec<_> = changes.iter().filter(|c| c.2 != 1).collect();
    let commander_s = reacted.first().map(|c| c.0);
    let first_s = match (estimator_s, commander_s) {
        (Some(a), Some(b)) => a.min(b),
        (a, b) => a.or(b)?,
    };
    let mut what: Vec<String> = Vec::new();
    if let Some(t) = estimator_s {
        what.push(format!("the estimator left Tracking at {t:.3} s"));
    }
    if reacted.is_empty() {
        what.push("the commander's phase did not change".into());
    }
    for (t, p, f) in changes.iter().take(6) {
        what.push(format!(
            "{} ({}) at {t:.3} s",
            phase_name(*p),
            cause_name(*f)
        ));
    }
    Some((first_s, what.join("; ")))
}

fn phase_name(phase: u32) -> &'static str {
    ["Disarmed", "Mission", "Hold", "Land"]
        .get(phase as usize)
        .copied()
        .unwrap_or("?")
}

fn cause_name(cause: u32) -> &'static str {
    [
        "no failsafe",
        "mission finished",
        "mocap lost",
        "estimate unusable",
        "actuator failed",
        "process unhealthy",
        "commanded",
    ]
    .get(cause as usize)
    .copied()
    .unwrap_or("?")
}

/// Emulated hardware stamps a cycle on the bridge's clock (simulated time + `offset_ns`): the
/// log is moved back onto simulated time, so that logs of every mode share one time axis. Every
/// row of a cycle had the same `t_s` and gets the same new one, so the join is unaffected.
fn rebase(log: &mut FlightLog, offset_ns: i64) {
    let shift = |t_s: &mut f64| {
        // Cycle stamps are whole ns: this undoes the recorder's scaling exactly while they are
        // below 2^53 ns (104 days of uptime), and beyond that to a few ns, the same for every
        // row of a cycle.
        let ns = (*t_s * 1e9).round() as i128 - i128::from(offset_ns);
        *t_s = ns as f64 * 1e-9;
    };
    log.ground_truth.iter_mut().for_each(|r| shift(&mut r.t_s));
    log.setpoint.iter_mut().for_each(|r| shift(&mut r.t_s));
    log.estimate.iter_mut().for_each(|r| shift(&mut r.t_s));
    log.actuators.iter_mut().for_each(|r| shift(&mut r.t_s));
}

/// An error naming the process, quoting the last error it logged, and pointing at its log.
fn process_failure(ended: &Ended, what: &str) -> anyhow::Error {
    let how = ended.ending.describe();
    let name = &ended.name;
    let log = ended.log.display();
    let gave_up = if ended.gave_up {
        " after reaching its restart limit"
    } else {
        ""
    };
    match &ended.last_error {
        Some(line) => anyhow::anyhow!("{name} {what}{gave_up} ({how}): {line} (log: {log})"),
        None => anyhow::anyhow!("{name} {what}{gave_up} ({how}); see {log}"),
    }
}

/// The config directory: `--config-dir`, else `./config`, else the checkout's `config/` next to
/// the build output (`target/<profile>/voliro` → `config/`).
pub fn find_config_dir(explicit: Option<&Path>, bin_dir: &Path) -> anyhow::Result<PathBuf> {
    if let Some(dir) = explicit {
        return Ok(dir.to_path_buf());
    }
    let candidates = [PathBuf::from("config"), bin_dir.join("../../config")];
    candidates
        .iter()
        .find(|d| d.join("stack.toml").is_file())
        .map(|d| d.canonicalize().unwrap_or_else(|_| d.clone()))
        .ok_or_else(|| {
            anyhow::anyhow!("no config directory with stack.toml found; pass --config-dir")
        })
}
