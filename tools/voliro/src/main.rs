//! `voliro`: fly the stack in simulation, allocate one wrench, run the estimator on recorded
//! files, and inspect a running stack.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use voliro_cli::hardware::HardwareMode;
use voliro_cli::schedule::{self, ActionKind};
use voliro_cli::sim::{self, SimOptions};
use voliro_runtime::prelude::*;
use voliro_supervisor::SwapTo;

#[derive(Parser)]
#[command(name = "voliro", about = "The Voliro flight stack's command-line tool")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Start the simulator and every service as separate processes, fly a scenario in
    /// lockstep (or in real time, or on emulated hardware), stop them all, and print the
    /// metrics.
    Sim {
        /// Scenario name: config/scenarios/<name>.toml (hover, flip, plus, ...).
        scenario: String,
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
        /// SIGKILL `<process>` at simulated time `<t_s>` (lockstep); the supervisor restarts it
        /// per its policy, resuming from its last state. Repeatable.
        #[arg(long, value_name = "PROCESS@T_S")]
        kill: Vec<String>,
        /// SIGSTOP `<process>` at simulated time `<t_s>` (lockstep): a hang, which the
        /// simulator names after the lockstep timeout. Repeatable.
        #[arg(long, value_name = "PROCESS@T_S")]
        hang: Vec<String>,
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
}

/// `--hardware`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum HardwareArg {
    Simulated,
    Emulated,
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the voliro binary")?;
    Ok(exe
        .parent()
        .context("the voliro binary has no directory")?
        .to_path_buf())
}

/// A node of its own for an inspecting tool, on the stack's namespace.
fn inspector_bus(config_dir: Option<&std::path::Path>, namespace: &str) -> anyhow::Result<Bus> {
    let args = ServiceArgs::new(sim::find_config_dir(config_dir, &bin_dir()?)?, namespace);
    Ok(Bus::open(
        &format!("voliro-inspect-{}", std::process::id()),
        &args,
    )?)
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
            hardware,
            swap,
            swap_binary,
            swap_config_dir,
            kill,
            hang,
        } => {
            let bin_dir = bin_dir()?;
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
            let config_dir = sim::find_config_dir(config_dir.as_deref(), &bin_dir)?;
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
                namespace: namespace.unwrap_or_else(|| format!("sim{}", std::process::id())),
                lockstep_timeout_s,
                realtime,
                hardware: match hardware {
                    HardwareArg::Simulated => HardwareMode::Simulated,
                    HardwareArg::Emulated => HardwareMode::Emulated,
                },
                schedule,
                swap_to: SwapTo {
                    binary: swap_binary.map(absolute).transpose()?,
                    config_dir: swap_config_dir.map(absolute).transpose()?,
                },
            };
            let result = sim::run(&options)?;
            if json {
                println!("{}", serde_json::to_string(&result)?);
            } else {
                println!("{}", serde_json::to_string_pretty(&result)?);
            }
            Ok(())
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
