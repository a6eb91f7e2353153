//! Sampling a scenario: quintic profiles between keyframes, derivatives as feed-forward.

use nalgebra::{UnitQuaternion, Vector3};

use crate::scenario::Scenario;

/// The reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub acceleration_m_s2: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    /// In the reference's body frame, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
    pub scored: bool,
    pub finished: bool,
    /// Force control along a direction (a keyframe's push), if this segment pushes.
    pub contact: Option<ContactSample>,
}

/// A push: along the unit `normal_w` (W), with `force_n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSample {
    pub normal_w: Vector3<f64>,
    pub force_n: f64,
}

/// `R = Rz(ψ) Rx(φ) Ry(θ)`, the paper's zxy convention.
pub fn euler_zxy_to_quaternion(yaw_rad: f64, roll_rad: f64, pitch_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_rad)
}

/// The body rate of `R(t) = Rz(ψ) Rx(φ) Ry(θ)` for Euler rates (ψ̇, φ̇, θ̇), in B.
/// From `[ω]× = Rᵀ Ṙ`: ω = θ̇ e_y + φ̇ Ry(θ)ᵀ e_x + ψ̇ (Rx(φ) Ry(θ))ᵀ e_z.
fn euler_zxy_rates_to_body_rate(
    roll_rad: f64,
    pitch_rad: f64,
    rates: &Vector3<f64>,
) -> Vector3<f64> {
    let (yaw_rate, roll_rate, pitch_rate) = (rates.x, rates.y, rates.z);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_rad);
    let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad);
    pitch_rate * Vector3::y()
        + roll_rate * ry.inverse_transform_vector(&Vector3::x())
        + yaw_rate * (rx * ry).inverse_transform_vector(&Vector3::z())
}

/// Minimum-jerk blend s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two derivatives in τ.
fn quintic(tau: f64) -> (f64, f64, f64) {
    let t2 = tau * tau;
    let t3 = t2 * tau;
    (
        t3 * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
        60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
    )
}

/// A validated scenario, ready to be sampled.
#[derive(Debug, Clone)]
pub struct Trajectory {
    scenario: Scenario,
}

impl Trajectory {
    /// The scenario must have passed [`Scenario::validate`].
    pub fn new(scenario: Scenario) -> Self {
        Self { scenario }
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The reference at `t_s`. Before 0 it is the first keyframe, after the end the last.
    pub fn sample(&self, t_s: f64) -> PoseSample {
        let frames = &self.scenario.keyframes;
        let end_s = self.scenario.duration_s();
        let t = t_s.clamp(0.0, end_s);
        let segment = frames
            .windows(2)
            .position(|w| t <= w[1].t_s)
            .unwrap_or(frames.len() - 2);
        let (a, b) = (&frames[segment], &frames[segment + 1]);
        let span_s = b.t_s - a.t_s;
        let (s, ds, dds) = quintic(((t - a.t_s) / span_s).clamp(0.0, 1.0));
        let (ds, dds) = (ds / span_s, dds / (span_s * span_s));

        let pa = Vector3::from(a.position_m);
        let delta_p = Vector3::from(b.position_m) - pa;
        let ea = Vector3::from(a.yaw_roll_pitch_deg).map(f64::to_radians);
        let delta_e = Vector3::from(b.yaw_roll_pitch_deg).map(f64::to_radians) - ea;
        let euler = ea + s * delta_e;
        let euler_rate = ds * delta_e;

        // A segment pushes if both its keyframes push along the same direction (the last
        // keyframe, held after the end, pushes on if it pushes).
        let direction = |d: Option<[f64; 3]>| d.map(|d| Vector3::from(d).normalize());
        let (da, db) = (direction(a.push_direction_w), direction(b.push_direction_w));
        let contact = match (da, db) {
            (Some(na), Some(nb)) if (na - nb).norm() < 1e-9 => Some(ContactSample {
                normal_w: na,
                force_n: a.push_force_n + s * (b.push_force_n - a.push_force_n),
            }),
            _ => None,
        };
        PoseSample {
            contact,
            position_m: pa + s * delta_p,
            velocity_m_s: ds * delta_p,
            acceleration_m_s2: dds * delta_p,
            attitude: euler_zxy_to_quaternion(euler.x, euler.y, euler.z),
            body_rate_rad_s: euler_zxy_rates_to_body_rate(euler.y, euler.z, &euler_rate),
            scored: t_s >= self.scenario.scored_from_s && t_s <= self.scenario.scored_until_s,
            finished: !self.scenario.endless && t_s >= end_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Keyframe, ScenarioError};

    fn scenario() -> Scenario {
        let k = |t_s, position_m, yaw_roll_pitch_deg| Keyframe {
            t_s,
            position_m,
            yaw_roll_pitch_deg,
            push_direction_w: None,
            push_force_n: 0.0,
        };
        Scenario {
            description: "test".into(),
            scored_from_s: 1.0,
            scored_until_s: 9.0,
            keyframes: vec![
                k(0.0, [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]),
                k(4.0, [1.0, -2.0, -1.5], [30.0, 20.0, 180.0]),
                k(10.0, [1.0, -2.0, -1.5], [30.0, 20.0, 180.0]),
            ],
            endless: false,
            arm_at_s: 0.0,
            faults: Vec::new(),
            contact: None,
        }
    }

    #[test]
    fn keyframes_are_hit_at_rest() {
        let t = Trajectory::new(scenario());
        let s = t.sample(4.0);
        assert!((s.position_m - Vector3::new(1.0, -2.0, -1.5)).norm() < 1e-12);
        assert!(s.velocity_m_s.norm() < 1e-12 && s.acceleration_m_s2.norm() < 1e-12);
        let expected =
            euler_zxy_to_quaternion(30f64.to_radians(), 20f64.to_radians(), 180f64.to_radians());
        assert!(s.attitude.angle_to(&expected) < 1e-12);
        assert!(s.body_rate_rad_s.norm() < 1e-12);
    }

    #[test]
    fn derivatives_agree_with_finite_differences() {
        let t = Trajectory::new(scenario());
        let h = 1e-5;
        for &time in &[0.7, 1.9, 2.0, 3.3] {
            let (before, now, after) = (t.sample(time - h), t.sample(time), t.sample(time + h));
            let velocity = (after.position_m - before.position_m) / (2.0 * h);
            let acceleration = (after.velocity_m_s - before.velocity_m_s) / (2.0 * h);
            assert!((velocity - now.velocity_m_s).norm() < 1e-6);
            assert!((acceleration - now.acceleration_m_s2).norm() < 1e-5);
            // Body rate: the rotation from now to after, in the body frame, per second.
            let step = now.attitude.inverse() * after.attitude;
            let rate = step.scaled_axis() / h;
            assert!(
                (rate - now.body_rate_rad_s).norm() < 1e-4,
                "{rate} vs {}",
                now.body_rate_rad_s
            );
        }
    }

    #[test]
    fn pitch_180_is_reached_through_the_pitch_axis_only() {
        let t = Trajectory::new(scenario());
        let mut s = scenario();
        s.keyframes[1].yaw_roll_pitch_deg = [0.0, 0.0, 180.0];
        let t2 = Trajectory::new(s);
        let mid = t2.sample(2.0);
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        assert!(mid.attitude.angle_to(&expected) < 1e-12);
        assert!(t.sample(2.0).attitude.angle_to(&expected) > 0.1);
    }

    #[test]
    fn an_endless_scenario_holds_its_last_keyframe_and_never_finishes() {
        let k = |t_s, position_m| Keyframe {
            t_s,
            position_m,
            yaw_roll_pitch_deg: [0.0; 3],
            push_direction_w: None,
            push_force_n: 0.0,
        };
        let mut scenario = Scenario {
            description: "hold".into(),
            scored_from_s: 1.0,
            scored_until_s: 2.0,
            keyframes: vec![k(0.0, [0.0, 0.0, 0.0]), k(2.0, [0.0, 0.0, -1.5])],
            endless: true,
            arm_at_s: 0.0,
            faults: Vec::new(),
            contact: None,
        };
        scenario.validate().unwrap();
        let t = Trajectory::new(scenario.clone());
        let late = t.sample(1e6);
        assert!(!late.finished);
        assert_eq!(late.position_m, Vector3::new(0.0, 0.0, -1.5));
        assert_eq!(late.velocity_m_s, Vector3::zeros());
        scenario.endless = false;
        assert!(Trajectory::new(scenario).sample(2.0).finished);
    }

    #[test]
    fn scored_and_finished_flags_follow_the_scenario() {
        let t = Trajectory::new(scenario());
        assert!(!t.sample(0.5).scored && t.sample(1.0).scored && t.sample(9.0).scored);
        assert!(!t.sample(9.5).scored);
        assert!(!t.sample(9.999).finished && t.sample(10.0).finished);
    }

    #[test]
    fn shipped_scenarios_are_valid() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/scenarios");
        let mut count = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            let scenario: Scenario =
                toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            scenario
                .validate()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            count += 1;
        }
        assert!(count >= 3);
    }

    #[test]
    fn validation_names_the_problem() {
        let mut s = scenario();
        s.keyframes[2].t_s = 3.0;
        assert!(matches!(
            s.validate(),
            Err(crate::ScenarioError::TimeNotIncreasing { index: 2, .. })
        ));
        let mut s = scenario();
        s.scored_until_s = 11.0;
        assert!(s.validate().is_err());
        let mut s = scenario();
        s.keyframes[1].position_m[0] = f64::NAN;
        assert!(matches!(
            s.validate(),
            Err(crate::ScenarioError::NotFinite { index: 1, .. })
        ));
    }

    #[test]
    fn a_push_blends_its_force_between_keyframes_pushing_the_same_way_only() {
        let mut sc = scenario();
        let north = Some([2.0, 0.0, 0.0]);
        sc.keyframes[1].push_direction_w = north;
        sc.keyframes[2].push_direction_w = north;
        sc.keyframes[2].push_force_n = 6.0;
        sc.validate().unwrap();
        let t = Trajectory::new(sc.clone());
        assert_eq!(t.sample(2.0).contact, None);
        let mid = t.sample(7.0).contact.unwrap();
        assert!((mid.normal_w - Vector3::x()).norm() < 1e-12);
        // Halfway in time the minimum-jerk blend is at half.
        assert!((mid.force_n - 3.0).abs() < 1e-12);
        assert!((t.sample(10.0).contact.unwrap().force_n - 6.0).abs() < 1e-12);
        let mut bad = sc.clone();
        bad.keyframes[0].push_force_n = 1.0;
        assert!(matches!(
            bad.validate(),
            Err(ScenarioError::BadPush { index: 0, .. })
        ));
        let mut bad = sc;
        bad.keyframes[1].push_direction_w = Some([0.0; 3]);
        assert!(matches!(
            bad.validate(),
            Err(ScenarioError::BadPush { index: 1, .. })
        ));
    }
}
