//! The air on the body (`[aero]` in `config/simulator.toml`): quadratic drag of the frame on
//! the air-relative velocity, per body axis. The rotors' own aerodynamics (blade flapping, rotor
//! drag, induced inflow) are not modelled, and the centre of pressure is taken at the centre of
//! gravity, so drag makes no moment.
//!
//! F_B = −½ ρ |v_rel| diag(C_d A) v_rel,B with v_rel = v − v_wind: the dynamic pressure
//! ½ ρ |v_rel|² acting on the area the body shows to the flow.

use nalgebra::Vector3;
use serde::Deserialize;

use crate::body::RigidBodyState;
use crate::config::SimConfigError;

/// `[aero]`: the body's drag and the air it flies through.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AeroConfig {
    /// Air density ρ, kg/m³.
    pub air_density_kg_m3: f64,
    /// Drag area C_d·A along each body axis x, y, z, m².
    pub drag_area_m2: [f64; 3],
    /// Whether drag acts in every run, also in still air (the vehicle's own motion). Off, drag
    /// acts only while a [`crate::VehicleFault::Wind`] blows: every figure from before drag
    /// existed is then reproduced bit for bit, which drag in still air would change.
    pub still_air_drag: bool,
}

impl Default for AeroConfig {
    fn default() -> Self {
        Self {
            air_density_kg_m3: 1.225,
            drag_area_m2: [0.04, 0.04, 0.06],
            still_air_drag: false,
        }
    }
}

impl AeroConfig {
    pub fn validate(&self) -> Result<(), SimConfigError> {
        let rho = self.air_density_kg_m3;
        if !(rho.is_finite() && rho > 0.0) {
            return Err(SimConfigError {
                key: "aero.air_density_kg_m3",
                value: format!("{rho:?}"),
                reason: "must be finite and > 0",
            });
        }
        if !self.drag_area_m2.iter().all(|a| a.is_finite() && *a >= 0.0) {
            return Err(SimConfigError {
                key: "aero.drag_area_m2",
                value: format!("{:?}", self.drag_area_m2),
                reason: "every component must be finite and >= 0",
            });
        }
        Ok(())
    }

    /// The air's velocity in W if drag acts: the wind's, else still air if drag acts without
    /// wind, else `None` (no drag at all: the physics is bit for bit what it was before drag
    /// existed).
    pub fn air_velocity_w(&self, wind_w_m_s: Option<Vector3<f64>>) -> Option<Vector3<f64>> {
        wind_w_m_s.or(self.still_air_drag.then(Vector3::zeros))
    }

    /// The drag force on `body` in air moving at `air_w_m_s` (W), in B, N.
    pub fn drag_force_b(&self, body: &RigidBodyState, air_w_m_s: &Vector3<f64>) -> Vector3<f64> {
        let v_rel_b = body
            .attitude
            .inverse_transform_vector(&(body.velocity_m_s - air_w_m_s));
        let area = Vector3::from(self.drag_area_m2);
        -0.5 * self.air_density_kg_m3 * v_rel_b.norm() * area.component_mul(&v_rel_b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn moving(velocity: Vector3<f64>, yaw_rad: f64) -> RigidBodyState {
        RigidBodyState {
            velocity_m_s: velocity,
            ..RigidBodyState::at_rest(
                Vector3::zeros(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad),
            )
        }
    }

    #[test]
    fn drag_is_exactly_zero_at_rest_in_still_air_and_when_moving_with_the_wind() {
        let aero = AeroConfig::default();
        let at_rest = moving(Vector3::zeros(), 0.3);
        assert_eq!(
            aero.drag_force_b(&at_rest, &Vector3::zeros()),
            Vector3::zeros()
        );
        let wind = Vector3::new(3.0, -1.0, 0.5);
        assert_eq!(
            aero.drag_force_b(&moving(wind, 1.0), &wind),
            Vector3::zeros()
        );
    }

    #[test]
    fn drag_opposes_the_air_relative_velocity_with_each_body_axis_area() {
        let aero = AeroConfig {
            drag_area_m2: [0.03, 0.05, 0.07],
            ..AeroConfig::default()
        };
        // Flying north at 4 m/s into a 2 m/s wind from the north, heading east: the body moves
        // through the air at 6 m/s along −y_B (north is to its left), so only the y area
        // counts, and drag pushes along +y_B.
        let body = moving(Vector3::new(4.0, 0.0, 0.0), std::f64::consts::FRAC_PI_2);
        let f = aero.drag_force_b(&body, &Vector3::new(-2.0, 0.0, 0.0));
        let expected_y = 0.5 * 1.225 * 6.0 * 0.05 * 6.0;
        assert!(
            (f - Vector3::new(0.0, expected_y, 0.0)).norm() < 1e-12,
            "{f}"
        );
        // Diagonal flow: |v_rel| is the whole speed, the area is per axis.
        let body = moving(Vector3::new(3.0, 4.0, 0.0), 0.0);
        let f = aero.drag_force_b(&body, &Vector3::zeros());
        let q = 0.5 * 1.225 * 5.0;
        assert!((f - Vector3::new(-q * 0.03 * 3.0, -q * 0.05 * 4.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn without_still_air_drag_only_a_wind_makes_drag() {
        let off = AeroConfig::default();
        assert_eq!(off.air_velocity_w(None), None);
        let w = Vector3::new(1.0, 2.0, 0.0);
        assert_eq!(off.air_velocity_w(Some(w)), Some(w));
        let on = AeroConfig {
            still_air_drag: true,
            ..off
        };
        assert_eq!(on.air_velocity_w(None), Some(Vector3::zeros()));
    }

    #[test]
    fn bad_aero_values_are_refused_by_key() {
        let mut a = AeroConfig {
            air_density_kg_m3: 0.0,
            ..AeroConfig::default()
        };
        assert_eq!(a.validate().unwrap_err().key, "aero.air_density_kg_m3");
        a.air_density_kg_m3 = 1.2;
        a.drag_area_m2[2] = -0.01;
        assert_eq!(a.validate().unwrap_err().key, "aero.drag_area_m2");
        a.drag_area_m2[2] = f64::NAN;
        assert_eq!(a.validate().unwrap_err().key, "aero.drag_area_m2");
    }
}
