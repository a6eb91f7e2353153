//! A wall: a plane the vehicle can touch with one point of its body (a tool, or a bumper), as
//! a unilateral spring-damper along the plane's normal with Coulomb friction across it.
//!
//! With the tool point `r` (in B, from the CoG), the plane through `p₀` with outward unit
//! normal `n` (pointing from the wall into free space), the tool's position and velocity in W
//! are `p_t = p + R r`, `v_t = v + R (ω × r)`, its depth `δ = (p₀ − p_t)·n` and its normal
//! speed `v_n = v_t·n`. In contact (`δ > 0`) the wall pushes with
//! `f_n = k δ − c v_n` along `n` (never pulls: `f_n ≥ 0`, so a fast retreat leaves it, as a
//! real wall does), and friction opposes the tangential velocity `v_τ = v_t − v_n n` with
//! `f_τ = −μ f_n v_τ / max(|v_τ|, v_s)`: Coulomb's `μ f_n` while sliding faster than `v_s`,
//! and a steep linear law below it (the regularisation an explicit integrator needs; static
//! friction holds the tool as long as the tangential push stays below `μ f_n`, up to a creep
//! of `v_s` times that push's share of `μ f_n`). The force acts at the tool point: in B it is
//! `F_B = Rᵀ F_W` and its moment about the CoG `r × F_B`.
//!
//! Off by default (`enabled = false` or no table): nothing changes. It comes from a scenario's
//! `[contact]` table (`config/scenarios/wall.toml`), read by the simulator. The stiffness and
//! the friction coefficient may be drawn per run from the seed (`*_spread_fraction`: uniform
//! within ± that fraction), so that a controller cannot be tuned to one wall.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use crate::body::{BodyWrench, RigidBodyState};
use crate::SimConfigError;

/// The random stream the wall's parameters are drawn from (0 is the sensors', the faults use
/// theirs): drawing them never moves another stream.
const CONTACT_STREAM: u64 = 0xC0_47AC7;

/// A scenario's `[contact]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactConfig {
    /// Whether the wall exists in this run.
    #[serde(default)]
    pub enabled: bool,
    /// A point of the wall's surface, in W (NED), m.
    pub plane_point_w_m: [f64; 3],
    /// The wall's outward normal in W (towards free space); normalised on load.
    pub plane_normal_w: [f64; 3],
    /// The point of the body that touches the wall, in B from the CoG, m.
    pub contact_point_body_m: [f64; 3],
    /// Normal stiffness, N/m.
    pub stiffness_n_m: f64,
    /// Normal damping, N s/m.
    pub damping_n_s_m: f64,
    /// Coulomb friction coefficient, 1.
    pub friction_coefficient: f64,
    /// Below this tangential speed friction grows linearly instead of at once, m/s.
    #[serde(default = "default_stick_speed_m_s")]
    pub stick_speed_m_s: f64,
    /// The stiffness is drawn uniformly within ± this fraction of its value, per seed.
    #[serde(default)]
    pub stiffness_spread_fraction: f64,
    /// The friction coefficient likewise.
    #[serde(default)]
    pub friction_spread_fraction: f64,
}

fn default_stick_speed_m_s() -> f64 {
    0.01
}

fn refuse(key: &'static str, value: impl std::fmt::Debug, reason: &'static str) -> SimConfigError {
    SimConfigError {
        key,
        value: format!("{value:?}"),
        reason,
    }
}

impl ContactConfig {
    pub fn validate(&self) -> Result<(), SimConfigError> {
        for (key, v) in [
            ("contact.plane_point_w_m", self.plane_point_w_m),
            ("contact.contact_point_body_m", self.contact_point_body_m),
            ("contact.plane_normal_w", self.plane_normal_w),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(refuse(key, v, "every component must be finite"));
            }
        }
        if Vector3::from(self.plane_normal_w).norm() < 1e-6 {
            return Err(refuse(
                "contact.plane_normal_w",
                self.plane_normal_w,
                "must not be zero",
            ));
        }
        for (key, v) in [
            ("contact.stiffness_n_m", self.stiffness_n_m),
            ("contact.stick_speed_m_s", self.stick_speed_m_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(refuse(key, v, "must be finite and > 0"));
            }
        }
        for (key, v) in [
            ("contact.damping_n_s_m", self.damping_n_s_m),
            ("contact.friction_coefficient", self.friction_coefficient),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(refuse(key, v, "must be finite and >= 0"));
            }
        }
        for (key, v) in [
            (
                "contact.stiffness_spread_fraction",
                self.stiffness_spread_fraction,
            ),
            (
                "contact.friction_spread_fraction",
                self.friction_spread_fraction,
            ),
        ] {
            if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                return Err(refuse(key, v, "must be in [0, 1)"));
            }
        }
        Ok(())
    }

    /// The wall of the run with `seed`, if enabled: its stiffness and friction drawn from the
    /// seed's own stream when they have a spread.
    pub fn model(&self, seed: u64) -> Option<ContactModel> {
        if !self.enabled {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(CONTACT_STREAM);
        let mut draw = |spread: f64| {
            if spread > 0.0 {
                1.0 + rng.random_range(-spread..=spread)
            } else {
                1.0
            }
        };
        let stiffness_n_m = self.stiffness_n_m * draw(self.stiffness_spread_fraction);
        let friction_coefficient = self.friction_coefficient * draw(self.friction_spread_fraction);
        Some(ContactModel {
            plane_point_w_m: Vector3::from(self.plane_point_w_m),
            normal_w: Vector3::from(self.plane_normal_w).normalize(),
            contact_point_body_m: Vector3::from(self.contact_point_body_m),
            stiffness_n_m,
            damping_n_s_m: self.damping_n_s_m,
            friction_coefficient,
            stick_speed_m_s: self.stick_speed_m_s,
        })
    }
}

/// The wall of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactModel {
    pub plane_point_w_m: Vector3<f64>,
    /// Unit, outward.
    pub normal_w: Vector3<f64>,
    pub contact_point_body_m: Vector3<f64>,
    pub stiffness_n_m: f64,
    pub damping_n_s_m: f64,
    pub friction_coefficient: f64,
    pub stick_speed_m_s: f64,
}

/// The wall's push on the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactForce {
    /// In W, N.
    pub force_w_n: Vector3<f64>,
    /// In B, about the CoG.
    pub wrench_b: BodyWrench,
    /// Along the outward normal, N (≥ 0).
    pub normal_force_n: f64,
}

impl ContactModel {
    /// The force on `body`, or `None` out of contact.
    pub fn force(&self, body: &RigidBodyState) -> Option<ContactForce> {
        let r = self.contact_point_body_m;
        let n = self.normal_w;
        let tool_w = body.position_m + body.attitude * r;
        let depth_m = (self.plane_point_w_m - tool_w).dot(&n);
        if depth_m <= 0.0 {
            return None;
        }
        let tool_velocity_w = body.velocity_m_s + body.attitude * body.body_rate_rad_s.cross(&r);
        let normal_speed = tool_velocity_w.dot(&n);
        let normal_force_n = self.stiffness_n_m * depth_m - self.damping_n_s_m * normal_speed;
        if normal_force_n <= 0.0 {
            return None;
        }
        let tangential = tool_velocity_w - normal_speed * n;
        let friction = -self.friction_coefficient * normal_force_n * tangential
            / tangential.norm().max(self.stick_speed_m_s);
        let force_w_n = normal_force_n * n + friction;
        let force_b = body.attitude.inverse_transform_vector(&force_w_n);
        Some(ContactForce {
            force_w_n,
            wrench_b: BodyWrench {
                force_n: force_b,
                moment_n_m: r.cross(&force_b),
            },
            normal_force_n,
        })
    }

    /// `wrench` plus the wall's push on `body` (unchanged out of contact).
    pub fn add_to(&self, body: &RigidBodyState, wrench: &BodyWrench) -> BodyWrench {
        match self.force(body) {
            None => *wrench,
            Some(c) => BodyWrench {
                force_n: wrench.force_n + c.wrench_b.force_n,
                moment_n_m: wrench.moment_n_m + c.wrench_b.moment_n_m,
            },
        }
    }
}

/// The part of a scenario file the simulator reads: its `[contact]` table, if any.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct ScenarioContact {
    #[serde(default)]
    pub contact: Option<ContactConfig>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn wall() -> ContactModel {
        ContactConfig {
            enabled: true,
            plane_point_w_m: [1.0, 0.0, 0.0],
            plane_normal_w: [-2.0, 0.0, 0.0],
            contact_point_body_m: [0.0, 0.0, 0.25],
            stiffness_n_m: 5000.0,
            damping_n_s_m: 100.0,
            friction_coefficient: 0.3,
            stick_speed_m_s: 0.01,
            stiffness_spread_fraction: 0.0,
            friction_spread_fraction: 0.0,
        }
        .model(1)
        .unwrap()
    }

    /// Pitched 90° (body z pointing north), the tool 0.25 m along body z touches the wall
    /// at x = 1 when the CoG is at x = 0.75.
    fn pitched(x_m: f64) -> RigidBodyState {
        RigidBodyState::at_rest(
            Vector3::new(x_m, 0.0, -1.5),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
        )
    }

    #[test]
    fn the_wall_pushes_back_with_its_stiffness_and_never_pulls() {
        let w = wall();
        assert_eq!(w.force(&pitched(0.749)), None);
        let c = w.force(&pitched(0.752)).unwrap();
        // 2 mm deep: 10 N south, along body −z, and no moment (the force is along r).
        assert!((c.force_w_n - Vector3::new(-10.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((c.wrench_b.force_n - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-9);
        assert!(c.wrench_b.moment_n_m.norm() < 1e-9);
        // Leaving at 0.5 m/s from 2 mm: k δ − c v = 10 − 50 < 0, no pull.
        let mut leaving = pitched(0.752);
        leaving.velocity_m_s.x = -0.5;
        assert_eq!(w.force(&leaving), None);
    }

    /// Sliding up the wall at 0.2 m/s: friction μ f_n opposes it (down, +z in NED), at the
    /// tool, so its moment about the CoG is r × F_B; checked against the cross product in W.
    #[test]
    fn sliding_costs_coulomb_friction_at_the_tool_point() {
        let w = wall();
        let mut body = pitched(0.752);
        body.velocity_m_s.z = -0.2;
        let c = w.force(&body).unwrap();
        assert!((c.force_w_n - Vector3::new(-10.0, 0.0, 3.0)).norm() < 1e-9);
        let r_w = body.attitude * w.contact_point_body_m;
        let moment_w = r_w.cross(&c.force_w_n);
        assert!((body.attitude * c.wrench_b.moment_n_m - moment_w).norm() < 1e-9);
        // Slowly (below the stick speed) friction is proportional to the speed.
        body.velocity_m_s.z = -0.005;
        let slow = w.force(&body).unwrap();
        assert!((slow.force_w_n.z - 1.5).abs() < 1e-9);
    }

    #[test]
    fn a_spread_draws_each_seed_its_own_wall_within_it_and_off_is_none() {
        let mut config = ContactConfig {
            stiffness_spread_fraction: 0.3,
            friction_spread_fraction: 0.5,
            ..ContactConfig {
                enabled: true,
                plane_point_w_m: [1.0, 0.0, 0.0],
                plane_normal_w: [-1.0, 0.0, 0.0],
                contact_point_body_m: [0.0, 0.0, 0.25],
                stiffness_n_m: 5000.0,
                damping_n_s_m: 100.0,
                friction_coefficient: 0.3,
                stick_speed_m_s: 0.01,
                stiffness_spread_fraction: 0.0,
                friction_spread_fraction: 0.0,
            }
        };
        let a = config.model(1).unwrap();
        let b = config.model(2).unwrap();
        assert_eq!(a, config.model(1).unwrap());
        assert_ne!(a.stiffness_n_m, b.stiffness_n_m);
        for m in [a, b] {
            assert!((3500.0..=6500.0).contains(&m.stiffness_n_m));
            assert!((0.15..=0.45).contains(&m.friction_coefficient));
        }
        config.enabled = false;
        assert_eq!(config.model(1), None);
        config.plane_normal_w = [0.0; 3];
        assert!(config.validate().is_err());
    }
}
