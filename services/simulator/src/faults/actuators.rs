//! Rotor and tilt faults, in the actuator dynamics and in the rotors' wrench.

use voliro_vehicle::ROTOR_COUNT_USIZE as N;

use crate::actuators::{
    advance_rotor, advance_tilt, ActuatorInput, ActuatorModel, ActuatorReading,
};
use crate::body::BodyWrench;
use crate::model::Model;

/// What the active faults do to the twelve actuators, per rotor (index 0 is rotor 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorFaults {
    /// The motor is off: its speed decays to zero whatever is commanded.
    pub rotor_off: [bool; N],
    /// Factor on the rotor's thrust and drag torque (1: healthy).
    pub thrust_scale: [f64; N],
    /// The tilt does not move.
    pub tilt_stuck: [bool; N],
    /// Time scale of the tilt drive (1: healthy).
    pub tilt_rate_scale: [f64; N],
    /// The true tilt minus the drive's reading, rad.
    pub tilt_offset_rad: [f64; N],
}

impl ActuatorFaults {
    pub fn healthy() -> Self {
        Self {
            rotor_off: [false; N],
            thrust_scale: [1.0; N],
            tilt_stuck: [false; N],
            tilt_rate_scale: [1.0; N],
            tilt_offset_rad: [0.0; N],
        }
    }

    /// [`crate::actuators::advance_actuators`] with these faults.
    pub fn advance(
        &self,
        state: &ActuatorReading,
        cmd: &ActuatorInput,
        model: &ActuatorModel,
        dt_s: f64,
    ) -> ActuatorReading {
        let mut next = *state;
        for i in 0..N {
            // A motor that is off is one whose ESC no longer drives it: it coasts down
            // exactly as it would under a zero command.
            let n_des = if self.rotor_off[i] {
                0.0
            } else {
                cmd.rotor_speed_rad_s[i]
            };
            next.rotor_speed_rad_s[i] =
                advance_rotor(state.rotor_speed_rad_s[i], n_des, model, dt_s);
            if self.tilt_stuck[i] {
                next.tilt_rate_rad_s[i] = 0.0;
                continue;
            }
            let drive = slowed(model, self.tilt_rate_scale[i]);
            let (alpha, rate) = advance_tilt(
                state.tilt_rad[i],
                state.tilt_rate_rad_s[i],
                cmd.tilt_rad[i],
                &drive,
                dt_s,
            );
            next.tilt_rad[i] = alpha;
            next.tilt_rate_rad_s[i] = rate;
        }
        next
    }

    /// [`Model::rotor_wrench`] with these faults: each rotor at its true tilt (reading plus
    /// offset), its force and drag torque scaled together (both are ∝ n², so a weak rotor is
    /// one with a smaller μ and κ alike).
    pub fn rotor_wrench(&self, model: &Model, actuators: &ActuatorReading) -> BodyWrench {
        let mut wrench = BodyWrench::zero();
        for i in 0..N {
            let tilt = match &model.tilt_zero_offset_rad {
                None => actuators.tilt_rad[i] + self.tilt_offset_rad[i],
                Some(zero) => actuators.tilt_rad[i] + zero[i] + self.tilt_offset_rad[i],
            };
            let w = model
                .geometry
                .wrench(i, actuators.rotor_speed_rad_s[i], tilt);
            wrench.force_n += self.thrust_scale[i] * w.force_n;
            wrench.moment_n_m += self.thrust_scale[i] * w.moment_n_m;
        }
        wrench.moment_n_m += model.com_offset_m.cross(&wrench.force_n);
        wrench
    }
}

/// The tilt drive run in slowed time: its trajectory is the healthy one's at `scale`·t. That
/// scales the rate limit and the position gain by `scale` and stretches the velocity loop's
/// time constant by 1/`scale`, which [`advance_tilt`]'s exact discretisation then follows.
fn slowed(model: &ActuatorModel, scale: f64) -> ActuatorModel {
    if scale == 1.0 {
        return *model;
    }
    ActuatorModel {
        max_tilt_rate_rad_s: model.max_tilt_rate_rad_s * scale,
        tilt_position_gain_per_s: model.tilt_position_gain_per_s * scale,
        tilt_time_constant_s: model.tilt_time_constant_s / scale,
        ..*model
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use voliro_vehicle::VehicleParams;

    #[test]
    fn a_slowed_tilt_drive_follows_the_healthy_trajectory_in_stretched_time() {
        let model = ActuatorModel::new(&VehicleParams::voliro_2018());
        let mut slow = ActuatorFaults::healthy();
        let scale = 0.4;
        slow.tilt_rate_scale = [scale; N];
        let cmd = ActuatorInput {
            tilt_rad: [2.0, -1.0, 0.5, 0.0, 3.0, -0.2],
            ..ActuatorInput::idle()
        };
        // 1000 steps of dt slowed against 1000 steps of scale·dt healthy: the same instants
        // of the same trajectory, the rate scaled.
        let (mut a, mut b) = (ActuatorReading::idle(), ActuatorReading::idle());
        let healthy = ActuatorFaults::healthy();
        for _ in 0..1000 {
            a = slow.advance(&a, &cmd, &model, 1e-3);
            b = healthy.advance(&b, &cmd, &model, scale * 1e-3);
        }
        for i in 0..N {
            assert!(
                (a.tilt_rad[i] - b.tilt_rad[i]).abs() < 1e-12,
                "rotor {}",
                i + 1
            );
            assert!((a.tilt_rate_rad_s[i] - scale * b.tilt_rate_rad_s[i]).abs() < 1e-12);
        }
        assert!(a.tilt_rad[4] > 1.0, "the drive moved: {}", a.tilt_rad[4]);
    }
}
