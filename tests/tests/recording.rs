//! Flight recordings (MCAP): `voliro sim --log` writes `flight.mcap`, which the Python `mcap`
//! reader (an independent implementation) opens and decodes, topic for topic as many messages
//! as the CSVs have rows; `voliro replay --through estimator` reproduces the recorded estimates
//! exactly (lockstep); `voliro plot` draws the flight's PNGs from it; and a `voliro record`
//! killed with SIGKILL leaves a file that still opens.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use voliro_system_tests::{bin_dir, config_dir, fly, json_of, scratch_dir, voliro, Table};

/// The Python reader's view of a file: counts per topic, schema names, and the cut if any.
fn python_read(path: &Path, allow_cut: bool) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/voliro/tests/mcap_check.py");
    let mut command = Command::new("python3");
    command.arg(&script).arg(path);
    if allow_cut {
        command.arg("--allow-cut");
    }
    let output = command.output().expect("run python3");
    assert!(
        output.status.success(),
        "the Python mcap reader failed on {} (tools/test installs it: pip install -r tools/voliro/tests/requirements.txt):\n{}",
        path.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    json_of(&output)
}

fn rows(dir: &Path, file: &str) -> u64 {
    Table::read(&dir.join(file)).rows.len() as u64
}

#[test]
fn a_flight_recording_decodes_in_python_replays_through_the_estimator_and_plots() {
    let (json, dir) = fly("hover", 2018, "mcap");
    assert_eq!(json["crashed"], false, "{json}");
    let mcap = dir.join("flight.mcap");
    let read = python_read(&mcap, false);
    assert!(read["cut"].is_null(), "{read}");
    let counts = &read["counts"];
    for (topic, csv) in [
        ("/sim/ground_truth", "ground_truth.csv"),
        ("/control/pose_setpoint", "setpoint.csv"),
        ("/estimation/state", "estimate.csv"),
        ("/actuators/command", "actuators.csv"),
    ] {
        assert_eq!(
            counts[topic].as_u64(),
            Some(rows(&dir, csv)),
            "{topic} against {csv}: {read}"
        );
    }
    // One IMU sample per cycle, and every other topic of the stack decoded too.
    assert_eq!(
        counts["/sensors/imu"].as_u64(),
        Some(rows(&dir, "ground_truth.csv"))
    );
    for topic in [
        "/sensors/mocap",
        "/actuators/state",
        "/control/force_setpoint",
        "/control/wrench_setpoint",
        "/system/health",
    ] {
        assert!(
            counts[topic].as_u64().is_some_and(|n| n > 0),
            "{topic}: {read}"
        );
    }
    assert_eq!(read["schemas"]["/tf"], "foxglove.FrameTransform", "{read}");
    assert_eq!(
        read["schemas"]["/foxglove/pose/truth"], "foxglove.PoseInFrame",
        "{read}"
    );

    // The estimator re-run on the recorded IMU and mocap: the real binary on the bus, and its
    // library in process. Lockstep: every estimate again, bit for bit.
    let mcap_arg = mcap.to_str().expect("utf-8 path");
    for run in ["bus", "in-process"] {
        let out = voliro(&[
            "replay",
            mcap_arg,
            "--through",
            "estimator",
            "--run",
            run,
            "--json",
        ]);
        let c = json_of(&out);
        let recorded = c["recorded_estimates"]
            .as_u64()
            .expect("recorded_estimates");
        assert_eq!(recorded, rows(&dir, "estimate.csv"), "{c}");
        assert_eq!(c["compared"].as_u64(), Some(recorded), "{run}: {c}");
        assert_eq!(c["identical"].as_u64(), Some(recorded), "{run}: {c}");
        assert_eq!(c["max_abs_difference"].as_f64(), Some(0.0), "{run}: {c}");
    }

    // The same figures from the recording as from the flight.
    let replot = dir.join("replot");
    let out = voliro(&[
        "plot",
        mcap_arg,
        "--out",
        replot.to_str().expect("utf-8 path"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for png in [
        "position.png",
        "orientation.png",
        "tilt.png",
        "rotor_speed.png",
    ] {
        let a = std::fs::read(dir.join(png)).expect(png);
        let b = std::fs::read(replot.join(png)).expect(png);
        assert!(a == b, "{png} differs between the flight and the recording");
    }
}

#[test]
fn a_recorder_killed_with_sigkill_leaves_a_file_that_still_opens() {
    let dir = scratch_dir("mcap-sigkill");
    let namespace = format!("mcapkill{}", std::process::id());
    let mcap = dir.join("killed.mcap");
    let mut recorder = Command::new(bin_dir().join("voliro"))
        .args(["record", "--namespace", &namespace, "--out"])
        .arg(&mcap)
        .arg("--config-dir")
        .arg(config_dir())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start voliro record");
    let mut sim = Command::new(bin_dir().join("voliro"))
        .args([
            "sim",
            "hover",
            "--json",
            "--namespace",
            &namespace,
            "--config-dir",
        ])
        .arg(config_dir())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start voliro sim");
    // Killed mid-flight, once a few chunks are on disk.
    let started = Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 2_000_000 {
        assert!(
            sim.try_wait().expect("sim").is_none(),
            "the flight ended before the recorder wrote 2 MB"
        );
        assert!(
            started.elapsed() < Duration::from_secs(300),
            "no recording after 300 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    recorder.kill().expect("SIGKILL the recorder");
    recorder.wait().expect("reap the recorder");
    let read = python_read(&mcap, true);
    // It really was cut (no footer), and what it holds decodes.
    assert!(!read["cut"].is_null(), "{read}");
    let imu = read["counts"]["/sensors/imu"].as_u64().unwrap_or(0);
    assert!(imu > 100, "{read}");
    // voliro reads it too, up to the cut: its figures can still be drawn.
    let out = voliro(&[
        "plot",
        mcap.to_str().expect("utf-8 path"),
        "--out",
        dir.join("plots").to_str().expect("utf-8 path"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The flight was not disturbed by the recorder's death.
    let status = sim.wait().expect("sim");
    assert!(status.success(), "the flight failed: {status}");
    let _ = std::fs::remove_dir_all(&dir);
}
