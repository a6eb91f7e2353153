//! The commands of recordings: `voliro record`, `voliro replay`, `voliro plot FILE.mcap`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use voliro_runtime::prelude::*;

use crate::mcap_log::{self, LiveRecorder, Recording};
use crate::replay::{self, EstimatorRun};

#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Topics to record, below the namespace (default: every recordable one).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// The running stack's namespace.
    #[arg(long, default_value = "default")]
    pub namespace: String,
    /// Stop after this much wall time, s (default: at SIGINT or SIGTERM).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Print the summary as one JSON line.
    #[arg(long)]
    pub json: bool,
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

/// Records until a signal or `--duration-s`; reports per topic what it holds and dropped.
pub fn run_record(args: RecordArgs, config_dir: PathBuf) -> anyhow::Result<()> {
    let topics = mcap_log::parse_topics(&args.topics)?;
    let bus = Bus::open(
        &format!("voliro-record-{}", std::process::id()),
        &ServiceArgs::new(config_dir.clone(), args.namespace.clone()),
    )?;
    // The signal handler before the first wait.
    shutdown_requested();
    let mut recorder =
        LiveRecorder::open(&bus, &topics, &args.out, Some(&config_dir), BTreeMap::new())?;
    let started = Instant::now();
    let limit = args.duration_s.map(|s| Duration::from_secs_f64(s.max(0.0)));
    while !shutdown_requested() && limit.is_none_or(|l| started.elapsed() < l) {
        if recorder.step()? == 0 {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let summary = recorder.finish()?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("{}:", summary.path);
        for t in &summary.topics {
            println!(
                "  {:<26} {:>8} messages, {} dropped",
                t.topic, t.messages, t.dropped
            );
        }
    }
    if summary.dropped() > 0 {
        tracing::warn!(
            dropped = summary.dropped(),
            "the recorder fell behind and dropped samples"
        );
    }
    Ok(())
}

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The recording.
    pub file: PathBuf,
    /// The namespace the replay publishes on (never a flying stack's).
    #[arg(long, default_value = "replay")]
    pub namespace: String,
    /// Topics to play (default: every recorded one).
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Pace: this many times faster than the recorded stamps (1: real time; `inf`: as fast
    /// as the bus takes them).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Re-run a process on the recorded inputs, in lockstep, and compare its outputs with the
    /// recorded ones. `estimator`: the recorded IMU and mocap in, the estimates compared.
    #[arg(long, value_parser = ["estimator"])]
    pub through: Option<String>,
    /// With `--through`: the real binary on the bus (default), or its library in this process.
    #[arg(long, value_enum, default_value_t = EstimatorRun::Bus)]
    pub run: EstimatorRun,
    /// Longest wait for one answer of the re-run process (wall clock), s.
    #[arg(long, default_value_t = 5.0)]
    pub timeout_s: f64,
    #[arg(long)]
    pub json: bool,
    /// Used when the recording has no config attached.
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

pub fn run_replay(args: ReplayArgs, config_dir: PathBuf, bin_dir: &Path) -> anyhow::Result<()> {
    let recording = Recording::read(&args.file)?;
    if let Some(cut) = &recording.truncated {
        tracing::warn!(file = %args.file.display(), cut, "the recording was cut: replaying what it holds");
    }
    let scratch = std::env::temp_dir().join(format!("voliro-replay-{}", std::process::id()));
    let result = (|| -> anyhow::Result<()> {
        let Some(_process) = args.through.as_deref() else {
            let topics = if args.topics.is_empty() {
                let recorded = recording.counts();
                mcap_log::RECORDABLE_TOPICS
                    .iter()
                    .copied()
                    .filter(|t| recorded.contains_key(&mcap_log::channel_topic(t)))
                    .collect()
            } else {
                mcap_log::parse_topics(&args.topics)?
            };
            let config =
                replay::replay_config_dir(&recording, &scratch.join("config"), &config_dir)?;
            let bus = Bus::open(
                &format!("voliro-replay-{}", std::process::id()),
                &ServiceArgs::new(config, args.namespace.clone()),
            )?;
            let summary = replay::play(&recording, &bus, &topics, args.speed)?;
            if args.json {
                println!("{}", serde_json::to_string(&summary)?);
            } else {
                println!(
                    "played {} messages of {} ({:.1} s recorded) in {:.1} s on namespace `{}`",
                    summary.published,
                    summary.topics.join(", "),
                    summary.recorded_s,
                    summary.wall_s,
                    args.namespace
                );
            }
            return Ok(());
        };
        let config = replay::replay_config_dir(&recording, &scratch.join("config"), &config_dir)?;
        let recorded = recording.decode(voliro_interfaces::STATE_ESTIMATE)?;
        if recorded.is_empty() {
            bail!(
                "{} has no recorded estimates to compare with",
                args.file.display()
            );
        }
        let timeout = Duration::from_secs_f64(args.timeout_s.max(0.0));
        let (replayed, run) = match args.run {
            EstimatorRun::Bus => (
                replay::estimator_on_bus(
                    &recording,
                    &bin_dir.join("estimator"),
                    &config,
                    &format!("{}{}", args.namespace, std::process::id()),
                    &scratch.join("estimator.log"),
                    timeout,
                )?,
                "bus",
            ),
            EstimatorRun::InProcess => {
                let estimator_config: voliro_estimator::EstimatorConfig = load_config(
                    &config,
                    "estimator.toml",
                    voliro_estimator::EstimatorConfig::validate,
                )?;
                (
                    replay::estimator_in_process(&recording, &estimator_config)?,
                    "in-process",
                )
            }
        };
        let comparison = replay::compare_estimates(run, &recorded, &replayed);
        if args.json {
            println!("{}", serde_json::to_string(&comparison)?);
        } else {
            println!(
                "estimator ({run}, lockstep) on {}: {} of {} recorded estimates compared, {} identical bit for bit; largest difference {:e}{}; position {:.3e} m, attitude {:.3e} rad",
                args.file.display(),
                comparison.compared,
                comparison.recorded_estimates,
                comparison.identical,
                comparison.max_abs_difference,
                comparison
                    .max_difference_field
                    .as_deref()
                    .map(|f| format!(" ({f})"))
                    .unwrap_or_default(),
                comparison.max_position_difference_m,
                comparison.max_attitude_difference_rad,
            );
        }
        if comparison.compared == 0 {
            bail!("no re-run estimate matches a recorded cycle");
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The recording.
    pub file: PathBuf,
    /// Where to write the PNGs.
    #[arg(long)]
    pub out: PathBuf,
    /// Used when the recording has no vehicle.toml attached.
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

/// The PNGs `voliro sim --log` draws, from a recording.
pub fn run_plot(args: PlotArgs, config_dir: PathBuf) -> anyhow::Result<()> {
    let recording = Recording::read(&args.file)?;
    if let Some(cut) = &recording.truncated {
        tracing::warn!(file = %args.file.display(), cut, "the recording was cut: plotting what it holds");
    }
    let (log, incomplete) = mcap_log::to_log::flight_log(&recording)?;
    if log.ground_truth.is_empty() {
        bail!(
            "{} has no complete cycle (ground truth, setpoint, estimate and command) to plot",
            args.file.display()
        );
    }
    if incomplete > 0 {
        tracing::warn!(
            incomplete,
            "cycles without every stream are left out, as `voliro sim` does"
        );
    }
    let scratch = std::env::temp_dir().join(format!("voliro-plot-{}", std::process::id()));
    std::fs::create_dir_all(&scratch)?;
    let vehicle_dir = if replay::write_attached_config(&recording, &scratch)?
        && scratch.join("vehicle.toml").is_file()
    {
        scratch.clone()
    } else {
        config_dir
    };
    let vehicle: anyhow::Result<voliro_vehicle::VehicleParams> = load_config(
        &vehicle_dir,
        "vehicle.toml",
        voliro_vehicle::VehicleParams::validate,
    )
    .context("the vehicle's n_max scales the rotor-speed plot");
    let _ = std::fs::remove_dir_all(&scratch);
    let vehicle = vehicle?;
    for path in crate::plots::write_all(&log, &args.out, vehicle.max_rotor_speed_rad_s())? {
        println!("{}", path.display());
    }
    Ok(())
}
