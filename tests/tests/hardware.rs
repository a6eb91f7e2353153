//! Emulated hardware (`voliro sim --hardware emulated`): the real esc-bridge and tilt-driver in
//! the loop, the simulator behind an emulated flight controller and emulated MCBL drives.
//!
//! The mode runs on the wall clock, so what a flight computes depends on the machine. The test in
//! the suite asserts only what load cannot change: the drivers ran in the loop, frames and moves
//! went over MAVLink and the serial lines, the stack's clock was the bridge's, the config differs
//! in the ports only. How well it flies (the simulation issue's bars, drive faults) is checked
//! by the opt-in tests. Nothing here is timed.

use std::sync::Mutex;

use voliro_system_tests::{config_dir, json_of, number, scratch_dir, toml_in, voliro};

/// Real-time flights share the machine's two cores: one at a time.
static ONE_FLIGHT_AT_A_TIME: Mutex<()> = Mutex::new(());

fn toml_of(file: &str) -> toml::Table {
    toml_in(&config_dir(), file)
}

fn fly_emulated(scenario: &str) -> (serde_json::Value, std::path::PathBuf) {
    let _one = ONE_FLIGHT_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir(&format!("{scenario}-emulated"));
    let log = dir.to_str().expect("utf-8 path");
    let output = voliro(&[
        "sim",
        scenario,
        "--hardware",
        "emulated",
        "--seed",
        "2018",
        "--log",
        log,
        "--json",
    ]);
    (json_of(&output), dir)
}

/// The drivers ran, in the loop, and the simulator published no IMU of its own: facts that no
/// load on the machine changes.
fn check_hardware_in_the_loop(json: &serde_json::Value, dir: &std::path::Path) {
    assert_eq!(json["mode"], "realtime", "{json}");
    assert_eq!(json["hardware"], "emulated", "{json}");
    let names: Vec<&str> = json["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    for driver in [
        "tilt-driver",
        "esc-bridge",
        "simulator",
        "allocator",
        "estimator",
    ] {
        assert!(names.contains(&driver), "{driver} did not run: {names:?}");
    }
    let counters = &json["hardware_counters"];
    // The ESC outputs came over MAVLink from the bridge, the tilts from M commands on the
    // drives' serial lines.
    assert!(number(counters, "fc_actuator_frames") > 0.0, "{counters}");
    assert!(number(counters, "drive_moves") > 0.0, "{counters}");
    assert_eq!(
        number(counters, "refused_throttle_frames"),
        0.0,
        "{counters}"
    );
    assert_eq!(number(counters, "refused_tilt_targets"), 0.0, "{counters}");
    // The bus IMU is the bridge's: the simulator found its own samples there, on one clock.
    assert!(number(counters, "clock_confirmed") > 0.0, "{counters}");
    assert_eq!(number(counters, "clock_contradicted"), 0.0, "{counters}");
    assert!(counters["stack_clock_offset_ns"].is_i64(), "{counters}");
    // The log is on simulated time again: the scored window starts where the scenario says.
    let start = number(json, "scored_start_s");
    let scenario = toml_of(&format!(
        "scenarios/{}.toml",
        json["scenario"].as_str().unwrap()
    ));
    let from = scenario["scored_from_s"].as_float().expect("scored_from_s");
    assert!(
        (from..from + 0.1).contains(&start),
        "scored from {start} s, not {from} s"
    );
    // The run's config differs from the vehicle's in the ports only.
    let run_tilt: toml::Table = toml::from_str(
        &std::fs::read_to_string(dir.join("emulated/config/tilt-driver.toml")).expect("run config"),
    )
    .expect("parses");
    let vehicle_tilt = toml_of("tilt-driver.toml");
    for key in [
        "baud_rate",
        "gear_ratio",
        "max_tilt_rate_rad_s",
        "reply_margin_s",
    ] {
        assert_eq!(run_tilt[key], vehicle_tilt[key], "{key}");
    }
    let bridge: toml::Table = toml::from_str(
        &std::fs::read_to_string(dir.join("emulated/config/esc-bridge.toml")).expect("run config"),
    )
    .expect("parses");
    assert!(bridge["address"]
        .as_str()
        .is_some_and(|a| a.starts_with("udpout:127.0.0.1:")));
    assert!(dir.join("tilt-driver.log").is_file() && dir.join("esc-bridge.log").is_file());
    // What the tilt-driver published: every message counted, and on a quiet machine a drive
    // is hardly ever faulted in flight.
    let drives = &json["tilt_drives"];
    assert!(number(drives, "messages") > 1000.0, "{drives}");
    assert!(number(drives, "budget_command_rate_hz") > 0.0, "{drives}");
    assert!(
        number(drives, "achieved_command_rate_hz_p50") > 0.0,
        "{drives}"
    );
    assert_eq!(number(drives, "refused_commands"), 0.0, "{drives}");
}

/// How well an emulated flight went: for the opt-in tests, on a quiet machine.
fn check_flight_quality(json: &serde_json::Value) {
    assert_eq!(json["crashed"], false, "{json}");
    let drives = &json["tilt_drives"];
    assert!(
        number(drives, "messages_with_fault") <= 0.01 * number(drives, "messages"),
        "drives faulted in flight: {drives}"
    );
}

#[test]
fn emulated_hardware_runs_the_real_drivers_in_the_loop() {
    let (json, dir) = fly_emulated("hover");
    check_hardware_in_the_loop(&json, &dir);
    // The devices outlive the drivers: `voliro` stops the simulator last, so no port vanished.
    let tilt_log = std::fs::read_to_string(dir.join("tilt-driver.log")).expect("tilt-driver log");
    assert!(!tilt_log.contains("PortLost"), "{tilt_log}");
    // Real time: each process was given its stack.toml priority, and said whether it got it.
    let stack = toml_of("stack.toml");
    for process in stack["process"].as_array().expect("[[process]]") {
        let name = process["name"].as_str().expect("name");
        let Some(priority) = process.get("realtime_priority") else {
            continue;
        };
        let log = std::fs::read_to_string(dir.join(format!("{name}.log"))).expect("process log");
        let granted = log.contains("SCHED_FIFO") && log.contains(&format!("priority={priority}"));
        assert!(
            granted || log.contains("no real-time scheduling"),
            "{name}: neither granted nor refused priority {priority}"
        );
    }
}

#[test]
fn the_allocator_never_commands_a_tilt_a_drive_refuses() {
    let limit = toml_of("allocator.toml")["command_travel_limit_rad"]
        .as_float()
        .expect("command_travel_limit_rad");
    let travel = toml_of("vehicle.toml")["tilt_travel_rad"]
        .as_float()
        .expect("tilt_travel_rad");
    assert!(limit <= travel && limit >= std::f64::consts::PI);
    let mut files = 0;
    for entry in std::fs::read_dir(config_dir()).expect("config dir") {
        let name = entry
            .expect("entry")
            .file_name()
            .into_string()
            .expect("utf-8");
        if !(name.starts_with("tilt-driver") && name.ends_with(".toml")) {
            continue;
        }
        files += 1;
        for drive in toml_of(&name)["drive"].as_array().expect("[[drive]]") {
            let min = drive["min_rad"].as_float().expect("min_rad");
            let max = drive["max_rad"].as_float().expect("max_rad");
            assert!(
                min <= -limit && max >= limit,
                "{name}: drive {} accepts [{min}, {max}] rad, the allocator commands ±{limit}",
                drive["name"]
            );
        }
    }
    assert!(files >= 2, "found only {files} tilt-driver configs");
}

/// Opt-in (`tools/test -- --ignored on_emulated_hardware`): how well a real-time flight goes
/// depends on the machine. With the stack at its `realtime_priority` (stack.toml) it met the bars
/// in every run on the 2-core development machine, idle, with both cores saturated by busy loops,
/// and with a second emulated stack beside it; at normal priority with both cores saturated it
/// crashed. Such a test does not belong in the deterministic suite.
#[test]
#[ignore = "real time: run it on a quiet machine"]
fn hover_on_emulated_hardware_meets_the_simulation_bars() {
    let (json, dir) = fly_emulated("hover");
    check_hardware_in_the_loop(&json, &dir);
    check_flight_quality(&json);
    assert!(number(&json, "position_rmse_m") <= 0.02, "{json}");
    assert!(number(&json, "attitude_rmse_deg") <= 1.0, "{json}");
    assert!(number(&json, "estimate_position_rmse_m") <= 0.01, "{json}");
    assert!(
        number(&json, "min_altitude_m") > 1.0,
        "it never took off: {json}"
    );
}

/// Opt-in, like the hover above: a real-time closed loop whose margin shrinks with the
/// machine's load.
#[test]
#[ignore = "real time: run it on a quiet machine"]
fn flip_on_emulated_hardware_goes_upside_down_and_back() {
    let (json, dir) = fly_emulated("flip");
    check_hardware_in_the_loop(&json, &dir);
    check_flight_quality(&json);
    assert!(number(&json, "position_max_error_m") <= 0.10, "{json}");
    assert!(number(&json, "estimate_position_rmse_m") <= 0.01, "{json}");
    assert!(
        (number(&json, "max_pitch_deg") - 180.0).abs() <= 1.0,
        "the flip did not reach 180°: {json}"
    );
    assert!(
        number(&json, "final_pitch_deg").abs() <= 1.0,
        "it did not come back: {json}"
    );
}
