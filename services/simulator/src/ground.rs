//! The ground plane z_W = 0 as a unilateral contact on the landing gear.
//!
//! The gear is modelled as a point `landing_gear_height_m` below the centre of gravity along
//! z_W, whatever the attitude: touchdowns more tilted than `max_ground_tilt_rad` are crashes
//! anyway, so the gear's real shape never matters for a valid landing.

use nalgebra::{UnitQuaternion, Vector3};

use crate::body::{exp_rotation, RigidBodyState};

/// The ground's parameters, from [`crate::SimConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundModel {
    pub landing_gear_height_m: f64,
    pub crash_speed_m_s: f64,
    pub max_ground_tilt_rad: f64,
    pub friction_time_constant_s: f64,
}

/// What happened when the gear reached the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    /// Speed of the centre of gravity at contact, m/s.
    pub speed_m_s: f64,
    /// Angle between z_B and z_W at contact, rad.
    pub tilt_rad: f64,
    pub crashed: bool,
    /// The impact's velocity change of the centre of gravity, in W, m/s.
    pub velocity_change_w_m_s: Vector3<f64>,
}

impl GroundModel {
    /// z_W of the centre of gravity when resting on the gear (negative: above the ground).
    pub fn rest_height_z_m(&self) -> f64 {
        -self.landing_gear_height_m
    }

    /// Whether the gear is at or below the ground.
    pub fn in_contact(&self, body: &RigidBodyState) -> bool {
        body.position_m.z >= self.rest_height_z_m()
    }

    /// The gear has just reached the ground: the vertical velocity stops (an inelastic impact)
    /// and the body is put back on the surface. A crash also stops everything else. The impact
    /// is an impulse within one substep, which the instantaneously sampled IMU does not see.
    pub fn touch_down(&self, body: &RigidBodyState) -> (RigidBodyState, Touchdown) {
        let speed_m_s = body.velocity_m_s.norm();
        let tilt_rad = tilt_from_vertical_rad(&body.attitude);
        let crashed = speed_m_s > self.crash_speed_m_s || tilt_rad > self.max_ground_tilt_rad;
        let mut next = *body;
        next.position_m.z = self.rest_height_z_m();
        next.velocity_m_s.z = 0.0;
        if crashed {
            next.velocity_m_s = Vector3::zeros();
            next.body_rate_rad_s = Vector3::zeros();
        }
        (
            next,
            Touchdown {
                speed_m_s,
                tilt_rad,
                crashed,
                velocity_change_w_m_s: next.velocity_m_s - body.velocity_m_s,
            },
        )
    }

    /// Whether a vehicle on the ground stays there: the net vertical force (rotors plus
    /// gravity, in W, positive down) pushes into the ground. `force_w_n` is the rotors' force
    /// in W.
    pub fn holds(&self, force_w_n: &Vector3<f64>, mass_kg: f64) -> bool {
        force_w_n.z + mass_kg * voliro_vehicle::GRAVITY_M_S2 >= 0.0
    }

    /// Resting for `dt_s`: the ground carries the vertical load and the gear's friction and
    /// footprint carry the horizontal forces and the moments, so what moves is only the
    /// residual horizontal velocity and body rate, both decaying with the friction time
    /// constant. Position and attitude follow that decay exactly (the rate keeps its direction
    /// in B), so the IMU and the truth stay consistent.
    pub fn rest(&self, body: &RigidBodyState, dt_s: f64) -> RigidBodyState {
        let tau = self.friction_time_constant_s;
        let decay = (-dt_s / tau).exp();
        let travelled = tau * (1.0 - decay);
        let v_h = Vector3::new(body.velocity_m_s.x, body.velocity_m_s.y, 0.0);
        let mut attitude = body.attitude * exp_rotation(&(body.body_rate_rad_s * travelled));
        attitude.renormalize();
        RigidBodyState {
            position_m: Vector3::new(
                body.position_m.x + v_h.x * travelled,
                body.position_m.y + v_h.y * travelled,
                self.rest_height_z_m(),
            ),
            velocity_m_s: v_h * decay,
            attitude,
            body_rate_rad_s: body.body_rate_rad_s * decay,
        }
    }

    /// The acceleration (in W) and angular acceleration (in B) of a resting vehicle.
    pub fn resting_acceleration(&self, body: &RigidBodyState) -> (Vector3<f64>, Vector3<f64>) {
        let tau = self.friction_time_constant_s;
        let v_h = Vector3::new(body.velocity_m_s.x, body.velocity_m_s.y, 0.0);
        (-v_h / tau, -body.body_rate_rad_s / tau)
    }
}

/// Angle between the body's z axis and the world's, rad: 0 level, π upside down.
pub fn tilt_from_vertical_rad(attitude: &UnitQuaternion<f64>) -> f64 {
    let z_b_in_w = attitude * Vector3::z();
    z_b_in_w.z.clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ground() -> GroundModel {
        GroundModel {
            landing_gear_height_m: 0.15,
            crash_speed_m_s: 1.5,
            max_ground_tilt_rad: 0.35,
            friction_time_constant_s: 0.05,
        }
    }

    #[test]
    fn tilt_is_measured_from_the_vertical() {
        let q = UnitQuaternion::from_euler_angles(0.3, 0.0, 2.0);
        assert!((tilt_from_vertical_rad(&q) - 0.3).abs() < 1e-12);
        let flipped = UnitQuaternion::from_euler_angles(0.0, std::f64::consts::PI, 0.0);
        assert!((tilt_from_vertical_rad(&flipped) - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn resting_slides_to_a_stop_over_the_friction_length() {
        let g = ground();
        let mut b =
            RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -0.15), UnitQuaternion::identity());
        b.velocity_m_s = Vector3::new(0.2, -0.1, 0.0);
        for _ in 0..4000 {
            b = g.rest(&b, 2.5e-4);
        }
        // Total slide: v0 × tau.
        let expected = Vector3::new(0.2, -0.1, 0.0) * 0.05;
        assert!((b.position_m.xy() - expected.xy()).norm() < 1e-9);
        assert_eq!(b.position_m.z, -0.15);
        assert!(b.velocity_m_s.norm() < 1e-8);
    }
}
