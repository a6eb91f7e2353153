//! MAV_CMD_INJECT_FAILURE (420) onto the fault tool's catalog (`voliro_runtime::faults`).
//!
//! param1 is the FAILURE_UNIT, param2 the FAILURE_TYPE (OK ends the unit's fault), param3 the
//! instance. The table (ARCHITECTURE.md, "Fault injection from the ground station"):
//!
//! | FAILURE_UNIT        | instance            | target                   | FAILURE_TYPE → kind      |
//! |---------------------|---------------------|--------------------------|--------------------------|
//! | SENSOR_GYRO (0)     | 0 or 1 (one IMU)    | `estimator:sensors/imu`  | OFF, STUCK, GARBAGE, WRONG, SLOW, DELAYED, INTERMITTENT → the message kind of that name |
//! | SENSOR_ACCEL (1)    | 0 or 1              | `estimator:sensors/imu`  | as the gyro              |
//! | SENSOR_VIO (6)      | 0 or 1 (one mocap)  | `estimator:sensors/mocap`| as the gyro              |
//! | SYSTEM_MOTOR (101)  | 1..6 = rotor        | `rotor-<n>` (simulator)  | OFF → `off`              |
//! | SYSTEM_SERVO (102)  | 1..6 = tilt drive   | `tilt-<n>` (simulator)   | STUCK → `stuck`          |
//!
//! A kind is chosen by the FAILURE_TYPE the catalog records for it, and only if every one of
//! its parameters has a default: INJECT_FAILURE carries no amounts (a weak rotor's
//! `thrust_scale`, a slow tilt's `rate_scale`), so those are UNSUPPORTED rather than guessed.
//! Everything else (other units, other types, all motors or servos at once: instance 0) is
//! UNSUPPORTED; an instance that does not exist
//! (rotor 7, IMU 2), or a fault the fault tool or its applier
//! refuses is DENIED.
//!
//! The answer follows the fault, not the request: ACCEPTED only when the applying process
//! reported the fault in effect (or, for OK, over). The bridge's loop never waits: it answers
//! IN_PROGRESS at once (a ground station then stops retransmitting and waits for the final
//! ACK), and sends the final result in the cycle the applier's FaultStatus arrives
//! ([`Injections::on_answer`]).

use voliro_runtime::faults::catalog::{self, Kind};
use voliro_runtime::faults::client::{self, FaultAnswer};
use voliro_runtime::faults::spec::check_params;
use voliro_runtime::prelude::interfaces::FaultRequest;
use voliro_runtime::text::text;

use crate::inbound::CommandRequest;

/// MAVLink's FAILURE_TYPE names, by value; the catalog's kinds carry them.
const FAILURE_TYPES: [&str; 8] = [
    "OK",
    "OFF",
    "STUCK",
    "GARBAGE",
    "WRONG",
    "SLOW",
    "DELAYED",
    "INTERMITTENT",
];

pub const FAILURE_UNIT_SENSOR_GYRO: u32 = 0;
pub const FAILURE_UNIT_SENSOR_ACCEL: u32 = 1;
pub const FAILURE_UNIT_SENSOR_VIO: u32 = 6;
pub const FAILURE_UNIT_SYSTEM_MOTOR: u32 = 101;
pub const FAILURE_UNIT_SYSTEM_SERVO: u32 = 102;

/// The process whose inputs a sensor failure breaks: the estimator, the sensors' consumer, in
/// simulation and on the vehicle alike.
const SENSOR_CONSUMER: &str = "estimator";

/// What one INJECT_FAILURE asks for, mapped.
#[derive(Debug, Clone, PartialEq)]
pub enum Mapped {
    Start {
        unit: u32,
        instance: u32,
        target: String,
        kind: &'static Kind,
        params: Vec<(&'static str, f64)>,
    },
    /// FAILURE_TYPE_OK: end the unit's fault.
    End { unit: u32, instance: u32 },
}

/// Why an INJECT_FAILURE is not carried out.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// Nothing in the stack implements it: MAV_RESULT_UNSUPPORTED.
    Unsupported(String),
    /// Implemented, but not with these parameters, or refused: MAV_RESULT_DENIED.
    Denied(String),
}

fn whole(value: f32, name: &str) -> Result<u32, Refusal> {
    if value.is_finite() && value >= 0.0 && value.fract() == 0.0 && value <= u32::MAX as f32 {
        Ok(value as u32)
    } else {
        Err(Refusal::Denied(format!(
            "{name} {value}: not a whole number >= 0"
        )))
    }
}

fn unit_name(unit: u32) -> String {
    match unit {
        FAILURE_UNIT_SENSOR_GYRO => "SENSOR_GYRO".into(),
        FAILURE_UNIT_SENSOR_ACCEL => "SENSOR_ACCEL".into(),
        FAILURE_UNIT_SENSOR_VIO => "SENSOR_VIO".into(),
        FAILURE_UNIT_SYSTEM_MOTOR => "SYSTEM_MOTOR".into(),
        FAILURE_UNIT_SYSTEM_SERVO => "SYSTEM_SERVO".into(),
        other => format!("unit {other}"),
    }
}

/// The catalog target of `unit`'s `instance` and the kinds it has.
fn target_of(unit: u32, instance: u32) -> Result<(String, &'static [Kind]), Refusal> {
    let name = unit_name(unit);
    match unit {
        FAILURE_UNIT_SENSOR_GYRO | FAILURE_UNIT_SENSOR_ACCEL | FAILURE_UNIT_SENSOR_VIO => {
            if instance > 1 {
                return Err(Refusal::Denied(format!(
                    "{name} instance {instance}: the vehicle has one (instance 0 or 1)"
                )));
            }
            let topic = if unit == FAILURE_UNIT_SENSOR_VIO {
                "sensors/mocap"
            } else {
                "sensors/imu"
            };
            Ok((format!("{SENSOR_CONSUMER}:{topic}"), catalog::MESSAGE_KINDS))
        }
        FAILURE_UNIT_SYSTEM_MOTOR | FAILURE_UNIT_SYSTEM_SERVO => {
            let part = if unit == FAILURE_UNIT_SYSTEM_MOTOR {
                "rotor"
            } else {
                "tilt"
            };
            if instance == 0 {
                return Err(Refusal::Unsupported(format!(
                    "{name} instance 0 (all at once): the catalog has no such target; name one, 1..6"
                )));
            }
            let target = format!("{part}-{instance}");
            let (class, _) = catalog::vehicle_target(&target).ok_or_else(|| {
                Refusal::Denied(format!(
                    "{name} instance {instance}: no {target}; the vehicle's are {part}-1..6"
                ))
            })?;
            Ok((target, class.kinds))
        }
        _ => Err(Refusal::Unsupported(format!(
            "FAILURE_UNIT {unit}: the vehicle has no such part (see ARCHITECTURE.md)"
        ))),
    }
}

/// Maps param1..3 of an INJECT_FAILURE.
pub fn map(param1: f32, param2: f32, param3: f32) -> Result<Mapped, Refusal> {
    let unit = whole(param1, "FAILURE_UNIT")?;
    let failure_type = whole(param2, "FAILURE_TYPE")?;
    let instance = whole(param3, "instance")?;
    let Some(type_name) = FAILURE_TYPES.get(failure_type as usize) else {
        return Err(Refusal::Unsupported(format!(
            "FAILURE_TYPE {failure_type}: not one MAVLink defines"
        )));
    };
    let (target, kinds) = target_of(unit, instance)?;
    if failure_type == 0 {
        return Ok(Mapped::End { unit, instance });
    }
    let name = unit_name(unit);
    let kind = kinds
        .iter()
        .find(|k| k.failure_type == Some(*type_name))
        .ok_or_else(|| {
            Refusal::Unsupported(format!("{name} {type_name}: nothing implements it"))
        })?;
    if let Some(p) = kind.params.iter().find(|p| p.default.is_none()) {
        return Err(Refusal::Unsupported(format!(
            "{name} {type_name} is `{}` of {target}, which needs `{}`; INJECT_FAILURE does not carry it (use `voliro fault`)",
            kind.name, p.key
        )));
    }
    let params = check_params(kind, &[]).map_err(Refusal::Denied)?;
    Ok(Mapped::Start {
        unit,
        instance,
        target,
        kind,
        params,
    })
}

/// The ACK an INJECT_FAILURE gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Accepted,
    Denied,
    Unsupported,
    Failed,
    InProgress,
}

/// What to do with one INJECT_FAILURE now.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Answer at once, with `text` for the log and a STATUSTEXT.
    Answer { verdict: Verdict, text: String },
    /// Send `request`, answer IN_PROGRESS; the final answer follows from
    /// [`Injections::on_answer`].
    Send {
        request: Box<FaultRequest>,
        text: String,
    },
    /// The same unit's request is already on its way (a retransmission): IN_PROGRESS again.
    AlreadyInProgress,
}

/// The final answer to a request sent earlier.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub reply_to: CommandRequest,
    pub verdict: Verdict,
    pub text: String,
    /// For a STATUSTEXT (50 characters): `<target> <kind>: in effect|ended|refused|no answer`.
    pub summary: String,
    /// A start nobody confirmed is cancelled, so that it cannot take effect after FAILED.
    pub cancel: Option<FaultRequest>,
}

#[derive(Debug, Clone)]
struct Active {
    unit: u32,
    instance: u32,
    fault_id: u64,
    target: String,
    kind: &'static str,
}

#[derive(Debug, Clone)]
struct Pending {
    unit: u32,
    instance: u32,
    fault_id: u64,
    target: String,
    kind: &'static str,
    start: bool,
    reply_to: CommandRequest,
}

/// The faults this bridge started and the requests on their way.
#[derive(Debug, Default)]
pub struct Injections {
    enabled: bool,
    active: Vec<Active>,
    pending: Vec<Pending>,
}

impl Injections {
    /// `enabled`: `inject_failure` of gcs-bridge.toml (after PX4's SYS_FAILURE_EN); when off,
    /// every mapped injection is DENIED.
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            ..Default::default()
        }
    }

    /// One INJECT_FAILURE; `fault_id` is the id a new fault gets.
    pub fn on_command(&mut self, command: &CommandRequest, fault_id: u64) -> Decision {
        let [p1, p2, p3, ..] = command.params;
        let mapped = match map(p1, p2, p3) {
            Ok(m) => m,
            Err(Refusal::Unsupported(text)) => {
                return Decision::Answer {
                    verdict: Verdict::Unsupported,
                    text,
                }
            }
            Err(Refusal::Denied(text)) => {
                return Decision::Answer {
                    verdict: Verdict::Denied,
                    text,
                }
            }
        };
        let denied = |text: String| Decision::Answer {
            verdict: Verdict::Denied,
            text,
        };
        if !self.enabled {
            return denied("fault injection is off (gcs-bridge.toml: inject_failure)".into());
        }
        let (unit, instance) = match &mapped {
            Mapped::Start { unit, instance, .. } | Mapped::End { unit, instance } => {
                (*unit, *instance)
            }
        };
        if self
            .pending
            .iter()
            .any(|p| p.unit == unit && p.instance == instance)
        {
            return Decision::AlreadyInProgress;
        }
        let active = self
            .active
            .iter()
            .position(|a| a.unit == unit && a.instance == instance);
        match mapped {
            Mapped::Start {
                target,
                kind,
                params,
                ..
            } => {
                if let Some(i) = active {
                    let a = &self.active[i];
                    return denied(format!(
                        "{} {instance}: `{}` of {} is in effect (fault {}); end it with FAILURE_TYPE_OK first",
                        unit_name(unit),
                        a.kind,
                        a.target,
                        a.fault_id
                    ));
                }
                let request = match client::start_request(fault_id, &target, kind, 0, &params) {
                    Ok(r) => r,
                    Err(e) => return denied(e),
                };
                let text = format!("fault {fault_id}: `{}` of {target} requested", kind.name);
                self.pending.push(Pending {
                    unit,
                    instance,
                    fault_id,
                    target,
                    kind: kind.name,
                    start: true,
                    reply_to: *command,
                });
                Decision::Send {
                    request: Box::new(request),
                    text,
                }
            }
            Mapped::End { .. } => {
                let Some(i) = active else {
                    return denied(format!(
                        "{} {instance}: no fault of it that this link started is in effect",
                        unit_name(unit)
                    ));
                };
                let a = self.active[i].clone();
                let request = match client::end_request(a.fault_id, &a.target, a.kind) {
                    Ok(r) => r,
                    Err(e) => return denied(e),
                };
                self.pending.push(Pending {
                    unit,
                    instance,
                    fault_id: a.fault_id,
                    target: a.target.clone(),
                    kind: a.kind,
                    start: false,
                    reply_to: *command,
                });
                Decision::Send {
                    request: Box::new(request),
                    text: format!(
                        "fault {}: end of `{}` of {} requested",
                        a.fault_id, a.kind, a.target
                    ),
                }
            }
        }
    }

    /// The final answer of the fault client to one of this bridge's requests, if it is one.
    pub fn on_answer(&mut self, answer: &FaultAnswer) -> Option<Outcome> {
        let i = self
            .pending
            .iter()
            .position(|p| p.fault_id == answer.fault_id())?;
        let p = self.pending.remove(i);
        let what = format!("fault {}: `{}` of {}", p.fault_id, p.kind, p.target);
        let (verdict, text, cancel) = match answer {
            FaultAnswer::Applied(s) => {
                self.active.push(Active {
                    unit: p.unit,
                    instance: p.instance,
                    fault_id: p.fault_id,
                    target: p.target.clone(),
                    kind: p.kind,
                });
                (
                    Verdict::Accepted,
                    format!("{what} in effect (applied by pid {})", s.applied_by_pid),
                    None,
                )
            }
            FaultAnswer::Ended(s) => {
                self.forget(p.fault_id);
                (
                    Verdict::Accepted,
                    format!("{what} ended (by pid {})", s.applied_by_pid),
                    None,
                )
            }
            FaultAnswer::Refused(s) => {
                if !p.start {
                    // Ended by someone else (`voliro fault --end`), or its applier restarted.
                    self.forget(p.fault_id);
                }
                (
                    Verdict::Denied,
                    format!(
                        "{what} refused by pid {}: {}",
                        s.applied_by_pid,
                        text(&s.reason)
                    ),
                    None,
                )
            }
            FaultAnswer::Silent { .. } => (
                Verdict::Failed,
                format!(
                    "{what}: no process acknowledged it within {:?}; not known to be in effect",
                    client::ANSWER_TIMEOUT
                ),
                if p.start {
                    client::end_request(p.fault_id, &p.target, p.kind).ok()
                } else {
                    None
                },
            ),
        };
        let state = match answer {
            FaultAnswer::Applied(_) => "in effect",
            FaultAnswer::Ended(_) => "ended",
            FaultAnswer::Refused(_) => "refused",
            FaultAnswer::Silent { .. } => "no answer",
        };
        Some(Outcome {
            reply_to: p.reply_to,
            verdict,
            text,
            summary: format!("{} {}: {state}", p.target, p.kind),
            cancel,
        })
    }

    fn forget(&mut self, fault_id: u64) {
        self.active.retain(|a| a.fault_id != fault_id);
    }
}

#[cfg(test)]
mod tests;
