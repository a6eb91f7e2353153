//! The stack as system services: the units `voliro systemd` writes pass `systemd-analyze
//! verify`; a service tells systemd READY=1 once it runs and WATCHDOG=1 only while it cycles;
//! and no other user can open the stack's iceoryx2 services.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use voliro_runtime::prelude::*;
use voliro_system_tests::{bin_dir, config_dir, scratch_dir};

#[test]
fn the_generated_units_pass_systemd_analyze_verify() {
    let out = scratch_dir("units");
    // The vehicle's set with its ground link (an optional process), and the simulated one.
    for (hardware, with) in [("real", Some("gcs-bridge")), ("simulated", None)] {
        let dir = out.join(hardware);
        let status = Command::new(bin_dir().join("voliro"))
            .args(["systemd", "--out"])
            .arg(&dir)
            .arg("--bin-dir")
            .arg(bin_dir().canonicalize().unwrap())
            .arg("--install-config-dir")
            .arg(config_dir().canonicalize().unwrap())
            .args(["--hardware", hardware, "--config-dir"])
            .arg(config_dir())
            .args(with.map(|w| ["--with", w]).into_iter().flatten())
            .status()
            .unwrap();
        assert!(status.success());
        let units: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.extension()
                    .is_some_and(|e| e == "service" || e == "target")
            })
            .collect();
        // Every process of the selection (with the ground link on the vehicle), the keeper
        // and the target.
        let expected = if hardware == "real" { 10 } else { 8 };
        assert_eq!(units.len(), expected, "{units:?}");
        let verify = Command::new("systemd-analyze")
            .arg("verify")
            .args(&units)
            .output()
            .expect(
                "systemd-analyze not found: install Debian's `systemd` package (tools/test does)",
            );
        let stderr = String::from_utf8_lossy(&verify.stderr);
        assert!(verify.status.success(), "{hardware}: {stderr}");
        // What verify tolerates but the vehicle must not: a unit that runs as root.
        for unit in &units {
            let text = std::fs::read_to_string(unit).unwrap();
            assert!(!text.contains("User=root"), "{}", unit.display());
        }
    }
}

/// Datagrams on the test's notification socket, as text.
fn next_notification(socket: &UnixDatagram) -> Option<String> {
    let mut buffer = [0u8; 512];
    match socket.recv(&mut buffer) {
        Ok(n) => Some(String::from_utf8_lossy(&buffer[..n]).into_owned()),
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => None,
        Err(e) if e.kind() == std::io::ErrorKind::TimedOut => None,
        Err(e) => panic!("notification socket: {e}"),
    }
}

#[test]
fn a_service_says_ready_and_pings_the_watchdog_while_its_loop_runs_inputs_or_not() {
    let dir = scratch_dir("notify");
    let socket_path = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let namespace = format!("notify{}", std::process::id());
    // A 200 ms watchdog: the runtime pings at most every 100 ms, on every turn of its loop.
    let mut service = Command::new(bin_dir().join("commander"))
        .args([
            "--scenario",
            "hover",
            "--namespace",
            &namespace,
            "--config-dir",
        ])
        .arg(config_dir())
        .env("NOTIFY_SOCKET", &socket_path)
        .env("WATCHDOG_USEC", "200000")
        .env_remove("WATCHDOG_PID")
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut received: Vec<String> = Vec::new();
    let start = Instant::now();
    while !received.iter().any(|m| m.contains("READY=1")) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no READY=1: {received:?}"
        );
        received.extend(next_notification(&socket));
    }
    // No IMU sample ever comes (a producer stalled at boot, as the ESC bridge waiting for the
    // FC link): the loop still runs, so the watchdog is pinged and systemd kills nothing.
    let mut pings = 0;
    let start = Instant::now();
    while pings < 3 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "too few pings without input: {pings}"
        );
        if let Some(m) = next_notification(&socket) {
            pings += m.matches("WATCHDOG=1").count();
        }
    }
    // The loop itself stops (SIGSTOP, as a hung process): no more pings, so systemd's
    // watchdog would fire. At most the one already in the socket's queue is read.
    unsafe { libc::kill(service.id() as i32, libc::SIGSTOP) };
    while next_notification(&socket).is_some() {}
    let mut after = 0;
    let quiet_from = Instant::now();
    while quiet_from.elapsed() < Duration::from_secs(2) {
        if let Some(m) = next_notification(&socket) {
            after += m.matches("WATCHDOG=1").count();
        }
    }
    assert_eq!(after, 0, "pings from a stopped loop");
    unsafe { libc::kill(service.id() as i32, libc::SIGCONT) };
    unsafe { libc::kill(service.id() as i32, libc::SIGTERM) };
    let status = service.wait().unwrap();
    assert!(status.success(), "{status}");
}

/// The uid and gid of `nobody`.
const NOBODY: u32 = 65534;

/// Starts `program` as `nobody` (the test must run as root).
fn as_nobody(program: &Path, args: &[&str]) -> std::process::Child {
    use std::os::unix::process::CommandExt;
    let mut command = Command::new(program);
    command.args(args);
    // SAFETY: setgid/setuid are async-signal-safe; they change only the child.
    unsafe {
        command.pre_exec(|| {
            if libc::setgroups(0, std::ptr::null()) != 0
                || libc::setgid(NOBODY) != 0
                || libc::setuid(NOBODY) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn another_user_cannot_open_the_stacks_services() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: switching to another user needs root (CI runs as root)");
        return;
    }
    // A copy of the binary and config that `nobody` may read, so that what fails is the bus.
    let dir = scratch_dir("other-user");
    let voliro = dir.join("voliro");
    std::fs::copy(bin_dir().join("voliro"), &voliro).unwrap();
    let config = dir.join("config");
    std::fs::create_dir_all(&config).unwrap();
    std::fs::copy(
        config_dir().join("iceoryx2.toml"),
        config.join("iceoryx2.toml"),
    )
    .unwrap();
    std::fs::copy(config_dir().join("stack.toml"), config.join("stack.toml")).unwrap();
    let open_up = |p: &Path, mode: u32| {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
    };
    for p in [&dir, &config] {
        open_up(p, 0o755);
    }
    open_up(&voliro, 0o755);
    for f in ["iceoryx2.toml", "stack.toml"] {
        open_up(&config.join(f), 0o644);
    }
    // The stack: a publisher of this user's, as every process of the stack is.
    let namespace = format!("private{}", std::process::id());
    let bus = Bus::open("owner", &ServiceArgs::new(config_dir(), namespace.clone())).unwrap();
    let mut imu = bus.publisher(interfaces::IMU).unwrap();
    imu.publish(interfaces::ImuSample::default(), 1, 1).unwrap();
    // Its owner can listen to it (the check below would pass for any failure otherwise).
    let listen = |config: &Path| {
        vec![
            "listener".to_string(),
            "sensors/imu".into(),
            "--namespace".into(),
            namespace.clone(),
            "--timeout-s".into(),
            "3".into(),
            "--config-dir".into(),
            config.display().to_string(),
        ]
    };
    let own_args = listen(&config);
    let own_args: Vec<&str> = own_args.iter().map(String::as_str).collect();
    let own = Command::new(&voliro)
        .args(&own_args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let other = as_nobody(&voliro, &own_args);
    // The listeners wait for samples: keep publishing until both have ended.
    let mut own = Some(own);
    let mut own_output = None;
    let mut other = Some(other);
    let mut other_output = None;
    let mut k = 2;
    let start = Instant::now();
    while own.is_some() || other.is_some() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the listeners never ended"
        );
        imu.publish(interfaces::ImuSample::default(), k, k).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(5));
        for (child, output) in [(&mut own, &mut own_output), (&mut other, &mut other_output)] {
            if child
                .as_mut()
                .is_some_and(|c| c.try_wait().unwrap().is_some())
            {
                *output = Some(child.take().unwrap().wait_with_output().unwrap());
            }
        }
    }
    let publishing = (own_output.unwrap(), other_output.unwrap());
    let (own, other) = publishing;
    assert!(
        own.status.success(),
        "the owner could not listen: {}",
        String::from_utf8_lossy(&own.stderr)
    );
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(
        !other.status.success(),
        "nobody listened to the stack's IMU"
    );
    // iceoryx2 refuses it its node already (its directories are the owner's; it reports an
    // InternalError), so nothing of the stack is reachable through the bus.
    assert!(
        stderr.contains("cannot create the iceoryx2 node")
            || stderr.contains("Permission")
            || stderr.contains("cannot open service"),
        "nobody failed, but not on the bus: {stderr}"
    );
    // Nor around it: the shared memory behind every service is the owner's alone, and opening
    // any of it as nobody is refused by the kernel. The one exception is iceoryx2's node
    // counter (`*.global_mgmt`), which iceoryx2 0.10 opens to every user on purpose, so that
    // users can share a domain; it holds a counter for node ids, none of the stack's data.
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.starts_with("iox2_") && !name.ends_with(".global_mgmt"))
        .map(|name| format!("/dev/shm/{name}"))
        .collect();
    assert!(!shm.is_empty(), "no iceoryx2 shared memory found");
    // (Other tests' stacks come and go meanwhile: a file that vanished is not counted.)
    for path in &shm {
        use std::os::unix::fs::PermissionsExt;
        let Ok(meta) = std::fs::metadata(path) else {
            continue;
        };
        let mode = meta.permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{path} is open to others: {mode:o}");
    }
    let probe = "import os, sys\n\
                 refused, vanished, opened = 0, 0, []\n\
                 for p in sys.argv[1:]:\n    \
                     try:\n        os.close(os.open(p, os.O_RDONLY)); opened.append(p)\n    \
                     except PermissionError: refused += 1\n    \
                     except FileNotFoundError: vanished += 1\n\
                 print(refused, vanished, opened); sys.exit(1 if opened else 0)";
    let mut args = vec!["python3", "-c", probe];
    args.extend(shm.iter().map(String::as_str));
    let output = as_nobody(Path::new("/usr/bin/env"), &args)
        .wait_with_output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "nobody opened the stack's memory: {stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The probe really tried (an interpreter nobody cannot run would pass too): this test's
    // own stack's files, at least, were there and refused.
    let counts: Vec<usize> = stdout
        .split_whitespace()
        .take(2)
        .map(|n| n.parse().unwrap())
        .collect();
    assert!(counts[0] >= 1, "nothing was refused: {stdout}");
    assert_eq!(counts[0] + counts[1], shm.len(), "{stdout}");
}

/// As under systemd: `voliro keeper` beside a position-control started with --resume, which is
/// killed and started again, as systemd would. `keeper_dies`: the keeper is SIGKILLed after it
/// kept the dead instance's state, and started again before the new instance. `gap_ns`: how much
/// later, on the stack clock, the new instance's first cycle comes. Returns the cycle the new
/// instance resumed after (0: from its initial state) and the last one the dead one answered.
fn restart_beside_the_keeper(tag: &str, keeper_dies: bool, gap_ns: u64) -> (u64, u64) {
    let namespace = format!("keeper{tag}{}", std::process::id());
    let state_dir = std::env::temp_dir().join(format!("voliro-test-kept-{namespace}"));
    let _ = std::fs::remove_dir_all(&state_dir);
    let spawn = |program: &str, args: &[&str]| {
        Command::new(bin_dir().join(program))
            .args(args)
            .args(["--namespace", &namespace, "--config-dir"])
            .arg(config_dir())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let state_dir_arg = state_dir.display().to_string();
    let keeper_args = ["keeper", "--state-dir", &state_dir_arg];
    let mut keeper = spawn("voliro", &keeper_args);
    // The wait for a kept state ends when it arrives: a long bound costs nothing.
    let args = [
        "--resume",
        "--handover-timeout-s",
        "20",
        "--kept-state-max-age-s",
        "1",
    ];
    let mut first = spawn("position-control", &args);
    let bus = Bus::open(
        "keeper-test",
        &ServiceArgs::new(config_dir(), namespace.clone()),
    )
    .unwrap();
    let mut estimates = bus.publisher(interfaces::STATE_ESTIMATE).unwrap();
    let mut setpoints = bus.publisher(interfaces::POSE_SETPOINT).unwrap();
    let mut forces = bus.subscriber(interfaces::FORCE_SETPOINT, 256).unwrap();
    let mut health = bus.subscriber(interfaces::HEALTH, 256).unwrap();
    // One cycle: the setpoint 0.2 m north of a tracking estimate, so the integral grows.
    let mut cycle_ns = 1_000_000u64;
    let mut step = |cycle_ns: u64| {
        let setpoint = interfaces::PoseSetpoint {
            position_m: [0.2, 0.0, -1.5],
            attitude_q_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        setpoints.publish(setpoint, cycle_ns, cycle_ns).unwrap();
        let estimate = interfaces::StateEstimate {
            status: interfaces::EstimatorStatus::Tracking,
            position_m: [0.0, 0.0, -1.5],
            attitude_q_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        estimates.publish(estimate, cycle_ns, cycle_ns).unwrap();
    };
    let start = Instant::now();
    let mut answered = 0;
    while answered < 300 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "position-control never answered"
        );
        step(cycle_ns);
        cycle_ns += 1_000_000;
        std::thread::sleep(Duration::from_millis(1));
        forces.receive_each(|_| answered += 1).unwrap();
    }
    let last_answered = forces.latest().unwrap().header.cycle_stamp_ns;
    unsafe { libc::kill(first.id() as i32, libc::SIGKILL) };
    first.wait().unwrap();
    // The keeper sees the state stop, and offers it and writes it down: waited for on the
    // file, not on a clock, so that a loaded machine cannot kill the keeper before it wrote.
    let kept_file = state_dir.join("position-control.state");
    let start = Instant::now();
    while !kept_file.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the keeper never kept the state"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    if keeper_dies {
        unsafe { libc::kill(keeper.id() as i32, libc::SIGKILL) };
        keeper.wait().unwrap();
        keeper = spawn("voliro", &keeper_args);
    }
    let mut second = spawn("position-control", &args);
    // Its first cycle comes `gap_ns` after the dead one's last.
    cycle_ns += gap_ns;
    let start = Instant::now();
    let resumed = loop {
        step(cycle_ns);
        cycle_ns += 1_000_000;
        let mut resumed = None;
        health
            .receive_each(|h| {
                let name = voliro_runtime::text::text(&h.name);
                if name == "position-control" && h.pid == second.id() && h.cycles > 0 {
                    resumed = Some(h.resumed_after_cycle_ns);
                }
            })
            .unwrap();
        if let Some(r) = resumed {
            break r;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the new instance never ran a cycle"
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    for child in [&mut second, &mut keeper] {
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        assert!(child.wait().unwrap().success());
    }
    let _ = std::fs::remove_dir_all(&state_dir);
    (resumed, last_answered)
}

/// It resumed after the last cycle the dead one answered (its state of that cycle went out
/// right after its force).
fn assert_resumed_where_it_stopped(resumed: u64, last_answered: u64) {
    assert!(
        resumed == last_answered || resumed + 1_000_000 == last_answered,
        "resumed after {resumed} ns, the dead instance answered up to {last_answered} ns"
    );
}

#[test]
fn a_process_restarted_without_a_supervisor_resumes_from_the_state_the_keeper_kept() {
    let (resumed, last_answered) = restart_beside_the_keeper("plain", false, 0);
    assert_resumed_where_it_stopped(resumed, last_answered);
}

#[test]
fn the_keepers_own_death_loses_no_state() {
    let (resumed, last_answered) = restart_beside_the_keeper("death", true, 0);
    assert_resumed_where_it_stopped(resumed, last_answered);
}

#[test]
fn a_kept_state_older_than_the_limit_is_refused_and_the_process_starts_afresh() {
    // 5 s of stack time pass between the dead instance's last cycle and the new one's first:
    // the state (limit 1 s) belongs to a vehicle that has moved on.
    let (resumed, _) = restart_beside_the_keeper("stale", false, 5_000_000_000);
    assert_eq!(resumed, 0, "it resumed from a 5 s old state");
}
