//! Emulated hardware (`voliro sim --hardware emulated`): the real esc-bridge and tilt-driver in
//! the loop, the simulator behind an emulated flight controller and emulated MCBL drives.
//!
//! The mode runs on the wall clock, so what a flight computes depends on the machine. The first
//! tests assert only what load cannot change: the drivers ran in the loop, frames and moves went
//! over MAVLink and the serial lines, the stack's clock was the bridge's, the config differs in
//! the ports only. The others check how well it flies (the simulation's bars, the FC link's
//! failsafe) with the stack at its real-time priority, as on the vehicle, where a loaded machine
//! must not change the outcome. Nothing here is timed.

use std::sync::Mutex;

use voliro_system_tests::{
    check_flip_over_and_back, config_copy, config_dir, json_of, number, scratch_dir, toml_in,
    voliro_with_config,
};

/// Real-time flights share the machine's two cores: one at a time.
static ONE_FLIGHT_AT_A_TIME: Mutex<()> = Mutex::new(());

fn toml_of(file: &str) -> toml::Table {
    toml_in(&config_dir(), file)
}

fn fly_emulated(scenario: &str) -> (serde_json::Value, std::path::PathBuf) {
    fly_emulated_in(&config_dir(), scenario)
}

fn fly_emulated_in(
    config: &std::path::Path,
    scenario: &str,
) -> (serde_json::Value, std::path::PathBuf) {
    let _one = ONE_FLIGHT_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = scratch_dir(&format!("{scenario}-emulated"));
    let log = dir.to_str().expect("utf-8 path");
    let output = voliro_with_config(
        config,
        &[
            "sim",
            scenario,
            "--hardware",
            "emulated",
            "--seed",
            "2018",
            "--log",
            log,
            "--json",
        ],
    );
    (json_of(&output), dir)
}

/// The drivers ran, in the loop, and the simulator published no IMU of its own: facts that no
/// load on the machine changes.
fn check_hardware_in_the_loop(json: &serde_json::Value, dir: &std::path::Path) {
    check_hardware_in_the_loop_of(json, dir, &config_dir());
}

/// As [`check_hardware_in_the_loop`], for a run with the config in `config`.
fn check_hardware_in_the_loop_of(
    json: &serde_json::Value,
    dir: &std::path::Path,
    config: &std::path::Path,
) {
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
    // No flight here kills or swaps anything: the supervisor has nothing to report. A source
    // that goes silent (the FC link off) leaves its consumers waiting, not hung.
    assert_eq!(
        json["supervisor_events"],
        serde_json::json!([]),
        "the supervisor stepped in: {json}"
    );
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
    // The bus IMU is the bridge's: the simulator found its own samples there, stamped through
    // the bridge's TIMESYNC estimate of the FC's drifting crystal, and measured them against
    // the true clock. A TIMESYNC sample's error is at most half its round trip, and round trips
    // above 10 ms are refused (esc-bridge.toml): a residual beyond 10 ms is a broken mapping
    // (wrong units, no drift estimate: 35 ppm over the flight), whatever the machine's load.
    assert!(number(counters, "clock_confirmed") > 0.0, "{counters}");
    assert!(counters["stack_clock_offset_ns"].is_i64(), "{counters}");
    assert!(number(counters, "fc_timesync_answered") > 0.0, "{counters}");
    let residual_us = number(counters, "clock_residual_max_abs_us");
    assert!(residual_us < 10_000.0, "{counters}");
    eprintln!(
        "FC clock ({} ppm): bridge IMU stamps vs the true instants: max |residual| {residual_us:.0} µs, rms {:.0} µs, mean {:+.0} µs; {} within 1 ms, {} beyond",
        number(counters, "fc_clock_drift_ppm"),
        number(counters, "clock_residual_rms_us"),
        number(counters, "clock_residual_mean_us"),
        number(counters, "clock_confirmed"),
        number(counters, "clock_contradicted"),
    );
    // The log is on simulated time again: the scored window starts where the scenario says, on
    // the mission clock, which starts at arming (once the pre-arm checks pass: when depends on
    // the machine's load) and stops while the vehicle holds. So it starts `scored_from_s` after
    // the arm, or later; never earlier.
    let start = number(json, "scored_start_s");
    let scenario = toml_in(
        config,
        &format!("scenarios/{}.toml", json["scenario"].as_str().unwrap()),
    );
    let from = scenario["scored_from_s"].as_float().expect("scored_from_s");
    let armed_at = first_mission_row_s(dir).expect("the vehicle armed");
    assert!(
        start >= armed_at + from - 0.002,
        "scored from {start} s, before the arm at {armed_at} s + {from} s"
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

/// When the mission clock started: the first row of `setpoint.csv` in the Mission phase, s.
fn first_mission_row_s(dir: &std::path::Path) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join("setpoint.csv")).expect("setpoint.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let (t, phase) = (
        header.iter().position(|c| *c == "t_s")?,
        header.iter().position(|c| *c == "phase")?,
    );
    lines.find_map(|l| {
        let cells: Vec<&str> = l.split(',').collect();
        // FlightPhase::Mission.
        (cells[phase] == "1").then(|| cells[t].parse().expect("t_s"))
    })
}

/// The largest `total=` the esc-bridge logged for its dropped frames (its log is what the bridge
/// counted; the run's JSON has the flight controller's side).
fn bridge_dropped_frames(dir: &std::path::Path) -> u64 {
    let log = std::fs::read_to_string(dir.join("esc-bridge.log")).expect("esc-bridge log");
    log.lines()
        .filter(|l| l.contains("dropped malformed or foreign MAVLink frames"))
        .filter_map(|l| {
            let at = l.find(" total=")? + " total=".len();
            l[at..]
                .split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .max()
        .unwrap_or(0)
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
        // An optional process (the gcs-bridge) runs only when asked for with `--with`.
        if process.get("optional").and_then(|o| o.as_bool()) == Some(true) {
            continue;
        }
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

/// How well a real-time flight goes on emulated hardware. The stack runs at its
/// `realtime_priority` (stack.toml, as on the vehicle), so other work on the machine cannot
/// starve it; a stall it does suffer (a page fault, the kernel) costs a hold, not the flight
/// (the commander's stale-estimate hold), and a slow start costs time before the arm, never the
/// flight. So it holds on CI's loaded 2-core machine as on the vehicle's companion computer.
#[test]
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
fn flip_on_emulated_hardware_goes_upside_down_and_back() {
    let (json, dir) = fly_emulated("flip");
    check_hardware_in_the_loop(&json, &dir);
    check_flight_quality(&json);
    check_flip_over_and_back(&json, 0.10);
    assert!(number(&json, "estimate_position_rmse_m") <= 0.01, "{json}");
}

/// Garbage on the MAVLink link for half a second in hover, both directions (`fc-link garbage`
/// from a scenario's `[[fault]]`): the emulated FC acknowledges it once in effect, spoils
/// frames both ways, the bridge counts what it drops, and the vehicle flies on. What load
/// cannot change is asserted: the counts are of frames the fault spoiled, not of timing.
/// `crashed` is asserted too: the burst spoils at most half the frames, and the stack must
/// survive that on any machine the hover itself flies on.
#[test]
fn a_garbage_burst_on_the_fc_link_is_counted_dropped_and_survived() {
    let config = config_copy("fc-garbage");
    let hover = std::fs::read_to_string(config.join("scenarios/hover.toml")).expect("hover");
    std::fs::write(
        config.join("scenarios/hover-fc-garbage.toml"),
        format!(
            "{hover}\n[[fault]]\nat_s = 10.0\nfor_s = 0.5\ntarget = \"fc-link\"\nkind = \"garbage\"\n\
             params = {{ noise_bytes = 32.0, corrupt_probability = 0.5 }}\n"
        ),
    )
    .expect("writing the scenario");
    let (json, dir) = fly_emulated_in(&config, "hover-fc-garbage");
    check_hardware_in_the_loop_of(&json, &dir, &config);
    let faults = json["faults"].as_array().expect("faults");
    assert_eq!(faults.len(), 1, "{json}");
    let fault = &faults[0];
    assert_eq!(fault["target"], "fc-link", "{fault}");
    assert_eq!(
        fault["acknowledged"], true,
        "the emulated FC did not acknowledge: {fault}"
    );
    let start = number(fault, "start_s");
    assert!((10.0..10.01).contains(&start), "{fault}");
    assert!((number(fault, "end_s") - 10.5).abs() < 0.01, "{fault}");
    let counters = &json["hardware_counters"];
    // Both directions were spoiled while it lasted: 0.5 s of 1 kHz IMU frames, 400 Hz
    // outputs; a frame is changed with probability 0.5.
    assert!(
        number(counters, "fc_noisy_to_bridge") >= 100.0,
        "{counters}"
    );
    assert!(
        number(counters, "fc_corrupted_to_bridge") >= 50.0,
        "{counters}"
    );
    assert!(
        number(counters, "fc_spoiled_from_bridge") >= 50.0,
        "{counters}"
    );
    // About half the spoiled datagrams lost their frame (the rest only carried noise).
    assert!(
        number(counters, "fc_undecodable_datagrams") >= 25.0,
        "{counters}"
    );
    assert!(number(counters, "fc_esc_status_sent") > 0.0, "{counters}");
    // Every spoiled frame the bridge received is a dropped frame or noise it counted.
    let dropped = bridge_dropped_frames(&dir);
    assert!(
        dropped >= 50,
        "the bridge counted {dropped} dropped frames for {} spoiled ones",
        number(counters, "fc_corrupted_to_bridge")
    );
    assert_eq!(json["crashed"], false, "{json}");
    let bridge_log = std::fs::read_to_string(dir.join("esc-bridge.log")).expect("bridge log");
    assert!(!bridge_log.contains("panicked"), "{bridge_log}");
    eprintln!("faults: {}", json["faults"]);
    eprintln!(
        "fc-link garbage: bridge dropped {dropped} frames; FC: {} noisy, {} corrupted to the bridge, {} spoiled from it, {} of them lost; IMU sent {}, matched on the bus {}; max position error {} m, attitude {} deg; rmse {} m",
        number(counters, "fc_noisy_to_bridge"),
        number(counters, "fc_corrupted_to_bridge"),
        number(counters, "fc_spoiled_from_bridge"),
        number(counters, "fc_undecodable_datagrams"),
        number(counters, "fc_imu_sent"),
        number(counters, "clock_confirmed"),
        number(&json, "position_max_error_m"),
        number(&json, "attitude_max_error_deg"),
        number(&json, "position_rmse_m"),
    );
}

/// The wall-clock second of the day at which the first line of `log` containing `what` was
/// written (tracing's RFC 3339 prefix), for reporting detection times; never asserted.
fn logged_at_s(log: &str, what: &str) -> Option<f64> {
    let line = log.lines().find(|l| l.contains(what))?;
    let time = line.get(11..26)?;
    let mut parts = time.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next()?.trim_end_matches('Z').parse().ok()?;
    Some(h * 3600.0 + m * 60.0 + s)
}

/// Real time: the FC silent and deaf for 0.5 s in hover. The bridge finds the silent
/// link, holds the last command, releases it (no setpoints) once the hold is over, and follows
/// again when the link and with it the IMU come back; the FC holds its last outputs meanwhile
/// (its offboard-loss timeout, 1 s, is longer than the fault). Nothing may cut the thrust. How
/// far the vehicle drifts in 0.5 s of open loop depends on the machine: the bound has margin.
#[test]
fn fc_link_off_for_half_a_second_is_held_released_and_survived() {
    let config = config_copy("fc-off");
    let hover = std::fs::read_to_string(config.join("scenarios/hover.toml")).expect("hover");
    std::fs::write(
        config.join("scenarios/hover-fc-off.toml"),
        format!(
            "{hover}\n[[fault]]\nat_s = 10.0\nfor_s = 0.5\ntarget = \"fc-link\"\nkind = \"off\"\n"
        ),
    )
    .expect("writing the scenario");
    let (json, dir) = fly_emulated_in(&config, "hover-fc-off");
    check_hardware_in_the_loop_of(&json, &dir, &config);
    let fault = &json["faults"][0];
    assert_eq!(fault["acknowledged"], true, "{fault}");
    let counters = &json["hardware_counters"];
    // 0.5 s of 1 kHz IMU frames kept back, and the bridge's 400 Hz frames unheard until the
    // bridge released (0.25 s after the last command).
    assert!(
        number(counters, "fc_suppressed_to_bridge") >= 400.0,
        "{counters}"
    );
    assert!(
        number(counters, "fc_unheard_from_bridge") >= 50.0,
        "{counters}"
    );
    assert_eq!(
        number(counters, "steps_without_outputs"),
        0.0,
        "the motors stopped: {counters}"
    );
    let bridge = std::fs::read_to_string(dir.join("esc-bridge.log")).expect("bridge log");
    let sim = std::fs::read_to_string(dir.join("simulator.log")).expect("simulator log");
    let start = logged_at_s(&sim, "vehicle fault starts").expect("the fault started");
    let after = |what: &str| {
        bridge
            .lines()
            .filter(|l| l.contains(what))
            .filter_map(|l| logged_at_s(l, what))
            .find(|&t| t >= start)
            .map(|t| t - start)
    };
    let lost = after("link LOST").expect("the bridge found the lost link");
    let holding = after("holding the last one unchanged").expect("the bridge held");
    let released = after("no more setpoints go").expect("the bridge released");
    let back = after("fresh commands again").expect("the bridge followed again");
    assert!(lost <= holding && holding <= released && released <= back);
    assert_eq!(json["crashed"], false, "{json}");
    eprintln!(
        "fc-link off 0.5 s: link lost after {lost:.3} s, holding after {holding:.3} s, released after {released:.3} s, following again after {back:.3} s; max position error {} m, attitude {} deg; counters {counters}",
        number(&json, "position_max_error_m"),
        number(&json, "attitude_max_error_deg"),
    );
}
