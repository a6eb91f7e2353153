//! Failures are detected, named and survived: a malformed config, a stage that stops
//! answering in lockstep, a process that dies mid-flight. None of them hangs the run.

use std::path::Path;
use std::time::{Duration, Instant};

use voliro_system_tests::{bin_dir, config_copy, config_dir};

fn sim(config: &Path, extra: &[&str]) -> std::process::Child {
    std::process::Command::new(bin_dir().join("voliro"))
        .args(["sim", "hover", "--json", "--config-dir"])
        .arg(config)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for the run to end (it must, by itself) and returns (success, stderr).
fn finish(child: std::process::Child) -> (bool, String) {
    let output = child.wait_with_output().unwrap();
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

#[test]
fn a_malformed_config_names_the_file_and_the_key() {
    let config = config_copy("bad-config");
    let path = config.join("position-control.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replace(
            "kp_per_s2 = [6.0, 6.0, 8.0]",
            "kp_per_s2 = [6.0, -1.0, 8.0]",
        ),
    )
    .unwrap();
    let (ok, stderr) = finish(sim(&config, &[]));
    assert!(!ok, "a negative gain was accepted");
    assert!(
        stderr.contains("position-control.toml") && stderr.contains("kp_per_s2"),
        "{stderr}"
    );

    let config = config_copy("bad-toml");
    let path = config.join("vehicle.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("mass_kg = 3.2", "mass_kg = \"heavy\"")).unwrap();
    let (ok, stderr) = finish(sim(&config, &[]));
    assert!(!ok);
    assert!(
        stderr.contains("vehicle.toml") && stderr.contains("mass_kg"),
        "{stderr}"
    );
}

/// Finds the pid of `process` started for the run with this namespace.
fn pid_of(process: &str, namespace: &str, timeout: Duration) -> i32 {
    let start = Instant::now();
    while start.elapsed() < timeout {
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
                continue;
            };
            let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
                continue;
            };
            let args: Vec<String> = cmdline
                .split(|&b| b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            let is_process = args
                .first()
                .is_some_and(|a| a.ends_with(&format!("/{process}")));
            if is_process && args.iter().any(|a| a == namespace) {
                return pid;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("{process} of {namespace} never started");
}

#[test]
fn a_stage_that_stops_answering_is_named() {
    let namespace = format!("stall{}", std::process::id());
    let child = sim(
        &config_dir(),
        &["--namespace", &namespace, "--lockstep-timeout-s", "1"],
    );
    let pid = pid_of("attitude-control", &namespace, Duration::from_secs(30));
    // Let it fly a little, then freeze attitude control.
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let (ok, stderr) = finish(child);
    unsafe { libc::kill(pid, libc::SIGKILL) };
    assert!(!ok, "the run succeeded with a frozen stage");
    assert!(
        stderr.contains("`attitude-control` has not answered"),
        "{stderr}"
    );
}

#[test]
fn a_process_that_dies_is_named_and_the_rest_stop() {
    let namespace = format!("dies{}", std::process::id());
    let child = sim(&config_dir(), &["--namespace", &namespace]);
    let pid = pid_of("estimator", &namespace, Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let (ok, stderr) = finish(child);
    assert!(!ok);
    assert!(
        stderr.contains("estimator exited during the flight"),
        "{stderr}"
    );
    // Nothing of that run is left behind.
    std::thread::sleep(Duration::from_millis(200));
    for process in ["simulator", "commander", "allocator", "position-control"] {
        let alive = std::fs::read_dir("/proc").unwrap().flatten().any(|e| {
            std::fs::read(e.path().join("cmdline")).is_ok_and(|c| {
                let c = String::from_utf8_lossy(&c);
                c.contains(process) && c.contains(&namespace)
            })
        });
        assert!(!alive, "{process} of the failed run is still running");
    }
}
