//! One tilt drive as the driver sees it: its setup, its fault state, and the start-up probe
//! that checks and configures it.

use std::time::Instant;

use crate::link::{Expect, Link, LinkError};
use crate::protocol::{frame, Answer, ErrorAnswer, MAX_LINE_BYTES};
use crate::units::{TiltConversion, TiltLimits, HALL_COUNTS_PER_MOTOR_REV};

/// `OST` bits the driver acts on (manual 5.5).
pub const OST_DEVIATION_ERROR: i64 = 1 << 5;
pub const OST_OVERTEMPERATURE: i64 = 1 << 7;

/// Longest numeric answer: sign, ten digits, CR LF.
pub const NUMBER_ANSWER_BYTES: usize = 13;
/// `OK` CR LF.
pub const OK_ANSWER_BYTES: usize = 4;

/// What is wrong with a drive (mirrors the bus's `DriveFault`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TiltFault {
    /// Answering and enabled.
    None,
    /// Not yet through start-up.
    #[default]
    NotReady,
    Timeout,
    Garbage,
    Overtemperature,
    DeviationError,
    PortLost,
    CommandRejected,
}

impl TiltFault {
    pub fn from_link(error: &LinkError) -> Self {
        match error {
            LinkError::Timeout { .. } => TiltFault::Timeout,
            LinkError::Garbage { .. } | LinkError::Unexpected { .. } => TiltFault::Garbage,
            LinkError::Rejected {
                error: ErrorAnswer::Overtemperature,
                ..
            } => TiltFault::Overtemperature,
            LinkError::Rejected { .. } => TiltFault::CommandRejected,
            LinkError::Io(_) => TiltFault::PortLost,
        }
    }
}

/// A drive's fixed setup, from the config.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSetup {
    pub name: String,
    /// 0..6, the paper's rotor number minus one.
    pub rotor_index: usize,
    /// Sent in front of every frame on a shared line.
    pub node: Option<u8>,
    pub conversion: TiltConversion,
    pub limits: TiltLimits,
    /// `SP`, rpm at the motor.
    pub speed_rpm: i64,
    /// `AC` and `DEC`, 1/s² at the motor.
    pub acceleration_rev_s2: i64,
}

impl DriveSetup {
    /// Fastest the position can change, counts per second.
    pub fn max_rate_counts_s(&self) -> f64 {
        self.speed_rpm as f64 * HALL_COUNTS_PER_MOTOR_REV / 60.0
    }
}

/// A measured position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub counts: i64,
    pub tilt_rad: f64,
    /// When the drive sampled it, on the driver's clock, ns.
    pub stamp_ns: u64,
    /// When the `POS` that produced it went out.
    pub(crate) asked_at: Instant,
}

/// A drive and its state.
#[derive(Debug, Clone)]
pub struct DriveSlot {
    pub setup: DriveSetup,
    pub fault: TiltFault,
    pub reading: Option<Reading>,
    /// The count last sent with `LA`.
    pub last_target: Option<i64>,
    /// `GTYP` and `VER`, once probed.
    pub identity: Option<(String, String)>,
    /// Why the drive is faulted, for messages.
    pub reason: Option<String>,
    /// How a faulted drive is brought back when `next_probe` comes.
    pub recovery: Recovery,
    pub(crate) next_probe: Instant,
}

/// How a faulted drive is brought back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// The drive was configured and running when one exchange failed (a lost or late answer,
    /// a corrupted byte): it still holds its settings and its last target, so reading its
    /// position and status is enough to trust it again. `left` such checks remain before a
    /// full probe.
    Resume { left: u8 },
    /// Start-up again from `ANSW`/`GTYP`: the drive's settings and state are unknown.
    Probe,
}

/// Quick checks of a drive that lost an answer before it is probed from scratch.
pub const RESUME_ATTEMPTS: u8 = 3;

impl DriveSlot {
    pub fn new(setup: DriveSetup) -> Self {
        Self {
            setup,
            fault: TiltFault::NotReady,
            reading: None,
            last_target: None,
            identity: None,
            reason: None,
            recovery: Recovery::Probe,
            next_probe: Instant::now(),
        }
    }

    pub fn is_ready(&self) -> bool {
        self.fault == TiltFault::None
    }
}

/// How a drive is brought up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeSettings {
    /// `GTYP` must contain this, case-insensitive.
    pub expected_type: String,
    /// End in `ANSW0` (queries only) rather than `ANSW2`.
    pub silent: bool,
    /// Send `HO` (define the present position as zero).
    pub home: bool,
    /// Ask `VER` (at start-up; a re-probe skips it).
    pub read_version: bool,
}

/// Why a probe failed: the fault to report and what happened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeFailure {
    pub fault: TiltFault,
    pub reason: String,
}

impl From<LinkError> for ProbeFailure {
    fn from(e: LinkError) -> Self {
        Self {
            fault: TiltFault::from_link(&e),
            reason: e.to_string(),
        }
    }
}

/// What a successful probe learnt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeReport {
    pub device_type: String,
    /// `None` when not asked.
    pub version: Option<String>,
    pub position_counts: i64,
}

fn number(answer: Answer) -> i64 {
    match answer {
        Answer::Number(n) => n,
        _ => 0,
    }
}

fn text(answer: Answer) -> String {
    match answer {
        Answer::Text(t) => t,
        _ => String::new(),
    }
}

/// Checks and configures one drive: answer mode, `GTYP`/`VER`, speed, acceleration, limits,
/// its position and status, then enables it holding where it is.
pub fn probe(
    link: &mut Link,
    setup: &DriveSetup,
    settings: &ProbeSettings,
) -> Result<ProbeReport, ProbeFailure> {
    let n = setup.node;
    // Whatever mode the drive is in, ANSW2 makes it confirm from now on; its own OK may or may
    // not come, so the next query skips it.
    link.send(&frame(n, "ANSW", Some(2)))?;
    let device_type =
        text(link.request(&frame(n, "GTYP", None), Expect::Text, true, MAX_LINE_BYTES)?);
    if !device_type
        .to_ascii_lowercase()
        .contains(&settings.expected_type.to_ascii_lowercase())
    {
        return Err(ProbeFailure {
            fault: TiltFault::NotReady,
            reason: format!(
                "GTYP answered `{device_type}`, expected `{}`",
                settings.expected_type
            ),
        });
    }
    let version = if settings.read_version {
        let answer = link.request(&frame(n, "VER", None), Expect::Text, false, MAX_LINE_BYTES)?;
        Some(text(answer))
    } else {
        None
    };
    let (lower, upper) = setup.limits.counts(&setup.conversion);
    let settings_frames = [
        ("SP", setup.speed_rpm),
        ("AC", setup.acceleration_rev_s2),
        ("DEC", setup.acceleration_rev_s2),
        ("LL", upper),
        ("LL", lower),
        ("APL", 1),
    ];
    for (command, value) in settings_frames {
        link.request(
            &frame(n, command, Some(value)),
            Expect::Ok,
            false,
            OK_ANSWER_BYTES,
        )?;
    }
    if settings.home {
        link.request(&frame(n, "HO", None), Expect::Ok, false, OK_ANSWER_BYTES)?;
    }
    let position = number(link.request(
        &frame(n, "POS", None),
        Expect::Number,
        false,
        NUMBER_ANSWER_BYTES,
    )?);
    let tilt = setup.conversion.to_rad(position);
    if let Err(e) = setup.limits.check(tilt) {
        return Err(ProbeFailure {
            fault: TiltFault::NotReady,
            reason: format!("not enabled: its position {position} counts = {e}"),
        });
    }
    check_status(number(link.request(
        &frame(n, "OST", None),
        Expect::Number,
        false,
        NUMBER_ANSWER_BYTES,
    )?))?;
    link.request(&frame(n, "EN", None), Expect::Ok, false, OK_ANSWER_BYTES)?;
    // Hold where it is until the first fresh command.
    link.request(
        &frame(n, "LA", Some(position)),
        Expect::Ok,
        false,
        OK_ANSWER_BYTES,
    )?;
    link.request(&frame(n, "M", None), Expect::Ok, false, OK_ANSWER_BYTES)?;
    if settings.silent {
        link.send(&frame(n, "ANSW", Some(0)))?;
        let target = number(link.request(
            &frame(n, "TPOS", None),
            Expect::Number,
            true,
            NUMBER_ANSWER_BYTES,
        )?);
        if target != position {
            return Err(ProbeFailure {
                fault: TiltFault::CommandRejected,
                reason: format!("TPOS {target} after LA {position}"),
            });
        }
    }
    Ok(ProbeReport {
        device_type,
        version,
        position_counts: position,
    })
}

/// The fault an `OST` value reports, if any.
pub fn check_status(bits: i64) -> Result<(), ProbeFailure> {
    if bits & OST_OVERTEMPERATURE != 0 {
        return Err(ProbeFailure {
            fault: TiltFault::Overtemperature,
            reason: format!("OST {bits}: over-temperature (bit 7)"),
        });
    }
    if bits & OST_DEVIATION_ERROR != 0 {
        return Err(ProbeFailure {
            fault: TiltFault::DeviationError,
            reason: format!("OST {bits}: deviation error (bit 5)"),
        });
    }
    Ok(())
}
