//! The `mcbl-emulator` binary's control language, one command per line on standard input:
//!
//! ```text
//! fault <drive> <kind> [seconds]   inject: no-reply | garbage | late [delay_s] |
//!                                   late-once [delay_s] | drop-byte | overtemperature |
//!                                   deviation | vanish | brown-out [silence_s]
//! clear <drive> [<kind> | all]     clear one fault, or all (the default)
//! line <line> up | down            make a whole line vanish or come back
//! position <drive> <counts>        set the actual position (a simulator's shaft)
//! status [<drive>]                 print drive state
//! help | quit
//! ```

use std::time::Duration;

use crate::fault::{
    Fault, FaultKind, DEFAULT_BROWN_OUT_SILENCE, DEFAULT_LATE_ANSWER_DELAY,
    DEFAULT_LATE_REPLY_DELAY,
};
use crate::server::Emulator;

/// One parsed control command.
#[derive(Debug, Clone, PartialEq)]
pub enum Control {
    Inject {
        drive: String,
        fault: Fault,
    },
    Clear {
        drive: String,
        kind: Option<FaultKind>,
    },
    Line {
        line: String,
        present: bool,
    },
    Position {
        drive: String,
        counts: f64,
    },
    Status {
        drive: Option<String>,
    },
    Help,
    Quit,
}

/// A control line that does not parse; the message says why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ControlError(pub String);

pub const HELP: &str = "commands: fault <drive> <no-reply|garbage|late [delay_s]|\
late-once [delay_s]|drop-byte|overtemperature|deviation|vanish|brown-out [silence_s]> | \
clear <drive> [<kind>|all] | line <line> up|down | position <drive> <counts> | \
status [<drive>] | help | quit";

/// Parses one control line. Blank lines and `#` comments give `Ok(None)`.
pub fn parse(line: &str) -> Result<Option<Control>, ControlError> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let err = |m: &str| Err(ControlError(format!("`{}`: {m}", line.trim())));
    let Some(&verb) = words.first() else {
        return Ok(None);
    };
    if verb.starts_with('#') {
        return Ok(None);
    }
    let control = match (verb, &words[1..]) {
        ("fault", [drive, kind, rest @ ..]) => {
            let kind: FaultKind = kind.parse().map_err(|e| ControlError(format!("{e}")))?;
            let seconds = match rest {
                [] => None,
                [value] => match value.parse::<f64>().ok().map(Duration::try_from_secs_f64) {
                    Some(Ok(d)) if d <= Duration::from_secs(3600) => Some(d),
                    Some(_) => return err("the time must be 0..=3600 s"),
                    None => return Err(ControlError(format!("bad time `{value}`"))),
                },
                _ => return err(HELP),
            };
            let fault = match (kind, seconds) {
                (FaultKind::LateReply, d) => Fault::LateReply {
                    delay: d.unwrap_or(DEFAULT_LATE_REPLY_DELAY),
                },
                (FaultKind::LateAnswer, d) => Fault::LateAnswer {
                    delay: d.unwrap_or(DEFAULT_LATE_ANSWER_DELAY),
                },
                (FaultKind::BrownOut, d) => Fault::BrownOut {
                    silence: d.unwrap_or(DEFAULT_BROWN_OUT_SILENCE),
                },
                (_, None) => simple_fault(kind),
                _ => return err("only `late`, `late-once` and `brown-out` take a time"),
            };
            Control::Inject {
                drive: (*drive).into(),
                fault,
            }
        }
        ("clear", [drive]) | ("clear", [drive, "all"]) => Control::Clear {
            drive: (*drive).into(),
            kind: None,
        },
        ("clear", [drive, kind]) => Control::Clear {
            drive: (*drive).into(),
            kind: Some(kind.parse().map_err(|e| ControlError(format!("{e}")))?),
        },
        ("line", [line, state @ ("up" | "down")]) => Control::Line {
            line: (*line).into(),
            present: *state == "up",
        },
        ("position", [drive, counts]) => match counts.parse::<f64>() {
            Ok(c) if c.is_finite() => Control::Position {
                drive: (*drive).into(),
                counts: c,
            },
            _ => return err("the position must be a finite number of counts"),
        },
        ("status", []) => Control::Status { drive: None },
        ("status", [drive]) => Control::Status {
            drive: Some((*drive).into()),
        },
        ("help", []) => Control::Help,
        ("quit", []) => Control::Quit,
        _ => return err(HELP),
    };
    Ok(Some(control))
}

/// A fault that takes no time argument.
fn simple_fault(kind: FaultKind) -> Fault {
    match kind {
        FaultKind::NoReply => Fault::NoReply,
        FaultKind::Garbage => Fault::Garbage,
        FaultKind::LateReply => Fault::LateReply {
            delay: DEFAULT_LATE_REPLY_DELAY,
        },
        FaultKind::LateAnswer => Fault::LateAnswer {
            delay: DEFAULT_LATE_ANSWER_DELAY,
        },
        FaultKind::BrownOut => Fault::BrownOut {
            silence: DEFAULT_BROWN_OUT_SILENCE,
        },
        FaultKind::DroppedByte => Fault::DroppedByte,
        FaultKind::Overtemperature => Fault::Overtemperature,
        FaultKind::DeviationError => Fault::DeviationError,
        FaultKind::Vanish => Fault::Vanish,
    }
}

/// Carries out `control`; returns the text to print.
pub fn apply(emulator: &Emulator, control: &Control) -> Result<String, String> {
    let e = |e: crate::server::EmulatorError| e.to_string();
    match control {
        Control::Inject { drive, fault } => {
            emulator.inject(drive, *fault).map_err(e)?;
            Ok(format!("ok: {drive} has {}", fault.kind()))
        }
        Control::Clear { drive, kind: None } => {
            emulator.clear_all(drive).map_err(e)?;
            Ok(format!("ok: {drive} cleared"))
        }
        Control::Clear {
            drive,
            kind: Some(kind),
        } => {
            emulator.clear(drive, *kind).map_err(e)?;
            Ok(format!("ok: {drive} cleared of {kind}"))
        }
        Control::Line { line, present } => {
            emulator.set_line_present(line, *present).map_err(e)?;
            Ok(format!(
                "ok: line {line} {}",
                if *present { "up" } else { "down" }
            ))
        }
        Control::Position { drive, counts } => {
            emulator
                .with_drive(drive, |d| d.set_position_counts(*counts))
                .map_err(e)?;
            Ok(format!("ok: {drive} at {counts} counts"))
        }
        Control::Status { drive } => {
            let names: Vec<String> = match drive {
                Some(d) => vec![d.clone()],
                None => emulator.drive_names().into_iter().map(|(d, _)| d).collect(),
            };
            let mut out = Vec::new();
            for name in names {
                let s = emulator.snapshot(&name).map_err(e)?;
                out.push(format!(
                    "{name}: node {} answ {} enabled {} pos {:.0} target {} temp {:.0} ost {}",
                    s.node,
                    s.answer_mode,
                    s.enabled,
                    s.position_counts,
                    s.target_counts,
                    s.temperature_c,
                    s.status_bits
                ));
            }
            Ok(out.join("\n"))
        }
        Control::Help => Ok(HELP.to_string()),
        Control::Quit => Ok("bye".to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_lines_parse_or_say_why_not() {
        assert_eq!(
            parse("fault tilt2 late 0.2").unwrap(),
            Some(Control::Inject {
                drive: "tilt2".into(),
                fault: Fault::LateReply {
                    delay: Duration::from_millis(200)
                }
            })
        );
        assert_eq!(
            parse("clear tilt1 overtemperature").unwrap(),
            Some(Control::Clear {
                drive: "tilt1".into(),
                kind: Some(FaultKind::Overtemperature)
            })
        );
        assert_eq!(
            parse("fault tilt3 late-once").unwrap(),
            Some(Control::Inject {
                drive: "tilt3".into(),
                fault: Fault::LateAnswer {
                    delay: Duration::from_millis(45)
                }
            })
        );
        assert_eq!(
            parse("fault tilt4 brown-out 0.25").unwrap(),
            Some(Control::Inject {
                drive: "tilt4".into(),
                fault: Fault::BrownOut {
                    silence: Duration::from_millis(250)
                }
            })
        );
        assert_eq!(
            parse("fault tilt4 brown-out").unwrap(),
            Some(Control::Inject {
                drive: "tilt4".into(),
                fault: Fault::BrownOut {
                    silence: Duration::from_millis(100)
                }
            })
        );
        assert!(parse("fault tilt4 brown-out soon").is_err());
        assert_eq!(parse("  # a comment").unwrap(), None);
        assert!(parse("fault tilt1 melted").is_err());
        assert!(parse("fault tilt1 garbage 3").is_err());
        assert!(parse("fault tilt1 late -1").is_err());
        assert!(parse("fault tilt1 late 1e30").is_err());
        assert!(parse("position tilt1 NaN").is_err());
        assert!(parse("line bus sideways").is_err());
    }
}
