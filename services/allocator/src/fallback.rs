//! The allocator's own controller, for when the wrench it is given cannot be flown.
//!
//! The allocator is the last stage before the actuators. When its wrench input is refused by
//! physics for longer than `refused_wrench_hold_s` (garbage on `control/wrench_setpoint`, a
//! corrupt attitude-control), holding the last command flies the vehicle open-loop: five
//! seconds of it drifted the hover out of the mocap volume and crashed it. So, in the Simplex
//! way, a known-good law takes over there: it flies the commander's pose setpoint (the hold,
//! then the landing the failsafe commands) on the estimate, and skips the two stages whose
//! output cannot be trusted. Good wrenches give control back to the cascade.
//!
//! The law is the cascade of position and attitude control without their memory (no
//! integrator, no observers), so it has no state to hand over on a swap and none to wind up
//! while it waits:
//! - force, in W: `F_W = m (a_ref + Kp (p_ref - p) + Kd (v_ref - v) - g)`, with g = (0, 0, g)
//!   in NED; in B, `F_B = R_wbᵀ F_W`;
//! - moment, as attitude-control computes it: the rotation vector of `q⁻¹ q_ref` times
//!   `k_attitude` plus the reference's rate is the rate setpoint, limited in magnitude;
//!   `M_cog = J k_rate (ω_sp - ω) + ω × J ω`, and about the rotor-plane centre (where the
//!   allocation's geometry is written) `M = M_cog - r_off × F_B`.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::config::ConfigError;

/// `[fallback]` in allocator.toml.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FallbackConfig {
    /// Whether the allocator flies the commander's setpoint itself once wrenches have been
    /// refused for `refused_wrench_hold_s`. Without it, it holds the last command.
    pub enabled: bool,
    /// Position gain per axis of W (N, E, D), 1/s². > 0.
    pub kp_per_s2: [f64; 3],
    /// Velocity gain per axis of W, 1/s. > 0; with `kp` at least critically damped.
    pub kd_per_s: [f64; 3],
    /// Attitude gain per body axis, 1/s. > 0.
    pub k_attitude_per_s: [f64; 3],
    /// Rate gain per body axis, 1/s. At least twice the attitude gain, so the loops stay apart.
    pub k_rate_per_s: [f64; 3],
    /// The rate setpoint's magnitude limit, rad/s. > 0.
    pub max_body_rate_rad_s: f64,
    /// The newest estimate and setpoint are flown only if this young against the cycle, s:
    /// older, the last command is held instead. > 0.
    pub input_max_age_s: f64,
}

impl FallbackConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let refuse = |key, value: f64, reason| ConfigError {
            key,
            value: value.to_string(),
            reason,
        };
        let positive = |key: &'static str, values: &[f64]| -> Result<(), ConfigError> {
            match values.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                Some(v) => Err(refuse(key, *v, "must be finite and > 0")),
                None => Ok(()),
            }
        };
        positive("fallback.kp_per_s2", &self.kp_per_s2)?;
        positive("fallback.kd_per_s", &self.kd_per_s)?;
        positive("fallback.k_attitude_per_s", &self.k_attitude_per_s)?;
        positive("fallback.k_rate_per_s", &self.k_rate_per_s)?;
        positive("fallback.max_body_rate_rad_s", &[self.max_body_rate_rad_s])?;
        positive("fallback.input_max_age_s", &[self.input_max_age_s])?;
        for (kp, kd) in self.kp_per_s2.iter().zip(&self.kd_per_s) {
            // s² + kd s + kp: damping ratio kd / (2 √kp) below 1 overshoots into the ground.
            if *kd < 2.0 * kp.sqrt() {
                return Err(refuse(
                    "fallback.kd_per_s",
                    *kd,
                    "must be at least 2 √kp per axis (critically damped or more)",
                ));
            }
        }
        for (ka, kr) in self.k_attitude_per_s.iter().zip(&self.k_rate_per_s) {
            if *kr < 2.0 * ka {
                return Err(refuse(
                    "fallback.k_rate_per_s",
                    *kr,
                    "must be at least twice k_attitude_per_s per axis",
                ));
            }
        }
        Ok(())
    }
}

/// The vehicle as the law needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    pub mass_kg: f64,
    pub inertia_kg_m2: Matrix3<f64>,
    /// From the centre of gravity to the centre of the rotor plane, in B, m.
    pub com_offset_m: Vector3<f64>,
    pub gravity_m_s2: f64,
}

/// The estimate, in W (NED) and B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    /// `q_wb`.
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vector3<f64>,
}

/// The commander's pose setpoint, with its feed-forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub acceleration_m_s2: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vector3<f64>,
}

/// The wrench the law asks for: the force in B, the moment about the rotor-plane centre in B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FallbackWrench {
    pub force_body_n: Vector3<f64>,
    pub moment_body_n_m: Vector3<f64>,
}

/// This cycle's wrench for `state` to follow `reference`.
pub fn wrench(
    config: &FallbackConfig,
    plant: &Plant,
    state: &State,
    reference: &Reference,
) -> FallbackWrench {
    let gravity_w = Vector3::new(0.0, 0.0, plant.gravity_m_s2);
    let acceleration = reference.acceleration_m_s2
        + Vector3::from(config.kp_per_s2).component_mul(&(reference.position_m - state.position_m))
        + Vector3::from(config.kd_per_s)
            .component_mul(&(reference.velocity_m_s - state.velocity_m_s));
    let force_w = plant.mass_kg * (acceleration - gravity_w);
    let force_body_n = state.attitude.inverse_transform_vector(&force_w);

    let error = state.attitude.inverse() * reference.attitude;
    let q = error.quaternion();
    let shorter_way = if q.w >= 0.0 { 1.0 } else { -1.0 };
    let attitude_error_rad = 2.0 * shorter_way * q.vector();
    let mut rate_setpoint = Vector3::from(config.k_attitude_per_s)
        .component_mul(&attitude_error_rad)
        + error.transform_vector(&reference.body_rate_rad_s);
    let rate_norm = rate_setpoint.norm();
    if rate_norm > config.max_body_rate_rad_s {
        rate_setpoint *= config.max_body_rate_rad_s / rate_norm;
    }
    let omega = state.body_rate_rad_s;
    let j = plant.inertia_kg_m2;
    let moment_about_cog = j * Vector3::from(config.k_rate_per_s)
        .component_mul(&(rate_setpoint - omega))
        + omega.cross(&(j * omega));
    FallbackWrench {
        force_body_n,
        moment_body_n_m: moment_about_cog - plant.com_offset_m.cross(&force_body_n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> FallbackConfig {
        FallbackConfig {
            enabled: true,
            kp_per_s2: [4.0, 4.0, 6.0],
            kd_per_s: [4.0, 4.0, 5.0],
            k_attitude_per_s: [6.0, 6.0, 4.0],
            k_rate_per_s: [25.0, 25.0, 15.0],
            max_body_rate_rad_s: 3.0,
            input_max_age_s: 0.02,
        }
    }

    fn plant() -> Plant {
        let v = voliro_vehicle::VehicleParams::voliro_2018();
        Plant {
            mass_kg: v.mass_kg,
            inertia_kg_m2: v.inertia(),
            com_offset_m: Vector3::from(v.com_offset_m),
            gravity_m_s2: voliro_vehicle::GRAVITY_M_S2,
        }
    }

    fn at_rest(position_m: Vector3<f64>, attitude: UnitQuaternion<f64>) -> Reference {
        Reference {
            position_m,
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    #[test]
    fn on_its_reference_it_carries_the_weight_in_any_attitude_and_turns_nothing() {
        let p = plant();
        for attitude in [
            UnitQuaternion::identity(),
            UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.3),
            UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
        ] {
            let position = Vector3::new(1.0, -2.0, -1.5);
            let state = State {
                position_m: position,
                velocity_m_s: Vector3::zeros(),
                attitude,
                body_rate_rad_s: Vector3::zeros(),
            };
            let w = wrench(&config(), &p, &state, &at_rest(position, attitude));
            // The rotors' force in W is the weight, upwards (NED: -z).
            let force_w = attitude * w.force_body_n;
            let weight = p.mass_kg * p.gravity_m_s2;
            assert!((force_w - Vector3::new(0.0, 0.0, -weight)).norm() < 1e-9);
            // About the CoG the rotors make no moment: r_off × F is what the rotors' moment
            // about the rotor-plane centre must cancel.
            let about_cog = w.moment_body_n_m + p.com_offset_m.cross(&w.force_body_n);
            assert!(about_cog.norm() < 1e-9, "{about_cog}");
        }
    }

    #[test]
    fn config_refuses_an_underdamped_position_loop_and_coupled_attitude_loops() {
        assert!(config().validate().is_ok());
        let underdamped = FallbackConfig {
            kd_per_s: [1.0, 4.0, 5.0],
            ..config()
        };
        assert_eq!(underdamped.validate().unwrap_err().key, "fallback.kd_per_s");
        let coupled = FallbackConfig {
            k_rate_per_s: [10.0, 25.0, 15.0],
            ..config()
        };
        assert_eq!(coupled.validate().unwrap_err().key, "fallback.k_rate_per_s");
        let nan = FallbackConfig {
            max_body_rate_rad_s: f64::NAN,
            ..config()
        };
        assert!(nan.validate().is_err());
    }

    /// The law against a rigid body integrated here on its own (Newton and Euler, the rotors'
    /// wrench acting at the rotor-plane centre): from 0.4 m off, 60° off and turning, it comes
    /// to the reference without overshooting the height by more than a few centimetres.
    #[test]
    fn it_brings_a_rigid_body_back_to_its_reference() {
        let (c, p) = (config(), plant());
        let reference = at_rest(
            Vector3::new(0.0, 0.0, -1.5),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5),
        );
        let mut state = State {
            position_m: Vector3::new(0.3, -0.2, -1.3),
            velocity_m_s: Vector3::new(0.2, 0.0, 0.1),
            attitude: UnitQuaternion::from_euler_angles(0.8, -0.6, 0.0),
            body_rate_rad_s: Vector3::new(0.5, -0.3, 0.2),
        };
        let dt = 0.001;
        let j_inv = p.inertia_kg_m2.try_inverse().unwrap();
        let mut highest_m = f64::INFINITY;
        for _ in 0..8000 {
            let w = wrench(&c, &p, &state, &reference);
            // The wrench about the CoG: the force applied at the rotor-plane centre.
            let moment_cog = w.moment_body_n_m + p.com_offset_m.cross(&w.force_body_n);
            let acceleration_w = state.attitude * w.force_body_n / p.mass_kg
                + Vector3::new(0.0, 0.0, p.gravity_m_s2);
            let omega = state.body_rate_rad_s;
            let omega_dot = j_inv * (moment_cog - omega.cross(&(p.inertia_kg_m2 * omega)));
            state.velocity_m_s += acceleration_w * dt;
            state.position_m += state.velocity_m_s * dt;
            state.body_rate_rad_s += omega_dot * dt;
            state.attitude *= UnitQuaternion::from_scaled_axis(state.body_rate_rad_s * dt);
            highest_m = highest_m.min(state.position_m.z);
        }
        assert!(
            (state.position_m - reference.position_m).norm() < 1e-3,
            "{}",
            state.position_m
        );
        assert!(state.attitude.angle_to(&reference.attitude) < 1e-3);
        assert!(highest_m > -1.55, "overshot to {highest_m} m");
    }
}
