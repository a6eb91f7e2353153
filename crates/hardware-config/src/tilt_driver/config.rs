//! `tilt-driver.toml`: the topology (which drive on which port, under which node), the line
//! settings, the gearing, and each tilt's zero offset, direction and limits.

use std::collections::{HashMap, HashSet};

use serde::Deserialize;

use super::units::{TiltConversion, CABLE_TRAVEL_RAD, HALL_COUNTS_PER_MOTOR_REV};

/// The transfer rates an MCBL 300x accepts (manual 3.6).
pub const SUPPORTED_BAUD_RATES: [u32; 9] =
    [600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200];
/// Upper bounds of `SP` (rpm) and `AC` / `DEC` (1/s²) in the manual.
pub const MAX_SPEED_RPM: f64 = 30_000.0;
pub const MAX_ACCELERATION_REV_S2: f64 = 30_000.0;
/// The range of `LA` and `LL`, counts.
pub const MAX_POSITION_COUNTS: f64 = 1.8e9;
/// Longest time setting accepted, s: anything longer is a typo, not a choice.
pub const MAX_PERIOD_S: f64 = 60.0;
/// Rotor units on the vehicle.
pub const ROTOR_COUNT: usize = 6;

/// The whole driver.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TiltDriverConfig {
    /// Of every port; the drives must have been set to it with `BAUD` beforehand.
    pub baud_rate: u32,
    /// Motor revolutions per output revolution.
    pub gear_ratio: f64,
    /// Counts per output revolution; defaults to 3000 × `gear_ratio`.
    #[serde(default)]
    pub counts_per_output_rev: Option<f64>,
    /// Output-shaft speed limit, sent as `SP` (converted to motor rpm).
    pub max_tilt_rate_rad_s: f64,
    /// Output-shaft acceleration, sent as `AC` and `DEC` (converted to motor 1/s²).
    pub max_tilt_acceleration_rad_s2: f64,
    /// `GTYP` must contain this (case-insensitive) for a drive to be accepted.
    pub expected_type: String,
    /// Added to the byte time of each exchange before it counts as timed out, s.
    pub reply_margin_s: f64,
    /// On a shared line, a node silent through its marker and then this long is presumed to
    /// have lost its answers (single lines never presume), s.
    pub resync_quiet_s: f64,
    /// How often a faulted drive (or a lost port) is probed again, s.
    pub reprobe_period_s: f64,
    /// A command older than this is not sent, s.
    pub command_max_age_s: f64,
    /// Without a new command, the positions are still read this often, s.
    pub idle_poll_period_s: f64,
    /// Each drive's `OST` is read every this many cycles.
    pub status_poll_every_cycles: u32,
    /// On a port with one drive: `ANSW2`, every command confirmed (else `ANSW0`, queries only).
    /// A shared line always runs `ANSW0` so that the broadcast `M` gets no colliding answers.
    pub confirm_commands: bool,
    /// Send `HO` at start-up: only if the tilts were put at the cable-neutral position by hand.
    pub home_at_startup: bool,
    /// XON/XOFF flow control on the lines that send command sequences without waiting for an
    /// answer (`ANSW0`): the manual asks for it on rapid command sequences.
    pub xon_xoff: bool,
    #[serde(rename = "drive")]
    pub drives: Vec<DriveConfig>,
}

/// One tilt drive.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveConfig {
    /// Named in every fault report.
    pub name: String,
    /// The paper's rotor number, 1..6.
    pub rotor: usize,
    /// Serial device. Drives that share it form one RS232 network.
    pub port: String,
    /// `NODEADR` of the drive; required (1..255) on a shared port, optional alone.
    #[serde(default)]
    pub node: Option<u8>,
    /// Tilt angle, from the cable-neutral position, at which the drive reads 0 counts, rad.
    pub zero_offset_rad: f64,
    /// +1 if positive counts turn the tilt positively about the arm, −1 otherwise.
    pub direction: i32,
    /// Allowed tilt range from the cable-neutral position, rad, within ±2π.
    pub min_rad: f64,
    pub max_rad: f64,
}

/// A value in `tilt-driver.toml` that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    /// The key, e.g. `drive[2].node`.
    pub key: String,
    pub reason: String,
}

fn invalid(key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        key: key.into(),
        reason: reason.into(),
    }
}

fn positive(key: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("{value}: must be finite and > 0")))
    }
}

impl TiltDriverConfig {
    pub fn counts_per_output_rev(&self) -> f64 {
        self.counts_per_output_rev
            .unwrap_or(HALL_COUNTS_PER_MOTOR_REV * self.gear_ratio)
    }

    /// `SP`: the output-shaft rate limit at the motor, rpm.
    pub fn speed_limit_rpm(&self) -> f64 {
        self.max_tilt_rate_rad_s / std::f64::consts::TAU * 60.0 * self.gear_ratio
    }

    /// `AC` and `DEC`: the output-shaft acceleration at the motor, revolutions per second².
    pub fn acceleration_rev_s2(&self) -> f64 {
        self.max_tilt_acceleration_rad_s2 / std::f64::consts::TAU * self.gear_ratio
    }

    pub fn conversion(&self, drive: &DriveConfig) -> TiltConversion {
        TiltConversion::new(
            self.counts_per_output_rev(),
            drive.zero_offset_rad,
            f64::from(drive.direction),
        )
    }

    /// Drives grouped by port, in config order: one group per serial line.
    pub fn lines(&self) -> Vec<(String, Vec<&DriveConfig>)> {
        let mut lines: Vec<(String, Vec<&DriveConfig>)> = Vec::new();
        for drive in &self.drives {
            match lines.iter_mut().find(|(port, _)| *port == drive.port) {
                Some((_, drives)) => drives.push(drive),
                None => lines.push((drive.port.clone(), vec![drive])),
            }
        }
        lines
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if !SUPPORTED_BAUD_RATES.contains(&self.baud_rate) {
            return Err(invalid(
                "baud_rate",
                format!("{}: not one of {SUPPORTED_BAUD_RATES:?}", self.baud_rate),
            ));
        }
        positive("gear_ratio", self.gear_ratio)?;
        if let Some(cpr) = self.counts_per_output_rev {
            positive("counts_per_output_rev", cpr)?;
        }
        positive("max_tilt_rate_rad_s", self.max_tilt_rate_rad_s)?;
        positive(
            "max_tilt_acceleration_rad_s2",
            self.max_tilt_acceleration_rad_s2,
        )?;
        let sp = self.speed_limit_rpm();
        if sp.round() < 1.0 || sp.round() > MAX_SPEED_RPM {
            return Err(invalid(
                "max_tilt_rate_rad_s",
                format!("gives SP = {sp:.0} rpm at the motor: must be 1..={MAX_SPEED_RPM}"),
            ));
        }
        let ac = self.acceleration_rev_s2();
        if ac.round() < 1.0 || ac.round() > MAX_ACCELERATION_REV_S2 {
            return Err(invalid(
                "max_tilt_acceleration_rad_s2",
                format!(
                    "gives AC = {ac:.0} 1/s² at the motor: must be 1..={MAX_ACCELERATION_REV_S2}"
                ),
            ));
        }
        if self.expected_type.trim().is_empty() {
            return Err(invalid("expected_type", "must not be empty"));
        }
        for (key, value) in [
            ("reply_margin_s", self.reply_margin_s),
            ("resync_quiet_s", self.resync_quiet_s),
            ("reprobe_period_s", self.reprobe_period_s),
            ("command_max_age_s", self.command_max_age_s),
            ("idle_poll_period_s", self.idle_poll_period_s),
        ] {
            positive(key, value)?;
            if value > MAX_PERIOD_S {
                return Err(invalid(key, format!("{value}: more than {MAX_PERIOD_S} s")));
            }
        }
        if self.status_poll_every_cycles == 0 {
            return Err(invalid("status_poll_every_cycles", "must be >= 1"));
        }
        if self.drives.is_empty() {
            return Err(invalid("drive", "at least one [[drive]] is needed"));
        }
        self.validate_drives()
    }

    fn validate_drives(&self) -> Result<(), ConfigError> {
        let mut names = HashSet::new();
        let mut rotors = HashSet::new();
        let sharing: HashMap<&str, usize> = self.drives.iter().fold(HashMap::new(), |mut m, d| {
            *m.entry(d.port.as_str()).or_default() += 1;
            m
        });
        let mut nodes = HashSet::new();
        for (i, d) in self.drives.iter().enumerate() {
            let key = |k: &str| format!("drive[{i}].{k}");
            if d.name.is_empty() || d.name.len() > 31 || !names.insert(d.name.as_str()) {
                return Err(invalid(key("name"), "empty, longer than 31 or duplicated"));
            }
            if !(1..=ROTOR_COUNT).contains(&d.rotor) || !rotors.insert(d.rotor) {
                return Err(invalid(
                    key("rotor"),
                    format!("{}: 1..=6, once each", d.rotor),
                ));
            }
            if d.port.trim().is_empty() {
                return Err(invalid(key("port"), "must not be empty"));
            }
            let shared = sharing.get(d.port.as_str()).copied().unwrap_or(0) > 1;
            match d.node {
                Some(0) | None if shared => {
                    return Err(invalid(
                        key("node"),
                        format!("port {} is shared: a node 1..=255 is required", d.port),
                    ))
                }
                Some(n) if !nodes.insert((d.port.as_str(), n)) => {
                    return Err(invalid(
                        key("node"),
                        format!("node {n} twice on {}", d.port),
                    ))
                }
                _ => {}
            }
            if d.direction != 1 && d.direction != -1 {
                return Err(invalid(key("direction"), "must be 1 or -1"));
            }
            for (k, v) in [("min_rad", d.min_rad), ("max_rad", d.max_rad)] {
                if !(v.is_finite() && v.abs() <= CABLE_TRAVEL_RAD) {
                    return Err(invalid(key(k), format!("{v}: must lie within ±2π (cable)")));
                }
            }
            // `LL` takes the upper limit as a positive and the lower one as a negative count:
            // the drive's zero must lie strictly inside the range.
            if !(d.min_rad < d.zero_offset_rad && d.zero_offset_rad < d.max_rad) {
                return Err(invalid(
                    key("zero_offset_rad"),
                    format!(
                        "{}: must lie strictly between min_rad {} and max_rad {}",
                        d.zero_offset_rad, d.min_rad, d.max_rad
                    ),
                ));
            }
            let conversion = self.conversion(d);
            for v in [d.min_rad, d.max_rad] {
                if conversion.counts_exact(v).abs() > MAX_POSITION_COUNTS {
                    return Err(invalid(
                        "counts_per_output_rev",
                        format!(
                            "drive `{}` at {v} rad is beyond the ±1.8e9 counts of LA",
                            d.name
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
