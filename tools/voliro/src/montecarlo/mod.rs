//! Monte-Carlo runs (`voliro sim <scenario> --runs N [--jobs J]`): each run draws the plant's
//! errors from `config/montecarlo.toml` with its own seed ([`draw`]) and flies as an independent
//! stack in its own namespace: a child `voliro sim <scenario> --montecarlo FILE --seed S --json`,
//! itself a self-contained command (a batch engine can run it: README, "Monte-Carlo runs").
//! The per-run JSON records are summarised into one table ([`aggregate`]), here or from files
//! (`voliro sim --merge FILES...`); the worst runs get the command that re-flies each alone, and
//! the worst a figure of its worst moment ([`replay`]).

pub mod aggregate;
pub mod draw;
pub mod replay;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde_json::Value;

/// A run set to fly.
pub struct RunSet {
    pub scenario: String,
    pub runs: usize,
    pub jobs: usize,
    pub first_seed: u64,
    pub montecarlo_file: PathBuf,
    pub config_dir: PathBuf,
    /// The `voliro` binary the children run.
    pub voliro: PathBuf,
    /// Where each run's record (`runs/<seed>.json`), stdout and stderr go.
    pub out_dir: PathBuf,
    pub lockstep_timeout_s: f64,
}

struct Running {
    seed: u64,
    child: Child,
    started: Instant,
    stdout: PathBuf,
}

/// The record of a run that did not fly to the end.
fn failed_record(scenario: &str, seed: u64, why: String) -> Value {
    serde_json::json!({"scenario": scenario, "seed": seed, "failed": why})
}

/// The record of a finished child: its JSON line, or why there is none.
fn record_of(set: &RunSet, run: &Running, status: std::process::ExitStatus) -> Value {
    let text = std::fs::read_to_string(&run.stdout).unwrap_or_default();
    let json = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .and_then(|l| serde_json::from_str::<Value>(l).ok());
    match (status.success(), json) {
        (true, Some(v)) => v,
        (_, _) => {
            let log = run.stdout.with_extension("stderr");
            let last = std::fs::read_to_string(&log)
                .ok()
                .and_then(|t| {
                    t.lines()
                        .rev()
                        .find(|l| l.contains("voliro:"))
                        .map(String::from)
                })
                .unwrap_or_default();
            failed_record(
                &set.scenario,
                run.seed,
                format!("{status}: {last} (log: {})", log.display()),
            )
        }
    }
}

fn spawn(set: &RunSet, seed: u64, set_tag: &str) -> anyhow::Result<Running> {
    let runs_dir = set.out_dir.join("runs");
    std::fs::create_dir_all(&runs_dir)
        .with_context(|| format!("cannot create {}", runs_dir.display()))?;
    let stdout = runs_dir.join(format!("{seed}.stdout"));
    let stderr = runs_dir.join(format!("{seed}.stderr"));
    let child = Command::new(&set.voliro)
        .arg("sim")
        .arg(&set.scenario)
        .arg("--montecarlo")
        .arg(&set.montecarlo_file)
        .args(["--seed", &seed.to_string(), "--json"])
        .arg("--config-dir")
        .arg(&set.config_dir)
        .args([
            "--namespace",
            &format!("mc{}{set_tag}s{seed}", std::process::id()),
        ])
        .args(["--lockstep-timeout-s", &set.lockstep_timeout_s.to_string()])
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&stdout)?)
        .stderr(std::fs::File::create(&stderr)?)
        .spawn()
        .with_context(|| format!("cannot start {}", set.voliro.display()))?;
    Ok(Running {
        seed,
        child,
        started: Instant::now(),
        stdout,
    })
}

/// Flies the set, at most `jobs` runs at a time; returns every run's record, by seed.
/// `set_tag` keeps two sets' namespaces apart.
pub fn fly(set: &RunSet, set_tag: &str) -> anyhow::Result<Vec<Value>> {
    let seeds: Vec<u64> = (0..set.runs as u64).map(|k| set.first_seed + k).collect();
    let mut pending = seeds.iter().copied();
    let mut running: Vec<Running> = Vec::new();
    let mut records: Vec<Value> = Vec::new();
    let started = Instant::now();
    loop {
        while running.len() < set.jobs.max(1) {
            let Some(seed) = pending.next() else { break };
            running.push(spawn(set, seed, set_tag)?);
        }
        if running.is_empty() {
            break;
        }
        let mut k = 0;
        while k < running.len() {
            match running[k].child.try_wait()? {
                None => k += 1,
                Some(status) => {
                    let run = running.swap_remove(k);
                    let record = record_of(set, &run, status);
                    let path = set.out_dir.join("runs").join(format!("{}.json", run.seed));
                    std::fs::write(&path, serde_json::to_string(&record)?)
                        .with_context(|| format!("cannot write {}", path.display()))?;
                    records.push(record);
                    eprintln!(
                        "{} {}/{}: seed {} {} in {:.1} s ({:.0} s so far)",
                        set.scenario,
                        records.len(),
                        set.runs,
                        run.seed,
                        if records.last().is_some_and(|r| r.get("failed").is_some()) {
                            "failed"
                        } else {
                            "flown"
                        },
                        run.started.elapsed().as_secs_f64(),
                        started.elapsed().as_secs_f64()
                    );
                }
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    records.sort_by_key(|r| r["seed"].as_u64());
    Ok(records)
}

/// Reads per-run records (`voliro sim --json` lines, or the records a set wrote) from `files`.
pub fn read_records(files: &[PathBuf]) -> anyhow::Result<Vec<Value>> {
    files
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read {}", f.display()))?;
            let line = text
                .lines()
                .rev()
                .find(|l| l.trim_start().starts_with('{'))
                .with_context(|| format!("{}: no JSON object", f.display()))?;
            serde_json::from_str(line).with_context(|| format!("{}: malformed JSON", f.display()))
        })
        .collect()
}

/// Writes the set's summary next to its records and returns its table.
pub fn write_summary(
    out_dir: &Path,
    title: &str,
    summary: &aggregate::Summary,
) -> anyhow::Result<String> {
    let path = out_dir.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(summary)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    let table = aggregate::table(title, summary);
    std::fs::write(out_dir.join("summary.md"), &table)?;
    Ok(table)
}
