//! Actuator faults in flight, through the real, separately spawned processes: a rotor whose
//! motor stops, and a tilt that sticks, each at t = 10 s of a hover. The commander does not
//! react to actuator faults yet: the allocation alone must hold the position. The bars
//! (issue 8): no crash; max position error ≤ 0.10 m, and ≤ 0.03 m once recovered (here: from
//! 2 s after the fault to the end). Everything is recomputed from the CSV logs.

use std::collections::HashMap;
use std::path::Path;

use voliro_system_tests::{
    config_dir, differing_logs, fly, number, scratch_dir, sim_output, Table,
};

const FAULT_AT_S: f64 = 10.0;
/// "Recovered": from this long after the fault on.
const RECOVERY_S: f64 = 2.0;

/// Attitude error angle between two (w, x, y, z) quaternions, degrees.
fn angle_deg(a: &[f64], b: &[f64]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    2.0 * dot.abs().min(1.0).acos().to_degrees()
}

/// What the logs show of the flight, from `from_s` on: (max position error, max attitude
/// error in degrees).
fn deviation_from(dir: &Path, from_s: f64) -> (f64, f64) {
    let truth = Table::read(&dir.join("ground_truth.csv"));
    let setpoint = Table::read(&dir.join("setpoint.csv"));
    let key = |t: f64| (t * 1e9).round() as i64;
    let truth_at: HashMap<i64, &Vec<f64>> = truth.rows.iter().map(|r| (key(r[0]), r)).collect();
    let (x, qw, scored) = (
        setpoint.column("x_m"),
        setpoint.column("qw"),
        setpoint.column("scored"),
    );
    let (mut pos, mut att, mut n) = (0.0f64, 0.0f64, 0);
    for sp in setpoint
        .rows
        .iter()
        .filter(|r| r[scored] == 1.0 && r[0] >= from_s)
    {
        let gt = truth_at[&key(sp[0])];
        let err: f64 = (0..3).map(|i| (gt[x + i] - sp[x + i]).powi(2)).sum();
        pos = pos.max(err.sqrt());
        att = att.max(angle_deg(&gt[qw..qw + 4], &sp[qw..qw + 4]));
        n += 1;
    }
    assert!(n > 1000, "only {n} scored rows after {from_s} s");
    (pos, att)
}

/// The first logged time at or after the fault when the allocator's `column` mask has `bit`.
fn first_with(dir: &Path, column: &str, bit: u32) -> Option<f64> {
    let actuators = Table::read(&dir.join("actuators.csv"));
    let c = actuators.column(column);
    actuators
        .rows
        .iter()
        .find(|r| r[0] >= FAULT_AT_S && (r[c] as u32) & bit != 0)
        .map(|r| r[0])
}

/// The checks both faults share; returns (detection delay, max error, recovered max error,
/// max attitude deviation).
fn check(scenario: &str, column: &str, bit: u32) -> (Option<f64>, f64, f64, f64) {
    let (json, dir) = fly(scenario, 2018, "fault");
    assert_eq!(json["crashed"], false, "{json}");
    // Before the fault nothing is given up.
    let actuators = Table::read(&dir.join("actuators.csv"));
    let (failed, fixed) = (
        actuators.column("failed_rotor_mask"),
        actuators.column("fixed_tilt_mask"),
    );
    assert!(
        actuators
            .rows
            .iter()
            .filter(|r| r[0] < FAULT_AT_S)
            .all(|r| r[failed] == 0.0 && r[fixed] == 0.0),
        "an actuator was given up before the fault"
    );
    // Only the faulty actuator is ever given up.
    let other = |r: &Vec<f64>| {
        let f = r[failed] as u32;
        let x = r[fixed] as u32;
        match column {
            "failed_rotor_mask" => f & !bit != 0 || x != 0,
            _ => x & !bit != 0 || f & !bit != 0,
        }
    };
    assert!(
        !actuators.rows.iter().any(other),
        "a healthy actuator was given up"
    );
    // The scenario acknowledges the fault, and its report names the allocator's reaction.
    let faults = json["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{json}");
    assert_eq!(faults[0]["acknowledged"], true, "{json}");

    let detected = first_with(&dir, column, bit).map(|t| t - FAULT_AT_S);
    let (max_error, max_attitude) = deviation_from(&dir, FAULT_AT_S);
    let (recovered, _) = deviation_from(&dir, FAULT_AT_S + RECOVERY_S);
    let whole = number(&json, "position_max_error_m");
    eprintln!(
        "{scenario}: detected after {detected:?} s, max position error {max_error:.4} m \
         (scored window {whole:.4} m), {recovered:.4} m from {RECOVERY_S} s after the fault, \
         max attitude deviation {max_attitude:.3}°; faults {}",
        json["faults"]
    );
    (detected, whole.max(max_error), recovered, max_attitude)
}

#[test]
fn hover_with_rotor_1_off_from_ten_seconds_holds_the_position_on_five_rotors() {
    let (detected, max_error, recovered, _) = check("hover-rotor1-off", "failed_rotor_mask", 1);
    let detected = detected.expect("rotor 1 was never found failed");
    // The motor coasts down with tau_down = 25 ms; the rule needs about one tau to see it and
    // one more to confirm it (services/allocator/src/monitor.rs).
    assert!(detected < 0.1, "found only after {detected} s");
    assert!(max_error <= 0.10, "max position error {max_error} m");
    assert!(recovered <= 0.03, "once recovered: {recovered} m");
}

#[test]
fn hover_with_tilt_3_stuck_from_ten_seconds_holds_the_position() {
    let (_, max_error, recovered, _) = check("hover-tilt3-stuck", "fixed_tilt_mask", 1 << 2);
    // Whether the stuck tilt is found depends on whether the hover ever asks it to move more
    // than the tracking tolerance; the bars hold either way.
    assert!(max_error <= 0.10, "max position error {max_error} m");
    assert!(recovered <= 0.03, "once recovered: {recovered} m");
}

#[test]
fn a_tilt_stuck_in_hover_is_found_when_a_roll_moves_the_others_and_the_position_is_held() {
    // In hover tilt 3 sticks within a few mrad of where it is wanted, and nothing shows it.
    // The roll to 30° from 12 s moves its command away: then it must be found, and the rotor
    // flown as fixed.
    let (detected, max_error, recovered, _) = check("roll-tilt3-stuck", "fixed_tilt_mask", 1 << 2);
    let detected = detected.expect("tilt 3 was never found stuck");
    assert!(
        detected > 2.0 && detected < 3.0,
        "found {detected} s after the fault (the roll starts 2 s after it)"
    );
    assert!(max_error <= 0.10, "max position error {max_error} m");
    assert!(recovered <= 0.03, "once recovered: {recovered} m");
}

#[test]
fn swapping_the_allocator_while_it_is_confirming_a_failure_changes_nothing() {
    // At 10.010 s rotor 1's speed has been below its floor for about 7 ms and the allocator is
    // timing the deficit; at 12 s it flies on five rotors. The successor must judge, and fly,
    // exactly as the instance it replaces: the logs are byte-identical to the flight without
    // the swap.
    let (_, baseline) = fly("hover-rotor1-off", 2018, "swap-baseline");
    for at_s in ["10.010", "12"] {
        let dir = scratch_dir(&format!("hover-rotor1-off-swap-{at_s}"));
        let out = sim_output(
            &config_dir(),
            "hover-rotor1-off",
            2018,
            &dir,
            &["--swap", &format!("allocator@{at_s}")],
        );
        let json = voliro_system_tests::json_of(&out);
        let swaps = json["swaps"].as_array().expect("swaps");
        assert_eq!(swaps.len(), 1, "{json}");
        assert_eq!(swaps[0]["outcome"], "done", "{json}");
        assert_eq!(
            differing_logs(&baseline, &dir),
            Vec::<&str>::new(),
            "swap at {at_s} s"
        );
    }
}
