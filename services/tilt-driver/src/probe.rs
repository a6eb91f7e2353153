//! The start-up probe: checks and configures one drive (answer mode, `GTYP`/`VER`, speed,
//! acceleration, limits), reads its position and status, and enables it holding where it is.
//! A drive this driver has run before is checked for the signs of a reset first, by the line
//! (`LineDriver::check_unchanged`): one that has reset is never probed, so never re-zeroed nor
//! enabled.

use crate::drive::{DriveSetup, TiltFault, NUMBER_ANSWER_BYTES, OK_ANSWER_BYTES};
use crate::link::{Expect, Link, LinkError};
use crate::protocol::{frame, Answer, MAX_LINE_BYTES};
use crate::values::{Quantity, OST_DEVIATION_ERROR, OST_OVERTEMPERATURE};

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

const POSITION: Expect = Expect::Number(Quantity::Position);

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

/// Checks and configures one drive (see the module documentation).
pub fn probe(
    link: &mut Link,
    setup: &DriveSetup,
    settings: &ProbeSettings,
) -> Result<ProbeReport, ProbeFailure> {
    let n = setup.node;
    let query = |link: &mut Link, command: &str, expect: Expect, bytes: usize| {
        link.request(&frame(n, command, None), n, expect, bytes)
            .map(|r| r.answer)
    };
    let command = |link: &mut Link, command: &str, value: Option<i64>| {
        link.request(&frame(n, command, value), n, Expect::Ok, OK_ANSWER_BYTES)
    };
    // Whatever mode the drive is in, ANSW2 makes it confirm from now on; its own OK may or may
    // not come, and the ledger settles it either way.
    link.send_unsure(&frame(n, "ANSW", Some(2)), n)?;
    let device_type = text(query(link, "GTYP", Expect::Text, MAX_LINE_BYTES)?);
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
        Some(text(query(link, "VER", Expect::Text, MAX_LINE_BYTES)?))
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
    for (name, value) in settings_frames {
        command(link, name, Some(value))?;
    }
    if settings.home {
        command(link, "HO", None)?;
    }
    let position = number(query(link, "POS", POSITION, NUMBER_ANSWER_BYTES)?);
    let tilt = setup.conversion.to_rad(position);
    if let Err(e) = setup.limits.check(tilt) {
        return Err(ProbeFailure {
            fault: TiltFault::NotReady,
            reason: format!("not enabled: its position {position} counts = {e}"),
        });
    }
    let status = Expect::Number(Quantity::Status);
    check_status(number(query(link, "OST", status, NUMBER_ANSWER_BYTES)?))?;
    command(link, "EN", None)?;
    // Hold where it is until the first fresh command.
    command(link, "LA", Some(position))?;
    command(link, "M", None)?;
    if settings.silent {
        link.send_unsure(&frame(n, "ANSW", Some(0)), n)?;
        let target = number(query(link, "TPOS", POSITION, NUMBER_ANSWER_BYTES)?);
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
