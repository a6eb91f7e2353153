//! Real time on a loaded machine: two busy loops at normal priority keep both cores of CI's
//! machine (and of the vehicle's companion computer under its own load) busy from before the
//! stack starts until it has landed, so the start-up, the flight and the landing all happen
//! under load. What is asserted is the outcome a loaded machine must not change: the flight
//! reached its manoeuvre, came back down and never crashed or cut the thrust in the air.
//! Nothing is timed. The tests of this file run one at a time, each in a binary of its own
//! so that no other test adds to the load.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;

use voliro_system_tests::{
    check_flip_over_and_back, config_copy, config_dir, json_of, number, scratch_dir,
    voliro_with_config,
};

/// One loaded flight at a time: the busy loops are the load, and two flights would double it.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Busy loops, one per core, at normal priority; stopped when dropped.
struct BusyLoops(Vec<Child>);

impl BusyLoops {
    fn start(count: usize) -> Self {
        let loops = (0..count)
            .map(|_| {
                Command::new("sh")
                    .args(["-c", "while :; do :; done"])
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .spawn()
                    .expect("start a busy loop")
            })
            .collect();
        Self(loops)
    }
}

impl Drop for BusyLoops {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// `voliro sim <scenario> --seed 2018 --json` with `extra`, both cores busy all along.
fn fly_loaded(config: &Path, scenario: &str, tag: &str, extra: &[&str]) -> serde_json::Value {
    let dir = scratch_dir(&format!("under-load-{tag}"));
    let log = dir.to_str().expect("utf-8 path");
    let mut args = vec!["sim", scenario, "--seed", "2018", "--log", log, "--json"];
    args.extend_from_slice(extra);
    let _load = BusyLoops::start(2);
    let output = voliro_with_config(config, &args);
    let json = json_of(&output);
    eprintln!(
        "{tag}: max error in the air {:.4} m, RMSE {:.4} m, chain latency {}",
        number(&json, "in_air_max_position_error_m"),
        number(&json, "position_rmse_m"),
        json["chain_latency_us"],
    );
    json
}

/// What every loaded flight must show: no crash, no cycle of zero thrust in the air, and down
/// on the ground at the end.
fn landed_safely(tag: &str, json: &serde_json::Value) {
    assert_eq!(json["crashed"], false, "{tag}: {json}");
    assert_eq!(
        number(json, "zero_thrust_cycles_in_air"),
        0.0,
        "{tag}: {json}"
    );
    assert_eq!(json["ended_on_ground"], true, "{tag}: {json}");
}

/// The real-time hover, started and flown with both cores busy: at the stack's SCHED_FIFO
/// priorities (stack.toml, as on the vehicle), and with every process at normal priority,
/// sharing the cores fairly with the load. A stall at start costs time before the arm; one in
/// the air costs a hold. Either way the hover is reached and held to the simulation's bars.
#[test]
fn the_real_time_hover_starts_and_flies_with_both_cores_busy_at_either_priority() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let normal = config_copy("under-load-normal-priority");
    let stack = std::fs::read_to_string(normal.join("stack.toml")).unwrap();
    // The processes' priorities only: the keeper's is a required key of its own table.
    let mut in_process = false;
    let without: String = stack
        .lines()
        .filter(|line| {
            if line.starts_with('[') {
                in_process = line.trim() == "[[process]]";
            }
            !(in_process && line.trim_start().starts_with("realtime_priority"))
        })
        .map(|line| format!("{line}\n"))
        .collect();
    assert!(without.len() < stack.len(), "stack.toml names no priority");
    std::fs::write(normal.join("stack.toml"), without).unwrap();

    for (config, tag) in [
        (config_dir(), "hover-realtime-priority"),
        (normal, "hover-normal-priority"),
    ] {
        let json = fly_loaded(&config, "hover", tag, &["--realtime"]);
        landed_safely(tag, &json);
        assert_eq!(json["mode"], "realtime", "{tag}: {json}");
        assert!(
            number(&json, "min_altitude_m") > 1.0,
            "{tag}: it never took off: {json}"
        );
        assert!(number(&json, "position_rmse_m") <= 0.02, "{tag}: {json}");
        assert!(
            number(&json, "in_air_max_position_error_m") <= 0.05,
            "{tag}: {json}"
        );
    }
}

/// The flip on emulated hardware (the real drivers over MAVLink and the serial lines), with
/// both cores busy: upside down and back, as `hardware.rs` asks of it on an idle machine.
#[test]
fn the_emulated_flip_goes_upside_down_and_back_with_both_cores_busy() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tag = "flip-emulated";
    let json = fly_loaded(&config_dir(), "flip", tag, &["--hardware", "emulated"]);
    landed_safely(tag, &json);
    assert_eq!(json["hardware"], "emulated", "{json}");
    check_flip_over_and_back(&json, 0.10);
}
