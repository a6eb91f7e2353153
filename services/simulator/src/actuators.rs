//! The twelve actuators: six rotor speeds (first-order lag, asymmetric up and down) and six tilt
//! drives (a position loop feeding a rate-limited first-order velocity loop, with the cable's
//! travel stop). Commands are checked here, before they reach the dynamics.

use voliro_vehicle::{VehicleParams, ROTOR_COUNT_USIZE as N};

/// The commanded setpoints, in the paper's rotor order (index 0 is rotor 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorInput {
    /// Desired rotor speeds, rad/s, within [0, n_max].
    pub rotor_speed_rad_s: [f64; N],
    /// Desired tilt angles from the cable-neutral position, rad, within ±tilt_travel.
    pub tilt_rad: [f64; N],
}

impl ActuatorInput {
    /// Rotors stopped, tilts at neutral.
    pub fn idle() -> Self {
        Self {
            rotor_speed_rad_s: [0.0; N],
            tilt_rad: [0.0; N],
        }
    }
}

/// The actuators' physical state: what the drives would measure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorReading {
    pub rotor_speed_rad_s: [f64; N],
    pub tilt_rad: [f64; N],
    pub tilt_rate_rad_s: [f64; N],
}

impl ActuatorReading {
    /// Everything at rest and at neutral.
    pub fn idle() -> Self {
        Self {
            rotor_speed_rad_s: [0.0; N],
            tilt_rad: [0.0; N],
            tilt_rate_rad_s: [0.0; N],
        }
    }
}

/// The actuators' limits and time constants, taken from [`VehicleParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorModel {
    pub max_rotor_speed_rad_s: f64,
    pub rotor_time_constant_up_s: f64,
    pub rotor_time_constant_down_s: f64,
    pub tilt_time_constant_s: f64,
    pub max_tilt_rate_rad_s: f64,
    pub tilt_travel_rad: f64,
    pub tilt_position_gain_per_s: f64,
}

impl ActuatorModel {
    pub fn new(params: &VehicleParams) -> Self {
        Self {
            max_rotor_speed_rad_s: params.max_rotor_speed_rad_s(),
            rotor_time_constant_up_s: params.rotor_time_constant_up_s,
            rotor_time_constant_down_s: params.rotor_time_constant_down_s,
            tilt_time_constant_s: params.tilt_time_constant_s,
            max_tilt_rate_rad_s: params.max_tilt_rate_rad_s,
            tilt_travel_rad: params.tilt_travel_rad,
            tilt_position_gain_per_s: params.tilt_position_gain_per_s,
        }
    }
}

/// Why a command was refused. `rotor_index` is 0-based; the message names the paper's rotor
/// number (index + 1).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// A rotor speed is NaN or infinite.
    #[error("rotor {} (index {rotor_index}): speed {value} rad/s is not finite", rotor_index + 1)]
    NonFiniteRotorSpeed { rotor_index: usize, value: f64 },
    /// A rotor speed is below zero or above n_max.
    #[error(
        "rotor {} (index {rotor_index}): speed {value} rad/s is outside [0, {max_rad_s}]",
        rotor_index + 1
    )]
    RotorSpeedOutOfRange {
        rotor_index: usize,
        value: f64,
        max_rad_s: f64,
    },
    /// A tilt angle is NaN or infinite.
    #[error("rotor {} (index {rotor_index}): tilt {value} rad is not finite", rotor_index + 1)]
    NonFiniteTilt { rotor_index: usize, value: f64 },
    /// A tilt angle is beyond the cable's travel.
    #[error(
        "rotor {} (index {rotor_index}): tilt {value} rad is outside ±{travel_rad}",
        rotor_index + 1
    )]
    TiltOutOfRange {
        rotor_index: usize,
        value: f64,
        travel_rad: f64,
    },
}

/// Checks a command against the actuators' ranges, rotor by rotor, speeds first.
pub fn check_command(cmd: &ActuatorInput, model: &ActuatorModel) -> Result<(), CommandError> {
    for (rotor_index, &value) in cmd.rotor_speed_rad_s.iter().enumerate() {
        if !value.is_finite() {
            return Err(CommandError::NonFiniteRotorSpeed { rotor_index, value });
        }
        if !(0.0..=model.max_rotor_speed_rad_s).contains(&value) {
            return Err(CommandError::RotorSpeedOutOfRange {
                rotor_index,
                value,
                max_rad_s: model.max_rotor_speed_rad_s,
            });
        }
    }
    for (rotor_index, &value) in cmd.tilt_rad.iter().enumerate() {
        if !value.is_finite() {
            return Err(CommandError::NonFiniteTilt { rotor_index, value });
        }
        if value.abs() > model.tilt_travel_rad {
            return Err(CommandError::TiltOutOfRange {
                rotor_index,
                value,
                travel_rad: model.tilt_travel_rad,
            });
        }
    }
    Ok(())
}

/// One rotor, exactly: n(t) = n_des + (n − n_des) e^(−t/τ). The time constant is chosen once per
/// step, which is exact because n approaches n_des monotonically and never crosses it.
pub(crate) fn advance_rotor(n: f64, n_des: f64, model: &ActuatorModel, dt_s: f64) -> f64 {
    let tau = if n_des > n {
        model.rotor_time_constant_up_s
    } else {
        model.rotor_time_constant_down_s
    };
    let next = n_des + (n - n_des) * (-dt_s / tau).exp();
    next.clamp(0.0, model.max_rotor_speed_rad_s)
}

/// One tilt drive. The position loop's output (the rate command) is held over the step, as a
/// drive's discrete position loop holds it; the velocity loop's first-order response to it is
/// exact, so the rate never leaves [ω, ω_cmd] and never exceeds the limit. Reaching the travel
/// stop zeroes the rate.
pub(crate) fn advance_tilt(
    alpha: f64,
    rate: f64,
    alpha_des: f64,
    model: &ActuatorModel,
    dt_s: f64,
) -> (f64, f64) {
    let limit = model.max_tilt_rate_rad_s;
    let rate_cmd = (model.tilt_position_gain_per_s * (alpha_des - alpha)).clamp(-limit, limit);
    let tau = model.tilt_time_constant_s;
    let decay = (-dt_s / tau).exp();
    let next_rate = (rate_cmd + (rate - rate_cmd) * decay).clamp(-limit, limit);
    let next_alpha = alpha + rate_cmd * dt_s + (rate - rate_cmd) * tau * (1.0 - decay);
    let travel = model.tilt_travel_rad;
    if next_alpha.abs() >= travel {
        (next_alpha.clamp(-travel, travel), 0.0)
    } else {
        (next_alpha, next_rate)
    }
}

/// Advances all twelve actuators by `dt_s` towards `cmd` (which must have passed
/// [`check_command`]).
pub fn advance_actuators(
    state: &ActuatorReading,
    cmd: &ActuatorInput,
    model: &ActuatorModel,
    dt_s: f64,
) -> ActuatorReading {
    let mut next = *state;
    for i in 0..N {
        next.rotor_speed_rad_s[i] = advance_rotor(
            state.rotor_speed_rad_s[i],
            cmd.rotor_speed_rad_s[i],
            model,
            dt_s,
        );
        let (alpha, rate) = advance_tilt(
            state.tilt_rad[i],
            state.tilt_rate_rad_s[i],
            cmd.tilt_rad[i],
            model,
            dt_s,
        );
        next.tilt_rad[i] = alpha;
        next.tilt_rate_rad_s[i] = rate;
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> ActuatorModel {
        ActuatorModel::new(&VehicleParams::voliro_2018())
    }

    /// Runs `seconds` in steps of `dt_s`, returning every state after the start.
    fn run(
        start: ActuatorReading,
        cmd: &ActuatorInput,
        seconds: f64,
        dt_s: f64,
    ) -> Vec<ActuatorReading> {
        let m = model();
        let steps = (seconds / dt_s).round() as usize;
        let mut s = start;
        (0..steps)
            .map(|_| {
                s = advance_actuators(&s, cmd, &m, dt_s);
                s
            })
            .collect()
    }

    #[test]
    fn rotor_lag_reaches_63_percent_at_tau_up_and_37_at_tau_down() {
        let m = model();
        let one_minus_inv_e = 1.0 - (-1.0f64).exp();
        let cmd = ActuatorInput {
            rotor_speed_rad_s: [1000.0; N],
            ..ActuatorInput::idle()
        };
        // 12.5 ms in 50 steps of 0.25 ms.
        let up = run(
            ActuatorReading::idle(),
            &cmd,
            m.rotor_time_constant_up_s,
            2.5e-4,
        );
        assert_eq!(up.len(), 50);
        let n = up[49].rotor_speed_rad_s[0];
        assert!((n - 1000.0 * one_minus_inv_e).abs() < 1e-9, "{n}");
        let spinning = ActuatorReading {
            rotor_speed_rad_s: [1000.0; N],
            ..ActuatorReading::idle()
        };
        let down = run(
            spinning,
            &ActuatorInput::idle(),
            m.rotor_time_constant_down_s,
            2.5e-4,
        );
        let n = down.last().unwrap().rotor_speed_rad_s[3];
        assert!((n - 1000.0 * (-1.0f64).exp()).abs() < 1e-9, "{n}");
    }

    #[test]
    fn tilt_slews_at_the_rate_limit_and_settles() {
        let m = model();
        let cmd = ActuatorInput {
            tilt_rad: [3.0, -3.0, 1.0, 0.0, 0.5, -0.2],
            ..ActuatorInput::idle()
        };
        let trace = run(ActuatorReading::idle(), &cmd, 1.5, 2.5e-4);
        let peak = trace
            .iter()
            .map(|s| s.tilt_rate_rad_s[0].abs())
            .fold(0.0, f64::max);
        assert!(peak <= m.max_tilt_rate_rad_s, "peak {peak}");
        assert!(peak > 0.999 * m.max_tilt_rate_rad_s, "peak {peak}");
        // Rate-limited: after 0.2 s at most 7.85 × 0.2 = 1.57 rad.
        let at_200ms = trace[799].tilt_rad[0];
        assert!(
            at_200ms <= 0.2 * m.max_tilt_rate_rad_s && at_200ms > 1.2,
            "{at_200ms}"
        );
        let last = trace.last().unwrap();
        for i in 0..N {
            assert!(
                (last.tilt_rad[i] - cmd.tilt_rad[i]).abs() < 1e-6,
                "rotor {i}"
            );
            assert!(last.tilt_rate_rad_s[i].abs() < 1e-5);
        }
    }

    #[test]
    fn tilt_stops_at_the_travel_limit() {
        let m = model();
        let travel = m.tilt_travel_rad;
        // Slewing at full rate 10 mrad short of the stop, commanded to the stop: the loop
        // overshoots, and the stop catches it.
        let start = ActuatorReading {
            tilt_rad: [travel - 0.01, -(travel - 0.01), 0.0, 0.0, 0.0, 0.0],
            tilt_rate_rad_s: [
                m.max_tilt_rate_rad_s,
                -m.max_tilt_rate_rad_s,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
            ..ActuatorReading::idle()
        };
        let cmd = ActuatorInput {
            tilt_rad: [travel, -travel, 0.0, 0.0, 0.0, 0.0],
            ..ActuatorInput::idle()
        };
        let trace = run(start, &cmd, 0.5, 2.5e-4);
        let mut touched = false;
        for s in &trace {
            assert!(s.tilt_rad[0] <= travel && s.tilt_rad[1] >= -travel);
            if s.tilt_rad[0] == travel {
                touched = true;
                assert_eq!(s.tilt_rate_rad_s[0], 0.0);
            }
        }
        assert!(touched, "the drive never reached the stop");
        assert_eq!(trace.last().unwrap().tilt_rad[1], -travel);
    }

    #[test]
    fn out_of_range_and_non_finite_commands_name_the_rotor() {
        let m = model();
        let mut cmd = ActuatorInput::idle();
        assert_eq!(check_command(&cmd, &m), Ok(()));
        cmd.rotor_speed_rad_s[5] = m.max_rotor_speed_rad_s;
        assert_eq!(check_command(&cmd, &m), Ok(()));
        cmd.rotor_speed_rad_s[2] = f64::NAN;
        match check_command(&cmd, &m) {
            Err(CommandError::NonFiniteRotorSpeed {
                rotor_index: 2,
                value,
            }) => {
                assert!(value.is_nan())
            }
            other => panic!("{other:?}"),
        }
        cmd.rotor_speed_rad_s[2] = -1.0;
        let e = check_command(&cmd, &m).unwrap_err();
        assert!(matches!(
            e,
            CommandError::RotorSpeedOutOfRange { rotor_index: 2, .. }
        ));
        assert!(e.to_string().contains("rotor 3 (index 2)"), "{e}");
        let mut cmd = ActuatorInput::idle();
        cmd.tilt_rad[4] = m.tilt_travel_rad + 1e-9;
        assert!(matches!(
            check_command(&cmd, &m),
            Err(CommandError::TiltOutOfRange { rotor_index: 4, .. })
        ));
        cmd.tilt_rad[4] = f64::NEG_INFINITY;
        assert!(matches!(
            check_command(&cmd, &m),
            Err(CommandError::NonFiniteTilt { rotor_index: 4, .. })
        ));
    }
}
