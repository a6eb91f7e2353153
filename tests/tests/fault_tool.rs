//! `voliro fault` on a running stack (`voliro sim --realtime`): a kind or a target that nothing
//! implements is refused before anything is sent, and exits non-zero; a real fault exits 0 only
//! on the applier's acknowledgement, and its effect shows in the flight's logs. Real time: the
//! test checks what happened, never how fast.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use voliro_system_tests::*;

#[test]
fn the_fault_tool_refuses_what_nothing_implements_and_its_faults_show_in_the_logs() {
    let namespace = format!("faulttool{}", std::process::id());
    let dir = scratch_dir("fault-tool");
    let sim = Command::new(bin_dir().join("voliro"))
        .args([
            "sim",
            "hover",
            "--realtime",
            "--json",
            "--namespace",
            &namespace,
        ])
        .arg("--log")
        .arg(&dir)
        .arg("--config-dir")
        .arg(config_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start voliro sim");

    for (target, kind, why) in [
        ("rotor-1", "melt", "melt"),
        ("rotor-9", "off", "rotor-9"),
        ("estimator:sensors/imu", "crash", "crash"),
        ("mocap", "delayed", "extra_s"),
    ] {
        let out = voliro(&["fault", target, kind, "--namespace", &namespace]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{target} {kind} was accepted");
        assert!(
            stderr.contains(why),
            "{target} {kind}: the reason does not name {why:?}: {stderr}"
        );
    }

    // In the air (the climb ends at 5 s of mission): mocap off for 1.5 s, within the
    // commander's hold, so the mission resumes. The stack may be slow to come up on a loaded
    // machine, so the test waits for the mission clock itself (the scored window, from 7 s),
    // not for the wall clock.
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let seen = voliro(&[
            "listener",
            "control/pose_setpoint",
            "--namespace",
            &namespace,
            "-n",
            "1",
        ]);
        if String::from_utf8_lossy(&seen.stdout).contains("scored: 1") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the stack never reached its scored window"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let out = voliro(&[
        "fault",
        "mocap",
        "off",
        "--for",
        "1.5",
        "--namespace",
        &namespace,
    ]);
    assert!(
        out.status.success(),
        "mocap off was not acknowledged: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    let output = sim.wait_with_output().expect("voliro sim ends by itself");
    let json = json_of(&output);
    let faults = json["faults"].as_array().expect("faults");
    assert_eq!(
        faults.len(),
        1,
        "only the real fault reached an applier: {json}"
    );
    assert_eq!(faults[0]["target"], "mocap");
    assert_eq!(faults[0]["acknowledged"], true);
    let start_s = number(&faults[0], "start_s");
    let table = Table::read(&dir.join("estimate.csv"));
    let (t, tracking) = (table.column("t_s"), table.column("tracking"));
    let lost = table
        .rows
        .iter()
        .filter(|r| r[t] >= start_s && r[t] < start_s + 1.5 && r[tracking] == 0.0)
        .count();
    assert!(lost > 0, "the estimator never left Tracking with mocap off");
    assert_eq!(json["crashed"], false);
    assert_eq!(json["ended_on_ground"], true, "{json}");
}
