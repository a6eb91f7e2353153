//! Attitude control: the paper's cascade. An outer loop turns the quaternion error into a body
//! rate, an inner loop turns the rate error into a moment, and the output is the full wrench.
//!
//! The paper writes the error as `q_des ⊗ q̂*`, which is the error expressed in the world frame,
//! and then uses it as a body rate. Here the error is taken in the body frame,
//! `q_err = q̂* ⊗ q_des`, so that its vector part is a body-frame rotation and can be compared
//! with the gyro; `sign(q_w,err)` picks the shorter way round, as in the paper, to avoid
//! unwinding. The rate loop is `M = J k_r (ω_des − ω̂) + ω̂ × J ω̂ − r_off × F` with `k_r` in 1/s,
//! the paper's `k_r` scaled by the inertia so that each axis has the same bandwidth.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Deserialize;

/// Gains, from `config/attitude-control.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeControlConfig {
    /// Attitude-loop gain per body axis: body rate per radian of error, 1/s.
    pub k_attitude_per_s: [f64; 3],
    /// Rate-loop gain per body axis: angular acceleration per rad/s of rate error, 1/s.
    pub k_rate_per_s: [f64; 3],
    /// Largest body rate the attitude loop may ask for, rad/s.
    pub max_body_rate_rad_s: f64,
    /// Deadline on the force setpoint (the trigger), s.
    pub force_deadline_s: f64,
    /// A pose setpoint older than this (against the force's cycle) is not flown: the vehicle
    /// holds the last setpoint's attitude without its feed-forward rate, s.
    pub setpoint_max_age_s: f64,
    /// An estimate older than this (against the force's cycle) is not flown on: no moment is
    /// commanded from a state that is not current, s.
    pub estimate_max_age_s: f64,
}

/// A config value that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: &'static str,
}

impl AttitudeControlConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key, values: &[f64]| {
            if values.iter().all(|v| v.is_finite() && *v > 0.0) {
                Ok(())
            } else {
                Err(ConfigError {
                    key,
                    reason: "every entry must be finite and > 0",
                })
            }
        };
        positive("k_attitude_per_s", &self.k_attitude_per_s)?;
        positive("k_rate_per_s", &self.k_rate_per_s)?;
        positive("max_body_rate_rad_s", &[self.max_body_rate_rad_s])?;
        positive("force_deadline_s", &[self.force_deadline_s])?;
        positive("setpoint_max_age_s", &[self.setpoint_max_age_s])?;
        positive("estimate_max_age_s", &[self.estimate_max_age_s])
    }
}

/// The reference for a setpoint `age_ns` old: past `max_age_ns` the commander has stopped, and
/// the vehicle holds the last setpoint's attitude at rest, without the feed-forward rate of a
/// manoeuvre nobody flies any more. `true` while holding.
pub fn reference_for_age(
    reference: AttitudeReference,
    age_ns: u64,
    max_age_ns: u64,
) -> (AttitudeReference, bool) {
    if age_ns <= max_age_ns {
        return (reference, false);
    }
    let hold = AttitudeReference {
        attitude: reference.attitude,
        body_rate_rad_s: Vector3::zeros(),
    };
    (hold, true)
}

/// The estimated rotational state.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeState {
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vector3<f64>,
}

/// The attitude reference.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeReference {
    pub attitude: UnitQuaternion<f64>,
    /// Feed-forward body rate of the reference, in its own body frame, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
}

/// The cascade. It has no memory: each cycle depends only on its inputs.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    config: AttitudeControlConfig,
    inertia_kg_m2: Matrix3<f64>,
    /// From the centre of gravity to the centre of the rotor plane, in B, m.
    com_offset_m: Vector3<f64>,
}

/// One cycle's result.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeOutput {
    pub body_rate_setpoint_rad_s: Vector3<f64>,
    /// About the centre of the rotor plane, N m.
    pub moment_n_m: Vector3<f64>,
    /// True if the attitude loop asked for more than `max_body_rate_rad_s` and was limited.
    pub rate_limited: bool,
}

impl AttitudeController {
    pub fn new(
        config: AttitudeControlConfig,
        inertia_kg_m2: Matrix3<f64>,
        com_offset_m: Vector3<f64>,
    ) -> Self {
        Self {
            config,
            inertia_kg_m2,
            com_offset_m,
        }
    }

    /// The moment for this cycle, given the body force the position loop asked for.
    pub fn update(
        &self,
        state: &AttitudeState,
        reference: &AttitudeReference,
        force_body_n: &Vector3<f64>,
    ) -> AttitudeOutput {
        let error = state.attitude.inverse() * reference.attitude;
        let q = error.quaternion();
        let shorter_way = if q.w >= 0.0 { 1.0 } else { -1.0 };
        // 2 q_v is the rotation vector for small errors, so k_attitude is a plain 1/s gain.
        let attitude_error_rad = 2.0 * shorter_way * q.vector();
        // The reference's own rate, seen from the current body frame.
        let feed_forward = error.transform_vector(&reference.body_rate_rad_s);
        let mut rate_setpoint = Vector3::from(self.config.k_attitude_per_s)
            .component_mul(&attitude_error_rad)
            + feed_forward;
        let rate_norm = rate_setpoint.norm();
        let rate_limited = rate_norm > self.config.max_body_rate_rad_s;
        if rate_limited {
            // Limit the magnitude but keep the direction: the rotation still heads the
            // shortest way to the reference.
            rate_setpoint *= self.config.max_body_rate_rad_s / rate_norm;
        }
        let omega = state.body_rate_rad_s;
        let angular_acceleration =
            Vector3::from(self.config.k_rate_per_s).component_mul(&(rate_setpoint - omega));
        let moment_about_cog =
            self.inertia_kg_m2 * angular_acceleration + omega.cross(&(self.inertia_kg_m2 * omega));
        // The rotors act about the rotor-plane centre; the force there adds r_off × F about
        // the CoG, so ask the rotors for that much less.
        let moment_n_m = moment_about_cog - self.com_offset_m.cross(force_body_n);
        AttitudeOutput {
            body_rate_setpoint_rad_s: rate_setpoint,
            moment_n_m,
            rate_limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn a_stale_setpoint_is_held_without_its_feed_forward_rate() {
        let turning = AttitudeReference {
            attitude: UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.2),
            body_rate_rad_s: Vector3::new(0.0, 0.6, 0.0),
        };
        let ms = 1_000_000u64;
        let (r, holding) = reference_for_age(turning, 500 * ms, 500 * ms);
        assert!(!holding && r.body_rate_rad_s == turning.body_rate_rad_s);
        let (r, holding) = reference_for_age(turning, 501 * ms, 500 * ms);
        assert!(holding && r.attitude == turning.attitude);
        assert_eq!(r.body_rate_rad_s, Vector3::zeros());
    }

    fn controller(com_offset_m: Vector3<f64>) -> AttitudeController {
        AttitudeController::new(
            AttitudeControlConfig {
                k_attitude_per_s: [6.0, 6.0, 4.0],
                k_rate_per_s: [20.0, 20.0, 10.0],
                max_body_rate_rad_s: 3.0,
                setpoint_max_age_s: 0.5,
                estimate_max_age_s: 0.02,
                force_deadline_s: 0.05,
            },
            Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09)),
            com_offset_m,
        )
    }

    fn still(attitude: UnitQuaternion<f64>) -> AttitudeState {
        AttitudeState {
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    fn target(attitude: UnitQuaternion<f64>) -> AttitudeReference {
        AttitudeReference {
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    #[test]
    fn small_pitch_error_gives_positive_pitch_moment_with_the_gains() {
        let c = controller(Vector3::zeros());
        let angle = 0.01;
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle)),
            &Vector3::zeros(),
        );
        // ω_des ≈ 6·0.01, M = J_yy · 20 · ω_des.
        let expected = 0.04 * 20.0 * 6.0 * 2.0 * (angle / 2.0).sin();
        assert!((out.moment_n_m.y - expected).abs() < 1e-12);
        assert!(out.moment_n_m.x.abs() < 1e-15 && out.moment_n_m.z.abs() < 1e-15);
    }

    #[test]
    fn error_is_in_the_body_frame() {
        // Upside down (180° about y), a roll error about body x must give a body-x moment of
        // the same sign, not a mirrored one.
        let c = controller(Vector3::zeros());
        let base = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI);
        let goal = base * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.05);
        let out = c.update(&still(base), &target(goal), &Vector3::zeros());
        assert!(out.moment_n_m.x > 0.0 && out.moment_n_m.y.abs() < 1e-12);
    }

    #[test]
    fn the_shorter_way_round_is_taken() {
        // A 350° rotation about z is a −10° one: the controller must turn negatively.
        let c = controller(Vector3::zeros());
        let goal = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 350f64.to_radians());
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(goal),
            &Vector3::zeros(),
        );
        assert!(out.body_rate_setpoint_rad_s.z < 0.0);
        // Same attitude, the other quaternion sign: same answer.
        let negated = UnitQuaternion::new_unchecked(-goal.into_inner());
        let again = c.update(
            &still(UnitQuaternion::identity()),
            &target(negated),
            &Vector3::zeros(),
        );
        assert!((again.moment_n_m - out.moment_n_m).norm() < 1e-12);
    }

    #[test]
    fn spinning_body_gets_the_gyroscopic_term() {
        let c = controller(Vector3::zeros());
        let omega = Vector3::new(1.0, 2.0, 0.5);
        let state = AttitudeState {
            attitude: UnitQuaternion::identity(),
            body_rate_rad_s: omega,
        };
        // The reference spins with the body: no rate error, only ω × Jω remains.
        let reference = AttitudeReference {
            attitude: UnitQuaternion::identity(),
            body_rate_rad_s: omega,
        };
        let out = c.update(&state, &reference, &Vector3::zeros());
        let j = Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09));
        assert!((out.moment_n_m - omega.cross(&(j * omega))).norm() < 1e-12);
    }

    #[test]
    fn com_offset_moment_is_removed_from_the_rotor_moment() {
        // CoG 1 cm below the rotor plane centre... r_off points from CoG to centre: −z (up).
        let r_off = Vector3::new(0.0, 0.0, -0.01);
        let c = controller(r_off);
        let force = Vector3::new(2.0, 0.0, -30.0);
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(UnitQuaternion::identity()),
            &force,
        );
        // The force acting at the centre adds r_off × F about the CoG; the rotors must
        // produce the opposite so that the CoG sees zero.
        assert!((out.moment_n_m + r_off.cross(&force)).norm() < 1e-12);
        assert!(out.moment_n_m.norm() > 0.0);
    }

    #[test]
    fn large_errors_are_rate_limited_and_reported() {
        let c = controller(Vector3::zeros());
        let goal = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.0);
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(goal),
            &Vector3::zeros(),
        );
        assert!(out.rate_limited);
        assert!((out.body_rate_setpoint_rad_s.norm() - 3.0).abs() < 1e-12);
    }
}
