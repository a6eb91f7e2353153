//! Position control: the paper's PID with feed-forward. It turns the position error in the world
//! frame into the total force the body must produce, expressed in the body frame.
//!
//! The paper writes `F_B = R_IBᵀ (k_p e + k_d ė + k_i ∫e + m g + p̈_des)` in a z-up frame. In
//! NED, holding the vehicle against gravity takes a force along −z, and the feed-forward must
//! be scaled by the mass to be a force, so here
//! `F_W = m (k_p e + k_d ė + k_i ∫e + p̈_des − g_W)`, `g_W = (0, 0, +g)`, `F_B = R_wbᵀ F_W`.
//! The gains are per unit mass (1/s², 1/s, 1/s³), so they do not change with the payload.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;
use voliro_vehicle::GRAVITY_M_S2;

/// Gains and limits, from `config/position-control.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionControlConfig {
    /// Proportional gain per axis (x, y, z), 1/s².
    pub kp_per_s2: [f64; 3],
    /// Derivative gain per axis, 1/s.
    pub kd_per_s: [f64; 3],
    /// Integral gain per axis, 1/s³.
    pub ki_per_s3: [f64; 3],
    /// The integral's contribution is held within this acceleration per axis, m/s²: it is
    /// there to trim a steady disturbance, not to fight a saturated actuator.
    pub integral_limit_m_s2: f64,
    /// A gap between estimates longer than this skips the integral and derivative update.
    pub max_dt_s: f64,
    /// Deadline on the state estimate, s.
    pub estimate_deadline_s: f64,
    /// A pose setpoint older than this (against the estimate's cycle) is not used: the
    /// vehicle holds the position where it was when the setpoints stopped, s.
    pub setpoint_max_age_s: f64,
    /// Without a usable estimate in the air, the body's force is this fraction of the weight,
    /// straight up in the last attitude that was known: a slow open-loop descent (0.95: the
    /// vehicle sinks at 0.49 m/s²), never zero thrust.
    pub blind_descent_thrust_fraction: f64,
}

/// A config value that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: &'static str,
}

impl PositionControlConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let non_negative = |key, values: &[f64]| {
            if values.iter().all(|v| v.is_finite() && *v >= 0.0) {
                Ok(())
            } else {
                Err(ConfigError {
                    key,
                    reason: "every entry must be finite and >= 0",
                })
            }
        };
        non_negative("kp_per_s2", &self.kp_per_s2)?;
        non_negative("kd_per_s", &self.kd_per_s)?;
        non_negative("ki_per_s3", &self.ki_per_s3)?;
        non_negative("integral_limit_m_s2", &[self.integral_limit_m_s2])?;
        for (key, v) in [
            ("max_dt_s", self.max_dt_s),
            ("estimate_deadline_s", self.estimate_deadline_s),
            ("setpoint_max_age_s", self.setpoint_max_age_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    key,
                    reason: "must be finite and > 0",
                });
            }
        }
        // Below ~0.8 the descent is a fall; at 1 or above it is no descent.
        let f = self.blind_descent_thrust_fraction;
        if !(f.is_finite() && (0.8..1.0).contains(&f)) {
            return Err(ConfigError {
                key: "blind_descent_thrust_fraction",
                reason: "must be in [0.8, 1)",
            });
        }
        Ok(())
    }
}

/// Why a handed-over state cannot be continued from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestoreError {
    #[error("the integral is not finite")]
    NonFinite,
    #[error("the integral on axis {axis} is {value_m_s2} m/s², beyond this controller's limit of {limit_m_s2} m/s²")]
    BeyondLimit {
        axis: usize,
        value_m_s2: f64,
        limit_m_s2: f64,
    },
}

/// The estimated state the controller needs.
#[derive(Debug, Clone, Copy)]
pub struct PositionState {
    pub stamp_ns: u64,
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// The reference, in W.
#[derive(Debug, Clone, Copy)]
pub struct PositionReference {
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub acceleration_m_s2: Vector3<f64>,
}

/// The reference for a setpoint `age_ns` old. Once it is older than `max_age_ns` the
/// commander has stopped (its process died or hangs): hold its last position, at rest. Its
/// feed-forward is not flown on: it belongs to a trajectory nobody follows any more. The last
/// setpoint is the one the vehicle tracked within millimetres, so the hold needs no state of
/// its own (and a swapped-in controller holds the same point). `true` while holding.
pub fn reference_for_age(
    reference: PositionReference,
    age_ns: u64,
    max_age_ns: u64,
) -> (PositionReference, bool) {
    if age_ns <= max_age_ns {
        return (reference, false);
    }
    let hold = PositionReference {
        position_m: reference.position_m,
        velocity_m_s: Vector3::zeros(),
        acceleration_m_s2: Vector3::zeros(),
    };
    (hold, true)
}

/// The PID with its integral state.
#[derive(Debug, Clone)]
pub struct PositionController {
    config: PositionControlConfig,
    mass_kg: f64,
    integral_m_s2: Vector3<f64>,
    last_stamp_ns: Option<u64>,
}

impl PositionController {
    pub fn new(config: PositionControlConfig, mass_kg: f64) -> Self {
        Self {
            config,
            mass_kg,
            integral_m_s2: Vector3::zeros(),
            last_stamp_ns: None,
        }
    }

    /// Forgets the integral (the vehicle is on the ground, or the estimate is not usable).
    pub fn reset(&mut self) {
        self.integral_m_s2 = Vector3::zeros();
        self.last_stamp_ns = None;
    }

    /// The integral term, m/s², for logging and tests.
    pub fn integral_m_s2(&self) -> Vector3<f64> {
        self.integral_m_s2
    }

    /// The stamp of the estimate the integral was last advanced at.
    pub fn last_stamp_ns(&self) -> Option<u64> {
        self.last_stamp_ns
    }

    /// Continues from another instance's integral and stamp (a hot-swap or a restart). An
    /// integral this controller's limit would never have reached is refused, not clipped: the
    /// instance is not the one to continue from it.
    pub fn restore(
        &mut self,
        integral_m_s2: Vector3<f64>,
        last_stamp_ns: Option<u64>,
    ) -> Result<(), RestoreError> {
        if !integral_m_s2.iter().all(|v| v.is_finite()) {
            return Err(RestoreError::NonFinite);
        }
        let limit = self.config.integral_limit_m_s2;
        if let Some(axis) = (0..3).find(|&a| integral_m_s2[a].abs() > limit) {
            return Err(RestoreError::BeyondLimit {
                axis,
                value_m_s2: integral_m_s2[axis],
                limit_m_s2: limit,
            });
        }
        self.integral_m_s2 = integral_m_s2;
        self.last_stamp_ns = last_stamp_ns;
        Ok(())
    }

    /// The blind descent's body-frame force, N: `blind_descent_thrust_fraction` of the weight,
    /// up in the world, expressed in the last attitude known to be right. The integral is
    /// forgotten: it trimmed a state no longer seen.
    pub fn blind_descent(&mut self, last_known_attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
        self.reset();
        let force_world = Vector3::new(
            0.0,
            0.0,
            -self.config.blind_descent_thrust_fraction * self.mass_kg * GRAVITY_M_S2,
        );
        last_known_attitude.inverse_transform_vector(&force_world)
    }

    /// The body-frame force for this estimate, N. `dt` comes from the estimate stamps. The
    /// integral advances only when `integrate` (in the air: on the ground it would wind up
    /// against the ground's reaction).
    pub fn update(
        &mut self,
        state: &PositionState,
        reference: &PositionReference,
        integrate: bool,
    ) -> Vector3<f64> {
        let position_error = reference.position_m - state.position_m;
        let velocity_error = reference.velocity_m_s - state.velocity_m_s;
        let dt_s = self
            .last_stamp_ns
            .filter(|&last| state.stamp_ns > last)
            .map(|last| (state.stamp_ns - last) as f64 * 1e-9)
            .filter(|&dt| dt <= self.config.max_dt_s);
        self.last_stamp_ns = Some(state.stamp_ns);
        if let Some(dt_s) = dt_s.filter(|_| integrate) {
            let limit = self.config.integral_limit_m_s2;
            for axis in 0..3 {
                let grown = self.integral_m_s2[axis]
                    + self.config.ki_per_s3[axis] * position_error[axis] * dt_s;
                // Conditional integration: past the limit the integral stops growing rather
                // than being clipped after the fact.
                if grown.abs() <= limit || grown.abs() < self.integral_m_s2[axis].abs() {
                    self.integral_m_s2[axis] = grown;
                }
            }
        }
        let kp = Vector3::from(self.config.kp_per_s2);
        let kd = Vector3::from(self.config.kd_per_s);
        let gravity = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let acceleration = kp.component_mul(&position_error)
            + kd.component_mul(&velocity_error)
            + self.integral_m_s2
            + reference.acceleration_m_s2
            - gravity;
        let force_world = self.mass_kg * acceleration;
        state.attitude.inverse_transform_vector(&force_world)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn config() -> PositionControlConfig {
        PositionControlConfig {
            kp_per_s2: [4.0, 5.0, 6.0],
            kd_per_s: [3.0, 3.0, 3.0],
            ki_per_s3: [1.0, 1.0, 1.0],
            integral_limit_m_s2: 2.0,
            max_dt_s: 0.05,
            estimate_deadline_s: 0.05,
            setpoint_max_age_s: 0.5,
            blind_descent_thrust_fraction: 0.95,
        }
    }

    fn at_rest(attitude: UnitQuaternion<f64>) -> PositionState {
        PositionState {
            stamp_ns: 0,
            position_m: Vector3::zeros(),
            velocity_m_s: Vector3::zeros(),
            attitude,
        }
    }

    fn hold(position_m: Vector3<f64>) -> PositionReference {
        PositionReference {
            position_m,
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
        }
    }

    #[test]
    fn level_hover_asks_for_weight_upwards() {
        let mut c = PositionController::new(config(), 3.2);
        let f = c.update(
            &at_rest(UnitQuaternion::identity()),
            &hold(Vector3::zeros()),
            true,
        );
        assert!((f - Vector3::new(0.0, 0.0, -3.2 * GRAVITY_M_S2)).norm() < 1e-12);
    }

    #[test]
    fn upside_down_the_lift_points_along_body_plus_z() {
        let mut c = PositionController::new(config(), 3.2);
        let flipped = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI);
        let f = c.update(&at_rest(flipped), &hold(Vector3::zeros()), true);
        assert!((f - Vector3::new(0.0, 0.0, 3.2 * GRAVITY_M_S2)).norm() < 1e-9);
    }

    #[test]
    fn error_north_pushes_north_with_kp_times_mass() {
        let mut c = PositionController::new(config(), 2.0);
        let f = c.update(
            &at_rest(UnitQuaternion::identity()),
            &hold(Vector3::new(0.5, 0.0, 0.0)),
            true,
        );
        assert!((f.x - 2.0 * 4.0 * 0.5).abs() < 1e-12);
        // 90° yaw: north is the body's −y.
        let mut c = PositionController::new(config(), 2.0);
        let yawed = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI / 2.0);
        let f = c.update(&at_rest(yawed), &hold(Vector3::new(0.5, 0.0, 0.0)), true);
        assert!((f.y + 4.0).abs() < 1e-12 && f.x.abs() < 1e-12);
    }

    #[test]
    fn moving_too_fast_down_brakes_upwards_with_kd() {
        let mut c = PositionController::new(config(), 1.0);
        let mut state = at_rest(UnitQuaternion::identity());
        state.velocity_m_s = Vector3::new(0.0, 0.0, 1.0);
        let f = c.update(&state, &hold(Vector3::zeros()), true);
        assert!((f.z - (-3.0 - GRAVITY_M_S2)).abs() < 1e-12);
    }

    #[test]
    fn integral_grows_with_time_from_stamps_and_stops_at_its_limit() {
        let mut c = PositionController::new(config(), 1.0);
        let reference = hold(Vector3::new(1.0, 0.0, 0.0));
        let mut state = at_rest(UnitQuaternion::identity());
        for k in 0..=1000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        // 1 s at 1 m error with ki = 1/s³: 1 m/s².
        assert!((c.integral_m_s2().x - 1.0).abs() < 1e-9);
        for k in 1001..=10_000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        assert!(c.integral_m_s2().x <= 2.0 + 1e-12 && c.integral_m_s2().x > 1.99);
    }

    #[test]
    fn a_restored_controller_continues_exactly_and_refuses_what_its_limit_forbids() {
        let reference = hold(Vector3::new(0.3, -0.2, 0.1));
        let mut state = at_rest(UnitQuaternion::identity());
        let mut original = PositionController::new(config(), 1.0);
        for k in 0..500 {
            state.stamp_ns = k * 1_000_000;
            original.update(&state, &reference, true);
        }
        let mut successor = PositionController::new(config(), 1.0);
        successor
            .restore(original.integral_m_s2(), original.last_stamp_ns())
            .unwrap();
        for k in 500..1000 {
            state.stamp_ns = k * 1_000_000;
            assert_eq!(
                original.update(&state, &reference, true),
                successor.update(&state, &reference, true)
            );
        }
        let err = successor
            .restore(Vector3::new(0.0, 2.5, 0.0), None)
            .unwrap_err();
        assert!(
            matches!(err, RestoreError::BeyondLimit { axis: 1, .. }),
            "{err}"
        );
        assert_eq!(
            successor.restore(Vector3::new(f64::NAN, 0.0, 0.0), None),
            Err(RestoreError::NonFinite)
        );
    }

    #[test]
    fn a_stale_setpoint_becomes_a_hold_at_its_position_at_rest() {
        let moving = PositionReference {
            position_m: Vector3::new(1.0, 0.0, -1.5),
            velocity_m_s: Vector3::new(0.5, 0.0, 0.0),
            acceleration_m_s2: Vector3::new(0.1, 0.0, 0.0),
        };
        let ms = 1_000_000u64;
        let (r, holding) = reference_for_age(moving, 500 * ms, 500 * ms);
        assert!(!holding && r.velocity_m_s == moving.velocity_m_s);
        let (r, holding) = reference_for_age(moving, 501 * ms, 500 * ms);
        assert!(holding && r.position_m == moving.position_m);
        assert_eq!(r.velocity_m_s + r.acceleration_m_s2, Vector3::zeros());
    }

    #[test]
    fn a_gap_in_estimates_does_not_integrate() {
        let mut c = PositionController::new(config(), 1.0);
        let reference = hold(Vector3::new(1.0, 0.0, 0.0));
        let mut state = at_rest(UnitQuaternion::identity());
        c.update(&state, &reference, true);
        state.stamp_ns = 1_000_000_000;
        c.update(&state, &reference, true);
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
    }

    #[test]
    fn on_the_ground_the_integral_does_not_wind_up() {
        let mut c = PositionController::new(config(), 3.2);
        let mut state = at_rest(UnitQuaternion::identity());
        // Resting 15 cm below a setpoint for a second, 1 ms steps.
        let reference = hold(Vector3::new(0.0, 0.0, -0.15));
        for k in 0..1000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, false);
        }
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
        for k in 1000..2000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        // In the air it integrates: ki_z e_z t = 1/s³ · (−0.15 m) · 1 s (1000 steps of 1 ms,
        // the first from the last step on the ground).
        assert!(
            (c.integral_m_s2().z - (-0.15)).abs() < 1e-9,
            "{}",
            c.integral_m_s2()
        );
    }

    #[test]
    fn the_blind_descent_lifts_a_fraction_of_the_weight_straight_up_in_the_world() {
        let mut c = PositionController::new(config(), 3.2);
        let tilted = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let f_body = c.blind_descent(&tilted);
        let f_world = tilted * f_body;
        let weight_n = 3.2 * GRAVITY_M_S2;
        assert!((f_world - Vector3::new(0.0, 0.0, -0.95 * weight_n)).norm() < 1e-12);
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
    }
}
