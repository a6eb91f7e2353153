//! `voliro sim --hardware emulated`: the run's own copy of the config directory
//! (`<work dir>/emulated/config`), in which only the port names differ from the vehicle's, and
//! the hand-over from the simulator (which owns the emulated devices) to the drivers.
//!
//! - `tilt-driver.toml`: every distinct port becomes `<work dir>/emulated/hardware/<its file
//!   name>`, where the simulator links the emulated drives' pseudo-terminals (so a shared RS232
//!   line stays one line).
//! - `esc-bridge.toml`: `address` becomes `udpout:` the flight controller's UDP endpoint, which
//!   the simulator reports in `<hardware dir>/endpoint.json` once it listens (port 0: free).
//!
//! Both files are edited as text, so every comment and value stays as it was, and then parsed
//! again and compared with the original: anything but the ports differing is an error.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

/// Who plays the sensors and actuators in a `voliro sim` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HardwareMode {
    /// The simulator publishes the sensors and takes the commands on the bus.
    #[default]
    Simulated,
    /// Emulated flight controller and drives, with the real esc-bridge and tilt-driver.
    Emulated,
    /// The vehicle's own flight controller and drives, on the ports its config names; no
    /// simulator (`voliro launch` only).
    Real,
}

impl HardwareMode {
    pub fn name(self) -> &'static str {
        match self {
            Self::Simulated => "simulated",
            Self::Emulated => "emulated",
            Self::Real => "real",
        }
    }
}

/// The per-run directories of an emulated-hardware run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunDirs {
    /// The run's config directory (a copy of the source, ports rewritten).
    pub config_dir: PathBuf,
    /// Where the pseudo-terminal links and `endpoint.json` go.
    pub hardware_dir: PathBuf,
}

/// The run's directory under the work directory, and the file that marks it as ours.
const RUN_DIR: &str = "emulated";
const MARKER: &str = ".voliro-emulated-run";

/// Copies `source` to `<work_dir>/emulated/config`, makes `<work_dir>/emulated/hardware`, and
/// points tilt-driver.toml's ports there. A previous run's directory is replaced; any other
/// directory of that name is left alone and refused, so a `--log` pointed at a checkout never
/// deletes anything but what a run made.
pub fn prepare(source: &Path, work_dir: &Path) -> anyhow::Result<RunDirs> {
    let run_dir = work_dir.join(RUN_DIR);
    if run_dir.exists() {
        if !run_dir.join(MARKER).is_file() {
            bail!(
                "{} exists and was not made by voliro sim: refusing to replace it",
                run_dir.display()
            );
        }
        std::fs::remove_dir_all(&run_dir)
            .with_context(|| format!("cannot clear {}", run_dir.display()))?;
    }
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create {}", run_dir.display()))?;
    std::fs::write(
        run_dir.join(MARKER),
        "made by voliro sim --hardware emulated\n",
    )
    .with_context(|| format!("cannot write into {}", run_dir.display()))?;
    let config_dir = run_dir.join("config");
    let hardware_dir = run_dir.join("hardware");
    voliro_runtime::config::copy_dir(source, &config_dir)?;
    std::fs::create_dir_all(&hardware_dir)
        .with_context(|| format!("cannot create {}", hardware_dir.display()))?;
    let hardware_dir = hardware_dir
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", hardware_dir.display()))?;
    let file = config_dir.join("tilt-driver.toml");
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    let rewritten = rewrite_tilt_ports(&text, &hardware_dir)
        .with_context(|| format!("rewriting the ports of {}", file.display()))?;
    write_atomically(&file, &rewritten)?;
    Ok(RunDirs {
        config_dir,
        hardware_dir,
    })
}

fn write_atomically(file: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = file.with_extension("toml.partial");
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, file).with_context(|| format!("cannot replace {}", file.display()))
}

/// Replaces every `"old"` by `"new"` in the text, then checks that the result parses to the
/// original with `expected` applied, and nothing else changed.
fn replace_values(
    text: &str,
    replacements: &[(String, String)],
    expected: impl FnOnce(&mut toml::Table),
) -> anyhow::Result<String> {
    let mut out = text.to_string();
    for (old, new) in replacements {
        if old.contains(['"', '\\']) || new.contains(['"', '\\']) {
            bail!("cannot rewrite `{old}` as text: it needs TOML escapes");
        }
        let quoted = format!("\"{old}\"");
        if !out.contains(&quoted) {
            bail!("`{old}` is not written as a plain \"...\" string");
        }
        out = out.replace(&quoted, &format!("\"{new}\""));
    }
    let mut want: toml::Table = toml::from_str(text).context("the original does not parse")?;
    expected(&mut want);
    let got: toml::Table = toml::from_str(&out).context("the rewritten file does not parse")?;
    if got != want {
        bail!("rewriting the text changed more than the port names");
    }
    Ok(out)
}

/// tilt-driver.toml with each distinct port moved to `dir/<file name of the port>` (a second
/// port of the same file name gets `-2`, `-3`, ...).
pub fn rewrite_tilt_ports(text: &str, dir: &Path) -> anyhow::Result<String> {
    let table: toml::Table = toml::from_str(text).context("tilt-driver.toml does not parse")?;
    let drives = table
        .get("drive")
        .and_then(|d| d.as_array())
        .context("tilt-driver.toml has no [[drive]]")?;
    let mut mapping: Vec<(String, String)> = Vec::new();
    for (i, drive) in drives.iter().enumerate() {
        let port = drive
            .get("port")
            .and_then(|p| p.as_str())
            .with_context(|| format!("drive[{i}] has no port"))?;
        if mapping.iter().any(|(old, _)| old == port) {
            continue;
        }
        let base: String = Path::new(port)
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("port")
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let mut name = base.clone();
        let mut k = 1;
        while mapping
            .iter()
            .any(|(_, new)| Path::new(new).file_name() == Some(name.as_ref()))
        {
            k += 1;
            name = format!("{base}-{k}");
        }
        mapping.push((port.to_string(), dir.join(name).display().to_string()));
    }
    let ports = mapping.clone();
    replace_values(text, &mapping, |t| {
        if let Some(drives) = t.get_mut("drive").and_then(|d| d.as_array_mut()) {
            for drive in drives {
                let Some(port) = drive
                    .get("port")
                    .and_then(|p| p.as_str())
                    .map(str::to_string)
                else {
                    continue;
                };
                if let Some((_, new)) = ports.iter().find(|(old, _)| *old == port) {
                    drive["port"] = toml::Value::String(new.clone());
                }
            }
        }
    })
}

/// esc-bridge.toml with `address` = `udpout:<fc>`.
pub fn rewrite_bridge_address(text: &str, fc: SocketAddr) -> anyhow::Result<String> {
    let table: toml::Table = toml::from_str(text).context("esc-bridge.toml does not parse")?;
    let old = table
        .get("address")
        .and_then(|a| a.as_str())
        .context("esc-bridge.toml has no address")?
        .to_string();
    let new = format!("udpout:{fc}");
    let expected = new.clone();
    replace_values(text, &[(old, new)], |t| {
        t.insert("address".into(), toml::Value::String(expected));
    })
}

/// Waits for the simulator's `endpoint.json` and returns the flight controller's address.
/// `alive` is asked between polls and may end the wait with its error (the simulator died).
pub fn wait_for_endpoint(
    dir: &Path,
    timeout: Duration,
    mut alive: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<SocketAddr> {
    let file = dir.join("endpoint.json");
    let start = Instant::now();
    while !file.is_file() {
        alive()?;
        if start.elapsed() > timeout {
            bail!(
                "the simulator wrote no {} within {timeout:?}",
                file.display()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is malformed", file.display()))?;
    let address: SocketAddr = json["fc_udp"]
        .as_str()
        .and_then(|a| a.parse().ok())
        .with_context(|| format!("{} has no valid fc_udp", file.display()))?;
    if !address.ip().is_loopback() {
        bail!("the flight controller's endpoint {address} is not on the loopback interface");
    }
    Ok(address)
}

/// Writes the bridge's address into the run's esc-bridge.toml.
pub fn point_bridge_at(config_dir: &Path, fc: SocketAddr) -> anyhow::Result<()> {
    let file = config_dir.join("esc-bridge.toml");
    let text = std::fs::read_to_string(&file)
        .with_context(|| format!("cannot read {}", file.display()))?;
    let rewritten = rewrite_bridge_address(&text, fc)
        .with_context(|| format!("rewriting the address of {}", file.display()))?;
    write_atomically(&file, &rewritten)
}

#[cfg(test)]
mod tests;
