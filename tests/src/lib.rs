//! Helpers for the end-to-end tests: find the built binaries, run `voliro`, read its JSON, and
//! read the CSV logs with a parser of our own (independent of the one `voliro` uses).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub mod ground_link;

/// The directory holding the built binaries: the test executable lives in `<dir>/deps/`.
pub fn bin_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("VOLIRO_BIN_DIR") {
        return PathBuf::from(dir);
    }
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable is in <target>/<profile>/deps")
        .to_path_buf();
    assert!(
        dir.join("voliro").is_file(),
        "{} has no `voliro` binary: run `cargo build --release --workspace` first (tools/test does)",
        dir.display()
    );
    dir
}

/// The checkout's `config/` directory.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// A fresh scratch directory for one test.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("voliro-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A copy of the checkout's config directory that a test may change, in its scratch directory.
pub fn config_copy(name: &str) -> PathBuf {
    let dir = scratch_dir(name).join("config");
    voliro_runtime::config::copy_dir(&config_dir(), &dir).expect("copy the config");
    dir
}

/// Runs `voliro` with `args` and the checkout's config.
pub fn voliro(args: &[&str]) -> Output {
    voliro_with_config(&config_dir(), args)
}

/// Runs `voliro` with `args` and the config in `config`.
pub fn voliro_with_config(config: &Path, args: &[&str]) -> Output {
    Command::new(bin_dir().join("voliro"))
        .args(args)
        .arg("--config-dir")
        .arg(config)
        .output()
        .expect("run voliro")
}

/// The last line of stdout, parsed as JSON; panics with stderr if the command failed.
pub fn json_of(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "voliro failed ({}):\n{stderr}",
        output.status
    );
    let last = stdout
        .lines()
        .last()
        .unwrap_or_else(|| panic!("no output; stderr:\n{stderr}"));
    serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {last}"))
}

/// The number `key` of a JSON object; panics naming the key if it is missing.
pub fn number(json: &serde_json::Value, key: &str) -> f64 {
    json[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` missing or not a number in {json}"))
}

/// The flip's own bar, on any machine: upside down (pitch 180° within 1°), back to level
/// within 1°, and at most `max_error_m` off the setpoint.
pub fn check_flip_over_and_back(json: &serde_json::Value, max_error_m: f64) {
    assert!(
        number(json, "position_max_error_m") <= max_error_m,
        "{json}"
    );
    assert!(
        (number(json, "max_pitch_deg") - 180.0).abs() <= 1.0,
        "the flip did not reach 180°: {json}"
    );
    assert!(
        number(json, "final_pitch_deg").abs() <= 1.0,
        "it did not come back: {json}"
    );
}

/// A TOML file of a config directory, parsed.
pub fn toml_in(config: &Path, file: &str) -> toml::Table {
    let path = config.join(file);
    toml::from_str(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{file}: {e}")))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
}

/// Flies `scenario` with logs in a scratch directory and returns (JSON, log dir).
pub fn fly(scenario: &str, seed: u64, tag: &str) -> (serde_json::Value, PathBuf) {
    let dir = scratch_dir(&format!("{scenario}-{tag}"));
    (fly_with(&config_dir(), scenario, seed, &dir), dir)
}

/// Flies `scenario` with the config in `config`, logs in `log`, and returns its JSON.
pub fn fly_with(config: &Path, scenario: &str, seed: u64, log: &Path) -> serde_json::Value {
    json_of(&sim_output(config, scenario, seed, log, &[]))
}

/// Runs `voliro sim scenario` with `extra` arguments, logs in `log`; returns its output.
pub fn sim_output(config: &Path, scenario: &str, seed: u64, log: &Path, extra: &[&str]) -> Output {
    let seed = seed.to_string();
    let log = log.to_str().expect("utf-8 path");
    let mut args = vec!["sim", scenario, "--seed", &seed, "--log", log, "--json"];
    args.extend_from_slice(extra);
    voliro_with_config(config, &args)
}

/// The flight logs `voliro sim --log` writes.
pub const FLIGHT_LOGS: [&str; 4] = [
    "ground_truth.csv",
    "setpoint.csv",
    "estimate.csv",
    "actuators.csv",
];

/// The flight logs of `a` and `b` that differ (byte for byte).
pub fn differing_logs(a: &Path, b: &Path) -> Vec<&'static str> {
    FLIGHT_LOGS
        .into_iter()
        .filter(|name| {
            let read = |dir: &Path| {
                std::fs::read(dir.join(name))
                    .unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()))
            };
            let first = read(a);
            assert!(first.len() > 1000, "{name} is nearly empty");
            first != read(b)
        })
        .collect()
}

/// A CSV file as its header and rows of numbers.
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    pub fn read(path: &Path) -> Table {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap_or_else(|| panic!("{} is empty", path.display()))
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let rows = lines
            .enumerate()
            .map(|(i, line)| {
                line.split(',')
                    .map(|v| {
                        v.trim().parse::<f64>().unwrap_or_else(|e| {
                            panic!("{} line {}: {v:?}: {e}", path.display(), i + 2)
                        })
                    })
                    .collect()
            })
            .collect();
        Table { header, rows }
    }

    pub fn column(&self, name: &str) -> usize {
        self.header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name:?} in {:?}", self.header))
    }
}

/// Who published each channel of a recording, in log order, read by the Python `mcap` reader:
/// `runs[channel]` is one entry per change of publisher (`publisher`: [instance id, epoch],
/// `first_cycle_ns`, `last_cycle_ns`, `count`); `last_health[pid]` is when each reporting
/// process was last alive (`tools/voliro/tests/mcap_check.py --instances`).
pub fn recorded_publishers(mcap: &Path) -> serde_json::Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/voliro/tests/mcap_check.py");
    let output = Command::new("python3")
        .arg(&script)
        .arg(mcap)
        .arg("--instances")
        .output()
        .expect("run python3");
    assert!(
        output.status.success(),
        "the Python mcap reader failed on {} (tools/test installs it):\n{}",
        mcap.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    json_of(&output)
}
