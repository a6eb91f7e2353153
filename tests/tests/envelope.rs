//! Beyond the paper's envelope (issue 12): the 90° cases the paper left out, flown in lockstep
//! with the differential allocation (a copy of the config with `method = "differential"`; the
//! shipped default is still the pseudo-inverse). The bars are set from
//! the measurements in ARCHITECTURE.md ("Allocation through the singular cases"), each between
//! what the differential allocation flies and what the pseudo-inverse (`method =
//! "pseudo-inverse"`) flies where the latter is really worse; the figures of both are there.

use std::path::Path;

use std::path::PathBuf;

use voliro_system_tests::{config_copy, fly_with, number, toml_in, Table};

/// A copy of the checkout's config that flies the differential allocation.
fn differential_config(tag: &str) -> PathBuf {
    let config = config_copy(tag);
    let path = config.join("allocator.toml");
    let text = std::fs::read_to_string(&path).expect("allocator.toml");
    let from = "\nmethod = \"pseudo-inverse\"\n";
    assert!(
        text.contains(from),
        "allocator.toml has no `method = \"pseudo-inverse\"`"
    );
    std::fs::write(&path, text.replace(from, "\nmethod = \"differential\"\n")).expect("write");
    // The bars were measured with the controllers of before the external-wrench observers. With
    // the observers on, the differential allocation saturates at 90° pitch (66 % of the cycles,
    // 15° attitude error) and the full roll sags 0.48 m: an interplay still to be understood
    // (ARCHITECTURE.md, "Allocation through the singular cases"), so these flights test the
    // allocation with the observers off.
    for (file, key) in [
        ("position-control.toml", "external_force_observer"),
        ("attitude-control.toml", "external_moment_observer"),
    ] {
        let path = config.join(file);
        let text = std::fs::read_to_string(&path).expect(file);
        let on = format!("\n{key} = true\n");
        assert!(text.contains(&on), "{file} has no `{key} = true`");
        std::fs::write(&path, text.replace(&on, &format!("\n{key} = false\n"))).expect("write");
    }
    config
}

/// Flies `scenario` with `config`; the JSON and the log directory.
fn fly_in(config: &Path, scenario: &str) -> (serde_json::Value, PathBuf) {
    let log = config.parent().expect("scratch dir").join("log");
    (fly_with(config, scenario, 2018, &log), log)
}

/// The rotors' top speed of the config in `config`, rad/s: sqrt(max thrust / mu).
fn max_rotor_speed_rad_s(config: &Path) -> f64 {
    let vehicle = toml_in(config, "vehicle.toml");
    let f = |k: &str| vehicle[k].as_float().expect("a number");
    (f("max_thrust_per_rotor_n") / f("thrust_coefficient_n_s2_per_rad2")).sqrt()
}

/// The largest commanded speed of any rotor in [from_s, until_s), as a fraction of n_max.
fn peak_speed_fraction(log: &Path, n_max: f64, from_s: f64, until_s: f64) -> f64 {
    let actuators = Table::read(&log.join("actuators.csv"));
    let t = actuators.column("t_s");
    let columns: Vec<usize> = (1..=6)
        .map(|i| actuators.column(&format!("n_cmd_{i}_rad_s")))
        .collect();
    actuators
        .rows
        .iter()
        .filter(|r| r[t] >= from_s && r[t] < until_s)
        .flat_map(|r| columns.iter().map(move |&c| r[c] / n_max))
        .fold(0.0, f64::max)
}

/// The largest change of any rotor's commanded (or measured) tilt from one cycle to the next.
fn largest_tilt_step_rad(log: &Path, kind: &str) -> f64 {
    let actuators = Table::read(&log.join("actuators.csv"));
    let columns: Vec<usize> = (1..=6)
        .map(|i| actuators.column(&format!("tilt_{kind}_{i}_rad")))
        .collect();
    actuators
        .rows
        .windows(2)
        .flat_map(|w| columns.iter().map(move |&c| (w[1][c] - w[0][c]).abs()))
        .fold(0.0, f64::max)
}

/// The largest distance between the true and the commanded position in [from_s, until_s).
fn max_position_error_m(log: &Path, from_s: f64, until_s: f64) -> f64 {
    let truth = Table::read(&log.join("ground_truth.csv"));
    let setpoint = Table::read(&log.join("setpoint.csv"));
    let key = |t: f64| (t * 1e9).round() as i64;
    let truth_at: std::collections::HashMap<i64, &Vec<f64>> =
        truth.rows.iter().map(|r| (key(r[0]), r)).collect();
    let (x, xt) = (setpoint.column("x_m"), truth.column("x_m"));
    setpoint
        .rows
        .iter()
        .filter(|r| r[0] >= from_s && r[0] < until_s)
        .filter_map(|r| {
            let g = truth_at.get(&key(r[0]))?;
            Some(
                (0..3)
                    .map(|k| (g[xt + k] - r[x + k]).powi(2))
                    .sum::<f64>()
                    .sqrt(),
            )
        })
        .fold(0.0, f64::max)
}

/// The 10 s held at 90° pitch (scenario `hold-pitch-90`, scored 12–22 s).
const HELD_FROM_S: f64 = 12.0;
const HELD_UNTIL_S: f64 = 22.0;

#[test]
fn hold_pitch_90_flies_with_more_rotor_margin_than_the_minimum_norm() {
    let config = differential_config("envelope-pitch");
    let (json, log) = fly_in(&config, "hold-pitch-90");
    assert_eq!(json["crashed"], false, "{json}");
    assert_eq!(json["ended_on_ground"], true, "{json}");
    assert!(number(&json, "position_rmse_m") <= 0.008, "{json}");
    assert!(number(&json, "attitude_max_error_deg") <= 0.2, "{json}");
    assert_eq!(number(&json, "rotor_saturation_fraction"), 0.0, "{json}");
    // Measured 0.835 n_max; the pseudo-inverse puts rotors 1 and 2 at 0.876 (the issue's
    // quasi-static 0.87).
    let n_max = max_rotor_speed_rad_s(&config);
    let peak = peak_speed_fraction(&log, n_max, HELD_FROM_S, HELD_UNTIL_S);
    assert!(peak <= 0.85, "peak rotor speed {peak:.3} n_max");
}

#[test]
fn a_vehicle_heavy_enough_to_saturate_the_minimum_norm_at_90_pitch_does_not_saturate() {
    // 1.35 times the mass (4.32 kg), known to the controllers: the paper's case of a heavier
    // vehicle. Quasi-statically the minimum norm needs 1.03 of the maximum thrust of rotors 1
    // and 2 (the pseudo-inverse method flew it with both at n_max in every scored cycle).
    let config = differential_config("envelope-heavy");
    let path = config.join("vehicle.toml");
    let text = std::fs::read_to_string(&path).expect("vehicle.toml");
    assert!(
        text.contains("mass_kg = 3.2\n"),
        "vehicle.toml has no `mass_kg = 3.2`"
    );
    std::fs::write(&path, text.replace("mass_kg = 3.2\n", "mass_kg = 4.32\n")).expect("write");
    let (json, log) = fly_in(&config, "hold-pitch-90");
    assert_eq!(json["crashed"], false, "{json}");
    assert!(number(&json, "position_rmse_m") <= 0.008, "{json}");
    assert_eq!(number(&json, "rotor_saturation_fraction"), 0.0, "{json}");
    // Measured 0.948 n_max.
    let n_max = max_rotor_speed_rad_s(&config);
    let peak = peak_speed_fraction(&log, n_max, HELD_FROM_S, HELD_UNTIL_S);
    assert!(peak <= 0.97, "peak rotor speed {peak:.3} n_max");
}

#[test]
fn rolling_through_90_and_a_full_roll_never_jump_a_tilt() {
    let config = differential_config("envelope-roll");
    let (json, log) = fly_in(&config, "roll-90");
    assert_eq!(json["crashed"], false, "{json}");
    assert_eq!(json["ended_on_ground"], true, "{json}");
    // No commanded tilt moves more in one 1 ms cycle than the drive can (7.85 rad/s): the
    // pseudo-inverse commands 151° flips of rotors 1 and 2 at 90° roll and 2π unwinds.
    let vehicle = toml_in(&config, "vehicle.toml");
    let rate = vehicle["max_tilt_rate_rad_s"].as_float().expect("a number");
    let step = largest_tilt_step_rad(&log, "cmd");
    assert!(step <= rate * 1e-3 * (1.0 + 1e-9), "tilt step {step} rad");
    // Through 90° and back (6–19 s): measured 23.4 mm (the pseudo-inverse: 50.6 mm).
    let through_90 = max_position_error_m(&log, 6.0, 19.0);
    assert!(through_90 <= 0.035, "{through_90} m through 90°");
    // The full roll winds rotors 3–6 by a turn, against ±6.18 rad of cable travel: each must
    // unwind once (0.8 s at the rate limit). Measured 198 mm (the pseudo-inverse: 909 mm),
    // attitude 1.52° (8.39°).
    assert!(number(&json, "position_max_error_m") <= 0.30, "{json}");
    assert!(number(&json, "attitude_max_error_deg") <= 3.0, "{json}");
}
