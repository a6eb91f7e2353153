//! `voliro bench`: the stack's speed, every figure beside baselines measured in the same run
//! (a five-process ring over a raw futex, over Unix datagram sockets, over iceoryx2 with the
//! stack's ports), and `BENCHMARKS.md` written from it. See BENCHMARKS.md for what each part
//! measures and how.

pub mod compute;
pub mod procstat;
pub mod report;
pub mod ring;
pub mod stack;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Serialize;

use ring::{StageReport, Transport};
use voliro_supervisor::{CpuClaim, Placement};

/// `voliro bench`.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// A smoke test: every part, each as small as it can be (seconds, not minutes). Its
    /// figures are not worth quoting.
    #[arg(long)]
    pub quick: bool,
    /// The real-time run lasts 10 minutes instead of `--realtime-s`.
    #[arg(long)]
    pub soak: bool,
    /// Length of the unloaded real-time run, s.
    #[arg(long, default_value_t = 60.0)]
    pub realtime_s: f64,
    /// Length of each of the other real-time runs (under a CPU hog, at normal priority), s.
    #[arg(long, default_value_t = 15.0)]
    pub load_s: f64,
    /// Cycles of each back-to-back ring.
    #[arg(long, default_value_t = 20_000)]
    pub ring_cycles: usize,
    /// Seconds of each ring paced at 1 kHz (for its CPU use).
    #[arg(long, default_value_t = 5.0)]
    pub paced_ring_s: f64,
    /// Parts to run (comma-separated): rings, lockstep, realtime, load, compute, scale, sizes.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "rings,lockstep,realtime,load,compute,scale,sizes"
    )]
    pub parts: Vec<String>,
    /// Where to write the report (Markdown).
    #[arg(long, default_value = "BENCHMARKS.md")]
    pub out: PathBuf,
    /// Print the report as one JSON object on the last line of stdout too.
    #[arg(long)]
    pub json: bool,
    /// Config directory (default: ./config, else the checkout's).
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

/// Everything one run measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub command: String,
    pub machine: Machine,
    pub started_utc: String,
    pub duration_s: f64,
    pub quick: bool,
    pub rings: Vec<RingResult>,
    pub lockstep: Vec<stack::LockstepResult>,
    pub realtime: Vec<stack::RealtimeResult>,
    pub compute: Vec<compute::ComputeResult>,
    pub scale: Vec<stack::ScaleResult>,
    pub sizes: Vec<RingResult>,
}

impl BenchReport {
    /// The baseline ring `transport` (back to back, 136 B) where the scheduler put it, if
    /// measured: the floor.
    pub fn baseline(&self, transport: Transport, wakeup: &str) -> Option<&RingResult> {
        self.baseline_on(transport, wakeup, Placement::Any)
    }

    /// The baseline ring `transport` placed so, if measured.
    pub fn baseline_on(
        &self,
        transport: Transport,
        wakeup: &str,
        placement: Placement,
    ) -> Option<&RingResult> {
        self.ring(transport, wakeup, placement, false)
    }

    /// The ring `transport` paced at 1 kHz, placed so, if measured.
    pub fn paced_on(
        &self,
        transport: Transport,
        wakeup: &str,
        placement: Placement,
    ) -> Option<&RingResult> {
        self.ring(transport, wakeup, placement, true)
    }

    fn ring(
        &self,
        transport: Transport,
        wakeup: &str,
        placement: Placement,
        paced: bool,
    ) -> Option<&RingResult> {
        self.rings.iter().find(|r| {
            r.transport == transport
                && (r.rate_hz > 0.0) == paced
                && r.placement == placement
                && (transport != Transport::Stack || r.wakeup == wakeup)
        })
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    pub cpu: String,
    pub cores: usize,
    pub kernel: String,
    /// `/proc/loadavg` when the run started: other work on the machine.
    pub load_average_at_start: String,
}

/// Percentiles of a set of times, µs.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl Percentiles {
    pub fn of(mut values: Vec<f64>) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        values.sort_by(f64::total_cmp);
        let at = |p: f64| values[((p / 100.0) * (values.len() - 1) as f64).round() as usize];
        Self {
            p50: at(50.0),
            p99: at(99.0),
            p999: at(99.9),
            max: *values.last().expect("not empty"),
        }
    }
}

/// One ring's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RingResult {
    pub transport: Transport,
    /// The stack transports: `VOLIRO_WAKEUP` (futex, iceoryx2); else the transport's own.
    pub wakeup: String,
    pub stages: usize,
    pub message_bytes: usize,
    /// `one-cpu`: every stage on one CPU; `any`: where the scheduler puts them.
    pub placement: Placement,
    /// 0: back to back.
    pub rate_hz: f64,
    pub cycles: usize,
    pub cycle_us: Percentiles,
    pub cycles_per_s: f64,
    /// The whole ring's CPU over the timed cycles, in cores (1.0 = one core busy).
    pub cpu_cores: f64,
    /// The largest stage's resident set, kB.
    pub max_rss_kb: u64,
}

pub fn run(args: &BenchArgs, bin_dir: &Path) -> anyhow::Result<BenchReport> {
    let started = Instant::now();
    let config_dir = crate::sim::find_config_dir(args.config_dir.as_deref(), bin_dir)?;
    let parts = |name: &str| args.parts.iter().any(|p| p == name);
    for part in &args.parts {
        if ![
            "rings", "lockstep", "realtime", "load", "compute", "scale", "sizes",
        ]
        .contains(&part.as_str())
        {
            bail!("--parts: unknown part `{part}`");
        }
    }
    let exe = std::env::current_exe().context("cannot locate the voliro binary")?;
    let scratch = std::env::temp_dir().join(format!("voliro-bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    let plan = Plan::new(args);
    let progress = |what: &str| {
        eprintln!(
            "voliro bench: {what} ({:.0} s)",
            started.elapsed().as_secs_f64()
        )
    };

    let mut report = BenchReport {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        machine: machine(),
        started_utc: utc_now(),
        duration_s: 0.0,
        quick: args.quick,
        rings: Vec::new(),
        lockstep: Vec::new(),
        realtime: Vec::new(),
        compute: Vec::new(),
        scale: Vec::new(),
        sizes: Vec::new(),
    };
    let ring = |transport, wakeup: &'static str, size, rate_hz, cycles, placement| RingRun {
        exe: &exe,
        config_dir: &config_dir,
        transport,
        wakeup,
        placement,
        stages: 5,
        size,
        rate_hz,
        cycles,
        warmup: (cycles / 10).clamp(10, 1000),
    };
    // The baselines first, so that a failure later still leaves them measured.
    if parts("rings") {
        for placement in PLACEMENTS {
            for (transport, wakeup) in RING_VARIANTS {
                progress(&format!(
                    "ring {transport:?} {wakeup}, back to back, {}",
                    placement.name()
                ));
                report
                    .rings
                    .push(ring(transport, wakeup, 136, 0.0, plan.ring_cycles, placement).run()?);
            }
        }
        for placement in PLACEMENTS {
            for (transport, wakeup) in RING_VARIANTS {
                progress(&format!(
                    "ring {transport:?} {wakeup}, 1 kHz, {}",
                    placement.name()
                ));
                report.rings.push(
                    ring(transport, wakeup, 136, 1000.0, plan.paced_cycles, placement).run()?,
                );
            }
        }
    }
    let sims = stack::Sims {
        exe: &exe,
        config_dir: &config_dir,
        scratch: &scratch,
    };
    if parts("lockstep") {
        // Each variant flies `lockstep_repeats` times, the variants interleaved, so that a
        // noisy minute of the machine does not land on one variant; the median flight counts.
        let variants: Vec<(Placement, &str)> = PLACEMENTS
            .into_iter()
            .flat_map(|p| ["futex", "iceoryx2", "iceoryx2-eager"].map(|w| (p, w)))
            .collect();
        let mut flights: Vec<Vec<stack::LockstepResult>> = vec![Vec::new(); variants.len()];
        for repeat in 0..plan.lockstep_repeats {
            for ((placement, wakeup), flown) in variants.iter().zip(&mut flights) {
                progress(&format!(
                    "lockstep {} with {wakeup}, {} ({} of {})",
                    plan.lockstep_scenario,
                    placement.name(),
                    repeat + 1,
                    plan.lockstep_repeats
                ));
                flown.push(sims.lockstep(&plan.lockstep_scenario, wakeup, *placement)?);
            }
        }
        report.lockstep = flights.into_iter().map(stack::median_flight).collect();
    }
    if parts("realtime") {
        progress(&format!("real time for {:.0} s", plan.realtime_s));
        report.realtime.push(sims.realtime(
            "no hog, SCHED_FIFO",
            plan.realtime_s,
            stack::Load::None,
            true,
            Placement::Any,
        )?);
    }
    if parts("load") {
        for (label, load, fifo, placement) in [
            (
                "no hog, normal priority",
                stack::Load::None,
                false,
                Placement::Any,
            ),
            (
                "both cores hogged, SCHED_FIFO",
                stack::Load::BothCores,
                true,
                Placement::Any,
            ),
            (
                "both cores hogged, normal priority",
                stack::Load::BothCores,
                false,
                Placement::Any,
            ),
            (
                "no hog, SCHED_FIFO, one CPU",
                stack::Load::None,
                true,
                Placement::OneCpu,
            ),
            (
                "both cores hogged, SCHED_FIFO, one CPU",
                stack::Load::BothCores,
                true,
                Placement::OneCpu,
            ),
        ] {
            progress(&format!("real time: {label}, {:.0} s", plan.load_s));
            report
                .realtime
                .push(sims.realtime(label, plan.load_s, load, fifo, placement)?);
        }
    }
    if parts("compute") {
        progress("compute per cycle");
        report.compute = compute::run(&config_dir, plan.compute_iterations)?;
    }
    if parts("scale") {
        for placement in PLACEMENTS {
            for n in plan.scale.iter().copied() {
                progress(&format!(
                    "{n} lockstep simulations at once, {}",
                    placement.name()
                ));
                report
                    .scale
                    .push(sims.parallel(&plan.lockstep_scenario, n, placement)?);
            }
        }
    }
    if parts("sizes") {
        for size in plan.sizes.iter().copied() {
            progress(&format!("ring of {size}-byte iceoryx2 slices"));
            report.sizes.push(
                ring(
                    Transport::Slice,
                    "futex",
                    size,
                    0.0,
                    plan.size_cycles,
                    Placement::Any,
                )
                .run()?,
            );
        }
    }
    report.duration_s = started.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&scratch);
    let markdown = report::markdown(&report);
    std::fs::write(&args.out, markdown)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    progress(&format!("wrote {}", args.out.display()));
    Ok(report)
}

/// The ring baselines: (transport, wake-up) back to back and paced.
const RING_VARIANTS: [(Transport, &str); 4] = [
    (Transport::Futex, "futex"),
    (Transport::Uds, "uds"),
    (Transport::Stack, "futex"),
    (Transport::Stack, "iceoryx2"),
];

/// Each baseline and lockstep part runs both ways: the scheduler's placement first (the
/// issue's floor), then every process on one CPU (the stack's lockstep default).
const PLACEMENTS: [Placement; 2] = [Placement::Any, Placement::OneCpu];

/// How big each part is.
struct Plan {
    ring_cycles: usize,
    paced_cycles: usize,
    lockstep_scenario: String,
    lockstep_repeats: usize,
    realtime_s: f64,
    load_s: f64,
    compute_iterations: usize,
    scale: Vec<usize>,
    sizes: Vec<usize>,
    size_cycles: usize,
}

impl Plan {
    fn new(args: &BenchArgs) -> Self {
        if args.quick {
            return Self {
                ring_cycles: 200,
                paced_cycles: 100,
                lockstep_scenario: stack::SHORT_SCENARIO.into(),
                lockstep_repeats: 1,
                realtime_s: 3.0,
                load_s: 3.0,
                compute_iterations: 200,
                scale: vec![1, 2],
                sizes: vec![64, 65_536],
                size_cycles: 200,
            };
        }
        Self {
            ring_cycles: args.ring_cycles,
            paced_cycles: (args.paced_ring_s * 1000.0).round().max(100.0) as usize,
            lockstep_scenario: "hover".into(),
            lockstep_repeats: 3,
            realtime_s: if args.soak { 600.0 } else { args.realtime_s },
            load_s: args.load_s,
            compute_iterations: 20_000,
            scale: vec![1, 2, 4],
            sizes: vec![64, 256, 1024, 4096, 16_384, 65_536],
            size_cycles: (args.ring_cycles / 4).max(1000),
        }
    }
}

/// One ring to start and time.
struct RingRun<'a> {
    exe: &'a Path,
    config_dir: &'a Path,
    transport: Transport,
    wakeup: &'a str,
    placement: Placement,
    stages: usize,
    size: usize,
    rate_hz: f64,
    cycles: usize,
    warmup: usize,
}

impl RingRun<'_> {
    fn run(&self) -> anyhow::Result<RingResult> {
        static RINGS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let name = format!(
            "{}-{}",
            std::process::id(),
            RINGS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        );
        ring::clean_up(&name, self.stages);
        // Held while the ring runs, as a lockstep stack holds its CPU.
        let claim = match self.placement {
            Placement::OneCpu => CpuClaim::least_held()?,
            Placement::Any => None,
        };
        let mut children = Vec::new();
        // The followers first, stage 0 last: it probes until the ring is closed anyway.
        for index in (0..self.stages).rev() {
            let mut command = Command::new(self.exe);
            command
                .arg("bench-stage")
                .args(["--transport", transport_arg(self.transport)])
                .args(["--ring", &name])
                .args(["--index", &index.to_string()])
                .args(["--stages", &self.stages.to_string()])
                .args(["--size", &self.size.to_string()])
                .args(["--cycles", &self.cycles.to_string()])
                .args(["--warmup", &self.warmup.to_string()])
                .args(["--rate-hz", &self.rate_hz.to_string()])
                .arg("--config-dir")
                .arg(self.config_dir)
                .env(voliro_runtime::doorbell::MECHANISM_ENV, self.wakeup)
                .env_remove(voliro_runtime::realtime::PRIORITY_ENV)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped());
            if !matches!(self.wakeup, "futex" | "iceoryx2") {
                command.env_remove(voliro_runtime::doorbell::MECHANISM_ENV);
            }
            if let Some(claim) = &claim {
                voliro_supervisor::placement::pin_to_cpu(&mut command, claim.cpu());
            }
            children.push(command.spawn().context("cannot start a ring stage")?);
        }
        let mut reports: Vec<StageReport> = Vec::new();
        let mut failure = None;
        for child in children {
            let output = child.wait_with_output()?;
            let stdout = String::from_utf8_lossy(&output.stdout);
            match stdout
                .lines()
                .last()
                .map(serde_json::from_str::<StageReport>)
            {
                Some(Ok(report)) if output.status.success() => reports.push(report),
                _ => {
                    failure.get_or_insert(format!(
                        "a {:?} ring stage failed ({}): {}",
                        self.transport,
                        output.status,
                        String::from_utf8_lossy(&output.stderr).trim()
                    ));
                }
            }
        }
        ring::clean_up(&name, self.stages);
        if let Some(failure) = failure {
            bail!(failure);
        }
        let lead = reports
            .iter()
            .find(|r| r.index == 0)
            .context("no report from stage 0")?;
        let timed_s: f64 = lead.cycles_us.iter().sum::<f64>() * 1e-6;
        let wall_s = lead.wall_s.max(1e-9);
        Ok(RingResult {
            transport: self.transport,
            wakeup: self.wakeup.to_string(),
            stages: self.stages,
            message_bytes: self.size,
            placement: self.placement,
            rate_hz: self.rate_hz,
            cycles: lead.cycles_us.len(),
            cycle_us: Percentiles::of(lead.cycles_us.clone()),
            cycles_per_s: lead.cycles_us.len() as f64 / timed_s.max(1e-9),
            cpu_cores: reports.iter().map(|r| r.cpu_s).sum::<f64>() / wall_s,
            max_rss_kb: reports.iter().map(|r| r.max_rss_kb).max().unwrap_or(0),
        })
    }
}

fn transport_arg(transport: Transport) -> &'static str {
    match transport {
        Transport::Futex => "futex",
        Transport::Uds => "uds",
        Transport::Stack => "stack",
        Transport::Slice => "slice",
    }
}

fn machine() -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = cpuinfo
        .lines()
        .find_map(|l| l.strip_prefix("model name"))
        .map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())
        .unwrap_or_else(|| "unknown".into());
    Machine {
        cpu,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
            .unwrap_or_default()
            .trim()
            .to_string(),
        load_average_at_start: std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
            .to_string(),
    }
}

/// Now as `YYYY-MM-DD HH:MM:SS UTC`.
fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rest) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + (month <= 2) as i64;
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

/// Waits for `child` for at most `limit`, killing it after.
pub(crate) fn wait_with_limit(
    child: &mut std::process::Child,
    limit: Duration,
) -> anyhow::Result<std::process::ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            bail!("gave up after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
