//! Lockstep makes a run a function of its seed: the same seed gives identical logs whatever
//! the machine's load; another seed does not.

use voliro_system_tests::{config_dir, fly, json_of, scratch_dir, sim_output};

const LOGS: [&str; 4] = [
    "ground_truth.csv",
    "setpoint.csv",
    "estimate.csv",
    "actuators.csv",
];

#[test]
fn same_seed_same_logs_other_seed_other_logs() {
    let (_, first) = fly("hover", 7, "repeat-a");
    let (_, second) = fly("hover", 7, "repeat-b");
    let (_, other) = fly("hover", 8, "repeat-c");
    for name in LOGS {
        let a = std::fs::read(first.join(name)).unwrap();
        let b = std::fs::read(second.join(name)).unwrap();
        assert!(a.len() > 1000, "{name} is nearly empty");
        assert!(a == b, "{name} differs between two runs with seed 7");
    }
    let a = std::fs::read(first.join("ground_truth.csv")).unwrap();
    let c = std::fs::read(other.join("ground_truth.csv")).unwrap();
    assert!(
        a != c,
        "seed 8 gave the same truth as seed 7: the seed is not used"
    );
}

/// Where the processes run (all on one CPU, the lockstep default, or anywhere) changes how
/// long a run takes, never what it computes. (How runs at once spread over the CPUs is
/// `voliro_supervisor::placement`'s unit test: here other tests' runs hold CPUs too.)
#[test]
fn placement_changes_no_byte() {
    let anywhere_dir = scratch_dir("hover-placement-any");
    let one_dir = scratch_dir("hover-placement-one");
    let (anywhere, one) = std::thread::scope(|s| {
        let a = s.spawn(|| {
            sim_output(
                &config_dir(),
                "hover",
                7,
                &anywhere_dir,
                &["--placement", "any"],
            )
        });
        let b = s.spawn(|| {
            sim_output(
                &config_dir(),
                "hover",
                7,
                &one_dir,
                &["--placement", "one-cpu"],
            )
        });
        (json_of(&a.join().unwrap()), json_of(&b.join().unwrap()))
    });
    assert_eq!(anywhere["placement"], "any");
    assert!(anywhere["cpu"].is_null(), "{anywhere}");
    assert_eq!(one["placement"], "one-cpu");
    assert!(one["cpu"].is_u64(), "{one}");
    for name in LOGS {
        let a = std::fs::read(anywhere_dir.join(name)).unwrap();
        let b = std::fs::read(one_dir.join(name)).unwrap();
        assert!(a.len() > 1000, "{name} is nearly empty");
        assert!(a == b, "{name} differs between placements");
    }
}
