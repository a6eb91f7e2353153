//! Failures are detected, named and survived: a malformed config, a stage that stops
//! answering in lockstep, a process that dies more often than it may. None of them hangs the
//! run, and none leaves a process behind. The faults land at simulated instants
//! (`voliro sim --hang/--kill`), so what happens does not depend on the machine's load.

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

/// Whether any process of the run in `namespace` is still alive.
fn alive_in(namespace: &str) -> Vec<String> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| {
            let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
            let text = String::from_utf8_lossy(&cmdline).replace('\0', " ");
            text.contains(namespace).then_some(text)
        })
        .collect()
}

/// Waits, bounded, until nothing of the run in `namespace` is left.
fn nothing_left_of(namespace: &str) {
    let start = Instant::now();
    while !alive_in(namespace).is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "left behind: {:?}",
            alive_in(namespace)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_stage_that_stops_answering_is_named() {
    let namespace = format!("stall{}", std::process::id());
    // SIGSTOP at a cycle boundary: the stage holds its ports and answers nothing. The timeout
    // only bounds how long the simulator waits for it; healthy stages answer in microseconds.
    let child = sim(
        &config_dir(),
        &[
            "--namespace",
            &namespace,
            "--hang",
            "attitude-control@3",
            "--lockstep-timeout-s",
            "3",
        ],
    );
    let (ok, stderr) = finish(child);
    assert!(!ok, "the run succeeded with a frozen stage");
    assert!(
        stderr.contains("`attitude-control` has not answered"),
        "{stderr}"
    );
    nothing_left_of(&namespace);
}

#[test]
fn a_process_that_dies_beyond_its_restart_limit_is_named_and_the_rest_stop() {
    // One restart allowed: the first kill is survived, the second is not.
    let config = config_copy("restart-limit");
    let path = config.join("stack.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let estimator = "name = \"estimator\"";
    let at = text
        .find(estimator)
        .expect("stack.toml lists the estimator");
    let (head, tail) = text.split_at(at);
    let tail = tail.replacen(
        "restart_limit = { count = 5, within_s = 10.0 }",
        "restart_limit = { count = 1, within_s = 60.0 }",
        1,
    );
    std::fs::write(&path, format!("{head}{tail}")).unwrap();
    let namespace = format!("dies{}", std::process::id());
    let child = sim(
        &config,
        &[
            "--namespace",
            &namespace,
            "--kill",
            "estimator@3",
            "--kill",
            "estimator@4",
        ],
    );
    let (ok, stderr) = finish(child);
    assert!(!ok);
    assert!(
        stderr.contains("estimator ended during the flight after reaching its restart limit"),
        "{stderr}"
    );
    nothing_left_of(&namespace);
}
