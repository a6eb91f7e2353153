//! Flights in which the simulated vehicle is not the one the controllers know (simulator.toml
//! `[plant]`): 10% heavier, 10–15% more inertia, rotors 5% weaker, 20% more rotor drag torque.
//! A real vehicle is never weighed, measured and calibrated exactly; the controllers must fly it
//! within the simulation bars all the same. Lockstep, so every figure is repeatable.

use std::path::{Path, PathBuf};

use voliro_system_tests::{
    check_flip_over_and_back, config_copy, fly_with, number, toml_in, Table,
};

const MASS_SCALE: f64 = 1.1;
const THRUST_COEFFICIENT_SCALE: f64 = 0.95;
/// Standard gravity, m/s² (as in the vehicle crate; restated so the check is our own).
const G: f64 = 9.80665;

/// The checkout's config with the mismatched plant.
fn mismatched_config(tag: &str) -> PathBuf {
    let dir = config_copy(&format!("mismatch-{tag}"));
    let path = dir.join("simulator.toml");
    let text = std::fs::read_to_string(&path).expect("simulator.toml");
    let mut changed = text.clone();
    for (from, to) in [
        ("mass_scale = 1.0", format!("mass_scale = {MASS_SCALE}")),
        (
            "inertia_scale = [1.0, 1.0, 1.0]",
            "inertia_scale = [1.15, 1.15, 1.1]".to_string(),
        ),
        (
            "thrust_coefficient_scale = 1.0",
            format!("thrust_coefficient_scale = {THRUST_COEFFICIENT_SCALE}"),
        ),
        (
            "drag_to_thrust_scale = 1.0",
            "drag_to_thrust_scale = 1.2".into(),
        ),
    ] {
        assert!(changed.contains(from), "simulator.toml has no `{from}`");
        changed = changed.replace(from, &to);
    }
    std::fs::write(&path, changed).expect("write simulator.toml");
    dir
}

fn fly(scenario: &str) -> (serde_json::Value, PathBuf) {
    let config = mismatched_config(scenario);
    let log = config.parent().expect("scratch dir").join("log");
    (fly_with(&config, scenario, 2018, &log), log)
}

fn vehicle_value(config: &Path, key: &str) -> f64 {
    toml_in(config, "vehicle.toml")[key]
        .as_float()
        .unwrap_or_else(|| panic!("vehicle.toml `{key}` is not a number"))
}

#[test]
fn hover_with_a_heavier_vehicle_and_weaker_rotors_meets_the_bars() {
    let (json, log) = fly("hover");
    assert_eq!(json["crashed"], false, "{json}");
    // Issue 12's target under model error (measured 2.6 mm with the external-force observer,
    // 11.0 mm without it).
    assert!(number(&json, "position_rmse_m") <= 0.005, "{json}");
    assert!(number(&json, "attitude_rmse_deg") <= 1.0, "{json}");

    // The mismatch reached the physics and the observer found the thrust it needs: over the
    // last two seconds of the mission (before its landing) the rotors hold the plant's weight, Σ μ' n² = m' g, which is 1.1 / 0.95
    // = 16% more than the model's rotor speeds squared would give.
    let config = log.parent().expect("scratch dir").join("config");
    let mass = vehicle_value(&config, "mass_kg") * MASS_SCALE;
    let mu = vehicle_value(&config, "thrust_coefficient_n_s2_per_rad2") * THRUST_COEFFICIENT_SCALE;
    let actuators = Table::read(&log.join("actuators.csv"));
    let t = actuators.column("t_s");
    let end = number(&json, "scored_end_s");
    let tail: Vec<&Vec<f64>> = actuators
        .rows
        .iter()
        .filter(|r| r[t] > end - 2.0 && r[t] <= end)
        .collect();
    let speed_columns: Vec<usize> = (1..=6)
        .map(|i| actuators.column(&format!("n_meas_{i}_rad_s")))
        .collect();
    let tilt_columns: Vec<usize> = (1..=6)
        .map(|i| actuators.column(&format!("tilt_meas_{i}_rad")))
        .collect();
    let mean_lift: f64 = tail
        .iter()
        .map(|r| {
            speed_columns
                .iter()
                .zip(&tilt_columns)
                .map(|(&n, &a)| mu * r[n] * r[n] * r[a].cos())
                .sum::<f64>()
        })
        .sum::<f64>()
        / tail.len() as f64;
    let weight = mass * G;
    assert!(
        (mean_lift - weight).abs() < 0.005 * weight,
        "the rotors lift {mean_lift:.3} N for a weight of {weight:.3} N"
    );
}

#[test]
fn flip_with_a_heavier_vehicle_and_weaker_rotors_meets_the_bars() {
    let (json, _) = fly("flip");
    assert_eq!(json["crashed"], false, "{json}");
    // Issue 12's target under model error, 2 cm (measured 4.5 mm with the observers, 62.6 mm
    // without them).
    check_flip_over_and_back(&json, 0.02);
}
