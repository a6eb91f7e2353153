//! The operator's commands on a running stack: `voliro status` (each process's state, pid,
//! restarts and active instance, from the supervisor) and `voliro swap` (replace one process in
//! flight, through the supervisor). Both check what they are given before anything is sent.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Serialize;
use voliro_interfaces::{
    self as ifc, StackStatus, SupervisorEventKind, SupervisorRequest, SupervisorRequestKind,
};
use voliro_runtime::prelude::*;
use voliro_runtime::text::{fits, fixed, text};
use voliro_supervisor::StackConfig;

/// How long a stack may take to show its supervisor's status (it publishes at 2 Hz).
const STATUS_TIMEOUT: Duration = Duration::from_secs(3);

/// One process, as `voliro status --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessLine {
    pub name: String,
    pub state: String,
    pub pid: u32,
    pub active_instance: u32,
    pub restarts: u32,
    pub health: String,
    pub cycles: u64,
}

/// The newest status of the stack in the bus's namespace, or an error naming the namespace.
pub fn stack_status(bus: &Bus) -> anyhow::Result<StackStatus> {
    let mut status: Subscriber<StackStatus> = bus.waking_subscriber(ifc::STACK_STATUS, 16)?;
    let start = Instant::now();
    loop {
        status.receive()?;
        if let Some(s) = status.latest() {
            return Ok(*s);
        }
        if start.elapsed() > STATUS_TIMEOUT || shutdown_requested() {
            bail!(
                "no stack is running in namespace {:?}: no supervisor status within {:?} \
                 (start one with `voliro launch`, or name its --namespace)",
                bus.namespace(),
                STATUS_TIMEOUT
            );
        }
        status.wait(Duration::from_millis(100))?;
    }
}

pub fn status_lines(status: &StackStatus) -> Vec<ProcessLine> {
    status.processes[..status.count as usize]
        .iter()
        .map(|p| ProcessLine {
            name: text(&p.name),
            state: format!("{:?}", p.state),
            pid: p.pid,
            active_instance: p.active_instance_id,
            restarts: p.restarts,
            health: format!("{:?}", p.health),
            cycles: p.cycles,
        })
        .collect()
}

pub fn print_status(status: &StackStatus) {
    println!("supervisor pid {}", status.supervisor_pid);
    println!(
        "{:<18} {:<11} {:>8} {:>9} {:>9} {:<15} {:>10}",
        "process", "state", "pid", "instance", "restarts", "health", "cycles"
    );
    for p in status_lines(status) {
        println!(
            "{:<18} {:<11} {:>8} {:>9} {:>9} {:<15} {:>10}",
            p.name, p.state, p.pid, p.active_instance, p.restarts, p.health, p.cycles
        );
    }
}

/// What `voliro swap` was asked.
pub struct SwapRequest {
    pub process: String,
    pub binary: Option<PathBuf>,
    pub config_dir: Option<PathBuf>,
    /// Longest wait for the outcome.
    pub timeout: Duration,
}

/// The outcome of a swap: its supervisor event's words and the new and old pids.
#[derive(Debug, Clone, Serialize)]
pub struct SwapOutcome {
    pub process: String,
    pub done: bool,
    pub detail: String,
    pub new_pid: u32,
    pub old_pid: u32,
    pub duration_ms: f64,
}

fn absolute(path: &Path, what: &str) -> anyhow::Result<PathBuf> {
    let path = path
        .canonicalize()
        .with_context(|| format!("{what} {}: not found", path.display()))?;
    let shown = path.display().to_string();
    if !fits::<256>(&shown) {
        bail!("{what} {shown}: longer than the 255 bytes a request carries");
    }
    Ok(path)
}

/// Checks the request against the stack's description and the running stack, sends it to
/// the supervisor, and waits for the outcome. Nothing is sent if a check fails.
pub fn swap(bus: &Bus, stack: &StackConfig, request: &SwapRequest) -> anyhow::Result<SwapOutcome> {
    let name = &request.process;
    let Some(process) = stack.process(name) else {
        let names: Vec<&str> = stack.processes.iter().map(|p| p.name.as_str()).collect();
        bail!(
            "no process {name:?} in stack.toml (its processes: {})",
            names.join(", ")
        );
    };
    if !process.hot_swap {
        let swappable: Vec<&str> = stack
            .processes
            .iter()
            .filter(|p| p.hot_swap)
            .map(|p| p.name.as_str())
            .collect();
        bail!(
            "{name} may not be hot-swapped (stack.toml: hot_swap); the ones that may: {}",
            swappable.join(", ")
        );
    }
    let binary = request
        .binary
        .as_deref()
        .map(|b| absolute(b, "binary"))
        .transpose()?;
    if let Some(binary) = &binary {
        voliro_supervisor::child::check_binary(binary).map_err(anyhow::Error::msg)?;
    }
    let config_dir = request
        .config_dir
        .as_deref()
        .map(|d| absolute(d, "config directory"))
        .transpose()?;
    if let Some(dir) = &config_dir {
        if !dir.is_dir() {
            bail!("config directory {}: not a directory", dir.display());
        }
    }
    let status = stack_status(bus)?;
    let running = status_lines(&status).into_iter().find(|p| p.name == *name);
    match running {
        Some(p) if p.state == "Running" => {}
        Some(p) => bail!(
            "{name} is {} in this stack, not running: nothing to swap",
            p.state
        ),
        None => bail!(
            "{name} does not run in this stack (namespace {:?})",
            bus.namespace()
        ),
    }
    let mut events = bus.waking_subscriber(ifc::SUPERVISOR_EVENT, 256)?;
    let mut requests = bus.status_publisher(ifc::SUPERVISOR_REQUEST)?;
    let request_id = (std::process::id() as u64) << 32 | (monotonic_ns() & 0xffff_ffff);
    let path_field = |p: &Option<PathBuf>| {
        p.as_ref()
            .map_or([0; 256], |p| fixed(&p.display().to_string()))
    };
    requests.publish(
        SupervisorRequest {
            request_id,
            kind: SupervisorRequestKind::Swap,
            process: fixed(name),
            binary: path_field(&binary),
            config_dir: path_field(&config_dir),
            ..Default::default()
        },
        monotonic_ns(),
        0,
    )?;
    let start = Instant::now();
    while start.elapsed() < request.timeout && !shutdown_requested() {
        let mut outcome = None;
        events.receive_each(|e| {
            let answer = matches!(
                e.kind,
                SupervisorEventKind::SwapDone | SupervisorEventKind::SwapRefused
            );
            if e.request_id == request_id && answer {
                outcome = Some(SwapOutcome {
                    process: name.clone(),
                    done: e.kind == SupervisorEventKind::SwapDone,
                    detail: text(&e.detail),
                    new_pid: e.pid,
                    old_pid: e.previous_pid,
                    duration_ms: e.latency_us as f64 * 1e-3,
                });
            }
        })?;
        if let Some(outcome) = outcome {
            return Ok(outcome);
        }
        events.wait(Duration::from_millis(50))?;
    }
    bail!(
        "no answer from the supervisor within {:?}: the swap may still be in progress (see `voliro status`)",
        request.timeout
    )
}
