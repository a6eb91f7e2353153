//! One emulated MCBL 300x: its state, and what it does with each command of the manual's
//! chapter 5 that a position host uses.

use crate::frame::{FrameError, HostFrame};
use crate::shaft::{RateLimitedLag, ShaftInput, ShaftModel};

mod commands;
mod power;

/// Hall counts per motor revolution (3 Hall sensors, the MCBL's resolution).
pub const COUNTS_PER_MOTOR_REV: f64 = 3000.0;
/// The manual's range of `LA`, `LL` and `HO`, counts.
pub const MAX_POSITION_COUNTS: i64 = 1_800_000_000;
/// The range of `SP` and `V`, rpm, and of `AC` / `DEC`, revolutions per second².
pub const MAX_SPEED_RPM: i64 = 30_000;
pub const MAX_ACCELERATION_REV_S2: i64 = 30_000;
/// Housing temperature at rest, and the one an injected over-temperature reports, °C.
pub const AMBIENT_TEMPERATURE_C: f64 = 35.0;
pub const OVERHEATED_TEMPERATURE_C: f64 = 130.0;
/// Distance to the target inside which the position counts as attained, counts.
pub const CORRIDOR_COUNTS: f64 = 20.0;
/// The transfer rates `BAUD` accepts.
pub const BAUD_RATES: [i64; 9] = [600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200];

/// `OST` bits (manual 5.5).
pub mod ost {
    pub const CURRENT_LIMIT: u32 = 1 << 4;
    pub const DEVIATION_ERROR: u32 = 1 << 5;
    pub const OVERVOLTAGE: u32 = 1 << 6;
    pub const OVERTEMPERATURE: u32 = 1 << 7;
    pub const POSITION_ATTAINED: u32 = 1 << 16;
}

/// The manual's answer strings. The manual prints an en dash in the over-temperature string;
/// the drive sends 8-bit ASCII, so the emulator sends a hyphen.
pub mod answer {
    pub const OK: &str = "OK";
    pub const UNKNOWN_COMMAND: &str = "Unknown command";
    pub const INVALID_PARAMETER: &str = "Invalid parameter";
    pub const COMMAND_NOT_AVAILABLE: &str = "Command not available";
    pub const OVERTEMPERATURE: &str = "Overtemperature - drive disabled";
}

/// What `GTYP`, `GSER` and `VER` report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub device_type: String,
    pub serial_number: String,
    pub version: String,
}

impl Default for Identity {
    fn default() -> Self {
        Self {
            device_type: "MCBL 3002 S RS".into(),
            serial_number: "00000000".into(),
            version: "Version: 4.1 MCBL 3002 (emulated)".into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Position,
    Velocity { rpm: f64, reference_counts: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Notify {
    TargetAttained,
    Passing { counts: f64, above: bool },
}

/// A drive's visible state, for tests and for a simulator driving the shaft.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSnapshot {
    pub node: u8,
    pub answer_mode: u8,
    pub enabled: bool,
    pub position_counts: f64,
    pub target_counts: i64,
    pub max_speed_rpm: i64,
    pub limits_counts: (i64, i64),
    pub limits_active: bool,
    pub temperature_c: f64,
    pub status_bits: u32,
}

/// One emulated drive.
pub struct Drive {
    node: u8,
    answer_mode: u8,
    /// `ANSW` after a power-up.
    power_on_answer_mode: u8,
    enabled: bool,
    loaded_target: i64,
    target: i64,
    position: f64,
    velocity_counts_s: f64,
    max_speed_rpm: i64,
    acceleration: i64,
    deceleration: i64,
    lower_limit: i64,
    upper_limit: i64,
    limits_active: bool,
    motion: Motion,
    notify: Option<Notify>,
    temperature_c: f64,
    overtemperature: bool,
    deviation_error: bool,
    baud: i64,
    identity: Identity,
    shaft: Box<dyn ShaftModel>,
}

enum Outcome {
    /// A query's value: sent in every answer mode.
    Value(String),
    /// A command's result: confirmed only with `ANSW2`.
    Done(Result<(), &'static str>),
}

impl Drive {
    /// A drive as shipped: node 0, disabled, at position 0, with the given answer mode and a
    /// [`RateLimitedLag`] shaft of time constant `lag_s`.
    pub fn new(node: u8, answer_mode: u8, lag_s: f64) -> Self {
        Self {
            node,
            answer_mode: answer_mode.min(2),
            power_on_answer_mode: answer_mode.min(2),
            enabled: false,
            loaded_target: 0,
            target: 0,
            position: 0.0,
            velocity_counts_s: 0.0,
            max_speed_rpm: 12_000,
            acceleration: 30_000,
            deceleration: 30_000,
            lower_limit: -MAX_POSITION_COUNTS,
            upper_limit: MAX_POSITION_COUNTS,
            limits_active: false,
            motion: Motion::Position,
            notify: None,
            temperature_c: AMBIENT_TEMPERATURE_C,
            overtemperature: false,
            deviation_error: false,
            baud: 9600,
            identity: Identity::default(),
            shaft: Box::new(RateLimitedLag::new(lag_s)),
        }
    }

    pub fn node(&self) -> u8 {
        self.node
    }

    pub fn set_identity(&mut self, identity: Identity) {
        self.identity = identity;
    }

    /// Replaces the shaft dynamics (a simulator passes [`crate::shaft::ExternalShaft`]).
    pub fn set_shaft_model(&mut self, model: Box<dyn ShaftModel>) {
        self.shaft = model;
    }

    /// The target of the last `M`, counts: what a simulator drives its shaft towards.
    pub fn target_counts(&self) -> i64 {
        self.target
    }

    /// Whether the drive is enabled and its shaft free (not overheated, not blocked).
    pub fn is_driving(&self) -> bool {
        self.enabled && !self.overtemperature && !self.deviation_error
    }

    /// `SP` in counts per second at the motor: the rate limit a simulator should respect.
    pub fn max_rate_counts_s(&self) -> f64 {
        self.max_speed_rpm as f64 * COUNTS_PER_MOTOR_REV / 60.0
    }

    /// Sets the actual position from outside, counts.
    pub fn set_position_counts(&mut self, counts: f64) {
        if counts.is_finite() {
            self.position = counts;
        }
    }

    /// Over-temperature: the drive disables itself; clearing cools it but leaves it disabled
    /// until the host enables it again.
    pub fn set_overtemperature(&mut self, hot: bool) {
        self.overtemperature = hot;
        if hot {
            self.enabled = false;
            self.temperature_c = OVERHEATED_TEMPERATURE_C;
        } else {
            self.temperature_c = AMBIENT_TEMPERATURE_C;
        }
    }

    /// A deviation error: the shaft is blocked and `OST` bit 5 is set until cleared.
    pub fn set_deviation_error(&mut self, blocked: bool) {
        self.deviation_error = blocked;
    }

    pub fn status_bits(&self) -> u32 {
        let mut bits = 0;
        if self.deviation_error {
            bits |= ost::DEVIATION_ERROR;
        }
        if self.overtemperature {
            bits |= ost::OVERTEMPERATURE;
        }
        if self.motion == Motion::Position
            && (self.position - self.target as f64).abs() <= CORRIDOR_COUNTS
        {
            bits |= ost::POSITION_ATTAINED;
        }
        bits
    }

    pub fn snapshot(&self) -> DriveSnapshot {
        DriveSnapshot {
            node: self.node,
            answer_mode: self.answer_mode,
            enabled: self.enabled,
            position_counts: self.position,
            target_counts: self.target,
            max_speed_rpm: self.max_speed_rpm,
            limits_counts: (self.lower_limit, self.upper_limit),
            limits_active: self.limits_active,
            temperature_c: self.temperature_c,
            status_bits: self.status_bits(),
        }
    }

    /// Whether this drive acts on a frame with this node field.
    pub fn is_addressed(&self, node: Option<u8>) -> bool {
        node.is_none_or(|n| n == self.node)
    }

    /// Executes a parsed frame. Returns the answer line (without CR LF), if this answer mode
    /// sends one.
    pub fn execute(&mut self, frame: &HostFrame) -> Option<String> {
        match self.run(frame) {
            Outcome::Value(text) => Some(text),
            Outcome::Done(result) => self.confirm(result),
        }
    }

    /// The answer to a frame that did not parse.
    pub fn reject(&self, error: FrameError) -> Option<String> {
        let text = match error {
            FrameError::UnknownCommand => answer::UNKNOWN_COMMAND,
            FrameError::InvalidParameter => answer::INVALID_PARAMETER,
            FrameError::NodeOutOfRange => return None,
        };
        self.confirm(Err(text))
    }

    fn confirm(&self, result: Result<(), &'static str>) -> Option<String> {
        (self.answer_mode == 2).then(|| result.err().unwrap_or(answer::OK).to_string())
    }

    fn current_ma(&self) -> i64 {
        if self.enabled {
            20 + (rpm(self.velocity_counts_s).abs() / 100.0).round() as i64
        } else {
            0
        }
    }

    /// Advances the shaft by `dt_s`. Returns an asynchronous notification (`p`) if one fired
    /// and this answer mode sends it.
    pub fn advance(&mut self, dt_s: f64) -> Option<String> {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return None;
        }
        let max_rate = self.max_rate_counts_s();
        let target = match &mut self.motion {
            Motion::Position => self.target as f64,
            Motion::Velocity {
                rpm,
                reference_counts,
            } => {
                let next = *reference_counts + *rpm * COUNTS_PER_MOTOR_REV / 60.0 * dt_s;
                *reference_counts = if self.limits_active {
                    next.clamp(self.lower_limit as f64, self.upper_limit as f64)
                } else {
                    next
                };
                *reference_counts
            }
        };
        let input = ShaftInput {
            target_counts: target,
            max_rate_counts_s: max_rate,
            position_counts: self.position,
            driven: self.is_driving(),
        };
        let next = self.shaft.advance(&input, dt_s);
        let next = if next.is_finite() {
            next
        } else {
            self.position
        };
        self.velocity_counts_s = (next - self.position) / dt_s;
        self.position = next;
        self.check_notify()
    }

    fn check_notify(&mut self) -> Option<String> {
        let fired = match self.notify? {
            Notify::TargetAttained => {
                self.motion == Motion::Position
                    && (self.position - self.target as f64).abs() <= CORRIDOR_COUNTS
            }
            Notify::Passing { counts, above } => (self.position > counts) != above,
        };
        if !fired {
            return None;
        }
        self.notify = None;
        (self.answer_mode >= 1).then(|| "p".to_string())
    }
}

fn rpm(counts_per_s: f64) -> f64 {
    counts_per_s * 60.0 / COUNTS_PER_MOTOR_REV
}
