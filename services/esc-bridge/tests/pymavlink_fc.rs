//! The esc-bridge binary against pymavlink playing the flight controller: heartbeats (armed
//! and disarmed), ESC commands, the IMU stream, loss of link and garbage bytes. See
//! `harness/mod.rs` for the rig and `fc_emulator.py` for the flight controller.

mod harness;

use harness::*;
use serde_json::json;

/// Per-rotor thrusts, N, of a command: all distinct, on both segments of the test curve.
const THRUSTS_A: [f64; 6] = [1.0, 2.5, 4.0, 6.0, 8.5, 12.0];
const THRUSTS_B: [f64; 6] = [5.0, 5.0, 3.0, 7.0, 2.0, 9.0];

fn speeds(h: &Harness, thrusts: [f64; 6]) -> [f64; 6] {
    thrusts.map(|t| h.speed_for_thrust(t))
}

/// The bridge heard, the FC armed, and command A sent: returns A's speeds and the controls the
/// bridge must put on the wire for them.
fn arm_and_command_a(h: &mut Harness) -> ([f64; 6], [f64; 8]) {
    h.fc.request(json!({"cmd": "wait_bridge"}));
    h.fc.heartbeat(true, 20.0);
    let a = speeds(h, THRUSTS_A);
    let expected_a = h.expected_controls(&a);
    h.set_command(Some(a));
    (a, expected_a)
}

#[test]
fn outputs_are_zero_while_disarmed_and_follow_the_commanded_speeds_once_armed() {
    let mut h = Harness::new("arming");
    h.fc.request(json!({"cmd": "wait_bridge"}));
    h.fc.heartbeat(false, 20.0);
    let a = speeds(&h, THRUSTS_A);
    h.set_command(Some(a));
    h.wait_status("link up, disarmed", |s| s.link_alive == 1 && s.armed == 0);

    // Disarmed, with fresh commands arriving: every control of every frame is stopped, −1
    // (PWM_MIN through a pass-through mixer; PX4 itself outputs PWM_DISARMED while disarmed).
    let from = h.actuator_count();
    let frames = h.wait_for("200 frames while disarmed", |h| {
        let (frames, _) = h.actuators(from);
        (frames.len() >= 200).then_some(frames)
    });
    for f in &frames {
        assert_eq!(
            f.controls, [STOPPED; 8],
            "disarmed output at {} µs",
            f.time_usec
        );
        assert_eq!(f.group, CONTROL_GROUP);
        assert_eq!(f.target, (1, 1), "addressed to the FC");
        assert_eq!(f.source, (1, 191), "sent as the onboard computer");
    }
    let (_, answer) = h.actuators(usize::MAX);
    assert_eq!(
        answer["bad_data"], 0,
        "pymavlink could not decode some bridge frames: {answer}"
    );
    let heartbeats = answer["bridge_heartbeats"].as_array().expect("heartbeats");
    assert!(
        !heartbeats.is_empty(),
        "the bridge sends a heartbeat of its own"
    );
    for hb in heartbeats {
        assert_eq!(hb["type"], 18, "MAV_TYPE_ONBOARD_CONTROLLER: {hb}");
        assert_eq!(hb["autopilot"], 8, "MAV_AUTOPILOT_INVALID: {hb}");
    }

    // Armed: the outputs become the commanded speeds' throttles, with nothing else between.
    let armed_from = h.actuator_count();
    h.fc.heartbeat(true, 20.0);
    let expected_a = h.expected_controls(&a);
    let frames = h.wait_frame("the outputs of command A", armed_from, |f| {
        close(&f.controls, &expected_a)
    });
    for f in &frames {
        assert!(
            f.controls == [STOPPED; 8] || close(&f.controls, &expected_a),
            "an output that is neither stopped nor commanded: {f:?}"
        );
    }
    // EscStatus reports what went on the wire (a status from before the switch may still be
    // in flight, hence the wait).
    let throttle_a = rotor_throttles(&frames[frames.len() - 1]);
    h.wait_status("EscStatus showing the outputs on the wire", |s| {
        s.armed == 1
            && s.failsafe == 0
            && s.output
                .iter()
                .zip(throttle_a)
                .all(|(r, w)| (r - w).abs() < 1e-6)
    });

    // A new command is followed.
    let b = speeds(&h, THRUSTS_B);
    let expected_b = h.expected_controls(&b);
    let from = h.actuator_count();
    h.set_command(Some(b));
    h.wait_frame("the outputs of command B", from, |f| {
        close(&f.controls, &expected_b)
    });

    // Disarmed again: back to exactly zero, although the commands keep coming.
    let from = h.actuator_count();
    h.fc.heartbeat(false, 20.0);
    let frames = h.wait_frame("zero outputs after the disarm", from, |f| {
        f.controls == [STOPPED; 8]
    });
    let first_zero = frames
        .iter()
        .position(|f| f.controls == [STOPPED; 8])
        .expect("a zero frame");
    let after = h.wait_for("100 frames after the disarm", |h| {
        let (frames, _) = h.actuators(from + first_zero);
        (frames.len() >= 100).then_some(frames)
    });
    assert!(
        after.iter().all(|f| f.controls == [STOPPED; 8]),
        "the disarm is not a ramp"
    );
    h.wait_status("disarmed", |s| s.armed == 0 && s.output == [0.0; 6]);

    let exit = h.bridge.stop();
    assert!(
        exit.success(),
        "esc-bridge exits cleanly on SIGTERM: {exit:?}\n{}",
        h.bridge.log()
    );
}

#[test]
fn stale_and_refused_commands_are_held_unchanged_then_released_to_the_fc_never_ramped() {
    let mut h = Harness::new("failsafe");
    let (a, expected_a) = arm_and_command_a(&mut h);
    h.wait_frame("the outputs of command A", 0, |f| {
        close(&f.controls, &expected_a)
    });
    h.wait_status("following", |s| s.armed == 1 && s.failsafe == 0);

    // Commands above n_max keep arriving, but are refused: they do not keep the watchdog
    // quiet, and none of them reaches the wire.
    let hold_from = h.actuator_count();
    let mut too_fast = a;
    too_fast[2] = h.vehicle.max_rotor_speed_rad_s() * 1.01;
    h.set_command(Some(too_fast));
    let holding = h.wait_status("holding while refused commands arrive", |s| s.failsafe == 1);
    assert_eq!(holding.armed, 1);
    // Then silence: the hold ends in the release, where no actuator frame goes out.
    h.set_command(None);
    h.wait_status("released", |s| s.failsafe == 2);
    let released_at = h.actuator_count();
    let (frames, _) = h.actuators(hold_from);
    assert!(!frames.is_empty(), "the hold sent frames");
    // Every frame from the refusal to the release carries command A's outputs, unchanged:
    // no ramp, no cut, no refused value.
    for f in &frames {
        assert!(
            close(&f.controls, &expected_a),
            "a held frame that is not the last command: {f:?}"
        );
    }
    // Released: the bridge sends no more actuator frames, its heartbeat goes on.
    let heartbeats_before = h.actuators(usize::MAX).1["bridge_heartbeats"]
        .as_array()
        .expect("heartbeats")
        .len();
    h.wait_for("two more bridge heartbeats while released", |h| {
        let (_, answer) = h.actuators(usize::MAX);
        (answer["bridge_heartbeats"]
            .as_array()
            .expect("heartbeats")
            .len()
            >= heartbeats_before + 2)
            .then_some(())
    });
    let (after, _) = h.actuators(released_at);
    // A frame sent just before the release may arrive after the status that reported it.
    assert!(
        after.len() <= 1,
        "frames after the release: {}",
        after.len()
    );
    let status = h.wait_status("still released", |_| true);
    assert_eq!(status.failsafe, 2);
    for (u, e) in status
        .output
        .iter()
        .zip(OUTPUT_CHANNEL.map(|c| (expected_a[c] + 1.0) / 2.0))
    {
        assert!(
            (u - e).abs() < 1e-6,
            "the report shows the last outputs sent"
        );
    }

    // Fresh valid commands end the failsafe.
    let from = h.actuator_count();
    h.set_command(Some(a));
    h.wait_frame("command A again", from, |f| close(&f.controls, &expected_a));
    h.wait_status("failsafe over", |s| s.failsafe == 0 && s.armed == 1);
}

#[test]
fn a_lost_heartbeat_is_reported_and_the_link_recovers() {
    let mut h = Harness::new("link");
    let first = h.wait_for("a first status", |h| h.statuses.first().copied());
    assert_eq!(first.link_alive, 0);
    assert_eq!(
        first.heartbeat_age_ms,
        u64::MAX,
        "no heartbeat yet reads as never"
    );
    assert_eq!(first.output, [0.0; 6]);

    let armed_from = h.actuator_count();
    let (_, expected_a) = arm_and_command_a(&mut h);
    h.wait_status("link up, armed, following", |s| {
        s.link_alive == 1 && s.armed == 1 && s.failsafe == 0
    });
    // The status can report armed before command A reaches the bridge (its frames are then
    // stopped ones): the link is cut only once A is on the wire.
    h.wait_frame("command A on the wire", armed_from, |f| {
        close(&f.controls, &expected_a)
    });

    h.fc.heartbeat(true, 0.0);
    let lost_from = h.actuator_count();
    let lost = h.wait_status("link lost", |s| s.link_alive == 0);
    assert!(lost.heartbeat_age_ms >= HEARTBEAT_TIMEOUT_MS, "{lost:?}");
    assert_eq!(lost.armed, 1, "the last known arming state is kept");
    // A lost link changes no output: the FC may still hear us, and the commands are fresh.
    assert_eq!(lost.failsafe, 0, "{lost:?}");
    let frames = h.wait_frame("frames while the link is lost", lost_from, |_| true);
    for f in &frames {
        assert!(close(&f.controls, &expected_a), "{f:?}");
    }

    let from = h.actuator_count();
    h.fc.heartbeat(true, 20.0);
    let back = h.wait_status("link back", |s| s.link_alive == 1 && s.failsafe == 0);
    assert!(back.heartbeat_age_ms < HEARTBEAT_TIMEOUT_MS);
    h.wait_frame("command A after the link came back", from, |f| {
        close(&f.controls, &expected_a)
    });
}

/// An IMU sample on the bus against the one pymavlink sent. The wire carries float32, so
/// each bus value must be a float32 exactly, and the same one (serde_json's default float
/// parser may be a unit in the last place off in f64, never in f32).
fn assert_sample(
    sample: &voliro_runtime::prelude::interfaces::ImuSample,
    sent: &serde_json::Value,
) {
    let same = |bus: &[f64; 3], key: &str| {
        let sent: Vec<f32> = sent[key]
            .as_array()
            .expect(key)
            .iter()
            .map(|v| v.as_f64().expect("a number") as f32)
            .collect();
        let bus32: Vec<f32> = bus.iter().map(|&v| v as f32).collect();
        assert!(
            bus.iter().all(|&v| f64::from(v as f32) == v),
            "{key} {bus:?} is not float32"
        );
        assert_eq!(bus32, sent, "{key}: passed unchanged, body FRD");
    };
    same(&sample.accel_m_s2, "acc");
    same(&sample.gyro_rad_s, "gyro");
}

/// The round trips the test config allows give a clock error of at most half of them.
const CLOCK_TOLERANCE_NS: f64 = 26_000_000.0;

fn sent_first(answer: &serde_json::Value) -> serde_json::Value {
    answer["sent"][0].clone()
}

fn time_usec(sent: &serde_json::Value) -> u64 {
    sent["time_usec"].as_u64().expect("time_usec")
}

/// A bus stamp against the instant the FC took the sample (CLOCK_MONOTONIC when pymavlink sent
/// it: the stack clock), within what the round trips allow.
fn assert_stamp(sample: &voliro_runtime::prelude::interfaces::ImuSample, sent: &serde_json::Value) {
    let truth = sent["mono_ns"].as_u64().expect("mono_ns") as f64;
    let error = sample.sample_stamp_ns as f64 - truth;
    assert!(
        error.abs() <= CLOCK_TOLERANCE_NS,
        "stamp {} is {error} ns off the instant the FC sent it",
        sample.sample_stamp_ns
    );
}

/// Consecutive stamps spaced as the FC's `time_usec`. The bridge maps each `time_usec` through
/// its clock estimate, a pure function that changes only when a TIMESYNC answer comes in. The FC
/// counts the answers it sent on the socket the samples go out on, and the bridge reads that
/// link in order: between two samples with no answer sent in between, the spacing is the FC's
/// exactly, up to the estimated skew (≤ 200 ppm) and the rounding to whole ns. Across an answer
/// the estimate may move by as much as its error, which [`assert_stamp`] bounds. This holds
/// whatever the load (a late answer is simply one more re-estimate). Returns how many pairs had
/// no answer between them, and were checked.
fn assert_spacing(
    samples: &[voliro_runtime::prelude::interfaces::ImuSample],
    sent: &[serde_json::Value],
) -> usize {
    let answers = |s: &serde_json::Value| {
        s["timesync_answers_before"]
            .as_u64()
            .expect("timesync_answers_before")
    };
    let mut checked = 0;
    for k in 1..samples.len().min(sent.len()) {
        if answers(&sent[k]) != answers(&sent[k - 1]) {
            continue;
        }
        let fc_ns = (time_usec(&sent[k]) - time_usec(&sent[k - 1])) as f64 * 1000.0;
        let bus_ns = samples[k].sample_stamp_ns as f64 - samples[k - 1].sample_stamp_ns as f64;
        assert!(
            (bus_ns - fc_ns).abs() <= fc_ns * 200e-6 + 2.0,
            "samples {} and {k}: bus spacing {bus_ns} ns, FC spacing {fc_ns} ns, and no TIMESYNC \
             answer between them",
            k - 1
        );
        checked += 1;
    }
    checked
}

#[test]
fn the_imu_stream_is_published_and_garbage_is_counted_and_dropped() {
    let mut h = Harness::new("garbage");
    let (_, expected_a) = arm_and_command_a(&mut h);
    h.wait_frame("the outputs of command A", 0, |f| {
        close(&f.controls, &expected_a)
    });
    let frames_from = h.actuator_count();
    let statuses_from = h.statuses.len();

    // The IMU stream: every sample, in order, values exact, stamps on the stack clock.
    h.wait_clock_synced();
    let period_us = 2_500u64;
    let answer = h.fc.request(json!({
        "cmd": "imu", "count": 40, "period_us": period_us, "seed": 1
    }));
    let sent = answer["sent"].as_array().expect("sent").clone();
    let samples = h.wait_for("40 IMU samples", |h| {
        (h.imu_samples.len() >= 40).then(|| h.imu_samples.clone())
    });
    assert_eq!(samples.len(), 40, "no extra samples");
    for (k, (sample, sent)) in samples.iter().zip(&sent).enumerate() {
        assert_sample(sample, sent);
        assert_stamp(sample, sent);
        if k > 0 {
            assert!(sample.sample_stamp_ns > samples[k - 1].sample_stamp_ns);
        }
        assert_eq!(
            sample.header.cycle_stamp_ns, sample.sample_stamp_ns,
            "an IMU sample starts a cycle"
        );
    }
    let spaced = assert_spacing(&samples, &sent);
    assert!(
        spaced > 0,
        "every pair of samples had a TIMESYNC answer between them"
    );
    assert_eq!(h.statuses.last().expect("a status").dropped_frames, 0);

    // Garbage: noise, a bad CRC, an unknown id, an unsupported flag, disarming heartbeats from
    // two foreign senders and a truncated datagram, with one valid sample among them.
    let last_sent = sent[sent.len() - 1].clone();
    let answer = h.fc.request(json!({"cmd": "garbage", "seed": 7}));
    let expected_dropped = answer["expected_dropped"]
        .as_u64()
        .expect("expected_dropped");
    let marker = h.wait_for("the valid sample among the garbage", |h| {
        h.imu_samples.get(40).copied()
    });
    assert_sample(&marker, &answer["marker"]);
    assert_stamp(&marker, &answer["marker"]);
    assert_spacing(
        &[samples[samples.len() - 1], marker],
        &[last_sent, answer["marker"].clone()],
    );
    h.wait_status("the drops counted", |s| {
        s.dropped_frames >= expected_dropped
    });

    // The link keeps working: a further batch arrives, and nothing else was dropped.
    let answer = h.fc.request(json!({
        "cmd": "imu", "count": 10, "period_us": period_us, "seed": 2
    }));
    let sent = answer["sent"].as_array().expect("sent").clone();
    let samples = h.wait_for("10 more samples", |h| {
        (h.imu_samples.len() >= 51).then(|| h.imu_samples[41..].to_vec())
    });
    for (sample, sent) in samples.iter().zip(&sent) {
        assert_sample(sample, sent);
    }
    let status = h.wait_status("a status after the last batch", |_| true);
    assert_eq!(status.dropped_frames, expected_dropped, "{status:?}");

    // The foreign disarms were not obeyed: the FC is reported armed throughout, and no output
    // was cut (no failsafe of the bridge ever sends 0 to an armed FC).
    for s in &h.statuses[statuses_from..] {
        assert_eq!(s.armed, 1, "{s:?}");
    }
    let (frames, answer) = h.actuators(frames_from);
    assert!(!frames.is_empty(), "the bridge kept sending");
    for f in &frames {
        assert_ne!(rotor_throttles(f), [0.0; 6], "an output cut: {f:?}");
    }
    h.wait_status("the link alive at the end", |s| s.link_alive == 1);
    assert_eq!(answer["bad_data"], 0);
}

#[test]
fn esc_telemetry_reaches_esc_status_on_the_stack_clock_and_impossible_speeds_are_refused() {
    let mut h = Harness::new("telemetry");
    arm_and_command_a(&mut h);
    let first = h.wait_for("a first status", |h| h.statuses.first().copied());
    assert_eq!(
        first.rotor_speed_stamp_ns, 0,
        "no telemetry yet reads as none"
    );
    // The FC's clock reaches the stack through TIMESYNC; an IMU sample gives a reference.
    h.wait_clock_synced();
    let answer = h.fc.request(json!({
        "cmd": "imu", "count": 1, "period_us": 2500, "seed": 3
    }));
    let start_usec = time_usec(&sent_first(&answer));
    let stamp0 = h
        .wait_for("the IMU sample", |h| h.imu_samples.first().copied())
        .sample_stamp_ns;

    // Rotor r is on ESC OUTPUT_CHANNEL[r]; ESC 5 and 7 drive nothing here.
    let rotor_rpm = [1000, 2000, 3000, 4000, 5000, 6000];
    let mut rpm = [0i64; 8];
    for (rotor, &channel) in OUTPUT_CHANNEL.iter().enumerate() {
        rpm[channel] = rotor_rpm[rotor];
    }
    rpm[5] = -77;
    let measured_usec = start_usec + 12_000;
    h.fc.request(json!({"cmd": "esc_status", "time_usec": measured_usec, "rpm": rpm}));
    let status = h.wait_status("the measured speeds", |s| s.rotor_speed_stamp_ns != 0);
    // Both through the one clock estimate; it may move by a few µs between the two (new
    // TIMESYNC samples), far less than the 20 ms between batches below.
    let age_of = |s: &voliro_runtime::prelude::interfaces::EscStatus| {
        s.rotor_speed_stamp_ns as f64 - stamp0 as f64
    };
    let near = |age: f64, expected_ms: f64| (age - expected_ms * 1e6).abs() < 1e6;
    assert!(
        near(age_of(&status), 12.0),
        "the FC's time_usec on the IMU's clock: {}",
        age_of(&status)
    );
    for (n, rpm) in status.rotor_speed_rad_s.iter().zip(rotor_rpm) {
        let expected = rpm as f64 * std::f64::consts::TAU / 60.0;
        assert!((n - expected).abs() < 1e-9, "{n} vs {expected}");
    }

    // A reverse speed on rotor 3's ESC, then a speed no motor of this vehicle reaches: both
    // batches refused, the previous speeds and stamp stay.
    let mut reverse = rpm;
    reverse[OUTPUT_CHANNEL[2]] = -3000;
    h.fc.request(json!({"cmd": "esc_status", "time_usec": measured_usec + 20_000, "rpm": reverse}));
    let mut too_fast = rpm;
    too_fast[OUTPUT_CHANNEL[0]] =
        (2.0 * h.vehicle.max_rotor_speed_rad_s() * 60.0 / std::f64::consts::TAU) as i64;
    h.fc.request(
        json!({"cmd": "esc_status", "time_usec": measured_usec + 40_000, "rpm": too_fast}),
    );
    // A later good one shows the refused ones were read (and not merely late).
    let mut later = rpm;
    later[OUTPUT_CHANNEL[5]] = 6100;
    h.fc.request(json!({"cmd": "esc_status", "time_usec": measured_usec + 60_000, "rpm": later}));
    let status = h.wait_status("the later speeds", |s| near(age_of(s), 72.0));
    assert!((status.rotor_speed_rad_s[5] - 6100.0 * std::f64::consts::TAU / 60.0).abs() < 1e-9);
    for s in h.statuses.iter().filter(|s| s.rotor_speed_stamp_ns != 0) {
        assert!(
            s.rotor_speed_rad_s
                .iter()
                .all(|&n| n >= 0.0 && n < 2.0 * h.vehicle.max_rotor_speed_rad_s()),
            "an impossible speed reached the bus: {s:?}"
        );
        // The refused rotors kept their speeds (3000 and 1000 rpm were all ESCs 2 and 0 ever
        // sent that was possible); the stamp is the oldest rotor's, so it may be that of a half
        // of a batch whose other half was refused, never a time no message was accepted at.
        let rpm_of = |n: f64| n * 60.0 / std::f64::consts::TAU;
        assert!(
            (rpm_of(s.rotor_speed_rad_s[2]) - 3000.0).abs() < 1e-6,
            "{s:?}"
        );
        assert!(
            (rpm_of(s.rotor_speed_rad_s[0]) - 1000.0).abs() < 1e-6,
            "{s:?}"
        );
        let age = age_of(s);
        assert!(
            [12.0, 32.0, 52.0, 72.0].iter().any(|&ms| near(age, ms)),
            "a stamp no batch had: {age}"
        );
    }
    let exit = h.bridge.stop();
    assert!(exit.success());
    let log = h.bridge.log();
    assert!(
        log.contains("refused ESC_STATUS telemetry") && log.contains("impossible_speed"),
        "the refusals were not reported: {log}"
    );
}

/// TIMESYNC against pymavlink playing PX4 (`mavlink_timesync.cpp`): the bridge's requests carry
/// `tc1 = 0` and its clock in ns in `ts1`; its answers to the FC's requests echo `ts1` and carry
/// the stack clock in ns in `tc1`, between the instants the FC sent the request and got the
/// answer (CLOCK_MONOTONIC, which Python reads too). Then the IMU stamps follow an FC whose
/// crystal runs 40 ppm fast, on the stack clock.
#[test]
fn timesync_is_px4_s_protocol_in_ns_both_ways_and_stamps_follow_a_drifting_fc() {
    let mut h = Harness::new("timesync");
    h.fc.request(json!({"cmd": "clock", "drift_ppm": 40.0}));
    h.fc.request(json!({"cmd": "wait_bridge"}));
    h.fc.heartbeat(false, 20.0);
    h.wait_clock_synced();
    let log = h.wait_for("20 requests of the bridge and 10 answers", |h| {
        let log = h.fc.request(json!({"cmd": "timesync"}));
        let enough = log["requests"].as_array().expect("requests").len() >= 20
            && log["answers"].as_array().expect("answers").len() >= 10;
        enough.then_some(log)
    });
    assert_eq!(
        log["bad_data"], 0,
        "pymavlink decodes every TIMESYNC: {log}"
    );
    let int =
        |v: &serde_json::Value, key: &str| v[key].as_i64().unwrap_or_else(|| panic!("{key}: {v}"));
    for r in log["requests"].as_array().expect("requests") {
        assert_eq!(int(r, "tc1"), 0, "a request: {r}");
        // The stack clock in ns: sent before it was received, and less than a second before
        // (a clock in µs would read 1000 times less).
        let in_flight = int(r, "received_mono_ns") - int(r, "ts1");
        assert!((0..1_000_000_000).contains(&in_flight), "{r}");
    }
    for a in log["answers"].as_array().expect("answers") {
        assert!(
            a["sent_mono_ns"].is_i64(),
            "ts1 echoes one of the FC's requests: {a}"
        );
        let (sent, tc1, received) = (
            int(a, "sent_mono_ns"),
            int(a, "tc1"),
            int(a, "received_mono_ns"),
        );
        assert!(
            sent <= tc1 && tc1 <= received,
            "the answer's tc1 {tc1} is not between the request {sent} and the answer {received}"
        );
    }
    let answer =
        h.fc.request(json!({"cmd": "imu", "count": 40, "period_us": 2500, "seed": 9}));
    let sent = answer["sent"].as_array().expect("sent").clone();
    let samples = h.wait_for("40 IMU samples", |h| {
        (h.imu_samples.len() >= 40).then(|| h.imu_samples.clone())
    });
    let mut worst = 0.0f64;
    let spaced = assert_spacing(&samples, &sent);
    assert!(
        spaced > 0,
        "every pair of samples had a TIMESYNC answer between them"
    );
    for (sample, sent_k) in samples.iter().zip(&sent) {
        assert_stamp(sample, sent_k);
        worst = worst.max(
            (sample.sample_stamp_ns as f64 - sent_k["mono_ns"].as_f64().expect("mono_ns")).abs(),
        );
    }
    eprintln!(
        "TIMESYNC with pymavlink: {} requests, {} answers checked; IMU stamps within {:.0} µs of the instants the FC sent them (40 ppm crystal); {spaced} of {} spacings exactly the FC's (no TIMESYNC answer between)",
        log["requests"].as_array().map_or(0, Vec::len),
        log["answers"].as_array().map_or(0, Vec::len),
        worst / 1e3,
        samples.len() - 1
    );
}

/// A restarted bridge is handed the last command ever published by the bus's history. It is
/// judged by its stamp, stale, and not followed: the new bridge joined an FC that was armed
/// all along (perhaps flying), so it sends no actuator setpoints at all until a fresh command
/// arrives, and then follows that one at once.
#[test]
fn a_restarted_bridge_takes_the_last_command_on_the_bus_as_stale_and_sends_nothing_until_a_fresh_one(
) {
    let mut h = Harness::new("restart");
    let (_, expected_a) = arm_and_command_a(&mut h);
    h.wait_frame("the outputs of command A", 0, |f| {
        close(&f.controls, &expected_a)
    });
    // The allocator falls silent; its last command stays in the bus's history. The old bridge
    // holds, then releases it: by then A is older than the command timeout.
    h.set_command(None);
    h.wait_status("the old bridge released", |s| s.failsafe == 2);
    h.restart_bridge();
    let from = h.actuator_count();
    h.wait_for("the new bridge judging the old command stale", |h| {
        h.bridge
            .log()
            .contains("already stale on arrival")
            .then_some(())
    });
    // The new bridge sees the FC armed, and sends nothing for a while of its statuses.
    h.wait_for("the new bridge up", |h| {
        h.bridge.log().contains("ARMED").then_some(())
    });
    let statuses = h.statuses.len();
    let joined = h.wait_for("50 statuses of the new bridge", |h| {
        (h.statuses.len() >= statuses + 50).then(|| h.statuses[h.statuses.len() - 1])
    });
    assert_eq!((joined.armed, joined.failsafe), (1, 2), "{joined:?}");
    assert_eq!(joined.output, [0.0; 6]);
    let (frames, _) = h.actuators(from);
    assert!(
        frames.is_empty(),
        "the restarted bridge sent {} actuator frames before any fresh command: {:?}",
        frames.len(),
        frames.first()
    );
    // A fresh command: followed at once.
    let b = speeds(&h, THRUSTS_B);
    let expected_b = h.expected_controls(&b);
    h.set_command(Some(b));
    let frames = h.wait_frame("the outputs of command B", from, |f| {
        close(&f.controls, &expected_b)
    });
    assert!(
        frames.iter().all(|f| close(&f.controls, &expected_b)),
        "the first frame of the new bridge is the fresh command, nothing else"
    );
    h.wait_status("following", |s| s.failsafe == 0 && s.armed == 1);
}
