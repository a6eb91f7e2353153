//! The worst runs of a set, made easy to look at: for each, the command that re-flies it alone
//! (with its logs and plots), and for the worst one that flew, that re-flight itself and a
//! figure of its worst moment (`worst/<seed>/worst-moment.png`). Re-flying also checks the
//! run: a lockstep flight of the same seed and draw must give the same record.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::Context;
use serde::Serialize;
use serde_json::Value;

use super::aggregate::Summary;
use super::RunSet;
use crate::plots;

/// Half the width of the worst-moment figure, s.
const MOMENT_HALF_WINDOW_S: f64 = 2.0;

/// The record fields a re-flight must reproduce: what the CSVs give, never the wall clock.
const REPRODUCED: [&str; 7] = [
    "sim_time_s",
    "crashed",
    "position_rmse_m",
    "position_max_error_m",
    "position_max_error_at_s",
    "attitude_rmse_deg",
    "attitude_max_error_deg",
];

/// One worst run, ready to be looked at.
#[derive(Debug, Clone, Serialize)]
pub struct Replay {
    pub seed: u64,
    /// Flies it alone: its logs and the flight's plots go to `log_dir`.
    pub command: String,
    pub log_dir: PathBuf,
    /// The figure of its worst moment, for the worst run that flew.
    pub plot: Option<PathBuf>,
    /// Whether the re-flight gave the same record (the fields of [`REPRODUCED`]).
    pub reflown_identical: Option<bool>,
    /// What went wrong re-flying or drawing it.
    pub problem: Option<String>,
}

/// The commands of `summary`'s worst runs; the worst that flew is re-flown and its worst
/// moment drawn. Problems re-flying are reported in the replay, not raised: the set's table
/// stands without them.
pub fn replay_worst(set: &RunSet, records: &[Value], summary: &Summary) -> Vec<Replay> {
    let worst_dir = set.out_dir.join("worst");
    let mut replays: Vec<Replay> = summary
        .worst_runs
        .iter()
        .map(|w| {
            let log_dir = worst_dir.join(w.seed.to_string());
            Replay {
                seed: w.seed,
                command: command_line(set, w.seed, &log_dir),
                log_dir,
                plot: None,
                reflown_identical: None,
                problem: None,
            }
        })
        .collect();
    let first_flown = summary
        .worst_runs
        .iter()
        .position(|w| w.position_max_error_at_s.is_some());
    if let Some(k) = first_flown {
        let worst = &summary.worst_runs[k];
        let record = records
            .iter()
            .find(|r| r["seed"].as_u64() == Some(worst.seed));
        let replay = &mut replays[k];
        match refly_and_draw(set, replay, record) {
            Ok(()) => {}
            Err(e) => {
                tracing::warn!(seed = replay.seed, error = %format!("{e:#}"), "the worst run could not be re-flown and drawn");
                replay.problem = Some(format!("{e:#}"));
            }
        }
    }
    replays
}

/// `voliro sim <scenario> --montecarlo FILE --seed S --config-dir DIR --log LOG`, as a line a
/// user can paste.
fn command_line(set: &RunSet, seed: u64, log_dir: &Path) -> String {
    format!(
        "{} sim {} --montecarlo {} --seed {seed} --config-dir {} --log {}",
        set.voliro.display(),
        set.scenario,
        set.montecarlo_file.display(),
        set.config_dir.display(),
        log_dir.display()
    )
}

fn refly_and_draw(set: &RunSet, replay: &mut Replay, record: Option<&Value>) -> anyhow::Result<()> {
    let _ = std::fs::remove_dir_all(&replay.log_dir);
    std::fs::create_dir_all(&replay.log_dir)
        .with_context(|| format!("cannot create {}", replay.log_dir.display()))?;
    let output = Command::new(&set.voliro)
        .arg("sim")
        .arg(&set.scenario)
        .arg("--montecarlo")
        .arg(&set.montecarlo_file)
        .args(["--seed", &replay.seed.to_string(), "--json"])
        .arg("--config-dir")
        .arg(&set.config_dir)
        .arg("--log")
        .arg(&replay.log_dir)
        .args([
            "--namespace",
            &format!("mc{}worst{}", std::process::id(), replay.seed),
        ])
        .args(["--lockstep-timeout-s", &set.lockstep_timeout_s.to_string()])
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("cannot start {}", set.voliro.display()))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let again: Value = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .and_then(|l| serde_json::from_str(l).ok())
        .with_context(|| {
            format!(
                "the re-flight printed no record ({}): {}",
                output.status,
                String::from_utf8_lossy(&output.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            )
        })?;
    if let Some(record) = record {
        let differing: Vec<&str> = REPRODUCED
            .iter()
            .copied()
            .filter(|k| record.get(*k) != again.get(*k))
            .collect();
        replay.reflown_identical = Some(differing.is_empty());
        if !differing.is_empty() {
            tracing::warn!(
                seed = replay.seed,
                ?differing,
                "the re-flown worst run gave another record than in the set"
            );
        }
    }
    let at_s = again["position_max_error_at_s"]
        .as_f64()
        .context("the re-flight has no position_max_error_at_s")?;
    let error_m = again["position_max_error_m"].as_f64().unwrap_or(f64::NAN);
    let log = crate::flight_log::read_csv_dir(&replay.log_dir)
        .with_context(|| format!("reading the logs in {}", replay.log_dir.display()))?;
    let plot = replay.log_dir.join("worst-moment.png");
    plots::plot_moment(&log, at_s, MOMENT_HALF_WINDOW_S, error_m, &plot)?;
    replay.plot = Some(plot);
    Ok(())
}

/// The replays as text, after the set's table.
pub fn text(replays: &[Replay]) -> String {
    let mut out = String::from("Re-fly a worst run alone:\n");
    for r in replays {
        out.push_str(&format!("  seed {}: {}\n", r.seed, r.command));
    }
    for r in replays {
        if let Some(plot) = &r.plot {
            let again = match r.reflown_identical {
                Some(true) => "; re-flown alone, it gave the same record",
                Some(false) => "; re-flown alone, it gave ANOTHER record than in the set",
                None => "",
            };
            out.push_str(&format!(
                "Seed {}'s worst moment: {}{again}\n",
                r.seed,
                plot.display()
            ));
        }
        if let Some(problem) = &r.problem {
            out.push_str(&format!(
                "Seed {} could not be re-flown and drawn: {problem}\n",
                r.seed
            ));
        }
    }
    out
}
