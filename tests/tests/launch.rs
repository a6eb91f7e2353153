//! `voliro launch`: the stack in real time, supervised, until it is stopped; `voliro status`
//! and `voliro swap` on it. Real time depends on the machine's load, so these tests assert only
//! what load cannot change: a swap is done and no cycle is answered twice, a killed process is
//! restarted, bad input is refused and changes nothing that runs. How well it flies meanwhile
//! is measured, not asserted (ARCHITECTURE.md, "Rates and figures").

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use voliro_system_tests::{bin_dir, config_copy, config_dir, scratch_dir};

fn voliro(args: &[&str]) -> Output {
    Command::new(bin_dir().join("voliro"))
        .args(args)
        .output()
        .expect("run voliro")
}

fn stderr_of(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// A launched stack, stopped (SIGTERM) when dropped.
struct Launched {
    child: Option<Child>,
    namespace: String,
    /// Where `voliro launch` writes its own log.
    stderr: std::path::PathBuf,
}

impl Launched {
    fn start(tag: &str, config: &Path) -> Self {
        let namespace = format!("{tag}{}", std::process::id());
        let log = scratch_dir(&format!("launch-{tag}"));
        let stderr = log.join("launch.stderr");
        let child = Command::new(bin_dir().join("voliro"))
            .args([
                "launch",
                "--namespace",
                &namespace,
                "--json",
                "--duration-s",
                "300",
            ])
            .arg("--log")
            .arg(&log)
            .arg("--config-dir")
            .arg(config)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start voliro launch");
        Self {
            child: Some(child),
            namespace,
            stderr,
        }
    }

    /// `voliro status --json`, once every process that is up reports Running.
    fn running_or_degraded(&self) -> serde_json::Value {
        self.status_where(|p| p["state"] == "Running" || p["state"] == "Down")
    }

    /// `voliro status --json`, once every process reports Running.
    fn running(&self) -> serde_json::Value {
        self.status_where(|p| p["state"] == "Running")
    }

    fn status_where(&self, ok: impl Fn(&serde_json::Value) -> bool) -> serde_json::Value {
        let start = Instant::now();
        loop {
            let output = voliro(&["status", "--namespace", &self.namespace, "--json"]);
            if output.status.success() {
                let stdout = String::from_utf8_lossy(&output.stdout);
                let status: serde_json::Value =
                    serde_json::from_str(stdout.lines().last().unwrap_or("null")).unwrap();
                let all = status
                    .as_array()
                    .is_some_and(|ps| !ps.is_empty() && ps.iter().all(&ok));
                if all {
                    return status;
                }
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "the stack never ran: {}\nvoliro launch said: {}",
                stderr_of(&output),
                std::fs::read_to_string(&self.stderr).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// `voliro <args> --namespace <this stack>`: its exit status and printed answer.
    fn operate(&self, args: &[&str]) -> (bool, String) {
        let mut all = args.to_vec();
        all.extend(["--namespace", &self.namespace]);
        let output = voliro(&all);
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            stderr_of(&output)
        );
        (output.status.success(), text)
    }

    /// Arms once the pre-arm checks pass (the estimate must track for a while first): the
    /// refusals before that, each with its reason.
    fn arm(&self) -> Vec<String> {
        let start = Instant::now();
        let mut refusals = Vec::new();
        loop {
            let (accepted, text) = self.operate(&["arm"]);
            if accepted {
                return refusals;
            }
            refusals.push(text);
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "never armed: {refusals:?}"
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The newest pose setpoint, as `voliro listener` prints it.
    fn setpoint(&self) -> String {
        let output = voliro(&[
            "listener",
            "control/pose_setpoint",
            "--namespace",
            &self.namespace,
            "-n",
            "1",
        ]);
        assert!(output.status.success(), "{}", stderr_of(&output));
        String::from_utf8_lossy(&output.stdout).into_owned()
    }

    /// Waits until the newest pose setpoint shows `wanted` (e.g. "phase: Hold").
    fn wait_for_setpoint(&self, wanted: &[&str]) -> String {
        let start = Instant::now();
        loop {
            let sp = self.setpoint();
            if wanted.iter().all(|w| sp.contains(w)) {
                return sp;
            }
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "never {wanted:?}: {sp}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn pid_of(status: &serde_json::Value, process: &str) -> u64 {
        status
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == process)
            .and_then(|p| p["pid"].as_u64())
            .unwrap_or_else(|| panic!("no {process} in {status}"))
    }

    /// Stops the stack and returns its summary.
    fn stop(mut self) -> serde_json::Value {
        let child = self.child.take().unwrap();
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let output = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success(),
            "launch failed: {}",
            stderr_of(&output)
        );
        serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
    }
}

impl Drop for Launched {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let _ = child.wait();
        }
    }
}

/// The newest health report of `process` in `namespace` (waits up to 5 s for one).
fn health_of(namespace: &str, process: &str) -> voliro_runtime::prelude::interfaces::Health {
    use voliro_runtime::prelude::*;
    let bus = Bus::open(
        "launch-test",
        &ServiceArgs::new(config_dir(), namespace.to_string()),
    )
    .unwrap();
    let mut health = bus.subscriber(interfaces::HEALTH, 256).unwrap();
    let start = Instant::now();
    loop {
        let mut found = None;
        health
            .receive_each(|h| {
                if voliro_runtime::text::text(&h.name) == process {
                    found = Some(*h);
                }
            })
            .unwrap();
        if let Some(h) = found {
            return h;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no health from {process}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn alive(pid: u64) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        !matches!(
            stat.rsplit_once(')')
                .map(|(_, r)| r.trim_start().chars().next()),
            Some(Some('Z' | 'X'))
        )
    })
}

#[test]
fn a_launched_stack_survives_a_swap_and_a_kill_and_answers_no_cycle_twice() {
    let stack = Launched::start("launch", &config_dir());
    let before = stack.running();
    stack.arm();
    let ns = stack.namespace.clone();
    let swap = voliro(&["swap", "attitude-control", "--namespace", &ns, "--json"]);
    assert!(swap.status.success(), "swap failed: {}", stderr_of(&swap));
    let outcome: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&swap.stdout)
            .lines()
            .last()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(outcome["done"], true, "{outcome}");
    let after_swap = stack.running();
    let old = Launched::pid_of(&before, "attitude-control");
    let new = Launched::pid_of(&after_swap, "attitude-control");
    assert_ne!(old, new);
    assert_eq!(outcome["new_pid"].as_u64(), Some(new));
    // The old instance is gone, not publishing beside the new one: it exits by itself after
    // the handover, and the allocator takes no wrench of a second instance (each one it
    // refuses, a repeated cycle or an older epoch, counts in its `duplicate_inputs`).
    let start = Instant::now();
    while alive(old) {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the old attitude-control (pid {old}) still runs after the swap"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let before_s = health_of(&ns, "allocator").duplicate_inputs;
    std::thread::sleep(Duration::from_secs(1));
    let after_s = health_of(&ns, "allocator").duplicate_inputs;
    assert_eq!(
        before_s,
        after_s,
        "the allocator refused {} wrenches of another instance in a second",
        after_s - before_s
    );
    // A crash of the swapped-in instance: restarted, with its state.
    unsafe { libc::kill(new as i32, libc::SIGKILL) };
    let start = Instant::now();
    let restarted = loop {
        let status = stack.running();
        let p = Launched::pid_of(&status, "attitude-control");
        if p != new {
            break status;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "never restarted");
        std::thread::sleep(Duration::from_millis(50));
    };
    let entry = restarted
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "attitude-control")
        .unwrap();
    assert_eq!(entry["restarts"], 1, "{restarted}");
    let summary = stack.stop();
    assert_eq!(summary["swaps"][0]["outcome"], "done", "{summary}");
    let restarts = summary["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 1, "{summary}");
    assert_eq!(restarts[0]["process"], "attitude-control");
    assert!(restarts[0]["death_to_first_output_ms"].as_f64().unwrap() > 0.0);
    // However late a stage was, no cycle got two commands: the swap's boundary is exact.
    assert_eq!(summary["duplicate_commands"], 0, "{summary}");
    assert!(summary["answered"].as_u64().unwrap() > 1000, "{summary}");
    assert_eq!(summary["down"].as_array().unwrap().len(), 0, "{summary}");
}

#[test]
fn bad_input_to_launch_and_swap_is_refused_and_changes_nothing_that_runs() {
    let stack = Launched::start("refuse", &config_dir());
    let before = stack.running();
    let ns = stack.namespace.clone();
    let refused = |args: &[&str], named: &str| {
        let output = voliro(args);
        assert!(!output.status.success(), "{args:?} was accepted");
        let stderr = stderr_of(&output);
        assert!(stderr.contains(named), "{args:?}: {stderr}");
    };
    refused(
        &["swap", "navigator", "--namespace", &ns],
        "no process \"navigator\"",
    );
    refused(
        &["swap", "simulator", "--namespace", &ns],
        "may not be hot-swapped",
    );
    refused(
        &[
            "swap",
            "allocator",
            "--namespace",
            &ns,
            "--binary",
            "/nonexistent/allocator",
        ],
        "not found",
    );
    refused(
        &[
            "swap",
            "allocator",
            "--namespace",
            &ns,
            "--config-dir",
            "/nonexistent",
        ],
        "not found",
    );
    refused(
        &["swap", "allocator", "--namespace", "nostack-here"],
        "no stack is running",
    );
    refused(
        &["launch", "--namespace", &ns, "--duration-s", "5"],
        "already runs",
    );
    // A second attitude-control started by hand beside the running one: it does not displace
    // the instance that flies (the fence names the holder), and exits with the reason.
    let stray = Command::new(bin_dir().join("attitude-control"))
        .args(["--namespace", &ns, "--config-dir"])
        .arg(config_dir())
        .args(["--instance-id", "4242"])
        .output()
        .unwrap();
    assert!(!stray.status.success(), "a second attitude-control started");
    let stray_log = stderr_of(&stray);
    assert!(stray_log.contains("holds control"), "{stray_log}");
    refused(
        &[
            "launch",
            "--scenario",
            "nowhere",
            "--namespace",
            "elsewhere",
            "--duration-s",
            "5",
        ],
        "nowhere.toml",
    );
    let bad = config_copy("bad-policy");
    let path = bad.join("stack.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        text.replacen(
            "count = 5, within_s = 10.0",
            "count = -1, within_s = 10.0",
            1,
        ),
    )
    .unwrap();
    let bad_dir = bad.to_str().unwrap();
    let launch_bad = |named: &str| {
        let args = [
            "launch",
            "--namespace",
            "elsewhere",
            "--config-dir",
            bad_dir,
            "--duration-s",
            "5",
        ];
        refused(&args, named);
    };
    launch_bad("count");
    let unknown_key = text.replacen(
        "hot_swap = true",
        "hot_swap = true\nswap_when = \"never\"",
        1,
    );
    std::fs::write(&path, unknown_key).unwrap();
    launch_bad("swap_when");
    // Nothing of that touched the stack: the same processes run, none restarted.
    let after = stack.running();
    for p in before.as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        assert_eq!(
            Launched::pid_of(&after, name),
            p["pid"].as_u64().unwrap(),
            "{name}"
        );
    }
    let summary = stack.stop();
    assert!(summary["swaps"].as_array().unwrap().is_empty(), "{summary}");
    assert!(
        summary["restarts"].as_array().unwrap().is_empty(),
        "{summary}"
    );
}

/// The simulator's cycle count in a status: the simulated time it has flown, ms.
/// Boot: every process runs, the vehicle stays disarmed for as long as nobody arms it.
#[test]
fn a_launched_stack_boots_disarmed_and_stays_there_until_an_operator_arms() {
    let stack = Launched::start("boot", &config_dir());
    stack.running();
    // Long past the old self-arm (0.23 s) and the mission's take-off (2 s).
    wait_until_simulated(&stack, 8_000);
    let sp = stack.setpoint();
    assert!(
        sp.contains("phase: Disarmed") && sp.contains("armed: 0"),
        "{sp}"
    );
    let summary = stack.stop();
    assert_eq!(summary["crashed"], false, "{summary}");
    let z = summary["final_position_m"][2].as_f64().unwrap();
    assert!(z > -0.2, "it left the ground: {summary}");
}

/// The operator's commands end to end on the command line: a refused arm with its reason,
/// take-off, hold, land, disarm, and the refusals that keep a flying vehicle up.
#[test]
fn arm_take_off_hold_land_and_disarm_from_the_command_line() {
    let stack = Launched::start("operator", &config_dir());
    stack.running();
    // At once: the estimate has not tracked long enough (or at all) yet.
    let (accepted, text) = stack.operate(&["arm"]);
    if !accepted {
        assert!(text.contains("arm refused: "), "{text}");
        let (_, disarm) = stack.operate(&["disarm"]);
        assert!(disarm.contains("already disarmed"), "{disarm}");
    } else {
        // A slow start let the dwell pass already: disarm again, on the ground.
        let (ok, text) = stack.operate(&["disarm"]);
        assert!(ok, "{text}");
    }
    let (ok, text) = stack.operate(&["takeoff", "--altitude-m", "99"]);
    assert!(!ok && text.contains("take-off refused"), "{text}");
    let start = Instant::now();
    loop {
        let (ok, text) = stack.operate(&["takeoff", "--altitude-m", "1.0"]);
        if ok {
            assert!(text.contains("taking off to 1 m"), "{text}");
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "{text}");
        std::thread::sleep(Duration::from_millis(200));
    }
    // 1 m above where it armed (z = -0.15 on the gear).
    let sp = stack.wait_for_setpoint(&["phase: Hold", "in_air: 1"]);
    assert!(sp.contains("-1.15"), "{sp}");
    for (args, refused) in [
        (&["disarm"][..], "disarm refused: in the air"),
        (&["kill"][..], "kill refused: in the air"),
    ] {
        let (ok, text) = stack.operate(args);
        assert!(!ok && text.contains(refused), "{args:?}: {text}");
    }
    let (ok, text) = stack.operate(&["hold"]);
    assert!(ok && text.contains("already holding"), "{text}");
    let (ok, text) = stack.operate(&["land"]);
    assert!(ok && text.contains("landing"), "{text}");
    stack.wait_for_setpoint(&["phase: Disarmed", "armed: 0", "in_air: 0"]);
    let (ok, text) = stack.operate(&["disarm"]);
    assert!(ok && text.contains("already disarmed"), "{text}");
    let summary = stack.stop();
    assert_eq!(summary["crashed"], false, "{summary}");
}

fn simulated_ms(status: &serde_json::Value) -> u64 {
    status
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "simulator")
        .and_then(|p| p["cycles"].as_u64())
        .unwrap()
}

/// Waits until the simulated vehicle has flown `ms` of simulated time.
fn wait_until_simulated(stack: &Launched, ms: u64) {
    let start = Instant::now();
    while simulated_ms(&stack.running_or_degraded()) < ms {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the flight never got there"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn without_its_commander_the_vehicle_holds_its_last_setpoint() {
    // The commander is not restarted: the stack flies on without it.
    let config = config_copy("no-commander");
    let path = config.join("stack.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let at = text.find("name = \"commander\"").unwrap();
    let (head, tail) = text.split_at(at);
    let tail = tail.replacen(
        "restart = \"on-failure\"\nrestart_limit = { count = 5, within_s = 10.0 }",
        "restart = \"never\"",
        1,
    );
    std::fs::write(&path, format!("{head}{tail}")).unwrap();
    let stack = Launched::start("orphan", &config);
    let status = stack.running();
    stack.arm();
    // Up at 1.5 m (the climb ends 5 s after the arm), then the commander dies.
    stack.wait_for_setpoint(&["phase: Mission", "position_m: [0.0, 0.0, -1.5]"]);
    let commander = Launched::pid_of(&status, "commander");
    unsafe { libc::kill(commander as i32, libc::SIGKILL) };
    wait_until_simulated(&stack, 11_000);
    let summary = stack.stop();
    assert_eq!(
        summary["down"],
        serde_json::json!(["commander"]),
        "{summary}"
    );
    assert_eq!(summary["crashed"], false, "{summary}");
    // Held at the last setpoint (1.5 m up); how precisely depends on the machine's load.
    let z = summary["final_position_m"][2].as_f64().unwrap();
    assert!((-2.0..=-1.0).contains(&z), "{summary}");
}

/// The figures of the notes: 60 s of hover in real time with one swap of attitude-control (at
/// about 20 s) and one SIGKILL of it (at about 40 s). It prints what the stack did and asserts
/// nothing that load could change. `tools/test -- --ignored sixty_seconds --nocapture`.
#[test]
#[ignore = "a one-minute real-time measurement: run it on a quiet machine"]
fn sixty_seconds_of_hover_with_a_swap_and_a_kill() {
    let stack = Launched::start("sixty", &config_dir());
    stack.running();
    stack.arm();
    let start = Instant::now();
    let at = |s: u64| {
        while start.elapsed() < Duration::from_secs(s) {
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    at(20);
    let ns = stack.namespace.clone();
    let swap = voliro(&["swap", "attitude-control", "--namespace", &ns, "--json"]);
    println!("swap: {}", String::from_utf8_lossy(&swap.stdout).trim());
    at(40);
    let pid = Launched::pid_of(&stack.running(), "attitude-control");
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    at(60);
    let summary = stack.stop();
    println!("{}", serde_json::to_string_pretty(&summary).unwrap());
    assert_eq!(summary["duplicate_commands"], 0);
}

#[test]
fn a_hung_process_is_found_killed_and_restarted_and_leaves_no_dead_node() {
    let stack = Launched::start("hang", &config_dir());
    let before = stack.running();
    let frozen = Launched::pid_of(&before, "allocator");
    // SIGSTOP: alive, holding its ports, answering nothing; its health falls silent.
    unsafe { libc::kill(frozen as i32, libc::SIGSTOP) };
    let start = Instant::now();
    loop {
        let status = stack.running();
        if Launched::pid_of(&status, "allocator") != frozen {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the hang was never found"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let ns = stack.namespace.clone();
    let summary = stack.stop();
    let hung: Vec<&serde_json::Value> = summary["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == "Hung")
        .collect();
    assert_eq!(hung.len(), 1, "{summary}");
    assert_eq!(hung[0]["process"], "allocator");
    assert!(
        hung[0]["detail"].as_str().unwrap().contains("silent"),
        "{summary}"
    );
    assert_eq!(summary["restarts"][0]["process"], "allocator", "{summary}");
    // The killed instance's node was cleaned up, and the rest stopped cleanly.
    let nodes = voliro(&["nodes", "--config-dir", config_dir().to_str().unwrap()]);
    let listing = String::from_utf8_lossy(&nodes.stdout);
    let suffix = format!("@{ns}");
    let left: Vec<&str> = listing.lines().filter(|l| l.contains(&suffix)).collect();
    assert!(left.is_empty(), "nodes left behind: {left:?}");
}
