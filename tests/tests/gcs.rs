//! The ground link against a simulated flight: pymavlink (services/gcs-bridge/tests/
//! ground_station.py) plays the ground station and the mocap relay of a real-time stack
//! (`voliro sim gcs-offboard --realtime --with gcs-bridge`). The checks are behavioural, on the
//! flight's ground truth: where the vehicle flew, never how fast anything answered.

use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;

use voliro_system_tests::ground_link::*;

/// One real-time stack at a time: three at once on a loaded 2-core machine would test the
/// machine, not the link.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn station(run: &Run, mode: &str, key: Option<&str>, stdin: bool) -> Child {
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../services/gcs-bridge/tests/ground_station.py");
    let mut command = Command::new("python3");
    command
        .arg(script)
        .args(["--listen", &run.station_port.to_string()])
        .args(["--bridge", &run.bridge_port.to_string()])
        .args(["--mode", mode]);
    if let Some(key) = key {
        command.args(["--key", key]);
    }
    command
        .stdin(if stdin { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python3 ground_station.py (pymavlink: tools/test installs it)")
}

fn station_result(child: Child) -> serde_json::Value {
    let out = child.wait_with_output().expect("ground station");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let last = stdout.lines().last().unwrap_or_else(|| {
        panic!(
            "the ground station printed nothing ({}): {stderr}",
            out.status
        )
    });
    let json: serde_json::Value =
        serde_json::from_str(last).unwrap_or_else(|e| panic!("not JSON ({e}): {last}\n{stderr}"));
    assert!(
        json.get("error").is_none(),
        "ground station: {json}\n{stderr}"
    );
    assert_eq!(
        json["bad_data"], 0,
        "pymavlink could not decode frames: {json}"
    );
    json
}

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("not a number: {x}")))
        .collect()
}

fn named(json: &serde_json::Value, name: &str) -> f64 {
    json["named"][name]
        .as_f64()
        .unwrap_or_else(|| panic!("no NAMED_VALUE_INT {name:?} in {}", json["named"]))
}

const MAV_RESULT_ACCEPTED: u64 = 0;
const MAV_RESULT_DENIED: u64 = 2;
const MAV_RESULT_UNSUPPORTED: u64 = 3;
const MAV_AUTOPILOT_PX4: u64 = 12;
const MAV_LANDED_STATE_IN_AIR: u64 = 2;

/// Telemetry at its rates and agreeing with the truth; a pose 1 m away at 30° roll flown
/// there; the stream's end a hold; a setpoint outside the fence, a NaN setpoint and a garbage
/// datagram each refused and counted; a disarm in the air denied; while it lands, a flood of
/// 30000 datagrams dropped beyond the bridge's budget and counted, and a command after it
/// answered (a fault of a part the vehicle lacks: unsupported); the landing unaffected.
#[test]
fn a_ground_station_sees_the_flight_and_flies_it_offboard() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("offboard", |_, _| {});
    let stack = start_stack(&run, &[]);
    let gs = station_result(station(&run, "offboard", None, false));
    let sim = stack_result(stack);
    assert_eq!(sim["crashed"], false, "{sim}");

    // Rates: the configured ones, within what a loaded machine's scheduling takes away.
    let rates = &gs["rates_hz"];
    for (message, hz) in [
        ("HEARTBEAT", 1.0),
        ("SYS_STATUS", 2.0),
        ("ATTITUDE_QUATERNION", 50.0),
        ("LOCAL_POSITION_NED", 50.0),
        ("ODOMETRY", 30.0),
        ("ACTUATOR_OUTPUT_STATUS", 10.0),
    ] {
        let seen = rates[message].as_f64().unwrap_or(0.0);
        assert!(
            (seen - hz).abs() <= 0.25 * hz + 0.34,
            "{message}: {seen} Hz, configured {hz} Hz: {rates}"
        );
    }

    // Values: the estimate against the truth at the same stack time, within the estimator's
    // error in hover (millimetres; 2 cm and 1° leave room for float32 and the nearest row).
    let truth = truth(&run.log);
    let telemetry = gs["telemetry"].as_array().unwrap();
    assert!(telemetry.len() > 50, "{telemetry:?}");
    for sample in telemetry {
        let s = numbers(sample);
        let (_, p, _) = truth_at(&truth, s[0]);
        let e = distance(&[s[1], s[2], s[3]], p);
        assert!(
            e < 0.02,
            "LOCAL_POSITION_NED {s:?} is {e} m from the truth {p:?}"
        );
    }
    for sample in gs["attitude"].as_array().unwrap() {
        let s = numbers(sample);
        let (_, _, q) = truth_at(&truth, s[0]);
        let e = angle(&[s[1], s[2], s[3], s[4]], q);
        assert!(
            e < 1f64.to_radians(),
            "ATTITUDE_QUATERNION {s:?} is {e} rad from {q:?}"
        );
    }

    // PX4's modes: the heartbeat says PX4 (the phases decode as its modes, ground_station.py),
    // a hold by DO_SET_MODE is taken, MANUAL is refused with its reason.
    assert_eq!(gs["autopilot"], MAV_AUTOPILOT_PX4, "{gs}");
    assert_eq!(gs["landed_state_hovering"], MAV_LANDED_STATE_IN_AIR, "{gs}");
    // AUTOPILOT_VERSION on request, with the true capabilities: MAVLink 2, COMMAND_INT, the
    // two offboard setpoints and parameters (bits 13, 3, 7, 6, 4), no mission protocol.
    assert_eq!(gs["autopilot_version_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    assert_eq!(
        gs["capabilities"].as_u64(),
        Some((1 << 13) | (1 << 3) | (1 << 7) | (1 << 6) | (1 << 4)),
        "{gs}"
    );
    let timesync = gs["timesync_answers"].as_array().unwrap();
    assert!(
        timesync.len() == 1 && timesync[0][1] == 123456789,
        "TIMESYNC: {gs}"
    );
    assert_eq!(gs["ping_answers"], serde_json::json!([77]), "PING: {gs}");
    assert_eq!(gs["hold_mode_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    // Its resend (confirmation 1) got the same answer, and the commander got the hold once.
    assert_eq!(gs["hold_resent_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    let bridge_log = std::fs::read_to_string(run.log.join("gcs-bridge.log")).unwrap();
    assert!(
        bridge_log.contains("resent after its answer"),
        "the resend was not recognised"
    );
    let holds_forwarded = bridge_log
        .lines()
        .filter(|l| l.contains("command forwarded to the commander") && l.contains("kind=Hold"))
        .count();
    assert_eq!(
        holds_forwarded, 1,
        "the hold went to the commander {holds_forwarded} times"
    );
    assert_eq!(gs["manual_mode_ack"], MAV_RESULT_UNSUPPORTED, "{gs}");
    assert!(
        gs["texts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t.as_str().unwrap() == "MANUAL is not a mode of this vehicle"),
        "{}",
        gs["texts"]
    );
    // Offboard (DO_SET_MODE by COMMAND_INT): accepted, flown, and there at the stream's end.
    assert_eq!(gs["offboard_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    assert_eq!(gs["phase_while_streaming"], "Offboard", "{gs}");
    let target = numbers(&gs["target"]);
    let target = [target[0], target[1], target[2]];
    let q = numbers(&gs["target_q"]);
    let q = [q[0], q[1], q[2], q[3]];
    let until_ms = gs["streamed_until_ms"].as_f64().unwrap();
    let (t, p, attitude) = truth_at(&truth, until_ms);
    let position_error = distance(p, &target);
    let attitude_error = angle(attitude, &q).to_degrees();
    println!(
        "offboard: at {t} ms the truth is {position_error:.4} m and {attitude_error:.3} deg from the setpoint"
    );
    assert!(
        position_error < 0.05,
        "{position_error} m from {target:?} at {t} ms"
    );
    assert!(attitude_error < 2.0, "{attitude_error} deg from {q:?}");
    // It got there by flying: a metre north of where it hovered when offboard began.
    let from_ms = gs["offboard_from_ms"].as_f64().unwrap();
    let (_, before, _) = truth_at(&truth, from_ms);
    assert!((p[0] - before[0] - 1.0).abs() < 0.05, "{before:?} → {p:?}");

    // Refusals, counted: the fence by the commander, the NaN and the garbage by the bridge.
    assert_eq!(named(&gs, "sp_fence"), 1.0, "{}", gs["named"]);
    assert!(named(&gs, "malformed") >= 1.0, "{}", gs["named"]);
    assert!(named(&gs, "garbage") >= 1.0, "{}", gs["named"]);
    // The flood: the excess dropped and counted, reported in SYS_STATUS and a STATUSTEXT, and
    // the oversized datagram dropped unread; the command after it (unsupported) still answered.
    // Dropped from the bridge's queue (`flood`) or, beyond the receive thread's budget, from the
    // socket's buffer by the kernel (`sock_drops`): either way counted.
    let sent = gs["flood_sent"].as_f64().unwrap();
    let flood = named(&gs, "flood") + named(&gs, "sock_drops");
    println!(
        "flood: {sent} datagrams in {:.3} s, {flood} dropped ({} from the queue), max SYS_STATUS drop rate {}",
        gs["flood_s"], named(&gs, "flood"), gs["max_drop_rate_comm"]
    );
    assert!(flood > 0.0 && flood <= sent, "{}", gs["named"]);
    assert_eq!(named(&gs, "oversized"), 1.0, "{}", gs["named"]);
    assert!(gs["max_drop_rate_comm"].as_u64().unwrap() > 0, "{gs}");
    assert!(
        gs["texts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t.as_str().unwrap().starts_with("gcs-bridge flood: dropped")),
        "{}",
        gs["texts"]
    );
    assert_eq!(gs["unsupported_ack"], MAV_RESULT_UNSUPPORTED, "{gs}");
    // Command ids outside our dialect are answered too (never silence).
    assert_eq!(gs["unknown_command_ack"], MAV_RESULT_UNSUPPORTED, "{gs}");
    assert_eq!(
        gs["unknown_command_int_ack"], MAV_RESULT_UNSUPPORTED,
        "{gs}"
    );
    assert_eq!(gs["disarm_in_air_ack"], MAV_RESULT_DENIED, "{gs}");
    assert_eq!(gs["land_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    // The fenced setpoint never moved the vehicle towards x = 10: nothing beyond the target.
    let max_x = truth.iter().map(|r| r.1[0]).fold(f64::MIN, f64::max);
    assert!(max_x < target[0] + 0.05, "flew to x = {max_x}");
    assert_eq!(sim["ended_on_ground"], true, "{sim}");
}

const KEY_HEX: &str = "5f2e0c1b8a9d7e6f41302f1e0d0c0b0a99887766554433221100ffeeddccbbaa";

/// With a key, an unsigned setpoint stream and an unsigned offboard command are refused and
/// counted, and the vehicle does not move; a signed command is obeyed. MAV_CMD_INJECT_FAILURE
/// (the bridge's `inject_failure = true`): unsigned, refused and counted, and rotor 3 keeps
/// turning; signed, IN_PROGRESS then ACCEPTED once the simulator applied it, and rotor 3 stops;
/// FAILURE_TYPE_OK ends it (a second OK has nothing to end: DENIED); a barometer the vehicle
/// lacks is UNSUPPORTED, a rotor 7 DENIED.
#[test]
fn with_signing_unsigned_setpoints_are_refused_and_the_vehicle_stays() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("signed", |config, text| {
        use std::os::unix::fs::PermissionsExt;
        let key = config.join("gcs.key");
        std::fs::write(&key, KEY_HEX).unwrap();
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        *text = text
            .replace("signing_key_file = \"\"", "signing_key_file = \"gcs.key\"")
            .replace("inject_failure = false", "inject_failure = true");
    });
    let stack = start_stack(&run, &[]);
    let gs = station_result(station(&run, "signed", Some(KEY_HEX), false));
    let sim = stack_result(stack);
    assert_eq!(sim["crashed"], false, "{sim}");

    assert!(gs["unsigned_offboard_ack"].is_null(), "answered: {gs}");
    assert_eq!(gs["phase_after_unsigned"], "Mission", "{gs}");
    assert!(named(&gs, "unsigned") >= 40.0, "{}", gs["named"]);
    assert_eq!(named(&gs, "setpoints"), 0.0, "{}", gs["named"]);
    assert_eq!(gs["signed_land_ack"], MAV_RESULT_ACCEPTED, "{gs}");

    // Fault injection from the ground station.
    assert!(gs["unsigned_inject_ack"].is_null(), "answered: {gs}");
    assert_eq!(gs["unsigned_inject_counted"], 1, "{gs}");
    let before = gs["rotor_speed_before_rad_s"].as_f64().unwrap();
    let lowest = gs["rotor_speed_lowest_rad_s"].as_f64().unwrap();
    println!("inject: rotor 3 at {before:.1} rad/s before, {lowest:.1} rad/s at its lowest after");
    assert!(
        before > 100.0,
        "rotor 3 at {before} rad/s in the hover: {gs}"
    );
    assert_eq!(gs["inject_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    assert!(gs["inject_in_progress"].as_u64().unwrap() >= 1, "{gs}");
    assert!(
        lowest < 0.1 * before,
        "rotor 3 did not stop: {lowest} rad/s at its lowest, {before} before"
    );
    assert!(
        gs["inject_texts"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t == "inject rotor-3 off: in effect"),
        "{gs}"
    );
    // A refusal longer than one STATUSTEXT's 50 bytes arrives whole, in chunks that pymavlink
    // reassembles by MAVLink's id and chunk_seq.
    assert!(
        gs["inject_texts"].as_array().unwrap().iter().any(|t| {
            let t = t.as_str().unwrap();
            t.len() > 50 && t.contains("instance 7") && t.ends_with("rotor-1..6")
        }),
        "{gs}"
    );
    // The stack saw it too: the simulator's report of the fault, and the allocator's reaction.
    let faults = sim["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 1, "{faults:?}");
    let fault = &faults[0];
    assert_eq!(
        (&fault["target"], &fault["kind"]),
        (&"rotor-3".into(), &"off".into()),
        "{fault}"
    );
    assert_eq!(fault["acknowledged"], true, "{fault}");
    assert!(fault["end_s"].is_number(), "never ended: {fault}");
    assert!(
        fault["reaction"]
            .as_str()
            .unwrap()
            .contains("without rotor 3"),
        "{fault}"
    );
    assert_eq!(gs["inject_end_ack"], MAV_RESULT_ACCEPTED, "{gs}");
    assert_eq!(gs["inject_end_again_ack"], MAV_RESULT_DENIED, "{gs}");
    assert_eq!(gs["inject_unsupported_ack"], MAV_RESULT_UNSUPPORTED, "{gs}");
    assert_eq!(gs["inject_denied_ack"], MAV_RESULT_DENIED, "{gs}");

    let truth = truth(&run.log);
    let (from, until) = (
        gs["unsigned_from_ms"].as_f64().unwrap(),
        gs["unsigned_until_ms"].as_f64().unwrap(),
    );
    let (_, start, _) = truth_at(&truth, from);
    let moved = truth
        .iter()
        .filter(|r| r.0 >= from && r.0 <= until)
        .map(|r| distance(&r.1, start))
        .fold(0.0, f64::max);
    println!("signed: the vehicle moved {moved:.4} m while unsigned setpoints 1 m away arrived");
    assert!(moved < 0.02, "moved {moved} m");
}

/// pymavlink as the mocap relay: the simulator's mocap is off, the relay's poses (the truth,
/// shifted 0.3 m east) are the only ones, and the vehicle flies on them: it arms, climbs and
/// hovers 0.3 m west of the setpoint in truth, as the shifted poses say it is at the setpoint.
#[test]
fn a_mocap_relay_replaces_the_simulators_mocap() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = prepare("mocap", |config, text| {
        *text = text.replace("mocap_relay = false", "mocap_relay = true");
        let sim = config.join("simulator.toml");
        let s = std::fs::read_to_string(&sim).unwrap();
        std::fs::write(&sim, format!("external_mocap = true\n{s}")).unwrap();
    });
    let stack = start_stack(&run, &[]);
    let mut gs = station(&run, "mocap", None, true);
    let mut relay_in = gs.stdin.take().unwrap();
    let feeder = std::thread::spawn({
        let namespace = run.namespace.clone();
        let config = run.config.clone();
        move || {
            use voliro_runtime::prelude::*;
            let args = ServiceArgs::new(config, namespace);
            let bus =
                Bus::open(&format!("gcs-test-relay-{}", std::process::id()), &args).expect("bus");
            let mut truth = bus
                .subscriber(interfaces::GROUND_TRUTH, 64)
                .expect("ground truth");
            let mut last_ms = 0u64;
            let mut silent_since = std::time::Instant::now();
            loop {
                let mut lines = String::new();
                truth
                    .receive_each(|g| {
                        let t_ms = g.header.cycle_stamp_ns / 1_000_000;
                        // 50 Hz, as a Vicon relay might send.
                        if t_ms >= last_ms + 20 {
                            last_ms = t_ms;
                            let p = g.position_m;
                            let q = g.attitude_q_wxyz;
                            lines.push_str(&format!(
                                "{t_ms} {} {} {} {} {} {} {}\n",
                                p[0],
                                p[1] + 0.3,
                                p[2],
                                q[0],
                                q[1],
                                q[2],
                                q[3]
                            ));
                        }
                    })
                    .expect("receive truth");
                if lines.is_empty() {
                    if silent_since.elapsed().as_secs_f64() > 5.0 {
                        break;
                    }
                } else {
                    silent_since = std::time::Instant::now();
                    if relay_in.write_all(lines.as_bytes()).is_err() {
                        break;
                    }
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
    });
    let sim = stack_result(stack);
    feeder.join().unwrap();
    let gs = station_result(gs);
    assert_eq!(sim["crashed"], false, "{sim}");
    assert!(gs["hover_ms"].is_number(), "never hovered: {gs}");
    assert!(named(&gs, "mocap") > 100.0, "{}", gs["named"]);

    let truth = truth(&run.log);
    let hover_ms = gs["hover_ms"].as_f64().unwrap();
    let (_, p, _) = truth_at(&truth, hover_ms);
    println!(
        "mocap relay: hovering at {p:?} in truth (setpoint 0, 0, -1.5; relay shifted +0.3 m east)"
    );
    assert!((p[1] + 0.3).abs() < 0.03, "east {} m, expected -0.3", p[1]);
    assert!(p[0].abs() < 0.03 && (p[2] + 1.5).abs() < 0.05, "{p:?}");
}
