//! Offboard: the ground station's pose setpoints (`gcs/offboard_setpoint`, from the
//! gcs-bridge), checked and rate-limited into a smooth reference.
//!
//! A setpoint is taken as the new target only if it is finite, its attitude a unit
//! quaternion, and its position inside the geofence box (`[offboard]` in commander.toml);
//! otherwise it is refused and counted, and the previous target stands. The reference moves
//! to the target on a limiter: in position a desired velocity along the error,
//! `min(v_max, √(a_max d), ω d)` (the braking distance at half the acceleration limit, then a
//! linear zone), followed with the acceleration `4ω (v_des − v)` clamped to `a_max`; in the
//! linear zone that is the critically damped `s² + 4ω s + 4ω²` (a double pole at −2ω), so the
//! reference arrives without overshoot and with a continuous acceleration. The attitude does
//! the same on the rotation vector from the reference to the target attitude, in the
//! reference's body frame, with the rate and angular acceleration limits. The velocity,
//! acceleration and body rate of the reference are the controllers' feed-forward.
//!
//! A stream that stops (no new setpoint for `setpoint_timeout_s`) is a hold
//! (`FailsafeCause::OffboardLost`); after `loss_hold_s` more without the operator taking over,
//! a landing.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::flight::{FlightConfigError, Pose};
use crate::trajectory::PoseSample;

/// `[offboard]` of commander.toml.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffboardConfig {
    /// No new setpoint for this long: hold, s.
    pub setpoint_timeout_s: f64,
    /// Held for this long after the stream stopped: land, s.
    pub loss_hold_s: f64,
    /// The geofence box, NED, m: a setpoint outside is refused.
    pub fence_min_m: [f64; 3],
    pub fence_max_m: [f64; 3],
    /// Limits of the reference: speed m/s, acceleration m/s², rate rad/s, angular
    /// acceleration rad/s².
    pub max_speed_m_s: f64,
    pub max_accel_m_s2: f64,
    pub max_rate_rad_s: f64,
    pub max_angular_accel_rad_s2: f64,
    /// The limiter's bandwidth near the target, rad/s (the double pole is at −2ω).
    pub bandwidth_rad_s: f64,
}

impl OffboardConfig {
    pub fn validate(&self) -> Result<(), FlightConfigError> {
        for (key, value) in [
            ("offboard.setpoint_timeout_s", self.setpoint_timeout_s),
            ("offboard.max_speed_m_s", self.max_speed_m_s),
            ("offboard.max_accel_m_s2", self.max_accel_m_s2),
            ("offboard.max_rate_rad_s", self.max_rate_rad_s),
            (
                "offboard.max_angular_accel_rad_s2",
                self.max_angular_accel_rad_s2,
            ),
            ("offboard.bandwidth_rad_s", self.bandwidth_rad_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FlightConfigError {
                    key,
                    value,
                    expected: "must be finite and > 0",
                });
            }
        }
        if !(self.loss_hold_s.is_finite() && self.loss_hold_s >= 0.0) {
            return Err(FlightConfigError {
                key: "offboard.loss_hold_s",
                value: self.loss_hold_s,
                expected: "must be finite and >= 0",
            });
        }
        for axis in 0..3 {
            let (lo, hi) = (self.fence_min_m[axis], self.fence_max_m[axis]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(FlightConfigError {
                    key: "offboard.fence_min_m",
                    value: lo,
                    expected: "each axis finite and below offboard.fence_max_m's",
                });
            }
        }
        Ok(())
    }

    pub fn inside_fence(&self, position_m: &Vector3<f64>) -> bool {
        (0..3).all(|i| (self.fence_min_m[i]..=self.fence_max_m[i]).contains(&position_m[i]))
    }
}

/// Why a setpoint was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// Non-finite, or an attitude that is no unit quaternion.
    Malformed,
    OutsideFence,
}

/// What the offboard setpoints did, for `CommanderStatus`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OffboardCounters {
    pub accepted: u64,
    pub refused_malformed: u64,
    pub refused_outside_fence: u64,
}

/// The limited reference and its derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reference {
    position_m: Vector3<f64>,
    velocity_m_s: Vector3<f64>,
    acceleration_m_s2: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
    body_rate_rad_s: Vector3<f64>,
}

/// The offboard target, the reference flown towards it, and the counts.
#[derive(Debug, Clone)]
pub struct Offboard {
    config: OffboardConfig,
    target: Option<Pose>,
    /// When the newest accepted setpoint was read, ns (the commander's clock).
    received_ns: Option<u64>,
    reference: Option<Reference>,
    last_ns: u64,
    counters: OffboardCounters,
}

/// The limiter's step is never taken longer than this, s (a commander that was paused).
const MAX_STEP_S: f64 = 0.02;

impl Offboard {
    pub fn new(config: OffboardConfig) -> Self {
        Self {
            config,
            target: None,
            received_ns: None,
            reference: None,
            last_ns: 0,
            counters: OffboardCounters::default(),
        }
    }

    pub fn config(&self) -> &OffboardConfig {
        &self.config
    }

    pub fn counters(&self) -> OffboardCounters {
        self.counters
    }

    /// A setpoint read at `now_ns`: checked, then the new target.
    pub fn offer(
        &mut self,
        now_ns: u64,
        position_m: &[f64; 3],
        attitude_q_wxyz: &[f64; 4],
    ) -> Result<(), Refusal> {
        let finite = position_m
            .iter()
            .chain(attitude_q_wxyz)
            .all(|v| v.is_finite());
        let norm = attitude_q_wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !finite || (norm - 1.0).abs() >= 1e-6 {
            self.counters.refused_malformed += 1;
            return Err(Refusal::Malformed);
        }
        let position = Vector3::from(*position_m);
        if !self.config.inside_fence(&position) {
            self.counters.refused_outside_fence += 1;
            return Err(Refusal::OutsideFence);
        }
        let [w, x, y, z] = *attitude_q_wxyz;
        self.target = Some(Pose {
            position_m: position,
            attitude: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
        });
        self.received_ns = Some(now_ns);
        self.counters.accepted += 1;
        Ok(())
    }

    /// Whether a setpoint has been taken within the timeout.
    pub fn fresh(&self, now_ns: u64) -> bool {
        self.received_ns.is_some_and(|t| {
            (now_ns.saturating_sub(t) as f64) * 1e-9 <= self.config.setpoint_timeout_s
        })
    }

    /// Starts the reference at the setpoint being flown, so the switch is bumpless.
    pub fn start(&mut self, now_ns: u64, from: &PoseSample) {
        self.reference = Some(Reference {
            position_m: from.position_m,
            velocity_m_s: from.velocity_m_s,
            acceleration_m_s2: Vector3::zeros(),
            attitude: from.attitude,
            body_rate_rad_s: from.body_rate_rad_s,
        });
        self.last_ns = now_ns;
    }

    /// Stops flying the reference (the target is kept, but a new start needs a fresh one).
    pub fn stop(&mut self) {
        self.reference = None;
    }

    /// Moves the reference on to `now_ns`.
    pub fn advance(&mut self, now_ns: u64) {
        let (Some(r), Some(target)) = (self.reference.as_mut(), self.target) else {
            return;
        };
        let dt = ((now_ns.saturating_sub(self.last_ns)) as f64 * 1e-9).min(MAX_STEP_S);
        self.last_ns = now_ns;
        if dt <= 0.0 {
            return;
        }
        let c = &self.config;
        let omega = c.bandwidth_rad_s;
        // Position.
        let a = limited_acceleration(
            &(target.position_m - r.position_m),
            &r.velocity_m_s,
            c.max_speed_m_s,
            c.max_accel_m_s2,
            omega,
        );
        r.acceleration_m_s2 = a;
        r.velocity_m_s += a * dt;
        r.position_m += r.velocity_m_s * dt;
        // Attitude, on the rotation vector in the reference's body frame.
        let error = (r.attitude.inverse() * target.attitude).scaled_axis();
        let alpha = limited_acceleration(
            &error,
            &r.body_rate_rad_s,
            c.max_rate_rad_s,
            c.max_angular_accel_rad_s2,
            omega,
        );
        r.body_rate_rad_s += alpha * dt;
        r.attitude *= UnitQuaternion::from_scaled_axis(r.body_rate_rad_s * dt);
    }

    /// The reference as a setpoint sample (never scored), if flying.
    pub fn sample(&self) -> Option<PoseSample> {
        self.reference.map(|r| PoseSample {
            position_m: r.position_m,
            velocity_m_s: r.velocity_m_s,
            acceleration_m_s2: r.acceleration_m_s2,
            attitude: r.attitude,
            body_rate_rad_s: r.body_rate_rad_s,
            scored: false,
            finished: false,
            // Offboard setpoints carry no contact request: a ground station cannot push.
            contact: None,
        })
    }
}

/// The limiter's law on one 3-vector error `e` with rate `v`: the desired rate along `e`,
/// `min(v_max, √(a_max |e|), ω |e|)`, followed with `4ω (v_des − v)`, clamped to `a_max`.
fn limited_acceleration(
    e: &Vector3<f64>,
    v: &Vector3<f64>,
    v_max: f64,
    a_max: f64,
    omega: f64,
) -> Vector3<f64> {
    let d = e.norm();
    let v_des = if d > 0.0 {
        e / d * v_max.min((a_max * d).sqrt()).min(omega * d)
    } else {
        Vector3::zeros()
    };
    let a = (v_des - v) * (4.0 * omega);
    let n = a.norm();
    if n > a_max {
        a * (a_max / n)
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> OffboardConfig {
        toml::from_str::<crate::CommanderConfig>(include_str!("../../../config/commander.toml"))
            .expect("the shipped commander.toml parses")
            .offboard
    }

    fn at(position_m: Vector3<f64>) -> PoseSample {
        PoseSample {
            position_m,
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            body_rate_rad_s: Vector3::zeros(),
            scored: false,
            finished: false,
            contact: None,
        }
    }

    #[test]
    fn setpoints_outside_the_fence_or_malformed_are_refused_and_counted() {
        let mut o = Offboard::new(config());
        let level = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(o.offer(0, &[0.0, 0.0, -1.5], &level), Ok(()));
        assert_eq!(
            o.offer(0, &[50.0, 0.0, -1.5], &level),
            Err(Refusal::OutsideFence)
        );
        assert_eq!(
            o.offer(0, &[f64::NAN, 0.0, -1.5], &level),
            Err(Refusal::Malformed)
        );
        assert_eq!(
            o.offer(0, &[0.0, 0.0, -1.5], &[0.5, 0.0, 0.0, 0.0]),
            Err(Refusal::Malformed)
        );
        assert_eq!(
            o.counters(),
            OffboardCounters {
                accepted: 1,
                refused_malformed: 2,
                refused_outside_fence: 1
            }
        );
        assert!(o.fresh(100_000_000));
        assert!(!o.fresh(10_000_000_000));
    }

    /// A 1 m step with a 30° roll: the reference keeps every limit at every step, arrives
    /// without overshooting, and its velocity and acceleration are the derivatives of its
    /// position (checked by finite differences).
    #[test]
    fn a_step_is_flown_within_the_limits_and_without_overshoot() {
        let c = config();
        let mut o = Offboard::new(c.clone());
        let start = Vector3::new(0.0, 0.0, -1.5);
        o.start(0, &at(start));
        let roll = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
        let q = [roll.w, roll.i, roll.j, roll.k];
        o.offer(0, &[1.0, 0.0, -1.5], &q).unwrap();
        let dt_ns = 1_000_000;
        let mut previous = o.sample().unwrap();
        let mut max_x = 0.0f64;
        for k in 1..=10_000u64 {
            o.advance(k * dt_ns);
            let s = o.sample().unwrap();
            assert!(s.velocity_m_s.norm() <= c.max_speed_m_s + 1e-9);
            assert!(s.acceleration_m_s2.norm() <= c.max_accel_m_s2 + 1e-9);
            assert!(s.body_rate_rad_s.norm() <= c.max_rate_rad_s + 1e-9);
            // Semi-implicit Euler: the position moves by the new velocity.
            let dp = (s.position_m - previous.position_m) / 1e-3;
            assert!((dp - s.velocity_m_s).norm() < 1e-9);
            let dv = (s.velocity_m_s - previous.velocity_m_s) / 1e-3;
            assert!((dv - s.acceleration_m_s2).norm() < 1e-9);
            max_x = max_x.max(s.position_m.x);
            previous = s;
        }
        assert!(max_x <= 1.0 + 1e-6, "overshoot: {max_x}");
        assert!((previous.position_m - Vector3::new(1.0, 0.0, -1.5)).norm() < 1e-4);
        assert!(previous.attitude.angle_to(&roll) < 1e-4);
    }
}
