//! `voliro`: fly the stack in simulation, allocate one wrench, run the estimator on recorded
//! files, and inspect a running stack.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use voliro_cli::sim::{self, SimOptions};
use voliro_interfaces::GcsCommandKind;
use voliro_runtime::prelude::*;
use voliro_supervisor::hardware::HardwareMode;
use voliro_supervisor::schedule::{self, ActionKind};
use voliro_supervisor::SwapTo;

#[derive(Parser)]
#[command(name = "voliro", about = "The Voliro flight stack's command-line tool")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per process: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Start the simulator and every service as separate processes, fly a scenario in
    /// lockstep (or in real time, or on emulated hardware), stop them all, and print the
    /// metrics.
    Sim {
        /// Scenario name: config/scenarios/<name>.toml (hover, flip, plus, ...).
        #[arg(required_unless_present = "merge")]
        scenario: Option<String>,
        /// Seed of the simulator's sensor noise (default: simulator.toml's).
        #[arg(long)]
        seed: Option<u64>,
        /// Write CSV logs, PNG plots and the processes' logs here.
        #[arg(long)]
        log: Option<PathBuf>,
        /// Print the metrics as one JSON object on the last line of stdout.
        #[arg(long)]
        json: bool,
        /// Config directory (default: ./config, else the checkout's).
        #[arg(long)]
        config_dir: Option<PathBuf>,
        /// Bus namespace (default: unique to this run, so parallel runs never meet).
        #[arg(long)]
        namespace: Option<String>,
        /// Wall-clock time a stage may take to answer one lockstep cycle before the run is
        /// stopped with that stage named, s.
        #[arg(long, default_value_t = 5.0)]
        lockstep_timeout_s: f64,
        /// Pace the simulator by the wall clock instead of lockstep: every stage then uses the
        /// newest sample of each input, as on the vehicle. Not bit-repeatable.
        #[arg(long)]
        realtime: bool,
        /// No simulated operator: the scenario does not arm at its `arm_at_s`, an operator
        /// does (a ground station's arm or take-off, `voliro arm`, `voliro takeoff`), as on the
        /// vehicle. The run ends at the first touchdown after a flight, or at its time limit,
        /// which grows by the operator's time to arm (60 s); it is scored where the vehicle held
        /// what the operator set (Hold, Offboard; if it never held, wherever it was armed). Real
        /// time only.
        #[arg(long)]
        operator_arms: bool,
        /// `emulated`: the simulator runs behind an emulated flight controller (MAVLink over
        /// UDP) and six emulated MCBL drives (pseudo-terminals), and the real esc-bridge and
        /// tilt-driver run in the loop with the vehicle's configuration (only the ports
        /// differ). Always real time.
        #[arg(long, value_enum, default_value_t = HardwareArg::Simulated)]
        hardware: HardwareArg,
        /// Hot-swap `<process>` at simulated time `<t_s>` (lockstep): a new instance takes
        /// over its state at that cycle boundary. Repeatable.
        #[arg(long, value_name = "PROCESS@T_S")]
        swap: Vec<String>,
        /// The binary the swapped-in instances run (default: the same).
        #[arg(long)]
        swap_binary: Option<PathBuf>,
        /// The config directory the swapped-in instances read (default: the same).
        #[arg(long)]
        swap_config_dir: Option<PathBuf>,
        /// Start an optional process of stack.toml as well (`gcs-bridge`: the ground link;
        /// real time only). Repeatable.
        #[arg(long, value_name = "PROCESS")]
        with: Vec<String>,
        /// Where the stack's processes run: `one-cpu` (all on the CPU the fewest running
        /// stacks hold) or `any` (the scheduler's choice). Default: stack.toml's `[placement]`
        /// (one CPU in lockstep, any in real time). Never changes what a lockstep run computes.
        #[arg(long, value_parser = voliro_supervisor::Placement::parse)]
        placement: Option<voliro_supervisor::Placement>,
        /// SIGKILL `<process>` at simulated time `<t_s>` (lockstep); the supervisor restarts it
        /// per its policy, resuming from its last state. Repeatable.
        #[arg(long, value_name = "PROCESS@T_S")]
        kill: Vec<String>,
        /// SIGSTOP `<process>` at simulated time `<t_s>` (lockstep): a hang, which the
        /// simulator names after the lockstep timeout. Repeatable.
        #[arg(long, value_name = "PROCESS@T_S")]
        hang: Vec<String>,
        /// One Monte-Carlo run: fly the plant errors this file's distributions draw with
        /// `--seed` (config/montecarlo.toml); the JSON gains `montecarlo_draw`.
        #[arg(long, value_name = "FILE")]
        montecarlo: Option<PathBuf>,
        #[command(flatten)]
        run_set: RunSetArgs,
    },
    /// Run the stack in real time until SIGINT or SIGTERM, supervised: a process that dies or
    /// hangs is restarted with its state; `voliro swap` replaces one in flight.
    Launch {
        /// The mission: config/scenarios/<name>.toml (`hold` never ends).
        #[arg(long, default_value = "hold")]
        scenario: String,
        /// `simulated`: the simulator is the vehicle. `emulated`: the real tilt-driver and
        /// esc-bridge in front of emulated devices. `real`: the vehicle's own flight controller
        /// and drives, on the ports of the config.
        #[arg(long, value_enum, default_value_t = LaunchHardware::Simulated)]
        hardware: LaunchHardware,
        /// The stack's namespace on the bus.
        #[arg(long, default_value = "default")]
        namespace: String,
        #[arg(long)]
        config_dir: Option<PathBuf>,
        /// The processes' logs (default: a scratch directory named after the namespace).
        #[arg(long)]
        log: Option<PathBuf>,
        /// Stop by itself after this much wall time, s.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Print what the stack did as one JSON line when it stops.
        #[arg(long)]
        json: bool,
        /// Start an optional process of stack.toml as well (`gcs-bridge`). Repeatable.
        #[arg(long, value_name = "PROCESS")]
        with: Vec<String>,
    },
    /// Arm a running stack (`voliro launch`, the systemd units) and start its mission, once
    /// every pre-arm check passes; refused with the failing check otherwise.
    Arm {
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Arm if disarmed (the pre-arm checks apply) and climb to a height above where the
    /// vehicle armed, then hold there.
    Takeoff {
        /// The height, m.
        #[arg(long, default_value_t = 1.0)]
        altitude_m: f64,
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Hold the present setpoint at rest.
    Hold {
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Land where the vehicle is; it disarms at the touchdown.
    Land {
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Return to launch: at the present height back to above where the vehicle armed, then
    /// land there (in the air only).
    Rtl {
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Disarm: on the ground only (refused in the air).
    Disarm {
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// The emergency stop: the rotors stop. On the ground a disarm; in the air only with
    /// --force, and then the vehicle falls.
    Kill {
        /// Stop the rotors in the air too.
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        target: voliro_cli::operator_cli::OperatorTarget,
    },
    /// Each process of a running stack: its state, pid, restarts and active instance.
    Status {
        #[arg(long, default_value = "default")]
        namespace: String,
        #[arg(long)]
        json: bool,
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// Replace a process of a running stack (`voliro launch`, `voliro sim --realtime`) by a new
    /// instance that takes over its state at a cycle boundary.
    Swap {
        /// position-control, attitude-control, allocator, commander or estimator.
        process: String,
        /// The new instance's binary (default: the running one's).
        #[arg(long)]
        binary: Option<PathBuf>,
        /// The new instance's config directory (default: the running one's).
        #[arg(long)]
        config_dir: Option<PathBuf>,
        #[arg(long, default_value = "default")]
        namespace: String,
        /// Longest wait for the outcome, s.
        #[arg(long, default_value_t = 60.0)]
        timeout_s: f64,
        #[arg(long)]
        json: bool,
        /// The config directory whose stack.toml describes the running stack (default:
        /// ./config, else the checkout's).
        #[arg(long)]
        stack_dir: Option<PathBuf>,
    },
    /// Write the stack's systemd units (one service per process and voliro.target) and the
    /// vehicle's iceoryx2.toml, made from stack.toml.
    Systemd {
        /// Where to write them.
        #[arg(long)]
        out: PathBuf,
        /// Where the binaries are installed on the vehicle (absolute).
        #[arg(long, default_value = "/opt/voliro/bin")]
        bin_dir: PathBuf,
        /// Where the config is installed on the vehicle (absolute).
        #[arg(long, default_value = "/etc/voliro")]
        install_config_dir: PathBuf,
        #[arg(long, default_value = "default")]
        namespace: String,
        /// The unprivileged user (and group) the stack runs as.
        #[arg(long, default_value = "voliro")]
        user: String,
        /// Which processes: `real` (the drivers, no simulator), `emulated`, or `simulated`.
        #[arg(long, value_enum, default_value_t = LaunchHardware::Real)]
        hardware: LaunchHardware,
        #[arg(long, default_value = "hold")]
        scenario: String,
        /// The config directory the units are made from (default: ./config, else the
        /// checkout's).
        #[arg(long)]
        config_dir: Option<PathBuf>,
        /// An optional process of stack.toml to run as a unit too (`gcs-bridge`: the ground
        /// link). Repeatable
        #[arg(long = "with", value_name = "PROCESS")]
        with: Vec<String>,
    },
    /// Inject a fault into a running stack; exits 0 only once the process that applies it says
    /// it is in effect. `--list` prints every target and kind that exists.
    Fault {
        /// `<process>` (crash, hang, slow) or `<process>:<topic>` (its samples of that topic).
        #[arg(required_unless_present_any = ["list", "end"])]
        target: Option<String>,
        /// off, stuck, garbage, wrong, slow, delayed, intermittent, duplicate, skew; crash, hang.
        #[arg(required_unless_present_any = ["list", "end"])]
        kind: Option<String>,
        /// How long it lasts, s (default: until ended).
        #[arg(long = "for")]
        for_s: Option<f64>,
        /// A parameter of the kind, `<key>=<value>` (its unit is in the key). Repeatable.
        #[arg(long = "param")]
        params: Vec<String>,
        /// End the fault with this id (the id a start printed) on `<target>`.
        #[arg(long, requires = "target")]
        end: Option<u64>,
        /// Print every target and kind that exists, with their parameters.
        #[arg(long)]
        list: bool,
        #[arg(long, default_value = "default")]
        namespace: String,
        #[arg(long)]
        json: bool,
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// Keep the handover state of a stack run by systemd, so that a restarted unit resumes
    /// from its dead instance's last cycle (`voliro launch` does this itself).
    Keeper {
        #[arg(long, default_value = "default")]
        namespace: String,
        #[arg(long)]
        config_dir: Option<PathBuf>,
        /// Where the kept states are written, so that a keeper started again still has them
        /// (the units: the shared runtime directory). Default: `<temp dir>/voliro-kept-<namespace>`.
        #[arg(long)]
        state_dir: Option<PathBuf>,
    },
    /// Allocate one body-frame wrench and print rotor speeds and tilts.
    Alloc {
        /// Force in the body frame, N.
        #[arg(long, num_args = 3, allow_negative_numbers = true, value_names = ["FX", "FY", "FZ"])]
        force: Vec<f64>,
        /// Moment in the body frame, N m.
        #[arg(long, num_args = 3, allow_negative_numbers = true, value_names = ["MX", "MY", "MZ"])]
        moment: Vec<f64>,
        /// Measured tilts to start from, rad (default: all zero).
        #[arg(long, num_args = 6, allow_negative_numbers = true)]
        tilt: Option<Vec<f64>>,
        #[arg(long)]
        json: bool,
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// Record bus topics of a running stack into an MCAP file, until SIGINT or SIGTERM.
    Record(voliro_cli::recording_cli::RecordArgs),
    /// Play a recording onto the bus, paced by its stamps; or re-run a process on its recorded
    /// inputs in lockstep and compare (`--through estimator`).
    Replay(voliro_cli::recording_cli::ReplayArgs),
    /// Draw the PNGs `voliro sim --log` draws, from a recording.
    Plot(voliro_cli::recording_cli::PlotArgs),
    /// Run the estimator offline on EuRoC-format IMU and mocap files (one row per IMU sample).
    Estimate(voliro_cli::offline::cli::EstimateArgs),
    /// Write synthetic IMU, mocap and truth CSVs and a sensor.yaml with known noise and latency.
    EstimateGen(voliro_cli::offline::cli::EstimateGenArgs),
    /// Score an estimate CSV against a truth CSV; prints JSON (RMSEs, bias errors).
    EstimateScore(voliro_cli::offline::cli::EstimateScoreArgs),
    /// Make a mocap CSV (NED) from a EuRoC ground truth, with latency and noise.
    EurocMocap(voliro_cli::offline::cli::EurocMocapArgs),
    /// Print the messages of one topic of a running stack (like uORB's `listener`).
    Listener {
        /// The topic below the namespace, e.g. `estimation/state`.
        topic: String,
        /// The stack's namespace (`voliro sim` prints it in each process's log).
        #[arg(long, default_value = "default")]
        namespace: String,
        /// How many messages to print.
        #[arg(short = 'n', long, default_value_t = 1)]
        count: usize,
        /// Give up after this long, s.
        #[arg(long, default_value_t = 5.0)]
        timeout_s: f64,
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// A table of every process's health, refreshed each second (like `uorb top`).
    Top {
        #[arg(long, default_value = "default")]
        namespace: String,
        /// How long to watch, s.
        #[arg(long, default_value_t = 10.0)]
        duration_s: f64,
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// List the iceoryx2 nodes on this machine, alive and dead.
    Nodes {
        #[arg(long)]
        config_dir: Option<PathBuf>,
    },
    /// Measure the stack beside baselines of the same run (rings over a futex, Unix sockets
    /// and iceoryx2; lockstep, real time, under load, compute, scale) and write BENCHMARKS.md.
    Bench(voliro_cli::bench::BenchArgs),
    /// One process of a `voliro bench` ring.
    #[command(hide = true)]
    BenchStage(voliro_cli::bench::ring::StageArgs),
}

/// `voliro sim --runs`: a Monte-Carlo run set, and `--merge` of per-run records.
#[derive(clap::Args)]
struct RunSetArgs {
    /// Fly N Monte-Carlo runs, seeds first_seed.. of `--montecarlo` (default:
    /// <config>/montecarlo.toml), each an independent stack; print the table.
    #[arg(long)]
    runs: Option<usize>,
    /// How many runs fly at once.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// The first run's seed (default: montecarlo.toml's `first_seed`).
    #[arg(long)]
    first_seed: Option<u64>,
    /// Where the run set's records and summary go (default: runs/montecarlo-<scenario>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Fly the same runs (same seeds, same draws) with this config directory too, and print
    /// both tables (e.g. two controllers).
    #[arg(long)]
    versus_config_dir: Option<PathBuf>,
    /// Summarise these per-run JSON files (`voliro sim ... --json` lines) into the table.
    #[arg(long, num_args = 1.., value_name = "FILES")]
    merge: Vec<PathBuf>,
}

/// `--hardware`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum HardwareArg {
    Simulated,
    Emulated,
}

/// `voliro launch --hardware`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LaunchHardware {
    Simulated,
    Emulated,
    Real,
}

fn launch_hardware(hardware: LaunchHardware) -> HardwareMode {
    match hardware {
        LaunchHardware::Simulated => HardwareMode::Simulated,
        LaunchHardware::Emulated => HardwareMode::Emulated,
        LaunchHardware::Real => HardwareMode::Real,
    }
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the voliro binary")?;
    Ok(exe
        .parent()
        .context("the voliro binary has no directory")?
        .to_path_buf())
}

/// One operator command to the stack of `target`: prints the commander's answer.
fn operate(
    kind: GcsCommandKind,
    altitude_m: f64,
    force: bool,
    target: &voliro_cli::operator_cli::OperatorTarget,
) -> anyhow::Result<()> {
    let bus = inspector_bus(target.config_dir.as_deref(), &target.namespace)?;
    let done = voliro_cli::operator_cli::send(&bus, kind, altitude_m, force, target.timeout_s)?;
    println!("{done}");
    Ok(())
}

/// A node of its own for an inspecting tool, on the stack's namespace.
fn inspector_bus(config_dir: Option<&std::path::Path>, namespace: &str) -> anyhow::Result<Bus> {
    let args = ServiceArgs::new(sim::find_config_dir(config_dir, &bin_dir()?)?, namespace);
    Ok(Bus::open(
        &format!("voliro-inspect-{}", std::process::id()),
        &args,
    )?)
}

/// `voliro sim <scenario> --runs N`: the run set, and with `--versus-config-dir` the same set
/// with another config; prints each table (and the summaries as JSON with `--json`).
fn run_monte_carlo(
    scenario: &str,
    runs: usize,
    args: &RunSetArgs,
    montecarlo: Option<PathBuf>,
    config_dir: PathBuf,
    lockstep_timeout_s: f64,
    json: bool,
) -> anyhow::Result<()> {
    use voliro_cli::montecarlo::{self, draw::MonteCarloConfig, RunSet};
    let file = montecarlo.unwrap_or_else(|| config_dir.join("montecarlo.toml"));
    let file = file
        .canonicalize()
        .with_context(|| format!("{}: not found", file.display()))?;
    let mc = MonteCarloConfig::load(&file)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/montecarlo-{scenario}")));
    let mut sets = vec![("A", config_dir)];
    if let Some(b) = &args.versus_config_dir {
        sets.push((
            "B",
            b.canonicalize()
                .with_context(|| format!("{}: not found", b.display()))?,
        ));
    }
    let mut summaries = Vec::new();
    for (tag, dir) in &sets {
        let out_dir = if sets.len() > 1 {
            out.join(tag)
        } else {
            out.clone()
        };
        std::fs::create_dir_all(&out_dir)
            .with_context(|| format!("cannot create {}", out_dir.display()))?;
        let set = RunSet {
            scenario: scenario.to_string(),
            runs,
            jobs: args.jobs,
            first_seed: args.first_seed.unwrap_or(mc.first_seed),
            montecarlo_file: file.clone(),
            config_dir: dir.clone(),
            voliro: std::env::current_exe()?,
            out_dir: out_dir.clone(),
            lockstep_timeout_s,
        };
        let records = montecarlo::fly(&set, tag)?;
        let title = format!("{tag} ({})", dir.display());
        let summary = montecarlo::aggregate::summarize(&records);
        println!("{}", montecarlo::write_summary(&out_dir, &title, &summary)?);
        let replays = montecarlo::replay::replay_worst(&set, &records, &summary);
        let path = out_dir.join("worst").join("replays.json");
        std::fs::create_dir_all(out_dir.join("worst"))?;
        std::fs::write(&path, serde_json::to_string_pretty(&replays)?)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("{}", montecarlo::replay::text(&replays));
        summaries.push(summary);
    }
    if json {
        println!("{}", serde_json::to_string(&summaries)?);
    }
    Ok(())
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Sim {
            scenario,
            seed,
            log,
            json,
            config_dir,
            namespace,
            lockstep_timeout_s,
            realtime,
            operator_arms,
            hardware,
            swap,
            swap_binary,
            swap_config_dir,
            kill,
            hang,
            montecarlo,
            run_set,
            with,
            placement,
        } => {
            let bin_dir = bin_dir()?;
            if !run_set.merge.is_empty() {
                let records = voliro_cli::montecarlo::read_records(&run_set.merge)?;
                let summary = voliro_cli::montecarlo::aggregate::summarize(&records);
                print!(
                    "{}",
                    voliro_cli::montecarlo::aggregate::table("merged", &summary)
                );
                if json {
                    println!("{}", serde_json::to_string(&summary)?);
                }
                return Ok(());
            }
            let scenario = scenario.context("a scenario is needed")?;
            if let Some(runs) = run_set.runs {
                let per_run = [
                    ("--seed (use --first-seed)", seed.is_some()),
                    ("--log", log.is_some()),
                    ("--namespace", namespace.is_some()),
                    ("--realtime", realtime),
                    ("--operator-arms", operator_arms),
                    ("--hardware", hardware != HardwareArg::Simulated),
                    ("--swap", !swap.is_empty()),
                    ("--kill", !kill.is_empty()),
                    ("--hang", !hang.is_empty()),
                    ("--placement", placement.is_some()),
                ];
                if let Some((option, _)) = per_run.iter().find(|(_, given)| *given) {
                    anyhow::bail!("--runs flies lockstep runs of their own seeds and namespaces: {option} is not an option of a run set");
                }
                let config_dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir)?;
                return run_monte_carlo(
                    &scenario,
                    runs,
                    &run_set,
                    montecarlo,
                    config_dir,
                    lockstep_timeout_s,
                    json,
                );
            }
            let mut schedule = Vec::new();
            for text in &swap {
                schedule.push(schedule::parse(ActionKind::Swap, text)?);
            }
            for text in &kill {
                schedule.push(schedule::parse(ActionKind::Kill, text)?);
            }
            for text in &hang {
                schedule.push(schedule::parse(ActionKind::Hang, text)?);
            }
            let absolute = |p: PathBuf| -> anyhow::Result<PathBuf> {
                p.canonicalize()
                    .with_context(|| format!("{}: not found", p.display()))
            };
            let mut config_dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir)?;
            let namespace = namespace.unwrap_or_else(|| format!("sim{}", std::process::id()));
            let draw = match &montecarlo {
                None => None,
                Some(file) => {
                    let mc = voliro_cli::montecarlo::draw::MonteCarloConfig::load(file)?;
                    let draw =
                        voliro_cli::montecarlo::draw::draw(&mc, seed.unwrap_or(mc.first_seed));
                    let work = match &log {
                        Some(dir) => dir.clone(),
                        None => std::env::temp_dir().join(format!("voliro-{namespace}")),
                    };
                    config_dir = voliro_cli::montecarlo::draw::prepare_config_dir(
                        &config_dir,
                        &work,
                        &mc,
                        &draw,
                    )?;
                    Some(draw)
                }
            };
            let log_dir = match log {
                Some(dir) => {
                    std::fs::create_dir_all(&dir)
                        .with_context(|| format!("cannot create {}", dir.display()))?;
                    Some(dir.canonicalize()?)
                }
                None => None,
            };
            let options = SimOptions {
                scenario,
                seed,
                log_dir,
                config_dir,
                bin_dir,
                namespace,
                lockstep_timeout_s,
                realtime,
                operator_arms,
                hardware: match hardware {
                    HardwareArg::Simulated => HardwareMode::Simulated,
                    HardwareArg::Emulated => HardwareMode::Emulated,
                },
                schedule,
                swap_to: SwapTo {
                    binary: swap_binary.map(absolute).transpose()?,
                    config_dir: swap_config_dir.map(absolute).transpose()?,
                },
                with,
                placement,
            };
            let result = sim::run(&options)?;
            if let Some(draw) = draw {
                let mut value = serde_json::to_value(&result)?;
                value["montecarlo_draw"] = serde_json::to_value(draw)?;
                println!("{}", serde_json::to_string(&value)?);
                return Ok(());
            }
            if json {
                println!("{}", serde_json::to_string(&result)?);
            } else {
                print!(
                    "{}",
                    voliro_cli::summary::human(&serde_json::to_value(&result)?)
                );
            }
            Ok(())
        }
        Command::Record(args) => {
            let dir = sim::find_config_dir(args.config_dir.as_deref(), &bin_dir()?)?;
            voliro_cli::recording_cli::run_record(args, dir)
        }
        Command::Replay(args) => {
            let bin_dir = bin_dir()?;
            let dir = sim::find_config_dir(args.config_dir.as_deref(), &bin_dir)?;
            voliro_cli::recording_cli::run_replay(args, dir, &bin_dir)
        }
        Command::Plot(args) => {
            let dir = sim::find_config_dir(args.config_dir.as_deref(), &bin_dir()?)?;
            voliro_cli::recording_cli::run_plot(args, dir)
        }
        Command::Launch {
            scenario,
            hardware,
            namespace,
            config_dir,
            log,
            duration_s,
            json,
            with,
        } => {
            let bin_dir = bin_dir()?;
            let options = voliro_supervisor::launch::LaunchOptions {
                scenario,
                hardware: launch_hardware(hardware),
                config_dir: sim::find_config_dir(config_dir.as_deref(), &bin_dir)?,
                bin_dir,
                namespace,
                log_dir: log,
                duration_s,
                with,
            };
            let summary = voliro_supervisor::launch::run(&options)?;
            if json {
                println!("{}", serde_json::to_string(&summary)?);
            } else {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            }
            Ok(())
        }
        Command::Arm { target } => operate(GcsCommandKind::Arm, 0.0, false, &target),
        Command::Takeoff { altitude_m, target } => {
            operate(GcsCommandKind::Takeoff, altitude_m, false, &target)
        }
        Command::Hold { target } => operate(GcsCommandKind::Hold, 0.0, false, &target),
        Command::Land { target } => operate(GcsCommandKind::Land, 0.0, false, &target),
        Command::Rtl { target } => operate(GcsCommandKind::ReturnToLaunch, 0.0, false, &target),
        Command::Disarm { target } => operate(GcsCommandKind::Disarm, 0.0, false, &target),
        Command::Kill { force, target } => operate(GcsCommandKind::Kill, 0.0, force, &target),
        Command::Status {
            namespace,
            json,
            config_dir,
        } => {
            let bus = inspector_bus(config_dir.as_deref(), &namespace)?;
            let status = voliro_cli::ops::stack_status(&bus)?;
            if json {
                let lines = voliro_cli::ops::status_lines(&status);
                println!("{}", serde_json::to_string(&lines)?);
            } else {
                voliro_cli::ops::print_status(&status);
            }
            Ok(())
        }
        Command::Swap {
            process,
            binary,
            config_dir,
            namespace,
            timeout_s,
            json,
            stack_dir,
        } => {
            let dir = sim::find_config_dir(stack_dir.as_deref(), &bin_dir()?)?;
            let stack: voliro_supervisor::StackConfig =
                load_config(&dir, "stack.toml", voliro_supervisor::StackConfig::validate)?;
            let bus = inspector_bus(Some(&dir), &namespace)?;
            let request = voliro_cli::ops::SwapRequest {
                process,
                binary,
                config_dir,
                timeout: std::time::Duration::from_secs_f64(timeout_s.max(0.0)),
            };
            let outcome = voliro_cli::ops::swap(&bus, &stack, &request)?;
            if json {
                println!("{}", serde_json::to_string(&outcome)?);
            } else {
                println!("{}", outcome.detail);
            }
            if !outcome.done {
                anyhow::bail!("swap of {} refused: {}", outcome.process, outcome.detail);
            }
            Ok(())
        }
        Command::Systemd {
            out,
            bin_dir,
            install_config_dir,
            namespace,
            user,
            hardware,
            scenario,
            config_dir,
            with,
        } => {
            let source = sim::find_config_dir(config_dir.as_deref(), &self::bin_dir()?)?;
            let stack: voliro_supervisor::StackConfig = load_config(
                &source,
                "stack.toml",
                voliro_supervisor::StackConfig::validate,
            )?;
            let options = voliro_supervisor::systemd_units::UnitOptions {
                bin_dir,
                config_dir: install_config_dir,
                namespace,
                user,
                hardware: launch_hardware(hardware),
                scenario,
                with,
            };
            for path in
                voliro_supervisor::systemd_units::write_units(&stack, &source, &options, &out)?
            {
                println!("{}", path.display());
            }
            Ok(())
        }
        Command::Fault {
            target,
            kind,
            for_s,
            params,
            end,
            list,
            namespace,
            json,
            config_dir,
        } => {
            if list {
                print!("{}", voliro_cli::fault::list());
                return Ok(());
            }
            let dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir()?)?;
            let stack = voliro_cli::fault::load_stack(&dir)?;
            let bus = inspector_bus(Some(&dir), &namespace)?;
            let args = voliro_cli::fault::FaultArgs {
                target: target.unwrap_or_default(),
                kind: kind.unwrap_or_default(),
                for_s,
                params,
                end,
            };
            let outcome = voliro_cli::fault::run(&bus, &stack, &args)?;
            if json {
                println!("{}", serde_json::to_string(&outcome)?);
            } else {
                println!(
                    "fault {} {} on {}: {} by pid {} from cycle {} ns",
                    outcome.fault_id,
                    outcome.kind,
                    outcome.target,
                    outcome.state,
                    outcome.applied_by_pid,
                    outcome.start_cycle_ns
                );
            }
            Ok(())
        }
        Command::Keeper {
            namespace,
            config_dir,
            state_dir,
        } => {
            let dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir()?)?;
            let state_dir = state_dir
                .unwrap_or_else(|| std::env::temp_dir().join(format!("voliro-kept-{namespace}")));
            let bus = Bus::open("keeper", &ServiceArgs::new(dir, namespace))?;
            voliro_supervisor::keeper::service::run(&bus, &state_dir)
        }
        Command::Alloc {
            force,
            moment,
            tilt,
            json,
            config_dir,
        } => {
            let config_dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir()?)?;
            let result =
                voliro_cli::alloc::allocate_once(&config_dir, &force, &moment, tilt.as_deref())?;
            if json {
                println!("{}", serde_json::to_string(&result)?);
            } else {
                println!("{}", serde_json::to_string_pretty(&result)?);
            }
            Ok(())
        }
        Command::Bench(args) => {
            let report = voliro_cli::bench::run(&args, &bin_dir()?)?;
            if args.json {
                println!("{}", serde_json::to_string(&report)?);
            }
            Ok(())
        }
        Command::BenchStage(args) => voliro_cli::bench::ring::run_stage(&args),
        Command::Estimate(args) => {
            voliro_cli::offline::cli::run_estimate(args, || sim::find_config_dir(None, &bin_dir()?))
        }
        Command::EstimateGen(args) => voliro_cli::offline::cli::run_estimate_gen(args),
        Command::EstimateScore(args) => voliro_cli::offline::cli::run_estimate_score(args),
        Command::EurocMocap(args) => voliro_cli::offline::cli::run_euroc_mocap(args),
        Command::Listener {
            topic,
            namespace,
            count,
            timeout_s,
            config_dir,
        } => {
            let bus = inspector_bus(config_dir.as_deref(), &namespace)?;
            let timeout = std::time::Duration::from_secs_f64(timeout_s.max(0.0));
            let printed = voliro_cli::inspect::listener(&bus, &topic, count, timeout)?;
            if printed < count {
                anyhow::bail!(
                    "only {printed} of {count} messages on `{topic}` within {timeout_s} s"
                );
            }
            Ok(())
        }
        Command::Top {
            namespace,
            duration_s,
            config_dir,
        } => {
            let bus = inspector_bus(config_dir.as_deref(), &namespace)?;
            voliro_cli::inspect::top(
                &bus,
                std::time::Duration::from_secs_f64(duration_s.max(0.0)),
            )
        }
        Command::Nodes { config_dir } => {
            let config_dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir()?)?;
            voliro_cli::inspect::nodes(&config_dir)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing("voliro");
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("voliro: {e:#}");
            ExitCode::FAILURE
        }
    }
}
