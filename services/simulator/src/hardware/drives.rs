//! The six tilt drives as emulated MCBL 300x controllers on pseudo-terminals, their shafts moved
//! by the simulator's physics.
//!
//! The emulator is built from the tilt-driver's own config: one line per configured port (a
//! shared port is one RS232 network with the configured nodes), at its baud rate. Each line's
//! pseudo-terminal is linked at exactly the path the driver opens, so every port must be
//! `<hardware dir>/<name>`: the simulator never touches a path outside the directory it was
//! given (a `/dev/ttyUSB0` in the file is refused, not replaced).
//!
//! Every shaft is an [`ExternalShaft`]: the drive's protocol logic (enable, limits, `LA`/`M`)
//! decides the target, the simulator's tilt dynamics move the shaft towards it, and the
//! simulator writes the actual position back, which the driver then reads with `POS`. Counts
//! and angles are converted with the drive's gearing, zero offset and direction from the config.

use std::path::{Path, PathBuf};
use std::time::Duration;

use voliro_hardware_config::tilt_driver::TiltDriverConfig;
use voliro_mcbl_emulator::prelude::*;

/// One emulated drive: where it sits and how its counts map to the tilt.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveMap {
    /// The drive's name (tilt-driver.toml `drive.name`).
    pub name: String,
    /// 0-based rotor index.
    pub rotor_index: usize,
    /// Hall counts per output revolution.
    pub counts_per_rev: f64,
    /// Tilt at 0 counts, rad.
    pub zero_offset_rad: f64,
    /// +1 or −1.
    pub direction: f64,
}

impl DriveMap {
    /// The tilt at a drive position, rad.
    pub fn tilt_rad(&self, counts: f64) -> f64 {
        self.zero_offset_rad + self.direction * std::f64::consts::TAU * counts / self.counts_per_rev
    }

    /// The drive position of a tilt, counts (not rounded: the shaft is continuous).
    pub fn counts(&self, tilt_rad: f64) -> f64 {
        self.direction * (tilt_rad - self.zero_offset_rad) / std::f64::consts::TAU
            * self.counts_per_rev
    }
}

/// Why the drives could not be emulated.
#[derive(Debug, thiserror::Error)]
pub enum DrivesError {
    /// A configured port is not a file directly inside the hardware directory.
    #[error(
        "drive `{drive}`: port {port} is not inside {dir}; emulated ports must be <dir>/<name>"
    )]
    PortOutsideDir {
        drive: String,
        port: String,
        dir: PathBuf,
    },
    /// The tilt-driver config itself is invalid.
    #[error("tilt-driver config: {0}")]
    Config(String),
    /// The emulator refused the lines or could not create them.
    #[error(transparent)]
    Emulator(#[from] EmulatorError),
}

/// The running emulated drives.
pub struct EmulatedDrives {
    emulator: Emulator,
    drives: Vec<DriveMap>,
}

/// What one drive tells the simulator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveTarget {
    /// Where the position loop is sent, rad.
    pub tilt_rad: f64,
    /// The drive is enabled and neither blocked nor overheated: it moves the shaft. Otherwise
    /// the geared shaft (256:1, not back-drivable) stays where it is.
    pub driven: bool,
}

impl EmulatedDrives {
    /// Starts one emulated line per port of `config`; each port must be `dir/<line>`.
    pub fn start(
        config: &TiltDriverConfig,
        dir: &Path,
        reply_latency: Duration,
    ) -> Result<Self, DrivesError> {
        config
            .validate()
            .map_err(|e| DrivesError::Config(e.to_string()))?;
        let mut lines = Vec::new();
        for (port, drives) in config.lines() {
            let path = Path::new(&port);
            let name = match (path.parent(), path.file_name().and_then(|n| n.to_str())) {
                (Some(parent), Some(name)) if parent == dir => name.to_string(),
                _ => {
                    return Err(DrivesError::PortOutsideDir {
                        drive: drives.first().map(|d| d.name.clone()).unwrap_or_default(),
                        port,
                        dir: dir.to_path_buf(),
                    })
                }
            };
            lines.push(LineSpec {
                name,
                drives: drives
                    .iter()
                    .map(|d| DriveSpec {
                        name: d.name.clone(),
                        node: d.node.unwrap_or(0),
                        // ANSW1 at power-on (the emulator's default); the driver sets its own.
                        answer_mode: 1,
                    })
                    .collect(),
            });
        }
        let emulator_config = EmulatorConfig {
            baud_rate: config.baud_rate,
            lines,
            // Unused: every shaft is external.
            shaft_lag_s: 0.0,
            reply_latency,
            link_dir: Some(dir.to_path_buf()),
            seed: 1,
        };
        let emulator = Emulator::start(&emulator_config)?;
        let drives: Vec<DriveMap> = config
            .drives
            .iter()
            .map(|d| DriveMap {
                name: d.name.clone(),
                rotor_index: d.rotor - 1,
                counts_per_rev: config.counts_per_output_rev(),
                zero_offset_rad: d.zero_offset_rad,
                direction: f64::from(d.direction),
            })
            .collect();
        for d in &drives {
            emulator.with_drive(&d.name, |drive| {
                drive.set_shaft_model(Box::new(ExternalShaft));
            })?;
        }
        Ok(Self { emulator, drives })
    }

    pub fn drives(&self) -> &[DriveMap] {
        &self.drives
    }

    /// The paths the driver opens, one per line.
    pub fn line_paths(&self) -> Vec<(String, Option<PathBuf>)> {
        self.emulator.line_paths()
    }

    /// Each rotor's drive target (`None` for a rotor without a configured drive).
    pub fn targets(&self) -> Result<[Option<DriveTarget>; 6], DrivesError> {
        let mut out = [None; 6];
        for d in &self.drives {
            let s = self.emulator.snapshot(&d.name)?;
            let blocked = s.status_bits & (ost::DEVIATION_ERROR | ost::OVERTEMPERATURE) != 0;
            if let Some(slot) = out.get_mut(d.rotor_index) {
                *slot = Some(DriveTarget {
                    tilt_rad: d.tilt_rad(s.target_counts as f64),
                    driven: s.enabled && !blocked,
                });
            }
        }
        Ok(out)
    }

    /// Sets every drive's actual position from the simulated tilts, rad.
    pub fn set_positions(&self, tilt_rad: &[f64; 6]) -> Result<(), DrivesError> {
        for d in &self.drives {
            let counts = d.counts(tilt_rad[d.rotor_index]);
            self.emulator
                .with_drive(&d.name, |drive| drive.set_position_counts(counts))?;
        }
        Ok(())
    }

    /// `M` frames each drive has received so far, summed (the driver's move commands).
    pub fn moves_received(&self) -> u64 {
        self.emulator
            .line_paths()
            .iter()
            .filter_map(|(line, _)| self.emulator.received(line).ok())
            .map(|log| log.frames.iter().filter(|f| f.command == "M").count() as u64)
            .sum()
    }
}

#[cfg(test)]
mod tests;
