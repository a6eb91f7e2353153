//! Fly the three paper scenarios through the real, separately spawned processes and check the
//! issue's bars, and that the JSON metrics are what the CSV logs show.

use std::collections::HashMap;
use std::path::Path;

use voliro_system_tests::{fly, number, Table};

/// Attitude error angle between two (w, x, y, z) quaternions, degrees.
fn angle_deg(a: &[f64], b: &[f64]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    2.0 * dot.abs().min(1.0).acos().to_degrees()
}

/// Recomputes the scored metrics from the CSV files with this test's own code.
fn metrics_from_csv(dir: &Path) -> HashMap<&'static str, f64> {
    let truth = Table::read(&dir.join("ground_truth.csv"));
    let setpoint = Table::read(&dir.join("setpoint.csv"));
    let estimate = Table::read(&dir.join("estimate.csv"));
    let key = |t: f64| (t * 1e9).round() as i64;
    let truth_at: HashMap<i64, &Vec<f64>> = truth.rows.iter().map(|r| (key(r[0]), r)).collect();
    let estimate_at: HashMap<i64, &Vec<f64>> =
        estimate.rows.iter().map(|r| (key(r[0]), r)).collect();
    let (x, qw, scored) = (
        setpoint.column("x_m"),
        setpoint.column("qw"),
        setpoint.column("scored"),
    );
    let (mut n, mut pos_sq, mut pos_max, mut att_sq, mut est_sq) = (0.0, 0.0, 0.0f64, 0.0, 0.0);
    for sp in setpoint.rows.iter().filter(|r| r[scored] == 1.0) {
        let gt = truth_at[&key(sp[0])];
        let est = estimate_at[&key(sp[0])];
        let err: f64 = (0..3).map(|i| (gt[x + i] - sp[x + i]).powi(2)).sum();
        pos_sq += err;
        pos_max = pos_max.max(err.sqrt());
        att_sq += angle_deg(&gt[qw..qw + 4], &sp[qw..qw + 4]).powi(2);
        est_sq += (0..3)
            .map(|i| (est[x + i] - gt[x + i]).powi(2))
            .sum::<f64>();
        n += 1.0;
    }
    assert!(n > 0.0, "no scored rows in {}", dir.display());
    HashMap::from([
        ("position_rmse_m", (pos_sq / n).sqrt()),
        ("position_max_error_m", pos_max),
        ("attitude_rmse_deg", (att_sq / n).sqrt()),
        ("estimate_position_rmse_m", (est_sq / n).sqrt()),
        ("scored_samples", n),
    ])
}

fn check_common(json: &serde_json::Value, dir: &Path) {
    assert_eq!(json["crashed"], false, "{json}");
    assert!(number(json, "estimate_position_rmse_m") <= 0.01, "{json}");
    let processes = json["processes"].as_array().expect("processes");
    let mut names: Vec<&str> = processes
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    names.sort();
    names.dedup();
    assert!(names.len() >= 6, "only {names:?} ran");
    for p in processes {
        assert!(p["pid"].as_u64().is_some_and(|pid| pid > 0), "{p}");
    }
    // The JSON must be what the logs show.
    for (key, from_csv) in metrics_from_csv(dir) {
        let reported = number(json, key);
        assert!(
            (reported - from_csv).abs() <= 1e-9 * from_csv.abs().max(1.0),
            "{key}: JSON {reported} but the CSVs give {from_csv}"
        );
    }
    for plot in [
        "position.png",
        "orientation.png",
        "tilt.png",
        "rotor_speed.png",
    ] {
        let bytes = std::fs::read(dir.join(plot)).unwrap_or_else(|e| panic!("{plot}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{plot} is not a PNG");
    }
}

#[test]
fn hover_holds_position_and_attitude() {
    let (json, dir) = fly("hover", 2018, "flight");
    check_common(&json, &dir);
    assert!(number(&json, "position_rmse_m") <= 0.02, "{json}");
    assert!(number(&json, "attitude_rmse_deg") <= 1.0, "{json}");
    assert!(
        number(&json, "min_altitude_m") > 1.0,
        "it never took off: {json}"
    );
}

#[test]
fn flip_goes_upside_down_and_back_holding_position() {
    let (json, dir) = fly("flip", 2018, "flight");
    check_common(&json, &dir);
    assert!(number(&json, "position_max_error_m") <= 0.10, "{json}");
    // Take-off included: 19.4 mm measured since the first keyframes rest on the gear; 49 mm
    // when they were 5 cm below it and the integrator wound up pushing into the ground.
    assert!(
        number(&json, "in_air_max_position_error_m") <= 0.03,
        "{json}"
    );
    // From the truth log: the body rotated about y to upside down and came back.
    let truth = Table::read(&dir.join("ground_truth.csv"));
    let qw = truth.column("qw");
    let rotation_deg = |r: &Vec<f64>| angle_deg(&r[qw..qw + 4], &[1.0, 0.0, 0.0, 0.0]);
    let max_rotation = truth.rows.iter().map(rotation_deg).fold(0.0, f64::max);
    assert!(
        max_rotation > 179.0,
        "the flip only reached {max_rotation}°"
    );
    let upside_down = truth
        .rows
        .iter()
        .find(|r| rotation_deg(r) > 179.0)
        .expect("an upside-down row");
    // Rotated about y only: the quaternion is (≈0, ≈0, ±1, ≈0).
    assert!(upside_down[qw + 2].abs() > 0.999, "{upside_down:?}");
    let last = truth.rows.last().expect("rows");
    assert!(rotation_deg(last) < 1.0, "it did not come back: {last:?}");
}

#[test]
fn plus_translates_at_fifty_degrees_roll() {
    let (json, dir) = fly("plus", 2018, "flight");
    check_common(&json, &dir);
    assert!(number(&json, "position_rmse_m") <= 0.05, "{json}");
    // Take-off included: 16 mm measured; 49 mm with the first keyframes below the ground.
    assert!(
        number(&json, "in_air_max_position_error_m") <= 0.03,
        "{json}"
    );
    assert!(number(&json, "attitude_rmse_deg") <= 2.0, "{json}");
    // The scored window really is at 50° roll and really covers the plus.
    let setpoint = Table::read(&dir.join("setpoint.csv"));
    let (x, y, qw, scored) = (
        setpoint.column("x_m"),
        setpoint.column("y_m"),
        setpoint.column("qw"),
        setpoint.column("scored"),
    );
    let rows: Vec<&Vec<f64>> = setpoint.rows.iter().filter(|r| r[scored] == 1.0).collect();
    assert!(rows
        .iter()
        .all(|r| (angle_deg(&r[qw..qw + 4], &[1.0, 0.0, 0.0, 0.0]) - 50.0).abs() < 1e-6));
    let reach = |c: usize| rows.iter().map(|r| r[c]).fold(f64::NEG_INFINITY, f64::max);
    assert!(reach(x) > 0.99 && reach(y) > 0.99);
}
