//! What to emulate: the lines, the drives on each, the baud rate and the shaft lag.

use std::path::PathBuf;
use std::time::Duration;

/// One drive on a line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveSpec {
    /// Unique across the emulator; faults are injected by this name.
    pub name: String,
    /// `NODEADR`; 0 for a drive alone on its port (as shipped).
    pub node: u8,
    /// `ANSW` at power-on.
    pub answer_mode: u8,
}

/// One serial line: a pseudo-terminal with one or more drives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LineSpec {
    /// Unique; also the name of the line's symlink in `link_dir`.
    pub name: String,
    pub drives: Vec<DriveSpec>,
}

/// The whole emulator.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Bits per second; every byte takes 10 bit times (start, 8 data, stop).
    pub baud_rate: u32,
    pub lines: Vec<LineSpec>,
    /// First-order lag of each shaft behind its rate-limited reference, s.
    pub shaft_lag_s: f64,
    /// Time from the end of a frame to the start of its answer (the drive's processing).
    pub reply_latency: Duration,
    /// If set, a symlink `<link_dir>/<line name>` points at each line's pseudo-terminal. It
    /// stays put when a vanished line comes back on a new pseudo-terminal, as a USB adapter's
    /// device path does.
    pub link_dir: Option<PathBuf>,
    /// Seeds the garbage and dropped-byte faults.
    pub seed: u64,
}

/// A configuration the emulator cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ConfigError {
    /// Zero baud, or a non-finite or negative lag.
    #[error("{0}")]
    Timing(String),
    /// Two lines or two drives share a name, or a name is empty or has a space or a slash.
    #[error("name `{0}`: empty, duplicated, or containing a space or a slash")]
    Name(String),
    /// A line has no drive, or two drives on a line answer to the same node, or a shared
    /// line has a drive on node 0.
    #[error("line `{0}`: {1}")]
    Nodes(String, String),
}

impl EmulatorConfig {
    /// One line per drive, each drive on node 0, named after the drive.
    pub fn one_port_per_drive(names: &[&str], baud_rate: u32) -> Self {
        Self {
            baud_rate,
            lines: names
                .iter()
                .map(|name| LineSpec {
                    name: (*name).to_string(),
                    drives: vec![DriveSpec {
                        name: (*name).to_string(),
                        node: 0,
                        answer_mode: 1,
                    }],
                })
                .collect(),
            ..Self::base(baud_rate)
        }
    }

    /// One RS232 network: every drive on `line`, on nodes 1, 2, … in order.
    pub fn shared_line(line: &str, names: &[&str], baud_rate: u32) -> Self {
        let drives = names
            .iter()
            .zip(1u8..)
            .map(|(name, node)| DriveSpec {
                name: (*name).to_string(),
                node,
                answer_mode: 1,
            })
            .collect();
        Self {
            lines: vec![LineSpec {
                name: line.to_string(),
                drives,
            }],
            ..Self::base(baud_rate)
        }
    }

    fn base(baud_rate: u32) -> Self {
        Self {
            baud_rate,
            lines: Vec::new(),
            shaft_lag_s: 0.02,
            reply_latency: Duration::ZERO,
            link_dir: None,
            seed: 1,
        }
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.baud_rate == 0 {
            return Err(ConfigError::Timing("baud_rate must be > 0".into()));
        }
        if !(self.shaft_lag_s.is_finite() && self.shaft_lag_s >= 0.0) {
            return Err(ConfigError::Timing(format!(
                "shaft_lag_s = {}: must be finite and >= 0",
                self.shaft_lag_s
            )));
        }
        let mut names = std::collections::HashSet::new();
        let bad_name = |n: &str| n.is_empty() || n.contains(' ') || n.contains('/');
        for line in &self.lines {
            if bad_name(&line.name) || !names.insert(format!("line:{}", line.name)) {
                return Err(ConfigError::Name(line.name.clone()));
            }
            if line.drives.is_empty() {
                return Err(ConfigError::Nodes(line.name.clone(), "no drive".into()));
            }
            let mut nodes = std::collections::HashSet::new();
            for drive in &line.drives {
                if bad_name(&drive.name) || !names.insert(format!("drive:{}", drive.name)) {
                    return Err(ConfigError::Name(drive.name.clone()));
                }
                if line.drives.len() > 1 && drive.node == 0 {
                    return Err(ConfigError::Nodes(
                        line.name.clone(),
                        format!("drive `{}` on node 0 of a shared line", drive.name),
                    ));
                }
                if !nodes.insert(drive.node) {
                    return Err(ConfigError::Nodes(
                        line.name.clone(),
                        format!("node {} used twice", drive.node),
                    ));
                }
            }
        }
        Ok(())
    }
}
