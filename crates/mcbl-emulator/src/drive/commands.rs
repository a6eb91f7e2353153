//! What a drive does with each command: the queries (answered in every mode) and the commands
//! (confirmed only with `ANSW2`), with the manual's argument ranges.

use super::{answer, rpm, Drive, Motion, Notify, Outcome, BAUD_RATES};
use super::{MAX_ACCELERATION_REV_S2, MAX_POSITION_COUNTS, MAX_SPEED_RPM};
use crate::frame::HostFrame;

impl Drive {
    pub(super) fn run(&mut self, frame: &HostFrame) -> Outcome {
        let arg = frame.argument;
        let value = |text: String| Outcome::Value(text);
        let query = |text: String| {
            if arg.is_some() {
                Outcome::Done(Err(answer::INVALID_PARAMETER))
            } else {
                value(text)
            }
        };
        match frame.command.as_str() {
            "POS" => query(format!("{}", self.position.round() as i64)),
            "TPOS" => query(format!("{}", self.target)),
            "GN" => query(format!("{}", rpm(self.velocity_counts_s).round() as i64)),
            "GRC" => query(format!("{}", self.current_ma())),
            "TEM" => query(format!("{}", self.temperature_c.round() as i64)),
            "OST" => query(format!("{}", self.status_bits())),
            "GTYP" => query(self.identity.device_type.clone()),
            "GSER" => query(self.identity.serial_number.clone()),
            "VER" => query(self.identity.version.clone()),
            "GNODEADR" => query(format!("{}", self.node)),
            command => Outcome::Done(self.command(command, arg)),
        }
    }

    fn command(&mut self, command: &str, arg: Option<i64>) -> Result<(), &'static str> {
        let none = |arg: Option<i64>| arg.map_or(Ok(()), |_| Err(answer::INVALID_PARAMETER));
        let within = |arg: Option<i64>, lo: i64, hi: i64| match arg {
            Some(v) if (lo..=hi).contains(&v) => Ok(v),
            _ => Err(answer::INVALID_PARAMETER),
        };
        match command {
            "EN" => {
                none(arg)?;
                self.refuse_if_hot()?;
                self.enabled = true;
            }
            "DI" => {
                none(arg)?;
                self.enabled = false;
            }
            "LA" => {
                self.loaded_target = within(arg, -MAX_POSITION_COUNTS, MAX_POSITION_COUNTS)?;
            }
            "LR" => {
                let delta = within(arg, -2 * MAX_POSITION_COUNTS, 2 * MAX_POSITION_COUNTS)?;
                let next = self.loaded_target + delta;
                within(Some(next), -MAX_POSITION_COUNTS, MAX_POSITION_COUNTS)?;
                self.loaded_target = next;
            }
            "M" => {
                none(arg)?;
                self.refuse_if_hot()?;
                self.target = self.clamp_to_limits(self.loaded_target);
                self.motion = Motion::Position;
            }
            "V" => {
                let rpm = within(arg, -MAX_SPEED_RPM, MAX_SPEED_RPM)?;
                self.refuse_if_hot()?;
                self.motion = Motion::Velocity {
                    rpm: rpm as f64,
                    reference_counts: self.position,
                };
            }
            "SP" => self.max_speed_rpm = within(arg, 0, MAX_SPEED_RPM)?,
            "AC" => self.acceleration = within(arg, 0, MAX_ACCELERATION_REV_S2)?,
            "DEC" => self.deceleration = within(arg, 0, MAX_ACCELERATION_REV_S2)?,
            "LL" => {
                let limit = within(arg, -MAX_POSITION_COUNTS, MAX_POSITION_COUNTS)?;
                if limit >= 0 {
                    self.upper_limit = limit;
                } else {
                    self.lower_limit = limit;
                }
            }
            "APL" => self.limits_active = within(arg, 0, 1)? == 1,
            "HO" => {
                let home = match arg {
                    None => 0,
                    Some(_) => within(arg, -MAX_POSITION_COUNTS, MAX_POSITION_COUNTS)?,
                };
                let delta = home as f64 - self.position;
                self.position = home as f64;
                self.shaft.shift(delta);
                self.target = home;
                self.loaded_target = home;
                self.motion = Motion::Position;
            }
            "NP" => {
                self.notify = Some(match arg {
                    None => Notify::TargetAttained,
                    Some(_) => {
                        let counts = within(arg, -MAX_POSITION_COUNTS, MAX_POSITION_COUNTS)? as f64;
                        Notify::Passing {
                            counts,
                            above: self.position > counts,
                        }
                    }
                });
            }
            "ANSW" => self.answer_mode = within(arg, 0, 2)? as u8,
            "NODEADR" => self.node = within(arg, 0, 255)? as u8,
            "BAUD" => {
                let rate = arg.ok_or(answer::INVALID_PARAMETER)?;
                if !BAUD_RATES.contains(&rate) {
                    return Err(answer::INVALID_PARAMETER);
                }
                self.baud = rate;
            }
            _ => return Err(answer::UNKNOWN_COMMAND),
        }
        Ok(())
    }

    fn refuse_if_hot(&self) -> Result<(), &'static str> {
        if self.overtemperature {
            Err(answer::OVERTEMPERATURE)
        } else {
            Ok(())
        }
    }

    fn clamp_to_limits(&self, counts: i64) -> i64 {
        if self.limits_active {
            counts.clamp(self.lower_limit, self.upper_limit)
        } else {
            counts
        }
    }
}
