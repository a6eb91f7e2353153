//! Hot-swap and restart in lockstep: a process replaced or killed at a simulated instant, with
//! its state handed over by the runtime. With the same binary and config a swap is exact: the
//! flight's logs are byte-identical to the flight without it. A replacement that cannot take
//! over is refused and changes nothing. Everything here is a function of the seed and the
//! schedule, whatever the machine's load.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use voliro_system_tests::{
    bin_dir, config_copy, config_dir, differing_logs, json_of, number, recorded_publishers,
    scratch_dir, sim_output, Table,
};

const SEED: u64 = 2018;
/// Mid-flip: the pitch ramps from 90° to 180° between 14 s and 19 s.
const MID_FLIP_S: &str = "16.5";

/// The flight without any swap or kill, flown once per scenario for all the tests.
fn baseline(scenario: &'static str) -> &'static Path {
    static HOVER: OnceLock<PathBuf> = OnceLock::new();
    static FLIP: OnceLock<PathBuf> = OnceLock::new();
    let cell = match scenario {
        "hover" => &HOVER,
        "flip" => &FLIP,
        other => panic!("no baseline for {other}"),
    };
    cell.get_or_init(|| {
        let log = scratch_dir(&format!("baseline-{scenario}"));
        json_of(&sim_output(&config_dir(), scenario, SEED, &log, &[]));
        log
    })
}

/// Flies `scenario` with `extra` arguments; returns the JSON and the log directory.
fn fly(scenario: &str, tag: &str, extra: &[&str]) -> (serde_json::Value, PathBuf) {
    let log = scratch_dir(&format!("{scenario}-{tag}"));
    let json = json_of(&sim_output(&config_dir(), scenario, SEED, &log, extra));
    (json, log)
}

/// The one entry of `json[key]` (`swaps` or `kills`).
fn only<'a>(json: &'a serde_json::Value, key: &str) -> &'a serde_json::Value {
    let list = json[key]
        .as_array()
        .unwrap_or_else(|| panic!("no `{key}` in {json}"));
    assert_eq!(list.len(), 1, "{json}");
    &list[0]
}

fn swap_is_bumpless(scenario: &'static str, process: &str, at_s: &str) {
    let schedule = format!("{process}@{at_s}");
    let (json, log) = fly(scenario, &format!("swap-{process}"), &["--swap", &schedule]);
    let swap = only(&json, "swaps");
    assert_eq!(swap["process"], process, "{json}");
    assert_eq!(swap["outcome"], "done", "{json}");
    assert!(
        swap["new_pid"].as_u64() != swap["old_pid"].as_u64(),
        "{json}"
    );
    let at: f64 = at_s.parse().unwrap();
    assert_eq!(
        swap["cycle_stamp_ns"].as_u64(),
        Some((at * 1e9).round() as u64)
    );
    // The replacement is the process from then on.
    let new_pid = swap["new_pid"].as_u64();
    let listed = json["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == process)
        .and_then(|p| p["pid"].as_u64());
    assert_eq!(listed, new_pid, "{json}");
    // The old instance stopped by itself after the handover (not killed at the run's end).
    assert_eq!(swap["old_ending"], "exit code 0", "{json}");
    // What the consumers got: the old instance's outputs up to the handover, then the new
    // one's, in a newer epoch, with no cycle missing or answered twice, and nothing of the old
    // one after.
    let channel = match process {
        "estimator" => "/estimation/state",
        "commander" => "/control/pose_setpoint",
        "position-control" => "/control/force_setpoint",
        "attitude-control" => "/control/wrench_setpoint",
        "allocator" => "/actuators/command",
        other => panic!("no output channel known for {other}"),
    };
    let recorded = recorded_publishers(&log.join("flight.mcap"));
    let runs = recorded["runs"][channel]
        .as_array()
        .expect("a recorded channel");
    assert_eq!(runs.len(), 2, "{channel}: {runs:?}");
    let (old, new) = (&runs[0], &runs[1]);
    assert_ne!(old["publisher"][0], new["publisher"][0], "{runs:?}");
    assert!(
        new["publisher"][1].as_u64() > old["publisher"][1].as_u64(),
        "the new instance does not hold a newer epoch: {runs:?}"
    );
    assert_eq!(
        new["first_cycle_ns"].as_u64(),
        old["last_cycle_ns"].as_u64().map(|c| c + 1_000_000),
        "{runs:?}"
    );
    assert!(
        old["last_cycle_ns"].as_u64() >= swap["cycle_stamp_ns"].as_u64(),
        "{runs:?}"
    );
    let differing = differing_logs(baseline(scenario), &log);
    assert!(
        differing.is_empty(),
        "a swap of {process} at {at_s} s changed {differing:?}"
    );
}

#[test]
fn swapping_position_control_is_bumpless_in_hover_and_mid_flip() {
    swap_is_bumpless("hover", "position-control", "10");
    swap_is_bumpless("flip", "position-control", MID_FLIP_S);
}

#[test]
fn swapping_attitude_control_is_bumpless_in_hover_and_mid_flip() {
    swap_is_bumpless("hover", "attitude-control", "10");
    swap_is_bumpless("flip", "attitude-control", MID_FLIP_S);
}

#[test]
fn swapping_the_allocator_is_bumpless_in_hover_and_mid_flip() {
    swap_is_bumpless("hover", "allocator", "10");
    swap_is_bumpless("flip", "allocator", MID_FLIP_S);
}

#[test]
fn swapping_the_commander_keeps_the_mission_clock() {
    swap_is_bumpless("hover", "commander", "10");
}

/// Largest distance between the true positions of two flights, m.
fn max_truth_divergence_m(a: &Path, b: &Path) -> f64 {
    let (a, b) = (
        Table::read(&a.join("ground_truth.csv")),
        Table::read(&b.join("ground_truth.csv")),
    );
    assert_eq!(a.rows.len(), b.rows.len());
    let x = a.column("x_m");
    a.rows
        .iter()
        .zip(&b.rows)
        .map(|(r, s)| {
            (0..3)
                .map(|i| (r[x + i] - s[x + i]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn swapping_the_estimator_hands_over_its_state_but_not_its_latency_buffer() {
    let (json, log) = fly("hover", "swap-estimator", &["--swap", "estimator@10"]);
    assert_eq!(only(&json, "swaps")["outcome"], "done", "{json}");
    // The newest filter state and its covariance are handed over; the 0.5 s of older states
    // behind the latency compensation are not, so the first pose captured before the swap is
    // fused at the handed-over state. That changes the flight, by far less than a micrometre.
    let divergence = max_truth_divergence_m(baseline("hover"), &log);
    assert!(
        divergence < 1e-6,
        "the swap moved the vehicle by {divergence} m"
    );
    assert_eq!(json["crashed"], false);
}

#[test]
fn a_swap_to_other_gains_mid_flip_still_meets_the_flips_bars() {
    let gains = config_copy("softer-gains");
    let path = gains.join("position-control.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let softer = text.replace("kp_per_s2 = [6.0, 6.0, 8.0]", "kp_per_s2 = [4.5, 4.5, 6.0]");
    assert_ne!(
        text, softer,
        "position-control.toml has no kp_per_s2 line to change"
    );
    std::fs::write(&path, softer).unwrap();
    let schedule = format!("position-control@{MID_FLIP_S}");
    let gains_dir = gains.to_str().unwrap();
    let (json, log) = fly(
        "flip",
        "swap-gains",
        &["--swap", &schedule, "--swap-config-dir", gains_dir],
    );
    assert_eq!(only(&json, "swaps")["outcome"], "done", "{json}");
    assert_eq!(json["crashed"], false, "{json}");
    assert!(number(&json, "position_max_error_m") <= 0.10, "{json}");
    assert!(number(&json, "max_pitch_deg") >= 179.0, "{json}");
    assert!(number(&json, "final_pitch_deg").abs() <= 1.0, "{json}");
    // Other gains fly differently: the log shows the swap.
    assert!(!differing_logs(baseline("flip"), &log).is_empty());
}

/// An executable script in the scratch directory.
fn script(tag: &str, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = scratch_dir(tag).join("replacement");
    std::fs::write(&path, format!("#!/bin/sh\n{body}\n")).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

fn refused_swap_changes_nothing(tag: &str, binary: &Path, reason: &str) {
    let (json, log) = fly(
        "hover",
        tag,
        &[
            "--swap",
            "position-control@10",
            "--swap-binary",
            binary.to_str().unwrap(),
        ],
    );
    let swap = only(&json, "swaps");
    let outcome = swap["outcome"].as_str().unwrap();
    assert!(outcome.contains(reason), "{json}");
    // The old instance kept control: it is still the process.
    let listed = json["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "position-control")
        .and_then(|p| p["pid"].as_u64());
    assert_eq!(listed, swap["old_pid"].as_u64(), "{json}");
    let differing = differing_logs(baseline("hover"), &log);
    assert!(differing.is_empty(), "a refused swap changed {differing:?}");
}

#[test]
fn a_swap_to_a_build_that_exits_at_start_is_refused_and_changes_nothing() {
    let broken = script(
        "exits-at-start",
        "echo 'this build cannot start' >&2\nexit 3",
    );
    refused_swap_changes_nothing("swap-exits", &broken, "exit code 3");
}

#[test]
fn a_swap_to_a_build_that_publishes_nan_is_refused_in_shadow_and_changes_nothing() {
    // The real binary with a NaN injected into every force it publishes: what a broken build
    // would compute. The shadow check sees it before the replacement may take over.
    let real = bin_dir().join("position-control");
    let nan = script(
        "publishes-nan",
        &format!(
            "exec {} --fault wrong:control/force_setpoint \"$@\"",
            real.display()
        ),
    );
    refused_swap_changes_nothing("swap-nan", &nan, "non-finite");
}

#[test]
fn a_swap_to_a_replacement_that_never_answers_is_refused_at_its_ready_timeout() {
    // What a hung build, or one of another interface version (its messages go to services
    // of another name), looks like to the supervisor: silence.
    let hung = script("never-answers", "exec sleep 1000");
    refused_swap_changes_nothing("swap-hung", &hung, "did not stand by within 5 s");
}

#[test]
fn a_swap_to_another_process_binary_is_refused_by_name() {
    let other = bin_dir().join("attitude-control");
    refused_swap_changes_nothing(
        "swap-other",
        &other,
        "names itself \"attitude-control\", not \"position-control\"",
    );
}

/// Kills `process` in hover at 10 s; returns the JSON and the log directory.
fn kill(process: &str) -> (serde_json::Value, PathBuf) {
    let schedule = format!("{process}@10");
    let (json, log) = fly("hover", &format!("kill-{process}"), &["--kill", &schedule]);
    let kill = only(&json, "kills");
    assert_eq!(kill["outcome"], "done", "{json}");
    assert!(
        kill["duration_ms"].as_f64().is_some_and(|ms| ms > 0.0),
        "{json}"
    );
    assert_eq!(json["crashed"], false, "{json}");
    (json, log)
}

#[test]
fn a_killed_control_stage_resumes_from_its_state_and_the_flight_is_unchanged() {
    for process in [
        "position-control",
        "attitude-control",
        "allocator",
        "commander",
    ] {
        let (_, log) = kill(process);
        let differing = differing_logs(baseline("hover"), &log);
        assert!(
            differing.is_empty(),
            "a SIGKILL of {process} and its restart changed {differing:?}"
        );
    }
}

#[test]
fn a_killed_estimator_resumes_from_its_newest_state() {
    let (_, log) = kill("estimator");
    let divergence = max_truth_divergence_m(baseline("hover"), &log);
    assert!(
        divergence < 1e-6,
        "the restart moved the vehicle by {divergence} m"
    );
}

/// Two deaths in one instant: each dead member's state is taken before either's cleanup, so
/// both resume where they stopped (the finding: the second's state was cleaned up with the
/// first's restart, and a fresh commander flew from the ground keyframe).
#[test]
fn two_processes_killed_at_once_both_resume_from_their_own_state() {
    for pair in [["estimator", "commander"], ["commander", "allocator"]] {
        let schedule: Vec<String> = pair.iter().map(|p| format!("{p}@10")).collect();
        let (json, log) = fly(
            "hover",
            &format!("kill-{}-{}", pair[0], pair[1]),
            &["--kill", &schedule[0], "--kill", &schedule[1]],
        );
        let kills = json["kills"].as_array().expect("kills");
        assert_eq!(kills.len(), 2, "{json}");
        assert!(kills.iter().all(|k| k["outcome"] == "done"), "{json}");
        assert_eq!(json["zero_thrust_cycles_in_air"], 0, "{json}");
        for process in pair {
            let restarted = std::fs::read_dir(&log)
                .unwrap()
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .find(|n| n.starts_with(&format!("{process}-")) && n.ends_with(".log"))
                .unwrap_or_else(|| panic!("no restarted {process} log in {}", log.display()));
            let text = std::fs::read_to_string(log.join(&restarted)).unwrap();
            assert!(
                text.contains("resumed from the previous instance's state")
                    && text.contains("resumed_after_cycle_ns=10000000000"),
                "{process} did not resume from cycle 10 s: {restarted}"
            );
        }
        // The estimator's latency buffer is not handed over (1e-13 m); nothing else moves.
        let divergence = max_truth_divergence_m(baseline("hover"), &log);
        assert!(
            divergence < 1e-6,
            "{pair:?} moved the vehicle by {divergence} m"
        );
    }
}

#[test]
fn a_schedule_that_makes_no_sense_is_refused_before_anything_starts() {
    let log = scratch_dir("bad-schedule");
    for (extra, named) in [
        (vec!["--swap", "navigator@10"], "no process \"navigator\""),
        (vec!["--swap", "simulator@10"], "hot_swap"),
        (vec!["--kill", "allocator@99"], "inside the flight"),
        (vec!["--kill", "allocator"], "<process>@<t_s>"),
        (
            vec!["--swap", "allocator@10", "--realtime"],
            "lockstep only",
        ),
        (
            vec![
                "--swap",
                "allocator@10",
                "--swap-binary",
                "/nonexistent/allocator",
            ],
            "not found",
        ),
    ] {
        let output = sim_output(&config_dir(), "hover", SEED, &log, &extra);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{extra:?} was accepted");
        assert!(stderr.contains(named), "{extra:?}: {stderr}");
        // Refused before anything started: no process logs were written.
        assert!(
            !log.join("simulator.log").exists(),
            "{extra:?} started the stack"
        );
    }
}

#[test]
fn a_swap_to_a_controller_that_cannot_take_the_state_is_refused_and_changes_nothing() {
    // A plant 10% heavier than the controllers think: at 10 s the external-force observer
    // holds about 2.9 N up (without it, the position integral about 1 m/s²). A replacement
    // whose limits are lower cannot continue from either.
    let plant = config_copy("heavier-plant");
    let path = plant.join("simulator.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, text.replace("mass_scale = 1.0", "mass_scale = 1.1")).unwrap();
    let tight = config_copy("tight-integral");
    std::fs::copy(&path, tight.join("simulator.toml")).unwrap();
    let gains = tight.join("position-control.toml");
    let text = std::fs::read_to_string(&gains).unwrap();
    let tighter = text
        .replace("integral_limit_m_s2 = 2.0", "integral_limit_m_s2 = 0.2")
        .replace(
            "external_force_limit_n = 15.0",
            "external_force_limit_n = 1.0",
        );
    assert_ne!(text, tighter);
    std::fs::write(&gains, tighter).unwrap();
    let without = scratch_dir("heavier-without");
    json_of(&sim_output(&plant, "hover", SEED, &without, &[]));
    let with = scratch_dir("heavier-with");
    let json = json_of(&sim_output(
        &plant,
        "hover",
        SEED,
        &with,
        &[
            "--swap",
            "position-control@10",
            "--swap-config-dir",
            tight.to_str().unwrap(),
        ],
    ));
    let outcome = only(&json, "swaps")["outcome"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(outcome.contains("cannot take the state"), "{json}");
    assert!(outcome.contains("beyond this controller's limit"), "{json}");
    let differing = differing_logs(&without, &with);
    assert!(differing.is_empty(), "a refused swap changed {differing:?}");
}
