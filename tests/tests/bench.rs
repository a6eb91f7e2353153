//! `voliro bench --quick`: every part runs and the report has its structure. No figure is
//! asserted (speed is the benchmark's business, not a test's); only what load cannot change:
//! which parts exist, that each measured something, and that the wake-up counts of the
//! mechanisms agree with how each works.

use voliro_system_tests::{json_of, scratch_dir, voliro};

#[test]
fn a_quick_bench_measures_every_part_and_writes_the_report() {
    let dir = scratch_dir("bench");
    let out = dir.join("BENCHMARKS.md");
    let output = voliro(&["bench", "--quick", "--json", "--out", out.to_str().unwrap()]);
    let report = json_of(&output);
    let list = |key: &str| {
        report[key]
            .as_array()
            .unwrap_or_else(|| panic!("`{key}` missing in {report}"))
            .clone()
    };

    // The baselines: three transports (the stack's with two wake-ups), back to back and at
    // 1 kHz, each where the scheduler puts it and on one CPU, each with cycles timed.
    let rings = list("rings");
    assert_eq!(rings.len(), 16, "{rings:?}");
    for placement in ["any", "one-cpu"] {
        assert_eq!(
            rings.iter().filter(|r| r["placement"] == placement).count(),
            8,
            "{rings:?}"
        );
    }
    for transport in ["futex", "uds", "stack"] {
        assert!(
            rings.iter().any(|r| r["transport"] == transport),
            "no {transport} ring"
        );
    }
    for ring in &rings {
        assert!(ring["cycles"].as_u64().unwrap() > 0, "{ring}");
        assert!(ring["cycle_us"]["p50"].as_f64().unwrap() > 0.0, "{ring}");
        assert_eq!(ring["stages"], 5);
    }

    // Lockstep with each wake-up mechanism, on one CPU and anywhere; the counts per step
    // follow the mechanism.
    let lockstep = list("lockstep");
    assert_eq!(lockstep.len(), 6, "{lockstep:?}");
    let anywhere = lockstep
        .iter()
        .find(|l| l["wakeup"] == "futex" && l["placement"] == "any")
        .expect("a lockstep run placed anywhere");
    let mechanism = |name: &str| {
        lockstep
            .iter()
            .find(|l| l["wakeup"] == name && l["placement"] == "one-cpu")
            .unwrap_or_else(|| panic!("no lockstep run with {name}"))
            .clone()
    };
    let futex = mechanism("futex");
    let eager = mechanism("iceoryx2-eager");
    let lazy = mechanism("iceoryx2");
    for run in [&futex, &eager, &lazy] {
        assert!(run["steps"].as_u64().unwrap() > 100, "{run}");
        assert!(run["wall_per_step_us"].as_f64().unwrap() > 0.0, "{run}");
        // The flight is the same: every mechanism publishes the same notifications.
        assert_eq!(
            run["steps"], futex["steps"],
            "the same flight, whatever wakes the processes"
        );
        let per_step = &run["wakeups_per_step"];
        // At least the chain's five hops, each a notification.
        assert!(per_step["notifications"].as_f64().unwrap() >= 5.0, "{run}");
        assert!(
            run["wakeups_per_step_by_process"]["estimator"].is_object(),
            "{run}"
        );
    }
    assert_eq!(
        anywhere["steps"], futex["steps"],
        "the same flight, wherever the processes run"
    );
    let listeners = |run: &serde_json::Value| {
        run["wakeups_per_step"]["listeners_notified"]
            .as_f64()
            .unwrap()
    };
    // A listener on every waking port reaches every listener a lazily created one does (and,
    // in practice, more: the ports lockstep never waits on have none).
    assert!(listeners(&eager) >= listeners(&lazy), "{eager} {lazy}");
    // The eager stack's listeners: one per waking port, 11 per step in the chain's topics.
    assert!(listeners(&eager) >= 10.0, "{eager}");
    // The doorbell makes a syscall only for a sleeper: never more than one per notification.
    let doorbell = &futex["wakeups_per_step"];
    assert!(
        doorbell["wake_syscalls"].as_f64().unwrap() <= doorbell["notifications"].as_f64().unwrap()
    );

    // Real time: with and without SCHED_FIFO, each with and without the hog; with
    // SCHED_FIFO on one CPU too.
    let realtime = list("realtime");
    assert_eq!(realtime.len(), 6, "{realtime:?}");
    assert_eq!(
        realtime
            .iter()
            .filter(|r| r["placement"] == "one-cpu")
            .count(),
        2,
        "{realtime:?}"
    );
    for run in &realtime {
        assert!(run["steps"].as_u64().unwrap() > 0, "{run}");
        assert!(
            run["chain_latency_us"]["p50"].as_f64().unwrap() > 0.0,
            "{run}"
        );
        let names: Vec<&str> = run["processes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["name"].as_str().unwrap())
            .collect();
        for process in ["simulator", "estimator", "allocator"] {
            assert!(names.contains(&process), "{process} not watched: {names:?}");
        }
    }

    let compute = list("compute");
    for call in [
        "allocation, unconstrained",
        "allocation, constrained",
        "EKF propagation",
        "EKF update",
        "position control",
        "attitude control",
    ] {
        assert!(
            compute
                .iter()
                .any(|c| c["name"].as_str().unwrap().starts_with(call)
                    && c["ns_per_call"].as_f64().unwrap() > 0.0),
            "no {call} in {compute:?}"
        );
    }
    let scale = list("scale");
    assert_eq!(
        scale
            .iter()
            .map(|s| s["simulations"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [1, 2, 1, 2]
    );
    let sizes = list("sizes");
    assert_eq!(
        sizes
            .iter()
            .map(|s| s["message_bytes"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [64, 65_536]
    );

    let markdown = std::fs::read_to_string(&out).expect("BENCHMARKS.md written");
    for section in [
        "# Benchmarks",
        "- Command: `",
        "- Machine: ",
        "## Baselines: a ring of five processes",
        "## The stack in lockstep",
        "## The stack in real time at 1 kHz",
        "## Compute per cycle",
        "## Several simulations at once",
        "## Message size over iceoryx2",
        "a `--quick` run",
    ] {
        assert!(markdown.contains(section), "no `{section}` in:\n{markdown}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
