//! The failsafe policy, flown: each case of issue 8's table is a scenario in
//! `config/scenarios/` with scheduled faults, flown in lockstep (so what happens does not depend
//! on the machine's load). For every one: no crash, no cycle in the air with every rotor
//! stopped, every fault acknowledged by the process that applied it, and the reaction the
//! policy in ARCHITECTURE.md ("Failing safe") names.

use std::path::Path;

use voliro_system_tests::*;

/// Every failsafe case flies these seeds: each seed draws other sensor noise, wind and
/// actuator errors, so a bound that holds on one seed only is found out.
const SEEDS: [u64; 3] = [2018, 7, 11];

/// Flies a shipped scenario on every seed of [`SEEDS`] and checks what holds for every
/// failsafe case: (seed, the run's JSON, its log directory) for each.
fn fly_cases(scenario: &str) -> Vec<(u64, serde_json::Value, std::path::PathBuf)> {
    SEEDS
        .iter()
        .map(|&seed| {
            let (json, dir) = fly(scenario, seed, "failsafe");
            check_safe(&format!("{scenario} seed {seed}"), &json);
            (seed, json, dir)
        })
        .collect()
}

fn check_safe(scenario: &str, json: &serde_json::Value) {
    assert_eq!(json["crashed"], false, "{scenario}: crashed: {json}");
    assert_eq!(
        number(json, "zero_thrust_cycles_in_air"),
        0.0,
        "{scenario}: every rotor stopped in the air: {json}"
    );
    for fault in json["faults"].as_array().expect("faults") {
        assert_eq!(fault["acknowledged"], true, "{scenario}: {fault}");
    }
    eprintln!(
        "{scenario}: in the air max {:.4} m / {:.2}°, ended on the ground: {}, faults {}",
        number(json, "in_air_max_position_error_m"),
        number(json, "in_air_max_attitude_error_deg"),
        json["ended_on_ground"],
        json["faults"]
    );
}

/// The rows of `estimate.csv` (t_s, tracking) and of `actuators.csv` (t_s, commanded rotors).
fn column(dir: &Path, file: &str, name: &str) -> Vec<(f64, f64)> {
    let table = Table::read(&dir.join(file));
    let t = table.column("t_s");
    let c = table.column(name);
    table.rows.iter().map(|r| (r[t], r[c])).collect()
}

#[test]
fn a_mission_ends_in_a_landing_and_a_disarm() {
    for (seed, json, dir) in fly_cases("hover") {
        assert_eq!(json["ended_on_ground"], true, "seed {seed}: {json}");
        let rotor_1 = column(&dir, "actuators.csv", "n_cmd_1_rad_s");
        let (_, last) = *rotor_1.last().unwrap();
        assert_eq!(
            last, 0.0,
            "seed {seed}: disarmed at the end: rotors stopped"
        );
    }
}

#[test]
fn arming_late_takes_off_without_a_jump() {
    for (seed, late, dir) in fly_cases("hover-arm-late") {
        let (on_time, _) = fly("hover", seed, "arm-reference");
        // Disarmed on the ground for the first 10 s: every rotor stopped.
        let rotor_1 = column(&dir, "actuators.csv", "n_cmd_1_rad_s");
        assert!(rotor_1
            .iter()
            .filter(|(t, _)| *t < 9.99)
            .all(|(_, n)| *n == 0.0));
        assert!(
            rotor_1.iter().any(|(t, n)| *t > 10.0 && *n > 0.0),
            "seed {seed}: it armed"
        );
        // The take-off after 10 s on the ground tracks as well as one armed at once: no
        // wound-up integrator, no clock that started at the first IMU sample.
        let late_max = number(&late, "in_air_max_position_error_m");
        let on_time_max = number(&on_time, "in_air_max_position_error_m");
        assert!(
            late_max <= on_time_max + 0.005,
            "seed {seed}: {late_max} m against {on_time_max} m"
        );
        assert_eq!(late["ended_on_ground"], true, "seed {seed}");
    }
}

#[test]
fn mocap_lost_for_two_seconds_is_held_through() {
    for (seed, json, _) in fly_cases("hover-mocap-loss-2s") {
        assert_eq!(
            json["ended_on_ground"], true,
            "seed {seed}: the mission resumed and landed: {json}"
        );
        assert!(
            number(&json, "in_air_max_position_error_m") < 0.10,
            "seed {seed}: {json}"
        );
    }
}

#[test]
fn mocap_lost_for_ten_seconds_lands_on_dead_reckoning() {
    for (seed, json, _) in fly_cases("hover-mocap-loss-10s") {
        assert_eq!(
            json["ended_on_ground"], true,
            "seed {seed}: it landed: {json}"
        );
    }
}

#[test]
fn a_mocap_jump_neither_cuts_the_thrust_nor_crashes() {
    for (seed, json, _) in fly_cases("hover-mocap-jump") {
        // The vehicle follows the mocap's frame: a 5 cm jump there and back moves it 5 cm each
        // way, with the transients of the hold and of the estimator's slide on top.
        assert!(
            number(&json, "in_air_max_position_error_m") < 0.20,
            "seed {seed}: {json}"
        );
    }
}

#[test]
fn gyro_samples_refused_mid_flip_are_never_called_tracking() {
    for (seed, json, dir) in fly_cases("flip-imu-refused") {
        eprintln!("seed {seed}");
        refused_gyro_is_never_tracking(&json, &dir);
    }
}

fn refused_gyro_is_never_tracking(json: &serde_json::Value, dir: &Path) {
    let fault = &json["faults"][0];
    let (from_s, to_s) = (number(fault, "start_s"), number(fault, "end_s"));
    let tracking = column(dir, "estimate.csv", "tracking");
    // From the first refused sample's cycle on to the fault's end, no estimate is Tracking.
    let during: Vec<_> = tracking
        .iter()
        .filter(|(t, _)| *t > from_s + 0.0015 && *t < to_s)
        .collect();
    assert!(!during.is_empty());
    assert!(
        during.iter().all(|(_, v)| *v == 0.0),
        "Tracking while refusing the IMU"
    );
    assert!(
        tracking.iter().any(|(t, v)| *t > to_s + 1.0 && *v == 1.0),
        "it recovered"
    );
}

#[test]
fn the_commander_killed_mid_plus_resumes_the_mission() {
    for (seed, json, _) in fly_cases("plus-commander-crash") {
        assert_eq!(json["kills"][0]["outcome"], "done", "seed {seed}: {json}");
        assert!(
            number(&json, "in_air_max_position_error_m") < 0.05,
            "seed {seed}: {json}"
        );
        assert_eq!(json["ended_on_ground"], true, "seed {seed}");
    }
}

#[test]
fn hover_and_plus_fly_in_wind_with_turbulence() {
    for scenario in ["hover-wind", "plus-wind"] {
        for (seed, json, _) in fly_cases(scenario) {
            assert_eq!(
                json["ended_on_ground"], true,
                "{scenario} seed {seed}: {json}"
            );
        }
    }
}

/// Garbage and a NaN on the input of every control stage, one after another, each for 20 ms:
/// shorter than every age limit, so each is refused and held over, and no failsafe is needed.
#[test]
fn garbage_and_nan_on_every_control_topic_never_reach_the_actuators() {
    let config = config_copy("garbage-nan");
    let inputs = [
        ("estimator", "sensors/imu"),
        ("estimator", "sensors/mocap"),
        ("commander", "estimation/state"),
        ("position-control", "estimation/state"),
        ("position-control", "control/pose_setpoint"),
        ("attitude-control", "control/force_setpoint"),
        ("attitude-control", "estimation/state"),
        ("attitude-control", "control/pose_setpoint"),
        ("allocator", "control/wrench_setpoint"),
        ("simulator", "actuators/command"),
    ];
    let mut scenario = std::fs::read_to_string(config.join("scenarios/hover.toml")).unwrap();
    let mut at_s = 8.0;
    for (process, topic) in inputs {
        for kind in ["garbage", "wrong"] {
            scenario.push_str(&format!(
                "\n[[fault]]\nat_s = {at_s:.1}\nfor_s = 0.02\ntarget = \"{process}:{topic}\"\nkind = \"{kind}\"\n"
            ));
            at_s += 0.5;
        }
    }
    std::fs::write(config.join("scenarios/hover-garbage.toml"), scenario).unwrap();
    for seed in SEEDS {
        let dir = scratch_dir(&format!("garbage-nan-log-{seed}"));
        let json = fly_with(&config, "hover-garbage", seed, &dir);
        garbage_never_reaches_the_actuators(&json, &dir, inputs.len(), seed);
        for (process, _) in inputs {
            let log = std::fs::read_to_string(dir.join(format!("{process}.log"))).unwrap();
            assert!(log.contains("refused"), "{process}: no refusal in its log");
        }
    }
}

fn garbage_never_reaches_the_actuators(
    json: &serde_json::Value,
    dir: &Path,
    faults: usize,
    seed: u64,
) {
    check_safe(&format!("hover-garbage seed {seed}"), json);
    assert_eq!(json["faults"].as_array().unwrap().len(), faults * 2);
    let actuators = std::fs::read_to_string(dir.join("actuators.csv")).unwrap();
    let non_finite = actuators
        .split([',', '\n'])
        .filter(|v| {
            let v = v.to_ascii_lowercase();
            v.contains("nan") || v.contains("inf")
        })
        .count();
    assert_eq!(
        non_finite, 0,
        "seed {seed}: non-finite values in actuators.csv"
    );
    assert!(
        number(json, "in_air_max_position_error_m") < 0.05,
        "seed {seed}: {json}"
    );
    // Refused and held over: no failsafe followed (the only landing is the mission's own).
    let failsafes = [
        "mocap lost",
        "estimate unusable",
        "actuator failed",
        "process unhealthy",
    ];
    for fault in json["faults"].as_array().unwrap() {
        let reaction = fault["reaction"].as_str().unwrap_or("");
        assert!(
            !failsafes.iter().any(|f| reaction.contains(f)),
            "seed {seed}: {fault}"
        );
    }
}

/// A clock skewed by 1 s on every input port, one after another, each for 1 s, on three seeds:
/// the stamps a consumer takes time from (the publication stamp, and a sensor's sampling
/// stamp) jump a second ahead while the cycle stamps stay. Every stage takes its time from the
/// cycle, and the estimator refuses an IMU sample whose sampling stamp is off its cycle
/// (`imu.max_stamp_offset_s`) and carries the state to the cycle's instant, then descends
/// blind once the refusals outlast `imu_refused_timeout_s`, and lands once samples are back.
/// Before, the estimator integrated the first skewed sample over a 1 s "gap", re-initialised
/// 1 s out of step with the poses, and explained the innovations as mocap noise (24,000x its
/// configured value): the vehicle flew 86.7 m away and climbed to 57 m (seed 7).
#[test]
fn clocks_skewed_by_a_second_on_every_input_never_fly_the_vehicle_away() {
    let config = config_copy("skew");
    let hover = std::fs::read_to_string(config.join("scenarios/hover.toml")).unwrap();
    let skew = |at_s: f64, target: &str| {
        format!("\n[[fault]]\nat_s = {at_s:.1}\nfor_s = 1.0\ntarget = \"{target}\"\nkind = \"skew\"\nparams = {{ skew_s = 1.0 }}\n")
    };
    let others = [
        "estimator:sensors/mocap",
        "commander:estimation/state",
        "position-control:estimation/state",
        "position-control:control/pose_setpoint",
        "attitude-control:control/force_setpoint",
        "attitude-control:estimation/state",
        "attitude-control:control/pose_setpoint",
        "allocator:control/wrench_setpoint",
        "simulator:actuators/command",
    ];
    let mut scenario = hover.clone();
    for (i, target) in others.iter().enumerate() {
        scenario.push_str(&skew(6.0 + 1.5 * i as f64, target));
    }
    std::fs::write(config.join("scenarios/hover-skew.toml"), scenario).unwrap();
    std::fs::write(
        config.join("scenarios/hover-skew-imu.toml"),
        format!("{hover}{}", skew(10.0, "estimator:sensors/imu")),
    )
    .unwrap();
    for seed in SEEDS {
        let dir = scratch_dir(&format!("skew-{seed}"));
        let json = fly_with(&config, "hover-skew", seed, &dir);
        check_safe(&format!("hover-skew seed {seed}"), &json);
        let error_m = number(&json, "in_air_max_position_error_m");
        assert!(
            error_m < 0.05,
            "hover-skew seed {seed}: {error_m} m: {json}"
        );
        assert_eq!(json["ended_on_ground"], true, "hover-skew seed {seed}");

        let dir = scratch_dir(&format!("skew-imu-{seed}"));
        let json = fly_with(&config, "hover-skew-imu", seed, &dir);
        check_safe(&format!("hover-skew-imu seed {seed}"), &json);
        // The blind descent's drift over 0.9 s: decimetres at most.
        let error_m = number(&json, "in_air_max_position_error_m");
        assert!(
            error_m < 0.3,
            "hover-skew-imu seed {seed}: {error_m} m: {json}"
        );
        assert_eq!(json["ended_on_ground"], true, "hover-skew-imu seed {seed}");
        let log = std::fs::read_to_string(dir.join("estimator.log")).unwrap();
        assert!(
            log.contains("off its cycle's"),
            "seed {seed}: no refusal logged"
        );
        assert!(
            !log.contains("IMU gap bridged"),
            "seed {seed}: a skewed sample was integrated over its gap"
        );
    }
}

/// Writes scenario `name` into `config`: the hover with garbage on `target` (a
/// `<process>:<topic>` port) from 10 s on, for `for_s`.
fn hover_with_garbage(config: &Path, name: &str, target: &str, for_s: f64) {
    let hover = std::fs::read_to_string(config.join("scenarios/hover.toml")).unwrap();
    std::fs::write(
        config.join(format!("scenarios/{name}.toml")),
        format!(
            "{hover}\n[[fault]]\nat_s = 10.0\nfor_s = {for_s}\ntarget = \"{target}\"\nkind = \"garbage\"\n"
        ),
    )
    .unwrap();
}

/// Finite garbage on position-control's force for 1 s and for 5 s, on three seeds: refused by
/// physics (attitude-control's force guard), held over for 0.5 s, then the weight is carried and
/// the commander holds, then lands; the landing waits for the vehicle. Before, one second of it
/// dropped the vehicle from 1.5 m and then ran the rotors on the ground.
#[test]
fn garbage_force_setpoints_for_one_and_five_seconds_crash_nothing() {
    let config = config_copy("garbage-long");
    for for_s in [1.0, 5.0] {
        let name = format!("hover-garbage-force-{for_s}s");
        hover_with_garbage(
            &config,
            &name,
            "position-control:control/force_setpoint",
            for_s,
        );
        for seed in SEEDS {
            let dir = scratch_dir(&format!("{name}-{seed}"));
            let json = fly_with(&config, &name, seed, &dir);
            check_safe(&name, &json);
            assert_eq!(json["ended_on_ground"], true, "{name} seed {seed}: {json}");
            // The vehicle drifts while the weight is carried without position control: at
            // most centimetres for 1 s, decimetres for 5 s (0.27-0.32 m on these seeds).
            let bound_m = if for_s < 2.0 { 0.05 } else { 0.5 };
            let error_m = number(&json, "in_air_max_position_error_m");
            assert!(error_m < bound_m, "{name} seed {seed}: {error_m} m: {json}");
            let log = std::fs::read_to_string(dir.join("attitude-control.log")).unwrap();
            assert!(log.contains("force setpoint refused by physics"), "{name}");
            let reaction = json["faults"][0]["reaction"].as_str().unwrap_or("");
            assert!(
                reaction.contains("Hold (process unhealthy)"),
                "{name}: {reaction}"
            );
        }
    }
}

/// Finite garbage on attitude-control's wrench for 1 s, on three seeds: refused by physics (the
/// allocator's wrench guard: beyond twice the actuators' reach) and answered with the last
/// command, open-loop, for 0.5 s; then the allocator reports `InputRefused`, which the
/// commander takes as a process unhealthy (the wrench's producer), not as an actuator failure:
/// it holds, and resumes the mission once the wrenches are plausible again (it lands if that
/// lasts `unhealthy_hold_s`). Before interface v8 the refusal read as an actuator failure, and a
/// refusal that cleared left the vehicle holding. Before that, the allocation flew the garbage it
/// saturated: 1.35 m off and a crash (seed 7).
///
/// From the hold on, the allocator flies the commander's setpoint itself (`fallback.rs`): the
/// last command held open-loop for 5 s had drifted the vehicle out of the mocap volume and
/// crashed it (3 of 3 seeds); with the fallback the same 5 s hold within centimetres, and land.
#[test]
fn garbage_wrench_setpoints_for_one_and_five_seconds_crash_nothing() {
    let config = config_copy("garbage-wrench");
    for for_s in [1.0, 5.0] {
        let name = &format!("hover-garbage-wrench-{for_s}s");
        hover_with_garbage(&config, name, "allocator:control/wrench_setpoint", for_s);
        for seed in SEEDS {
            garbage_wrenches_are_survived(&config, name, for_s, seed);
        }
    }
}

fn garbage_wrenches_are_survived(config: &Path, name: &str, for_s: f64, seed: u64) {
    let dir = scratch_dir(&format!("{name}-{seed}"));
    let json = fly_with(config, name, seed, &dir);
    check_safe(name, &json);
    // Mostly the drift of the 0.5 s of the last command held open-loop before the fallback
    // flies: 10-23 mm for 1 s, 13-30 mm for 5 s on these seeds (held open-loop for the whole
    // second it was 0.11-0.25 m; for 5 s, a crash).
    let error_m = number(&json, "in_air_max_position_error_m");
    eprintln!("{name} seed {seed}: {error_m} m: {}", json["faults"]);
    assert!(error_m < 0.06, "{name} seed {seed}: {error_m} m: {json}");
    let log = std::fs::read_to_string(dir.join("allocator.log")).unwrap();
    assert!(
        log.contains("far beyond what the actuators produce"),
        "{name}"
    );
    assert!(
        log.contains("the allocator flies the commander's setpoint itself")
            && log.contains("the fallback gives control back"),
        "{name} seed {seed}: the fallback did not fly"
    );
    let reaction = json["faults"][0]["reaction"].as_str().unwrap_or("");
    assert!(
        reaction.contains("Hold (process unhealthy)") && !reaction.contains("actuator"),
        "{name}: {reaction}"
    );
    if for_s > 2.0 {
        // Longer than the commander's `unhealthy_hold_s`: it lands, and the fallback flies
        // the landing.
        assert!(
            reaction.contains("Land (process unhealthy)"),
            "{name}: {reaction}"
        );
        assert_eq!(json["ended_on_ground"], true, "{name} seed {seed}: {json}");
    }
}

/// A fall on a dead-reckoned estimate: five seconds of garbage wrenches with the allocator's
/// fallback switched off, so that it holds its last command open-loop, the vehicle drifts out
/// of the mocap volume and falls (as it did before the fallback). What must not follow is the
/// rotors running on the ground: the estimate cannot see the touchdown (it drifts tens of
/// metres), so the IMU and the rotors' measured force do
/// (`services/commander/src/flight/ground_contact.rs`). Before, seed 7 ran them at
/// 600-1050 rad/s on the floor for the remaining 33 s of the run.
#[test]
fn a_fall_on_dead_reckoning_stops_the_rotors_on_the_ground_within_two_seconds() {
    let config = config_copy("garbage-wrench-5s");
    let allocator = config.join("allocator.toml");
    let text = std::fs::read_to_string(&allocator).unwrap();
    assert!(text.contains("[fallback]\nenabled = true"));
    std::fs::write(
        &allocator,
        text.replace("[fallback]\nenabled = true", "[fallback]\nenabled = false"),
    )
    .unwrap();
    let name = "hover-garbage-wrench-5s";
    hover_with_garbage(&config, name, "allocator:control/wrench_setpoint", 5.0);
    for seed in SEEDS {
        let dir = scratch_dir(&format!("{name}-{seed}"));
        let json = fly_with(&config, name, seed, &dir);
        let truth = Table::read(&dir.join("ground_truth.csv"));
        let (t, crashed) = (truth.column("t_s"), truth.column("crashed"));
        let fell_s = truth.rows.iter().find(|r| r[crashed] != 0.0).map(|r| r[t]);
        let commands = Table::read(&dir.join("actuators.csv"));
        let t_cmd = commands.column("t_s");
        let rotors: Vec<usize> = (1..=6)
            .map(|i| commands.column(&format!("n_cmd_{i}_rad_s")))
            .collect();
        let last_turning_s = commands
            .rows
            .iter()
            .filter(|r| rotors.iter().any(|&c| r[c] > 1.0))
            .map(|r| r[t_cmd])
            .fold(f64::NAN, f64::max);
        eprintln!(
            "{name} seed {seed}: fell at {fell_s:?} s, rotors turned until {last_turning_s} s: {}",
            json["faults"]
        );
        // Without the fallback it falls on every seed: a test of the detector must have a fall.
        let fell_s = fell_s.unwrap_or_else(|| panic!("{name} seed {seed}: no fall: {json}"));
        assert!(
            last_turning_s - fell_s < 2.0,
            "{name} seed {seed}: the rotors turned {:.2} s after the fall",
            last_turning_s - fell_s
        );
        let commander = std::fs::read_to_string(dir.join("commander.log")).unwrap();
        assert!(
            commander.contains("seen on the IMU and the rotors"),
            "{name} seed {seed}: the disarm was not the inertial detector's"
        );
        assert_eq!(
            number(&json, "zero_thrust_cycles_in_air"),
            0.0,
            "{name} seed {seed}: {json}"
        );
    }
}

/// Finite garbage on the estimator's IMU samples for 1 s, on three seeds. About one garbage
/// sample in 64 lies within full scale by chance (mostly near zero: free fall); such samples are
/// not trusted until five in range come in a row, so the stand-in is never a garbage one. The
/// refused stream is flown on the stand-in for 0.1 s (`imu_refused_timeout_s`), then the state
/// is given up and the vehicle descends blind, level, until the samples are back and a pose
/// re-initialises the filter; it lands. Before, 14 of the 1000 samples were integrated and the
/// vehicle crashed (seed 7); with only the trust, the stand-in's 0.5 s left it turning at
/// 1.3 rad/s and seed 2018 crashed. Five seconds still crash two of these seeds: 4.9 s without
/// an IMU is flown without any attitude feedback (ARCHITECTURE.md, "Garbage refused by physics").
#[test]
fn garbage_imu_samples_for_one_second_crash_nothing() {
    let config = config_copy("garbage-imu");
    let name = "hover-garbage-imu-1s";
    hover_with_garbage(&config, name, "estimator:sensors/imu", 1.0);
    for seed in SEEDS {
        let dir = scratch_dir(&format!("{name}-{seed}"));
        let json = fly_with(&config, name, seed, &dir);
        check_safe(name, &json);
        assert_eq!(json["ended_on_ground"], true, "{name} seed {seed}: {json}");
        // The blind descent's drift: 0.11-0.21 m on these seeds.
        let error_m = number(&json, "in_air_max_position_error_m");
        eprintln!("{name} seed {seed}: {error_m} m");
        assert!(error_m < 0.4, "{name} seed {seed}: {error_m} m: {json}");
        let log = std::fs::read_to_string(dir.join("estimator.log")).unwrap();
        assert!(log.contains("exceeds full scale"), "{name}");
        assert!(
            log.contains("the state is no longer propagated"),
            "{name}: the refused stream was given up"
        );
        // A refused stream is logged about once a second, not once a sample.
        let refusals = log.matches("IMU sample refused").count();
        assert!(refusals <= 5, "{name}: {refusals} refusal lines");
        let reaction = json["faults"][0]["reaction"].as_str().unwrap_or("");
        assert!(
            reaction.contains("Land (estimate unusable)"),
            "{name}: {reaction}"
        );
    }
}

/// Issue 8's first row: the closed loop with a motion capture noisier than the estimator's
/// config says (2 mm / 0.5° instead of 1 mm / 0.115°). It crashed (5.4 m error) before the
/// estimator measured the noise itself.
#[test]
fn a_mocap_noisier_than_the_config_says_is_still_flown_on() {
    let config = config_copy("noisy-mocap");
    let path = config.join("simulator.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text
        .replace(
            "mocap_position_noise_std_m = 0.001",
            "mocap_position_noise_std_m = 0.002",
        )
        .replace(
            "mocap_attitude_noise_std_rad = 0.002",
            "mocap_attitude_noise_std_rad = 0.00873",
        );
    assert!(
        text.contains("0.00873"),
        "simulator.toml's mocap keys changed"
    );
    std::fs::write(&path, text).unwrap();
    for seed in SEEDS {
        let dir = scratch_dir(&format!("noisy-mocap-log-{seed}"));
        let json = fly_with(&config, "hover", seed, &dir);
        check_safe(&format!("hover with noisy mocap, seed {seed}"), &json);
        assert_eq!(json["ended_on_ground"], true, "seed {seed}: {json}");
        assert!(
            number(&json, "position_rmse_m") < 0.02,
            "seed {seed}: {json}"
        );
    }
}
