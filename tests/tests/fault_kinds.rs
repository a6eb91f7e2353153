//! Every fault kind that `voliro fault --list` offers does what it says, and its effect shows in
//! the run's logs: a kind that is acknowledged and changes nothing is a lie to the person testing
//! with it. Each kind is injected into the lockstep hover at 10 s, and its case names where its
//! effect must appear: the consumer's log line, a counter in the recorded health, the reaction in
//! the run's JSON, the flight itself departing from the fault-free one at the fault's start (not
//! before), or the test elsewhere that covers it (the FC link's kinds need emulated hardware).
//! The table must cover the list: a new kind without a case fails here.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use voliro_system_tests::{bin_dir, config_copy, json_of, scratch_dir, Table};

/// Where a kind's effect must show.
#[derive(Debug, Clone, Copy)]
enum Effect {
    /// The run's JSON: the fault's `reaction` contains this.
    Reaction(&'static str),
    /// A process's log (`<process>.log`) contains this.
    Log(&'static str, &'static str),
    /// The recorded health of a process (flight.mcap, read with the Python `mcap` reader): the
    /// counter reached at least this.
    Health(&'static str, &'static str, f64),
    /// The supervisor's own log (voliro's stderr) contains this.
    Supervisor(&'static str),
    /// The lockstep run stops with an error containing this (a stage that never answers).
    RunStops(&'static str),
    /// This CSV departs from the fault-free flight's, first at or after the fault's start.
    Flight(&'static str),
    /// Covered by the named test, in another file.
    Elsewhere(&'static str),
}

struct Case {
    /// The target's pattern as `voliro fault --list` prints it.
    pattern: &'static str,
    kind: &'static str,
    target: &'static str,
    /// The `params` inline table's content, or "".
    params: &'static str,
    for_s: f64,
    effect: Effect,
}

const FAULT_AT_S: f64 = 10.0;

const fn case(
    pattern: &'static str,
    kind: &'static str,
    target: &'static str,
    params: &'static str,
    effect: Effect,
) -> Case {
    Case {
        pattern,
        kind,
        target,
        params,
        for_s: 1.0,
        effect,
    }
}

const MESSAGE: &str = "<process>:<topic>";
const PROCESS: &str = "<process>";
const MOCAP_PORT: &str = "estimator:sensors/mocap";

/// The kinds a process's ports apply, and the process kinds.
const PORT_AND_PROCESS_CASES: &[Case] = &[
    case(
        MESSAGE,
        "off",
        MOCAP_PORT,
        "",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        MESSAGE,
        "stuck",
        MOCAP_PORT,
        "",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        MESSAGE,
        "garbage",
        MOCAP_PORT,
        "",
        Effect::Log("estimator", "mocap pose refused"),
    ),
    case(
        MESSAGE,
        "wrong",
        MOCAP_PORT,
        "",
        Effect::Log("estimator", "refused a non-finite sample"),
    ),
    case(
        MESSAGE,
        "slow",
        MOCAP_PORT,
        "",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        MESSAGE,
        "delayed",
        MOCAP_PORT,
        "",
        Effect::Reaction("the estimator left Tracking"),
    ),
    // A dropped pose's stand-in repeats the last one, which the estimator refuses as not new.
    case(
        MESSAGE,
        "intermittent",
        MOCAP_PORT,
        "",
        Effect::Log("estimator", "reason=OutOfOrder"),
    ),
    // On a stream the copy is delivered: the estimator refuses the pose it has fused already.
    case(
        MESSAGE,
        "duplicate",
        MOCAP_PORT,
        "",
        Effect::Log("estimator", "reason=OutOfOrder"),
    ),
    // On a chain topic the port refuses the copy as a second answer to the cycle, and counts
    // it: one a cycle for the second.
    case(
        MESSAGE,
        "duplicate",
        "allocator:control/wrench_setpoint",
        "",
        Effect::Health("allocator", "duplicate_inputs", 1000.0),
    ),
    case(
        MESSAGE,
        "skew",
        MOCAP_PORT,
        "skew_s = 0.5",
        Effect::Log("estimator", "reason=AheadOfImu"),
    ),
    case(
        PROCESS,
        "crash",
        "position-control",
        "",
        Effect::Supervisor("restarted process=position-control"),
    ),
    // SIGSTOP for the fault's duration: in lockstep simulated time stops with the stage, so the
    // duration never ends and the run stops naming it (in real time the supervisor's hang
    // detection acts first: tests/tests/supervision.rs).
    case(
        PROCESS,
        "hang",
        "position-control",
        "",
        Effect::RunStops("`position-control` has not answered"),
    ),
    // 0.2 s of busy wait a cycle, for ten cycles: far beyond any cycle a loaded machine makes.
    Case {
        for_s: 0.01,
        ..case(
            PROCESS,
            "slow",
            "position-control",
            "extra_s = 0.2",
            Effect::Health("position-control", "max_cycle_compute_us", 200_000.0),
        )
    },
];

/// The simulated vehicle's and world's kinds.
const VEHICLE_CASES: &[Case] = &[
    case(
        "rotor-<1..6>",
        "off",
        "rotor-1",
        "",
        Effect::Reaction("the allocator allocates without rotor 1"),
    ),
    case(
        "rotor-<1..6>",
        "weak",
        "rotor-1",
        "thrust_scale = 0.5",
        Effect::Flight("ground_truth.csv"),
    ),
    case(
        "tilt-<1..6>",
        "stuck",
        "tilt-1",
        "",
        Effect::Flight("actuators.csv"),
    ),
    case(
        "tilt-<1..6>",
        "slow",
        "tilt-1",
        "rate_scale = 0.1",
        Effect::Flight("actuators.csv"),
    ),
    case(
        "tilt-<1..6>",
        "wrong",
        "tilt-1",
        "offset_rad = 0.2",
        Effect::Flight("ground_truth.csv"),
    ),
    case(
        "mocap",
        "off",
        "mocap",
        "",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        "mocap",
        "wrong",
        "mocap",
        "north_m = 0.5",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        "mocap",
        "delayed",
        "mocap",
        "extra_s = 0.2",
        Effect::Flight("estimate.csv"),
    ),
    case(
        "imu",
        "drift",
        "imu",
        "gyro_x_rad_s = 0.5",
        Effect::Reaction("the estimator left Tracking"),
    ),
    case(
        "imu",
        "noise",
        "imu",
        "gyro_std_rad_s = 0.5",
        Effect::Flight("estimate.csv"),
    ),
    case(
        "imu",
        "vibration",
        "imu",
        "accel_amplitude_m_s2 = 20.0, frequency_hz = 180.0",
        Effect::Flight("estimate.csv"),
    ),
    case(
        "imu",
        "stuck",
        "imu",
        "axis = 2",
        Effect::Reaction("the estimator left Tracking"),
    ),
    // Below gravity: every accelerometer reading on z saturates.
    case(
        "imu",
        "clip",
        "imu",
        "accel_range_m_s2 = 5.0",
        Effect::Flight("estimate.csv"),
    ),
    case(
        "wind",
        "on",
        "wind",
        "north_m_s = 3.0",
        Effect::Flight("ground_truth.csv"),
    ),
    case(
        "payload",
        "on",
        "payload",
        "mass_kg = 0.3, x_m = 0.1",
        Effect::Flight("ground_truth.csv"),
    ),
    case(
        "fc-link",
        "off",
        "fc-link",
        "",
        Effect::Elsewhere(
            "hardware.rs: fc_link_off_for_half_a_second_is_held_released_and_survived",
        ),
    ),
    case(
        "fc-link",
        "garbage",
        "fc-link",
        "",
        Effect::Elsewhere(
            "hardware.rs: a_garbage_burst_on_the_fc_link_is_counted_dropped_and_survived",
        ),
    ),
];

/// (pattern, kind) for every kind `voliro fault --list` prints.
fn listed_kinds() -> BTreeSet<(String, String)> {
    let output = Command::new(bin_dir().join("voliro"))
        .args(["fault", "--list"])
        .output()
        .unwrap();
    assert!(output.status.success(), "{output:?}");
    let mut kinds = BTreeSet::new();
    let mut pattern = None;
    for line in String::from_utf8_lossy(&output.stdout).lines() {
        if let Some(kind_line) = line.strip_prefix("  ") {
            if !kind_line.starts_with(' ') {
                let kind = kind_line.split_whitespace().next().unwrap().to_string();
                kinds.insert((pattern.clone().expect("a kind before any target"), kind));
            }
        } else if let Some((p, _)) = line.split_once("  (") {
            pattern = Some(p.to_string());
        }
    }
    assert!(kinds.len() > 20, "could not read the list: {kinds:?}");
    kinds
}

#[test]
fn every_listed_kind_has_a_case() {
    let listed = listed_kinds();
    let cased: BTreeSet<(String, String)> = PORT_AND_PROCESS_CASES
        .iter()
        .chain(VEHICLE_CASES)
        .map(|c| (c.pattern.to_string(), c.kind.to_string()))
        .collect();
    let missing: Vec<_> = listed.difference(&cased).collect();
    let unlisted: Vec<_> = cased.difference(&listed).collect();
    assert!(missing.is_empty(), "kinds without a case: {missing:?}");
    assert!(
        unlisted.is_empty(),
        "cases of kinds not listed: {unlisted:?}"
    );
}

/// Flies the hover with `case`'s fault (or none) on seed 7; returns voliro's output and the log
/// directory.
fn fly(config: &Path, name: &str, case: Option<&Case>) -> (Output, PathBuf) {
    let hover = std::fs::read_to_string(config.join("scenarios/hover.toml")).unwrap();
    let fault = case.map_or(String::new(), |c| {
        let params = if c.params.is_empty() {
            String::new()
        } else {
            format!("params = {{ {} }}\n", c.params)
        };
        format!(
            "\n[[fault]]\nat_s = {FAULT_AT_S}\nfor_s = {}\ntarget = \"{}\"\nkind = \"{}\"\n{params}",
            c.for_s, c.target, c.kind
        )
    });
    let scenario = format!("hover-kind-{name}");
    std::fs::write(
        config.join(format!("scenarios/{scenario}.toml")),
        format!("{hover}{fault}"),
    )
    .unwrap();
    let dir = scratch_dir(&format!("kind-{name}"));
    let output = Command::new(bin_dir().join("voliro"))
        .args(["sim", &scenario, "--seed", "7", "--json", "--log"])
        .arg(&dir)
        .arg("--config-dir")
        .arg(config)
        .output()
        .unwrap();
    (output, dir)
}

/// The largest value of each health counter of each process, from the recording.
fn recorded_health(dir: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/voliro/tests/mcap_check.py");
    let output = Command::new("python3")
        .arg(&script)
        .arg(dir.join("flight.mcap"))
        .arg("--health")
        .output()
        .expect("run python3");
    json_of(&output)
}

/// The first instant at which `file` differs between two runs, if it does.
fn first_difference_s(file: &str, a: &Path, b: &Path) -> Option<f64> {
    let (a, b) = (Table::read(&a.join(file)), Table::read(&b.join(file)));
    let t = a.column("t_s");
    a.rows
        .iter()
        .zip(&b.rows)
        .find(|(x, y)| x != y)
        .map(|(x, _)| x[t])
        .or_else(|| (a.rows.len() != b.rows.len()).then_some(f64::INFINITY))
}

fn check_all(cases: &[Case], tag: &str) {
    let config = config_copy(&format!("fault-kinds-{tag}"));
    let needs_baseline = cases.iter().any(|c| matches!(c.effect, Effect::Flight(_)));
    let baseline = needs_baseline.then(|| {
        let (output, dir) = fly(&config, &format!("{tag}-none"), None);
        json_of(&output);
        dir
    });
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        if let Effect::Elsewhere(test) = c.effect {
            eprintln!(
                "{} {} on {}: covered by {test}",
                c.pattern, c.kind, c.target
            );
            continue;
        }
        let name = format!("{tag}-{i}-{}", c.kind);
        let (output, dir) = fly(&config, &name, Some(c));
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        let found = match c.effect {
            Effect::RunStops(text) => {
                (!output.status.success() && stderr.contains(text)).then(|| text.to_string())
            }
            effect => {
                let json = json_of(&output);
                let fault = &json["faults"][0];
                assert_eq!(fault["acknowledged"], true, "{name}: {fault}");
                match effect {
                    Effect::Reaction(text) => {
                        let reaction = fault["reaction"].as_str().unwrap_or("");
                        reaction.contains(text).then(|| reaction.to_string())
                    }
                    Effect::Log(process, text) => {
                        let log = std::fs::read_to_string(dir.join(format!("{process}.log")))
                            .unwrap_or_default();
                        log.lines().find(|l| l.contains(text)).map(str::to_string)
                    }
                    Effect::Health(process, counter, at_least) => {
                        let value = recorded_health(&dir)[process][counter]
                            .as_f64()
                            .unwrap_or(0.0);
                        (value >= at_least).then(|| format!("{process} {counter} = {value}"))
                    }
                    Effect::Supervisor(text) => stderr
                        .lines()
                        .find(|l| l.contains(text))
                        .map(str::to_string),
                    Effect::Flight(file) => {
                        let base = baseline.as_ref().unwrap();
                        first_difference_s(file, &dir, base)
                            .filter(|t| *t >= FAULT_AT_S)
                            .map(|t| format!("{file} departs at {t} s"))
                    }
                    Effect::RunStops(_) | Effect::Elsewhere(_) => unreachable!(),
                }
            }
        };
        match found {
            Some(evidence) => eprintln!(
                "{} {} on {}: {}",
                c.pattern,
                c.kind,
                c.target,
                evidence.chars().take(200).collect::<String>()
            ),
            None => failures.push(format!(
                "{} {} on {}: no {:?} (logs in {})",
                c.pattern,
                c.kind,
                c.target,
                c.effect,
                dir.display()
            )),
        }
    }
    assert!(
        failures.is_empty(),
        "kinds without their effect:\n{}",
        failures.join("\n")
    );
}

#[test]
fn every_port_and_process_kind_shows_its_effect() {
    check_all(PORT_AND_PROCESS_CASES, "port");
}

#[test]
fn every_vehicle_kind_shows_its_effect() {
    check_all(VEHICLE_CASES, "vehicle");
}
