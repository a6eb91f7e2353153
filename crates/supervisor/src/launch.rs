//! `voliro launch`: the stack in real time until SIGINT or SIGTERM, supervised: a process that
//! dies or hangs is restarted per its policy with its state, `voliro swap` replaces one in
//! flight, `voliro status` shows them. By default the simulated vehicle flies the endless
//! `hold` scenario; `--hardware emulated` puts the real drivers in front of emulated devices,
//! `--hardware real` drives the vehicle's own.
//!
//! On exit it reports what the stack did: every cycle the IMU started and whether a command
//! answered it, once, and every restart and swap.

mod ledger;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::{ActionRecord, Ended, StackConfig, Supervisor};
use anyhow::{bail, Context};
use serde::Serialize;
use voliro_commander::Scenario;
use voliro_runtime::bus::{list_nodes, NodeLiveness};
use voliro_runtime::prelude::*;

use crate::hardware::HardwareMode;
use crate::stack_plan::{self, PlanOptions};

pub struct LaunchOptions {
    pub scenario: String,
    pub hardware: HardwareMode,
    pub config_dir: PathBuf,
    pub bin_dir: PathBuf,
    pub namespace: String,
    /// Process logs; default a scratch directory named after the namespace.
    pub log_dir: Option<PathBuf>,
    /// Stop by itself after this much wall time, s (measurements, tests).
    pub duration_s: Option<f64>,
    /// Optional processes to start as well (`--with gcs-bridge`).
    pub with: Vec<String>,
}

/// What `voliro launch --json` prints when it stops.
#[derive(Debug, Clone, Serialize)]
pub struct LaunchSummary {
    pub namespace: String,
    pub hardware: &'static str,
    pub wall_time_s: f64,
    /// Cycles the IMU started while the stack ran.
    pub cycles: usize,
    /// Of those, cycles an actuator command answered.
    pub answered: usize,
    /// Cycles no command answered (a stage skipped the sample, or was down), the last 50 ms
    /// before the stop not counted.
    pub unanswered: usize,
    /// Where they were: runs of consecutive unanswered cycles, on the stack clock (the first
    /// 100; `unanswered_spans_not_listed` counts the others).
    pub unanswered_spans: Vec<Span>,
    pub unanswered_spans_not_listed: usize,
    /// Commands refused because their cycle had been answered already, or came from a
    /// superseded instance: a cycle answered twice shows here.
    pub duplicate_commands: u64,
    /// Every swap asked for with `voliro swap`.
    pub swaps: Vec<ActionRecord>,
    /// Every restart: process, pid, and the time from the death to the first output.
    pub restarts: Vec<RestartRecord>,
    /// Processes that ended for good (restart limit).
    pub down: Vec<String>,
    /// Simulated vehicle only: whether it hit the ground too hard, and where it was at the end
    /// (NED, m).
    pub crashed: Option<bool>,
    pub final_position_m: Option<[f64; 3]>,
    /// Simulated vehicle only: the largest distance between the true position and the
    /// setpoint of the same cycle, from the scenario's `scored_from_s` on, m.
    pub max_position_error_m: Option<f64>,
    /// Every death, hang and swap the supervisor reported, with the largest position error in
    /// the second after it (simulated vehicle only); the first 1000, the others counted.
    pub events: Vec<EventRecord>,
    pub events_not_listed: usize,
    pub log_dir: PathBuf,
}

/// One supervisor event, placed on the stack clock.
#[derive(Debug, Clone, Serialize)]
pub struct EventRecord {
    pub kind: String,
    pub process: String,
    /// The newest cycle when the launcher saw it, s.
    pub at_s: f64,
    pub detail: String,
    pub max_position_error_m_next_1s: Option<f64>,
}

/// A run of consecutive cycles.
#[derive(Debug, Clone, Serialize)]
pub struct Span {
    pub from_s: f64,
    pub to_s: f64,
    pub cycles: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct RestartRecord {
    pub process: String,
    pub pid: u32,
    pub death_to_first_output_ms: f64,
}

/// Whether a stack already runs in `namespace`: a node of its supervisor or of one of its
/// processes is alive (a tool looking at it, `voliro status` say, is not a stack). Listing
/// the nodes can fail while another process's node is being created or removed: it is tried
/// again.
fn running_node(
    config_dir: &std::path::Path,
    namespace: &str,
    stack: &StackConfig,
) -> anyhow::Result<Option<String>> {
    let suffix = format!("@{namespace}");
    let of_a_stack = |name: &str| {
        let process = name.split('#').next().unwrap_or("");
        process == "supervisor" || stack.process(process).is_some()
    };
    let mut attempt = 0;
    let nodes = loop {
        match list_nodes(config_dir) {
            Ok(nodes) => break nodes,
            Err(e) if attempt < 20 => {
                tracing::debug!(error = %e, "listing the nodes failed; trying again");
                attempt += 1;
                std::thread::sleep(Duration::from_millis(25));
            }
            Err(e) => return Err(e).context("cannot tell whether a stack already runs"),
        }
    };
    Ok(nodes
        .into_iter()
        .find(|n| {
            n.state == NodeLiveness::Alive && n.name.ends_with(&suffix) && of_a_stack(&n.name)
        })
        .map(|n| n.name))
}

pub fn run(options: &LaunchOptions) -> anyhow::Result<LaunchSummary> {
    let started = Instant::now();
    // Everything is checked before anything starts: a bad file changes nothing that runs.
    let stack: StackConfig = load_config(&options.config_dir, "stack.toml", StackConfig::validate)?;
    let scenario: Scenario = load_config(
        &options.config_dir,
        &format!("scenarios/{}.toml", options.scenario),
        Scenario::validate,
    )?;
    if let Some(node) = running_node(&options.config_dir, &options.namespace, &stack)? {
        bail!(
            "a stack already runs in namespace {:?} ({node} is alive): stop it, or launch in \
             another namespace",
            options.namespace
        );
    }
    let work_dir = options.log_dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("voliro-launch-{}", options.namespace))
    });
    std::fs::create_dir_all(&work_dir)
        .with_context(|| format!("cannot create {}", work_dir.display()))?;
    let cpu_claim = stack_plan::claim_cpu(stack.placement.realtime);
    let plan = stack_plan::plan(
        &stack,
        &PlanOptions {
            scenario: &options.scenario,
            seed: None,
            bin_dir: &options.bin_dir,
            config_dir: &options.config_dir,
            work_dir: &work_dir,
            namespace: &options.namespace,
            lockstep_timeout_s: None,
            hardware: options.hardware,
            duration_s: None,
            report: None,
            pauses: &[],
            extra_peers: &[],
            extra_args: &Default::default(),
            with: &options.with,
            cpu: cpu_claim.as_ref().map(crate::CpuClaim::cpu),
            scenario_arms: false,
            end_after_landing: false,
        },
    )?;
    for (spec, _) in &plan.specs {
        crate::child::check_binary(&spec.binary)
            .map_err(|e| anyhow::anyhow!("{}: {e}", spec.name))?;
    }
    let service_args = ServiceArgs::new(plan.config_dir.clone(), options.namespace.clone());
    let bus = Bus::open("voliro-launch", &service_args)?;
    // Deep enough for the 2 ms between polls at 1 kHz, with margin for a slow poll.
    let mut imu = bus.subscriber(voliro_interfaces::IMU, 512)?;
    let mut commands = bus.subscriber(voliro_interfaces::ACTUATOR_COMMAND, 512)?;
    let mut truth = bus.subscriber(voliro_interfaces::GROUND_TRUTH, 512)?;
    let mut setpoints = bus.subscriber(voliro_interfaces::POSE_SETPOINT, 512)?;
    let mut events = bus.subscriber(voliro_interfaces::SUPERVISOR_EVENT, 64)?;
    let mut crashed = false;
    let mut ledger = ledger::ChainLedger::new((scenario.scored_from_s * 1e9) as u64);
    let mut supervisor = Supervisor::new(&service_args, plan.specs.clone(), stack.swap)?;
    stack_plan::start(&plan, &mut supervisor, ended_error)?;
    tracing::info!(
        namespace = %options.namespace,
        hardware = options.hardware.name(),
        scenario = %options.scenario,
        logs = %work_dir.display(),
        "stack launched: supervised until SIGINT or SIGTERM"
    );
    let mut down = Vec::new();
    let deadline = options.duration_s.map(Duration::from_secs_f64);
    let outcome = loop {
        if shutdown_requested() {
            tracing::info!("termination requested: stopping the stack");
            break Ok(());
        }
        if deadline.is_some_and(|d| started.elapsed() >= d) {
            break Ok(());
        }
        for e in supervisor.poll()? {
            if e.name == "simulator" {
                return finish(supervisor, Err(ended_error(&e))).map(|_| unreachable!());
            }
            tracing::error!(
                process = %e.name,
                ending = %e.ending.describe(),
                "down for good: the stack runs without it"
            );
            down.push(e.name.clone());
        }
        imu.receive_each(|m| ledger.started(m.header.cycle_stamp_ns))?;
        commands.receive_each(|m| ledger.answered(m.header.cycle_stamp_ns))?;
        setpoints.receive_each(|m| ledger.setpoint(m.header.cycle_stamp_ns, m.position_m))?;
        truth.receive_each(|m| {
            crashed |= m.crashed != 0;
            ledger.truth(m.header.cycle_stamp_ns, m.position_m);
        })?;
        events.receive_each(|e| {
            use voliro_interfaces::SupervisorEventKind as K;
            if matches!(
                e.kind,
                K::Exited | K::Hung | K::SwapDone | K::SwapRefused | K::GaveUp
            ) {
                ledger.event(
                    format!("{:?}", e.kind),
                    voliro_runtime::text::text(&e.process),
                    voliro_runtime::text::text(&e.detail),
                );
            }
        })?;
        ledger.judge();
        std::thread::sleep(Duration::from_millis(2));
    };
    let records = supervisor.records().to_vec();
    let restarts = supervisor
        .restarts()
        .iter()
        .map(|(process, pid, latency)| RestartRecord {
            process: process.clone(),
            pid: *pid,
            death_to_first_output_ms: latency.as_secs_f64() * 1e3,
        })
        .collect();
    finish(supervisor, outcome)?;
    // The newest 50 ms are not judged: the chain needs a few ms to answer a sample.
    ledger.judge();
    Ok(LaunchSummary {
        namespace: options.namespace.clone(),
        hardware: options.hardware.name(),
        wall_time_s: started.elapsed().as_secs_f64(),
        cycles: ledger.cycles,
        answered: ledger.answered,
        unanswered: ledger.cycles - ledger.answered,
        unanswered_spans: ledger.spans,
        unanswered_spans_not_listed: ledger.spans_not_listed,
        duplicate_commands: commands.duplicates(),
        swaps: records.into_iter().filter(|r| r.is_swap).collect(),
        restarts,
        down,
        crashed: truth.latest().map(|_| crashed),
        final_position_m: truth.latest().map(|t| t.position_m),
        max_position_error_m: ledger.max_error_m,
        events: ledger.events,
        events_not_listed: ledger.events_not_listed,
        log_dir: work_dir,
    })
}

fn finish(mut supervisor: Supervisor, outcome: anyhow::Result<()>) -> anyhow::Result<()> {
    // The simulator (with emulated hardware, the devices) stops last, so no driver sees its
    // port vanish.
    supervisor.stop_all(Duration::from_secs(5), Some("simulator"));
    outcome
}

fn ended_error(e: &Ended) -> anyhow::Error {
    let quote = e.last_error.as_deref().unwrap_or("");
    anyhow::anyhow!(
        "{} ended ({}) {quote} (log: {})",
        e.name,
        e.ending.describe(),
        e.log.display()
    )
}
