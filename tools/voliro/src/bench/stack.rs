//! The stack itself under `voliro bench`: lockstep flights (wall time per step, wake-up
//! counts), real-time flights (chain latency stamped at arrival, CPU and memory per process),
//! the same under a CPU hog, and several simulations at once.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Serialize;
use voliro_runtime::wakeups::WakeupCounts;
use voliro_supervisor::Placement;

use super::procstat::{self, ProcessUsage};
use super::Percentiles;

/// The scenario `--quick` flies: a short hop, so that a smoke test takes seconds.
pub const SHORT_SCENARIO: &str = "bench-short";

pub struct Sims<'a> {
    pub exe: &'a Path,
    pub config_dir: &'a Path,
    pub scratch: &'a Path,
}

/// Wake-up counts per simulated step, summed over the stack's processes.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct PerStep {
    pub notifications: f64,
    pub listeners_notified: f64,
    pub wake_syscalls: f64,
    pub waits: f64,
    pub sleeps: f64,
    pub woken: f64,
    pub empty_wakes: f64,
    pub timeouts: f64,
}

impl PerStep {
    fn of(counts: &WakeupCounts, steps: f64) -> Self {
        let per = |n: u64| n as f64 / steps.max(1.0);
        Self {
            notifications: per(counts.notifications),
            listeners_notified: per(counts.listeners_notified),
            wake_syscalls: per(counts.wake_syscalls),
            waits: per(counts.waits),
            sleeps: per(counts.sleeps),
            woken: per(counts.woken),
            empty_wakes: per(counts.empty_wakes),
            timeouts: per(counts.timeouts),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct LockstepResult {
    pub scenario: String,
    /// `VOLIRO_WAKEUP`: futex (the doorbell), iceoryx2 (its event service, listeners created
    /// at the first wait), iceoryx2-eager (a listener on every waking port: the stack before).
    pub wakeup: String,
    /// `voliro sim --placement`: one-cpu (the lockstep default) or any.
    pub placement: Placement,
    pub steps: u64,
    pub wall_time_s: f64,
    pub wall_per_step_us: f64,
    pub real_time_factor: f64,
    /// IMU publication to the answering command's arrival, µs.
    pub chain_latency_us: Percentiles,
    /// Summed over the stack's processes.
    pub wakeups_per_step: PerStep,
    /// Each process's own, per step.
    pub wakeups_per_step_by_process: BTreeMap<String, PerStep>,
    /// The wall time per step of every flight of this variant, µs, in the order flown; the
    /// figures above are the median flight's.
    pub flights_wall_per_step_us: Vec<f64>,
}

/// The flight of median wall time per step of one variant's flights, with all their times.
pub fn median_flight(mut flights: Vec<LockstepResult>) -> LockstepResult {
    let times: Vec<f64> = flights.iter().map(|f| f.wall_per_step_us).collect();
    flights.sort_by(|a, b| a.wall_per_step_us.total_cmp(&b.wall_per_step_us));
    let mut median = flights.swap_remove(flights.len() / 2);
    median.flights_wall_per_step_us = times;
    median
}

#[derive(Debug, Clone, Serialize)]
pub struct RealtimeResult {
    pub label: String,
    pub placement: Placement,
    pub duration_s: f64,
    pub steps: u64,
    /// IMU publication to the arrival of the answering command, stamped when it arrives, µs.
    pub chain_latency_us: Percentiles,
    /// Cycles answered later than the 1 ms period, plus cycles never answered.
    pub deadline_misses: u64,
    pub unanswered: u64,
    /// Processes of the stack that ran `SCHED_FIFO`, of those watched.
    pub fifo_processes: usize,
    pub watched_processes: usize,
    /// The stack's services (simulator included, the voliro tool not), in cores.
    pub stack_cpu_cores: f64,
    /// Of that, the simulator's: the vehicle and its sensors, which on the vehicle are not
    /// a process of the stack (the drivers stand in its place).
    pub simulator_cpu_cores: f64,
    /// The `voliro sim` process itself: the recorder and the supervisor.
    pub tool_cpu_cores: f64,
    pub processes: Vec<ProcessUsage>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ScaleResult {
    pub simulations: usize,
    pub placement: Placement,
    /// Simulated steps of all of them per second of wall time.
    pub steps_per_s: f64,
    /// Each one's wall time per step, µs (the mean over the simulations).
    pub wall_per_step_us: f64,
    pub wall_time_s: f64,
}

/// What the bench reads of `voliro sim --json`.
#[derive(Debug, Clone, serde::Deserialize)]
struct SimJson {
    sim_time_s: f64,
    wall_time_s: f64,
    real_time_factor: f64,
    chain_latency_us: LatencyJson,
}

#[derive(Debug, Clone, serde::Deserialize)]
struct LatencyJson {
    p50: f64,
    p99: f64,
    #[serde(default)]
    p999: f64,
    max: f64,
    #[serde(default)]
    answered: u64,
    #[serde(default)]
    later_than_period: u64,
}

impl LatencyJson {
    fn percentiles(&self) -> Percentiles {
        Percentiles {
            p50: self.p50,
            p99: self.p99,
            p999: self.p999,
            max: self.max,
        }
    }
}

/// The background load: busy threads, one per core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Load {
    None,
    BothCores,
}

struct Hog {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hog {
    fn start(load: Load) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let cores = match load {
            Load::None => 0,
            Load::BothCores => std::thread::available_parallelism().map_or(2, |n| n.get()),
        };
        let threads = (0..cores)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Hog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

impl Sims<'_> {
    /// A copy of the config directory with the bench's scenarios, optionally without the
    /// processes' real-time priorities.
    fn config_copy(&self, fifo: bool, realtime_s: Option<f64>) -> anyhow::Result<PathBuf> {
        let dir = self.scratch.join(format!(
            "config-{}-{}",
            if fifo { "fifo" } else { "normal" },
            realtime_s.map_or(0, |s| (s * 1000.0) as u64)
        ));
        if !dir.is_dir() {
            voliro_runtime::config::copy_dir(self.config_dir, &dir)?;
            std::fs::write(
                dir.join("scenarios").join(format!("{SHORT_SCENARIO}.toml")),
                scenario_text(None),
            )?;
            if !fifo {
                // Every process at normal priority: their `realtime_priority` goes (the
                // keeper's, a systemd unit's setting, stays: the bench starts no keeper).
                let path = dir.join("stack.toml");
                let mut stack: toml::Table = toml::from_str(&std::fs::read_to_string(&path)?)?;
                if let Some(processes) = stack.get_mut("process").and_then(|p| p.as_array_mut()) {
                    for p in processes.iter_mut().filter_map(|p| p.as_table_mut()) {
                        p.remove("realtime_priority");
                    }
                }
                std::fs::write(&path, toml::to_string(&stack)?)?;
            }
        }
        if let Some(seconds) = realtime_s {
            std::fs::write(
                dir.join("scenarios")
                    .join(format!("{}.toml", realtime_scenario(seconds))),
                scenario_text(Some(seconds)),
            )?;
        }
        Ok(dir)
    }

    fn sim(
        &self,
        scenario: &str,
        config: &Path,
        wakeup: &str,
        realtime: bool,
        placement: Placement,
    ) -> Command {
        let mut command = Command::new(self.exe);
        command
            .arg("sim")
            .arg(scenario)
            .arg("--json")
            .arg("--config-dir")
            .arg(config)
            .args(["--placement", placement.name()])
            .env(voliro_runtime::doorbell::MECHANISM_ENV, wakeup)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if realtime {
            command.arg("--realtime");
        }
        command
    }

    pub fn lockstep(
        &self,
        scenario: &str,
        wakeup: &str,
        placement: Placement,
    ) -> anyhow::Result<LockstepResult> {
        let config = self.config_copy(true, None)?;
        let counts_dir = self
            .scratch
            .join(format!("counts-{wakeup}-{}", placement.name()));
        let _ = std::fs::remove_dir_all(&counts_dir);
        std::fs::create_dir_all(&counts_dir)?;
        let mut command = self.sim(scenario, &config, wakeup, false, placement);
        command.env(voliro_runtime::wakeups::COUNTS_DIR_ENV, &counts_dir);
        let result = finish(command.spawn()?, Duration::from_secs(600))?;
        let steps = (result.sim_time_s * 1000.0).round() as u64;
        let mut total = WakeupCounts::default();
        let mut by_process = BTreeMap::new();
        for entry in std::fs::read_dir(&counts_dir)? {
            let path = entry?.path();
            let counts: WakeupCounts = serde_json::from_str(&std::fs::read_to_string(&path)?)
                .with_context(|| format!("{}: malformed", path.display()))?;
            let process = path
                .file_stem()
                .and_then(|s| s.to_str())
                .and_then(|s| s.rsplit_once('-').map(|(name, _pid)| name.to_string()))
                .unwrap_or_default();
            add(&mut total, &counts);
            let entry = by_process
                .entry(process)
                .or_insert_with(WakeupCounts::default);
            add(entry, &counts);
        }
        if by_process.is_empty() {
            bail!(
                "no process wrote its wake-up counts to {}",
                counts_dir.display()
            );
        }
        Ok(LockstepResult {
            scenario: scenario.into(),
            wakeup: wakeup.into(),
            placement,
            steps,
            wall_time_s: result.wall_time_s,
            wall_per_step_us: result.wall_time_s * 1e6 / steps.max(1) as f64,
            real_time_factor: result.real_time_factor,
            chain_latency_us: result.chain_latency_us.percentiles(),
            wakeups_per_step: PerStep::of(&total, steps as f64),
            wakeups_per_step_by_process: by_process
                .iter()
                .map(|(name, counts)| (name.clone(), PerStep::of(counts, steps as f64)))
                .collect(),
            flights_wall_per_step_us: Vec::new(),
        })
    }

    pub fn realtime(
        &self,
        label: &str,
        seconds: f64,
        load: Load,
        fifo: bool,
        placement: Placement,
    ) -> anyhow::Result<RealtimeResult> {
        let config = self.config_copy(fifo, Some(seconds))?;
        let scenario = realtime_scenario(seconds);
        let hog = Hog::start(load);
        let mut child = self
            .sim(&scenario, &config, "futex", true, placement)
            .spawn()?;
        let root = child.id();
        let output = Output::take(&mut child)?;
        let mut watch = procstat::Watch::default();
        let mut policies = BTreeMap::new();
        let start = Instant::now();
        // Readings from 1 s in (the stack is up) to the end.
        let limit = Duration::from_secs_f64(seconds * 3.0 + 120.0);
        let status = loop {
            if let Some(status) = child.try_wait()? {
                break status;
            }
            if start.elapsed() > Duration::from_secs(1) {
                watch.sample(root);
                for pid in procstat::children(root) {
                    if let Some(policy) = procstat::policy(pid) {
                        policies.insert(pid, policy);
                    }
                }
            }
            if start.elapsed() > limit {
                let _ = child.kill();
                bail!("the real-time flight did not end within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(250));
        };
        drop(hog);
        let (stdout, stderr) = output.join();
        let result = parse_output(status, &stdout, &stderr)?;
        let steps = (result.sim_time_s * 1000.0).round() as u64;
        let latency = &result.chain_latency_us;
        let unanswered = steps.saturating_sub(latency.answered);
        let processes = watch.usage();
        let tool = |p: &ProcessUsage| p.name == "voliro";
        Ok(RealtimeResult {
            label: label.into(),
            placement,
            duration_s: result.sim_time_s,
            steps,
            chain_latency_us: latency.percentiles(),
            deadline_misses: latency.later_than_period + unanswered,
            unanswered,
            fifo_processes: policies
                .values()
                .filter(|&&p| p == libc::SCHED_FIFO as u32)
                .count(),
            watched_processes: policies.len(),
            stack_cpu_cores: processes
                .iter()
                .filter(|p| !tool(p))
                .map(|p| p.cpu_fraction)
                .sum(),
            simulator_cpu_cores: processes
                .iter()
                .filter(|p| p.name == "simulator")
                .map(|p| p.cpu_fraction)
                .sum(),
            tool_cpu_cores: processes
                .iter()
                .filter(|p| tool(p))
                .map(|p| p.cpu_fraction)
                .sum(),
            processes,
        })
    }

    pub fn parallel(
        &self,
        scenario: &str,
        n: usize,
        placement: Placement,
    ) -> anyhow::Result<ScaleResult> {
        let config = self.config_copy(true, None)?;
        let start = Instant::now();
        let children: Vec<_> = (0..n)
            .map(|_| {
                self.sim(scenario, &config, "futex", false, placement)
                    .spawn()
            })
            .collect::<Result<_, _>>()?;
        let mut results = Vec::new();
        for child in children {
            results.push(finish(child, Duration::from_secs(900))?);
        }
        let wall_time_s = start.elapsed().as_secs_f64();
        let steps: Vec<f64> = results.iter().map(|r| r.sim_time_s * 1000.0).collect();
        Ok(ScaleResult {
            simulations: n,
            placement,
            steps_per_s: results
                .iter()
                .zip(&steps)
                .map(|(r, s)| s / r.wall_time_s.max(1e-9))
                .sum(),
            wall_per_step_us: results
                .iter()
                .zip(&steps)
                .map(|(r, s)| r.wall_time_s * 1e6 / s.max(1.0))
                .sum::<f64>()
                / n as f64,
            wall_time_s,
        })
    }
}

fn add(total: &mut WakeupCounts, counts: &WakeupCounts) {
    total.notifications += counts.notifications;
    total.listeners_notified += counts.listeners_notified;
    total.wake_syscalls += counts.wake_syscalls;
    total.waits += counts.waits;
    total.sleeps += counts.sleeps;
    total.woken += counts.woken;
    total.empty_wakes += counts.empty_wakes;
    total.timeouts += counts.timeouts;
}

/// A child's stdout and stderr, read while it runs, so that a chatty child never blocks on a
/// full pipe.
struct Output {
    stdout: std::thread::JoinHandle<String>,
    stderr: std::thread::JoinHandle<String>,
}

impl Output {
    fn take(child: &mut std::process::Child) -> anyhow::Result<Self> {
        let stdout = child.stdout.take().context("no stdout")?;
        let stderr = child.stderr.take().context("no stderr")?;
        Ok(Self {
            stdout: std::thread::spawn(move || std::io::read_to_string(stdout).unwrap_or_default()),
            stderr: std::thread::spawn(move || std::io::read_to_string(stderr).unwrap_or_default()),
        })
    }

    fn join(self) -> (String, String) {
        (
            self.stdout.join().unwrap_or_default(),
            self.stderr.join().unwrap_or_default(),
        )
    }
}

fn finish(mut child: std::process::Child, limit: Duration) -> anyhow::Result<SimJson> {
    let output = Output::take(&mut child)?;
    let status = super::wait_with_limit(&mut child, limit)?;
    let (stdout, stderr) = output.join();
    parse_output(status, &stdout, &stderr)
}

fn parse_output(
    status: std::process::ExitStatus,
    stdout: &str,
    stderr: &str,
) -> anyhow::Result<SimJson> {
    if !status.success() {
        let tail: Vec<&str> = stderr.lines().rev().take(5).collect();
        bail!(
            "voliro sim failed ({status}): {}",
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
    }
    let line = stdout
        .lines()
        .last()
        .context("voliro sim printed nothing")?;
    serde_json::from_str(line).context("voliro sim's JSON is malformed")
}

fn realtime_scenario(seconds: f64) -> String {
    format!("bench-realtime-{}ms", (seconds * 1000.0).round() as u64)
}

/// A hover whose flight lasts about `seconds` (take-off, hold, landing; the landing takes
/// about 5 s), or, for None, the short hop of `--quick`.
fn scenario_text(seconds: Option<f64>) -> String {
    let (climb_s, height_m, end_s) = match seconds {
        None => (2.0, 0.4, 2.5),
        Some(s) => {
            let end = (s - 5.0).max(2.5);
            let climb = (end * 0.5).clamp(2.0, 5.0);
            (
                climb,
                if end > 6.0 { 1.5 } else { 0.4 },
                end.max(climb + 0.5),
            )
        }
    };
    // Scored from the start of the mission: a real-time flight at normal priority on a loaded
    // machine may hold (a stage reported late) and land before a later window begins, and a
    // flight with no scored row fails `voliro sim`. The bench does not use the score.
    let scored_from = 0.0;
    format!(
        "description = \"voliro bench: take off, hold, land (generated)\"\n\
         scored_from_s = {scored_from:.3}\n\
         scored_until_s = {end_s:.3}\n\n\
         [[keyframe]]\nt_s = 0.0\nposition_m = [0.0, 0.0, -0.15]\nyaw_roll_pitch_deg = [0.0, 0.0, 0.0]\n\n\
         [[keyframe]]\nt_s = 1.0\nposition_m = [0.0, 0.0, -0.15]\nyaw_roll_pitch_deg = [0.0, 0.0, 0.0]\n\n\
         [[keyframe]]\nt_s = {climb_s:.3}\nposition_m = [0.0, 0.0, -{height_m:.3}]\nyaw_roll_pitch_deg = [0.0, 0.0, 0.0]\n\n\
         [[keyframe]]\nt_s = {end_s:.3}\nposition_m = [0.0, 0.0, -{height_m:.3}]\nyaw_roll_pitch_deg = [0.0, 0.0, 0.0]\n"
    )
}
