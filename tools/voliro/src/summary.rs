//! What a person sees: `voliro sim` without `--json` prints a short summary with units and
//! a sensible precision (errors in mm and degrees, next to the bars the end-to-end tests hold
//! each scenario to), and a progress bar on stderr while it flies, when stderr is a terminal.
//!
//! The summary reads the same JSON object `--json` prints, by field name, so the two can never
//! disagree.

use std::fmt::Write as _;
use std::io::IsTerminal;

use serde_json::Value;

/// A bar a test holds a metric to: the metric's JSON field, its largest allowed value.
#[derive(Debug, Clone, Copy)]
pub struct Bar {
    pub field: &'static str,
    pub max: f64,
}

/// The bars of `tests/tests/flight.rs` (every scenario: the estimate's position RMSE; then
/// each paper scenario's own), so the summary says what the tests would.
pub fn bars(scenario: &str) -> Vec<Bar> {
    let mut bars = vec![Bar {
        field: "estimate_position_rmse_m",
        max: 0.010,
    }];
    let own: &[Bar] = match scenario {
        "hover" => &[
            Bar {
                field: "position_rmse_m",
                max: 0.020,
            },
            Bar {
                field: "attitude_rmse_deg",
                max: 1.0,
            },
        ],
        "flip" => &[Bar {
            field: "position_max_error_m",
            max: 0.10,
        }],
        "plus" => &[
            Bar {
                field: "position_rmse_m",
                max: 0.05,
            },
            Bar {
                field: "attitude_rmse_deg",
                max: 2.0,
            },
        ],
        _ => &[],
    };
    bars.extend_from_slice(own);
    bars
}

fn number(json: &Value, field: &str) -> Option<f64> {
    json.get(field).and_then(Value::as_f64)
}

/// `value` of `field` in its display unit: metres as mm, degrees as degrees.
fn shown(field: &str, value: f64) -> String {
    if field.ends_with("_m") {
        format!("{:.1} mm", value * 1e3)
    } else if field.ends_with("_deg") {
        format!("{value:.2}°")
    } else {
        format!("{value:.3}")
    }
}

/// A metric, with its bar if the scenario's tests have one.
fn metric(json: &Value, bars: &[Bar], field: &str) -> String {
    let Some(value) = number(json, field) else {
        return "n/a".into();
    };
    let mut text = shown(field, value);
    if let Some(bar) = bars.iter().find(|b| b.field == field) {
        let verdict = if value <= bar.max { "ok" } else { "OVER" };
        let _ = write!(text, " (bar {}: {verdict})", shown(field, bar.max));
    }
    text
}

fn yes_no(value: Option<bool>) -> &'static str {
    match value {
        Some(true) => "yes",
        Some(false) => "no",
        None => "n/a",
    }
}

/// The human summary of a `voliro sim` result (its `--json` object).
pub fn human(json: &Value) -> String {
    let scenario = json["scenario"].as_str().unwrap_or("?");
    let bars = bars(scenario);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{scenario} (seed {}, {}, {} hardware): {:.1} s flown in {:.1} s ({:.1}× real time; {:.1} s in all)",
        json["seed"],
        json["mode"].as_str().unwrap_or("?"),
        json["hardware"].as_str().unwrap_or("?"),
        number(json, "sim_time_s").unwrap_or(f64::NAN),
        number(json, "wall_time_s").unwrap_or(f64::NAN),
        number(json, "real_time_factor").unwrap_or(f64::NAN),
        number(json, "total_wall_time_s").unwrap_or(f64::NAN),
    );
    let _ = writeln!(
        s,
        "  scored window     {:.2}..{:.2} s, {} cycles",
        number(json, "scored_start_s").unwrap_or(f64::NAN),
        number(json, "scored_end_s").unwrap_or(f64::NAN),
        json["scored_samples"]
    );
    let _ = writeln!(
        s,
        "  position error    RMSE {}, max {}",
        metric(json, &bars, "position_rmse_m"),
        metric(json, &bars, "position_max_error_m")
    );
    let _ = writeln!(
        s,
        "  attitude error    RMSE {}, max {}",
        metric(json, &bars, "attitude_rmse_deg"),
        metric(json, &bars, "attitude_max_error_deg")
    );
    let _ = writeln!(
        s,
        "  estimate error    position RMSE {}, attitude RMSE {}",
        metric(json, &bars, "estimate_position_rmse_m"),
        metric(json, &bars, "estimate_attitude_rmse_deg")
    );
    let _ = writeln!(
        s,
        "  in the air        max position error {}, max attitude error {}, zero-thrust cycles {}",
        metric(json, &bars, "in_air_max_position_error_m"),
        metric(json, &bars, "in_air_max_attitude_error_deg"),
        json["zero_thrust_cycles_in_air"]
    );
    let _ = writeln!(
        s,
        "  crashed: {}; lowest altitude in the window {:.2} m; landed and disarmed: {}",
        yes_no(json["crashed"].as_bool()),
        number(json, "min_altitude_m").unwrap_or(f64::NAN),
        yes_no(json["ended_on_ground"].as_bool())
    );
    if let Some(latency) = json.get("chain_latency_us") {
        let _ = writeln!(
            s,
            "  chain latency     p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            latency["p50"].as_f64().unwrap_or(f64::NAN),
            latency["p99"].as_f64().unwrap_or(f64::NAN),
            latency["max"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if let Some(processes) = json["processes"].as_array() {
        let list: Vec<String> = processes
            .iter()
            .map(|p| format!("{} {}", p["name"].as_str().unwrap_or("?"), p["pid"]))
            .collect();
        let _ = writeln!(s, "  processes         {}", list.join(", "));
    }
    for (key, what) in [("swaps", "swap"), ("kills", "kill")] {
        for r in json[key].as_array().into_iter().flatten() {
            let _ = writeln!(
                s,
                "  {what}              {} at {} s: {}",
                r["process"].as_str().unwrap_or("?"),
                r["at_s"],
                r["outcome"].as_str().unwrap_or("?")
            );
        }
    }
    for f in json["faults"].as_array().into_iter().flatten() {
        let detected = f["detected_after_s"]
            .as_f64()
            .map_or("not detected".to_string(), |t| {
                format!("detected after {:.0} ms", t * 1e3)
            });
        let _ = writeln!(
            s,
            "  fault             {} {} at {} s: {detected}; {}",
            f["target"].as_str().unwrap_or("?"),
            f["kind"].as_str().unwrap_or("?"),
            f["start_s"],
            f["reaction"].as_str().unwrap_or("")
        );
    }
    match json["log_dir"].as_str() {
        Some(dir) => {
            let _ = writeln!(
                s,
                "  logs              {dir}: CSVs, flight.mcap, each process's log; plots position.png, orientation.png, tilt.png, rotor_speed.png"
            );
        }
        None => {
            let _ = writeln!(s, "  logs              none kept (pass --log DIR)");
        }
    }
    let failed: Vec<&Bar> = bars
        .iter()
        .filter(|b| number(json, b.field).is_none_or(|v| v > b.max))
        .collect();
    if !failed.is_empty() {
        let names: Vec<&str> = failed.iter().map(|b| b.field).collect();
        let _ = writeln!(s, "  OVER THE TESTS' BARS: {}", names.join(", "));
    }
    s
}

/// A progress bar of the flight on stderr, shown only when stderr is a terminal.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    /// A bar over `expected_s` of simulated flight (it may run longer: failsafes, landing), if
    /// `enabled` (emulated hardware stamps on another clock).
    pub fn new(scenario: &str, expected_s: f64, enabled: bool) -> Self {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::with_draw_target(
                Some((expected_s.max(0.1) * 10.0) as u64),
                indicatif::ProgressDrawTarget::stderr(),
            );
            let style =
                indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {msg} ({elapsed})")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(scenario.to_string());
            bar
        });
        Self { bar }
    }

    /// The flight has reached `t_s` of simulated time.
    pub fn update(&self, t_s: f64) {
        if let Some(bar) = &self.bar {
            let length = bar.length().unwrap_or(0);
            bar.set_position(((t_s * 10.0) as u64).min(length));
            bar.set_message(format!("{t_s:.1} s"));
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_summary_shows_mm_and_degrees_against_the_scenarios_bars() {
        let json = json!({
            "scenario": "hover", "seed": 2018, "mode": "lockstep", "hardware": "simulated",
            "sim_time_s": 28.2, "wall_time_s": 5.4, "real_time_factor": 5.2,
            "position_rmse_m": 0.0029, "position_max_error_m": 0.0054,
            "attitude_rmse_deg": 1.5, "estimate_position_rmse_m": 0.0013,
            "crashed": false, "processes": [{"name": "estimator", "pid": 7}],
            "log_dir": "/tmp/x"
        });
        let text = human(&json);
        assert!(text.contains("RMSE 2.9 mm (bar 20.0 mm: ok)"), "{text}");
        assert!(text.contains("RMSE 1.50° (bar 1.00°: OVER)"), "{text}");
        assert!(text.contains("crashed: no"), "{text}");
        assert!(text.contains("estimator 7"), "{text}");
        assert!(text.contains("/tmp/x"), "{text}");
        assert!(
            text.contains("OVER THE TESTS' BARS: attitude_rmse_deg"),
            "{text}"
        );
    }
}
