//! The ground link against ground tools we did not write, as their users run them: MAVSDK-Python
//! (PyPI `mavsdk` 4.1.0, its native binding, with its defaults: system 245, component 190)
//! drives a real-time stack that boots disarmed and waits for its operator
//! (`voliro sim gcs-offboard --realtime --with gcs-bridge --operator-arms`). The flight is judged
//! on the simulator's ground truth, never on the client's own telemetry, and never on how fast
//! anything answered.

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;

use voliro_system_tests::ground_link::*;
use voliro_system_tests::Table;

/// One real-time stack at a time, as in gcs.rs: two at once on a loaded 2-core machine would
/// test the machine, not the link.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The client's result: its last stdout line, JSON, without an error.
fn client_result(script: &str, run: &Run, extra: &[&str]) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../services/gcs-bridge/tests")
        .join(script);
    let out = Command::new("python3")
        .arg(&script)
        .args(["--listen", &run.station_port.to_string()])
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("python3 {}: {e}", script.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stdout.lines().last().unwrap_or_else(|| {
        panic!(
            "{} printed nothing ({}): {stderr}",
            script.display(),
            out.status
        )
    });
    let json: serde_json::Value =
        serde_json::from_str(last).unwrap_or_else(|e| panic!("not JSON ({e}): {last}\n{stderr}"));
    assert!(json.get("error").is_none(), "{json}\n{stderr}");
    json
}

/// The rows of setpoint.csv in `phase`, as (t_s) ranges: the first and last cycle of each
/// stretch.
fn phase_stretches(log: &Path, phase: u32) -> Vec<(f64, f64)> {
    let t = Table::read(&log.join("setpoint.csv"));
    let (ct, cp) = (t.column("t_s"), t.column("phase"));
    let mut stretches: Vec<(f64, f64)> = Vec::new();
    let mut inside = false;
    for r in &t.rows {
        let here = r[cp] == f64::from(phase);
        match (inside, here) {
            (false, true) => stretches.push((r[ct], r[ct])),
            (true, true) => stretches.last_mut().unwrap().1 = r[ct],
            _ => {}
        }
        inside = here;
    }
    stretches
}

const OFFBOARD: u32 = 4;

/// The flight ended as every flight must: no crash, down on the ground, and never a cycle of
/// zero thrust in the air.
fn landed_safely(sim: &serde_json::Value) {
    assert_eq!(sim["crashed"], false, "{sim}");
    assert_eq!(sim["ended_on_ground"], true, "{sim}");
    assert_eq!(sim["zero_thrust_cycles_in_air"], 0, "{sim}");
}

/// MAVSDK with its defaults: it connects, waits until `health()` says armable and home is
/// known, arms, takes off (to the bridge's 1 m: MAVSDK's `takeoff()` names no height), sets a
/// position gain in the hover, flies 0.5 m north offboard with `set_position_ned`, holds and
/// lands; `landed_state()` ends on the ground, and `flight_mode()` names each mode on the way.
/// The truth: 1 m up, then 0.5 m north within 5 cm, no crash, the vehicle down and disarmed at
/// the end.
#[test]
fn mavsdk_with_its_defaults_arms_takes_off_flies_offboard_holds_and_lands() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("mavsdk", |_, _| {});
    let stack = start_stack(&run, &["--operator-arms"]);
    let client = client_result(
        "mavsdk_client.py",
        &run,
        &["--finish", "land", "--set-param", "PC_KP_X", "6.5"],
    );
    let sim = stack_result(stack);
    check_the_offboard_flight(&run, &client, &sim, "LAND");

    // The parameter, set in the hover with MAVSDK's get/set_param_float: read as shipped, in
    // effect after the set (position-control swapped onto the new config), and a value outside
    // its range refused with the value kept.
    let param = &client["param"];
    println!("parameter: {param}");
    assert_eq!(param["before"], 6.0, "{param}");
    assert_eq!(param["after"], 6.5, "{param}");
    assert_eq!(
        param["out_of_range_refused"], "VALUE_OUT_OF_RANGE",
        "{param}"
    );
    assert_eq!(param["after_refusal"], 6.5, "{param}");
    let log = |name: &str| std::fs::read_to_string(run.log.join(name)).unwrap_or_default();
    assert!(
        log("gcs-bridge.log").contains("parameter in effect"),
        "the swap was not seen"
    );
    // The first instance handed over, and a second one (its own log) took over.
    assert!(
        log("position-control.log").contains("the replacement has taken over"),
        "position-control was not swapped"
    );
    let replacements = std::fs::read_dir(&run.log)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("position-control-") && n.ends_with(".log"))
        .count();
    assert_eq!(
        replacements, 1,
        "position-control was swapped {replacements} times"
    );
    // The stack's own config is untouched: nothing was saved.
    let shipped = std::fs::read_to_string(run.config.join("position-control.toml")).unwrap();
    assert!(shipped.contains("kp_per_s2 = [6.0, 6.0, 8.0]"), "{shipped}");
}

/// The same with MAVSDK's `return_to_launch()` after the hold: back at its height to above
/// where it armed, and down there, within 5 cm of where it took off.
#[test]
fn mavsdk_return_to_launch_lands_where_the_vehicle_armed() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("mavsdk-rtl", |_, _| {});
    let stack = start_stack(&run, &["--operator-arms"]);
    let client = client_result("mavsdk_client.py", &run, &["--finish", "rtl"]);
    let sim = stack_result(stack);
    check_the_offboard_flight(&run, &client, &sim, "RETURN_TO_LAUNCH");
    let truth = truth(&run.log);
    let (_, armed_at, _) = truth[0];
    let (_, down_at, _) = truth[truth.len() - 1];
    let off_home = distance(
        &[down_at[0], down_at[1], 0.0],
        &[armed_at[0], armed_at[1], 0.0],
    );
    println!(
        "return to launch: down at {down_at:?}, {off_home:.4} m from where it armed {armed_at:?}"
    );
    assert!(off_home < 0.05, "down {off_home} m from home");
}

/// What both flights show: the modes MAVSDK named (`finish` the one after the hold), the
/// landed states, and on the truth the take-off's height and the offboard flight's end.
fn check_the_offboard_flight(
    run: &Run,
    client: &serde_json::Value,
    sim: &serde_json::Value,
    finish: &str,
) {
    println!("MAVSDK steps: {}", client["steps"]);
    landed_safely(sim);

    // What MAVSDK decoded on the way: each mode named (none UNKNOWN), in the order flown.
    let modes: Vec<&str> = client["flight_modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    assert!(!modes.contains(&"UNKNOWN"), "{modes:?}");
    let wanted = ["TAKEOFF", "HOLD", "OFFBOARD", "HOLD", finish, "READY"];
    let mut rest = modes.iter();
    for mode in wanted {
        assert!(
            rest.any(|m| *m == mode),
            "{mode} not seen in order in {modes:?}"
        );
    }
    let landed = client["landed_states"].as_array().unwrap();
    assert!(landed.iter().any(|s| s == "IN_AIR"), "{landed:?}");
    assert_eq!(landed.last().unwrap(), "ON_GROUND", "{landed:?}");
    let armable = &client["steps"][1];
    assert_eq!(armable["step"], "armable", "{}", client["steps"]);
    assert_eq!(armable["home_position_ok"], true, "{armable}");
    assert_eq!(armable["local_position_ok"], true, "{armable}");

    // The truth. One offboard stretch, at the end of which the vehicle is at the target.
    let truth = truth(&run.log);
    let offboard = phase_stretches(&run.log, OFFBOARD);
    let [(from_s, until_s)] = offboard.as_slice() else {
        panic!("offboard stretches: {offboard:?}")
    };
    let target = {
        let t = client["target_ned_m"].as_array().unwrap();
        let v: Vec<f64> = t.iter().map(|x| x.as_f64().unwrap()).collect();
        [v[0], v[1], v[2]]
    };
    let (_, start, _) = truth_at(&truth, from_s * 1000.0);
    let (_, end, _) = truth_at(&truth, until_s * 1000.0);
    let (_, ground, _) = truth[0];
    let off_target = distance(end, &target);
    println!(
        "offboard {from_s:.2}-{until_s:.2} s: from {start:?} to {end:?}, {off_target:.4} m from the target {target:?}; climbed {:.3} m",
        ground[2] - start[2]
    );
    assert!(off_target < 0.05, "{off_target} m from {target:?}");
    assert!(
        (end[0] - start[0] - 0.5).abs() < 0.05,
        "{start:?} → {end:?}"
    );
    // The take-off climbed the bridge's 1 m above where the vehicle armed.
    assert!(
        ((ground[2] - start[2]) - 1.0).abs() < 0.05,
        "{ground:?} → {start:?}"
    );
}

/// MAVProxy, headless with its defaults (255/230), typed into as at its console: `arm throttle`
/// (repeated while the pre-arm checks refuse), `takeoff 1`, `mode LOITER` (which MAVProxy
/// itself cannot send to a PX4 vehicle: see mavproxy_client.py), the mode by its PX4 numbers
/// (`long DO_SET_MODE 1 4 3`), `land`. Each command ACCEPTED, no false "fence breach"; the
/// truth: 1 m up, and down where it took off, no crash.
#[test]
fn mavproxy_at_its_console_arms_takes_off_holds_and_lands() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("mavproxy", |_, _| {});
    let stack = start_stack(&run, &["--operator-arms"]);
    // MAVProxy's own logs (mav.tlog, mav.parm) go with the run's.
    let logs = run.log.display().to_string();
    let client = client_result("mavproxy_client.py", &run, &["--logs", &logs]);
    let sim = stack_result(stack);
    println!("MAVProxy steps: {}", client["steps"]);
    landed_safely(&sim);
    for step in client["steps"].as_array().unwrap() {
        if let Some(ack) = step["ack"].as_str() {
            assert!(ack.contains("ACCEPTED"), "{step}");
        }
    }
    println!("MAVProxy's `mode LOITER`: {}", client["mode_by_name"]);
    assert_eq!(client["fence_breach_announced"], false, "{client}");
    let truth = truth(&run.log);
    let (_, ground, _) = truth[0];
    let top = truth
        .iter()
        .map(|r| ground[2] - r.1[2])
        .fold(f64::MIN, f64::max);
    let (_, down_at, _) = truth[truth.len() - 1];
    let drift = distance(&[down_at[0], down_at[1], 0.0], &[ground[0], ground[1], 0.0]);
    println!("MAVProxy flight: {top:.3} m up at most, down {drift:.4} m from where it armed");
    assert!((top - 1.0).abs() < 0.05, "climbed {top} m");
    assert!(drift < 0.05, "down {drift} m from where it took off");
}

/// QGroundControl's connection sequence, with its timeouts and retries (pymavlink plays it:
/// `qgc_sequence.py`): AUTOPILOT_VERSION, the full parameter list, the home position, and the
/// mission, fence and rally lists, each complete; then its operator arms, takes off and lands.
#[test]
fn qgroundcontrols_connection_sequence_completes_then_its_operator_flies() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("qgc", |_, _| {});
    let stack = start_stack(&run, &["--operator-arms"]);
    let client = client_result("qgc_sequence.py", &run, &[]);
    let sim = stack_result(stack);
    println!("QGroundControl's sequence: {}", client["steps"]);
    landed_safely(&sim);
    // Every parameter, with its shipped value; the plan lists empty.
    let parameters = client["parameters"].as_object().unwrap();
    let count = client["steps"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["step"] == "parameters")
        .map(|s| s["count"].as_u64().unwrap())
        .unwrap();
    assert_eq!(parameters.len() as u64, count, "{parameters:?}");
    assert_eq!(parameters["PC_KP_Z"], 8.0, "{parameters:?}");
    assert_eq!(parameters["AC_KRATE_X"], 25.0, "{parameters:?}");
    for list in ["mission_count", "fence_count", "rally_count"] {
        assert_eq!(client[list], 0, "{client}");
    }
    // Home is where the vehicle rests before it arms (the CoG 0.15 m above the ground).
    let home = client["home_ned_m"].as_array().unwrap();
    assert!((home[2].as_f64().unwrap() + 0.15).abs() < 0.02, "{home:?}");
}
