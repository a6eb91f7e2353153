//! The run set's result: per metric the p50, p95 and maximum over the runs that flew, the seed
//! of the worst (largest), and how many runs crashed or failed to fly at all.
//!
//! A run's record is its `voliro sim --json` object (a failed run: `{"seed", "failed"}`), so the
//! same table comes from a set flown here, or from files written anywhere (`voliro sim --merge`).

use serde::Serialize;
use serde_json::Value;

/// Fields of `voliro sim --json` that are not a measure of the flight (times, counts of the
/// window, identities), left out of the table.
const NOT_METRICS: [&str; 12] = [
    "seed",
    "sim_time_s",
    "wall_time_s",
    "total_wall_time_s",
    "real_time_factor",
    "incomplete_cycles",
    "scored_samples",
    "scored_start_s",
    "scored_end_s",
    "in_air_cycles",
    "final_pitch_deg",
    "position_max_error_at_s",
];

/// How many of the worst runs the summary lists, each with the command that re-flies it.
pub const WORST_RUNS_LISTED: usize = 3;

/// Shown first, in this order; the other metrics follow alphabetically.
const HEADLINE: [&str; 4] = [
    "position_rmse_m",
    "position_max_error_m",
    "attitude_rmse_deg",
    "attitude_max_error_deg",
];

/// The percentile `p` (0..=100) of `sorted` (ascending, not empty), interpolated linearly
/// between the closest ranks: rank h = (N − 1) p/100, x[⌊h⌋] + (h − ⌊h⌋)(x[⌊h⌋+1] − x[⌊h⌋]).
/// (Hyndman and Fan's type 7, numpy's default.)
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    assert!(!sorted.is_empty(), "percentile of no values");
    let h = (sorted.len() - 1) as f64 * p / 100.0;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// One metric over the runs that flew.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricSummary {
    pub metric: String,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
    /// The seed of the run with the largest value.
    pub worst_seed: u64,
    /// How many runs have it.
    pub runs: usize,
}

/// The run set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub runs: usize,
    /// Runs that flew and were scored.
    pub flown: usize,
    /// Runs whose vehicle crashed (`crashed` true).
    pub crashed: usize,
    pub crashed_seeds: Vec<u64>,
    /// Runs that did not fly to the end (a process failed, the lockstep stalled): no metrics.
    pub failed: usize,
    pub failed_seeds: Vec<u64>,
    /// The seed of the worst run: the first of [`Summary::worst_runs`] (a failure counts as
    /// worse than a crash, a crash as worse than any error).
    pub worst_seed: Option<u64>,
    /// The worst runs, worst first: those that failed, then those that crashed, then by
    /// `position_max_error_m`; at most [`WORST_RUNS_LISTED`].
    pub worst_runs: Vec<WorstRun>,
    pub metrics: Vec<MetricSummary>,
}

/// One of the worst runs of a set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorstRun {
    pub seed: u64,
    /// `failed`, `crashed` or `flown`.
    pub outcome: &'static str,
    /// None for a run that did not fly to the end.
    pub position_max_error_m: Option<f64>,
    /// When that error was reached, s of simulated time.
    pub position_max_error_at_s: Option<f64>,
}

/// The worst runs of `records`, worst first (see [`Summary::worst_runs`]).
fn worst_runs(records: &[Value]) -> Vec<WorstRun> {
    let mut runs: Vec<(u8, f64, WorstRun)> = records
        .iter()
        .map(|r| {
            let error_m = r["position_max_error_m"].as_f64();
            let (rank, outcome) = if r.get("failed").is_some() {
                (0, "failed")
            } else if r["crashed"].as_bool() == Some(true) {
                (1, "crashed")
            } else {
                (2, "flown")
            };
            let run = WorstRun {
                seed: seed_of(r),
                outcome,
                position_max_error_m: error_m,
                position_max_error_at_s: r["position_max_error_at_s"].as_f64(),
            };
            (rank, error_m.unwrap_or(f64::INFINITY), run)
        })
        .collect();
    // Within a rank the largest error first; a NaN error counts as the largest.
    runs.sort_by(|a, b| {
        let error = |e: f64| if e.is_nan() { f64::INFINITY } else { e };
        a.0.cmp(&b.0)
            .then(error(b.1).total_cmp(&error(a.1)))
            .then(a.2.seed.cmp(&b.2.seed))
    });
    runs.into_iter()
        .take(WORST_RUNS_LISTED)
        .map(|(_, _, run)| run)
        .collect()
}

fn seed_of(record: &Value) -> u64 {
    record["seed"].as_u64().unwrap_or(u64::MAX)
}

/// Summarises the records of one run set.
pub fn summarize(records: &[Value]) -> Summary {
    let scenario = records
        .iter()
        .find_map(|r| r["scenario"].as_str())
        .unwrap_or("?")
        .to_string();
    let (failed, flown): (Vec<&Value>, Vec<&Value>) =
        records.iter().partition(|r| r.get("failed").is_some());
    let crashed: Vec<u64> = flown
        .iter()
        .filter(|r| r["crashed"].as_bool() == Some(true))
        .map(|r| seed_of(r))
        .collect();
    let mut names: Vec<String> = flown
        .iter()
        .filter_map(|r| r.as_object())
        .flat_map(|o| o.iter())
        .filter(|(k, v)| v.is_number() && !NOT_METRICS.contains(&k.as_str()))
        .map(|(k, _)| k.clone())
        .collect();
    names.sort_by_key(|n| {
        (
            HEADLINE
                .iter()
                .position(|h| h == n)
                .unwrap_or(HEADLINE.len()),
            n.clone(),
        )
    });
    names.dedup();
    let metrics = names
        .iter()
        .filter_map(|name| {
            let mut values: Vec<(f64, u64)> = flown
                .iter()
                .filter_map(|r| Some((r[name.as_str()].as_f64()?, seed_of(r))))
                .filter(|(v, _)| v.is_finite())
                .collect();
            if values.is_empty() {
                return None;
            }
            values.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let sorted: Vec<f64> = values.iter().map(|v| v.0).collect();
            let &(max, worst_seed) = values.last()?;
            Some(MetricSummary {
                metric: name.clone(),
                p50: percentile(&sorted, 50.0),
                p95: percentile(&sorted, 95.0),
                max,
                worst_seed,
                runs: values.len(),
            })
        })
        .collect();
    let worst_runs = worst_runs(records);
    Summary {
        scenario,
        runs: records.len(),
        flown: flown.len(),
        crashed: crashed.len(),
        crashed_seeds: crashed,
        failed: failed.len(),
        failed_seeds: failed.iter().map(|r| seed_of(r)).collect(),
        worst_seed: worst_runs.first().map(|w| w.seed),
        worst_runs,
        metrics,
    }
}

/// A value for the table: 4 significant digits.
fn cell(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (3 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.digits$}")
}

/// The summary as a Markdown table, with a title line.
pub fn table(title: &str, s: &Summary) -> String {
    let mut out = format!(
        "{title}: {} runs of {}: {} flown, {} crashed{}, {} failed{}; worst seed {}\n\n",
        s.runs,
        s.scenario,
        s.flown,
        s.crashed,
        seeds(&s.crashed_seeds),
        s.failed,
        seeds(&s.failed_seeds),
        s.worst_seed.map_or("-".to_string(), |w| w.to_string()),
    );
    out.push_str("| metric | p50 | p95 | max | worst seed |\n|---|---|---|---|---|\n");
    for m in &s.metrics {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} |\n",
            m.metric,
            cell(m.p50),
            cell(m.p95),
            cell(m.max),
            m.worst_seed
        ));
    }
    if s.worst_runs.is_empty() {
        return out;
    }
    out.push_str("\nWorst runs, worst first:\n\n| seed | outcome | position_max_error_m | at_s |\n|---|---|---|---|\n");
    for w in &s.worst_runs {
        out.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            w.seed,
            w.outcome,
            w.position_max_error_m.map_or("-".into(), cell),
            w.position_max_error_at_s
                .map_or("-".into(), |t| format!("{t:.3}")),
        ));
    }
    out
}

fn seeds(list: &[u64]) -> String {
    if list.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = list.iter().take(10).map(u64::to_string).collect();
    let more = if list.len() > 10 { ", ..." } else { "" };
    format!(" (seeds {}{more})", shown.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn percentiles_match_hand_computation() {
        let x = [1.0, 2.0, 3.0, 4.0, 10.0];
        // h = 4 × 0.5 = 2 → x[2] = 3; h = 4 × 0.95 = 3.8 → 4 + 0.8 × (10 − 4) = 8.8.
        assert_eq!(percentile(&x, 50.0), 3.0);
        assert!((percentile(&x, 95.0) - 8.8).abs() < 1e-12);
        assert_eq!(percentile(&x, 100.0), 10.0);
        assert_eq!(percentile(&x, 0.0), 1.0);
        // Even count: the median is the mean of the middle two.
        assert_eq!(percentile(&[1.0, 2.0, 3.0, 4.0], 50.0), 2.5);
        assert_eq!(percentile(&[7.0], 95.0), 7.0);
        // 50 values 1..=50: h = 49 × 0.95 = 46.55 → 47 + 0.55 = 47.55.
        let fifty: Vec<f64> = (1..=50).map(f64::from).collect();
        assert!((percentile(&fifty, 95.0) - 47.55).abs() < 1e-12);
        assert!((percentile(&fifty, 50.0) - 25.5).abs() < 1e-12);
    }

    fn run(seed: u64, rmse: f64, max: f64, crashed: bool) -> Value {
        json!({"scenario": "hover", "seed": seed, "position_rmse_m": rmse,
               "position_max_error_m": max, "crashed": crashed, "wall_time_s": 3.0,
               "attitude_rmse_deg": 0.1})
    }

    #[test]
    fn the_summary_counts_crashes_and_failures_and_names_the_worst_seed() {
        let records = vec![
            run(1, 0.003, 0.010, false),
            run(2, 0.002, 0.030, false),
            run(3, 0.004, 0.020, true),
            json!({"scenario": "hover", "seed": 4, "failed": "estimator ended"}),
            run(5, 0.001, 0.005, false),
        ];
        let s = summarize(&records);
        assert_eq!((s.runs, s.flown, s.crashed, s.failed), (5, 4, 1, 1));
        assert_eq!(s.crashed_seeds, vec![3]);
        assert_eq!(s.failed_seeds, vec![4]);
        // A run that did not fly is the worst of all, then a crash, then the largest error.
        assert_eq!(s.worst_seed, Some(4));
        let worst: Vec<(u64, &str, Option<f64>)> = s
            .worst_runs
            .iter()
            .map(|w| (w.seed, w.outcome, w.position_max_error_m))
            .collect();
        assert_eq!(
            worst,
            [
                (4, "failed", None),
                (3, "crashed", Some(0.020)),
                (2, "flown", Some(0.030))
            ]
        );
        let names: Vec<&str> = s.metrics.iter().map(|m| m.metric.as_str()).collect();
        assert_eq!(
            names,
            [
                "position_rmse_m",
                "position_max_error_m",
                "attitude_rmse_deg"
            ],
            "times are no metric"
        );
        let rmse = &s.metrics[0];
        // Sorted 0.001 0.002 0.003 0.004: p50 h = 1.5 → 0.0025; p95 h = 2.85 → 0.00385.
        assert!((rmse.p50 - 0.0025).abs() < 1e-15);
        assert!((rmse.p95 - 0.00385).abs() < 1e-15);
        assert_eq!((rmse.max, rmse.worst_seed, rmse.runs), (0.004, 3, 4));
        assert_eq!(s.metrics[1].worst_seed, 2);
        let text = table("A", &s);
        assert!(
            text.contains("| position_max_error_m | 0.01500 | 0.02850 | 0.03000 | 2 |"),
            "{text}"
        );
        assert!(
            text.contains("1 crashed (seeds 3), 1 failed (seeds 4)"),
            "{text}"
        );
        assert!(text.contains("| 2 | flown | 0.03000 | - |"), "{text}");
    }

    #[test]
    fn without_failures_or_crashes_the_worst_seed_is_the_largest_error() {
        let s = summarize(&[run(8, 0.1, 0.2, false), run(9, 0.1, 0.3, false)]);
        assert_eq!(s.worst_seed, Some(9));
        assert_eq!(s.crashed, 0);
    }
}
