//! The ESCs and motors behind the flight controller's outputs: normalised throttle → thrust
//! (the measured thrust curve, the table the ESC bridge inverts) → rotor speed `n = √(F/μ)`.
//!
//! This is the physical side of the bridge's `ThrottleCurve`: the bridge maps a commanded speed
//! to a throttle through the table, the emulated ESC maps the throttle back through the same
//! table, so a correct bridge makes the rotor turn at the speed the allocator asked for (to the
//! float32 precision of the MAVLink controls).

use voliro_vehicle::VehicleParams;

/// Why an ESC model could not be built from a thrust table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EscModelError {
    /// The two columns differ in length or have fewer than two points.
    #[error("the thrust curve needs at least two (thrust, throttle) points of equal count, got {thrust} and {throttle}")]
    Shape { thrust: usize, throttle: usize },
    /// A point is not finite, the columns do not strictly increase, thrust does not start at
    /// 0 N, or a throttle is outside [0, 1].
    #[error("the thrust curve is not an invertible table from 0 N with throttles in [0, 1]")]
    NotInvertible,
    /// The vehicle's thrust coefficient is not finite and positive.
    #[error("thrust coefficient {0} N/(rad/s)² must be finite and > 0")]
    ThrustCoefficient(f64),
}

/// A throttle that no ESC would take.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ThrottleError {
    /// NaN or infinite.
    #[error("rotor {}: throttle {throttle} is not finite", rotor + 1)]
    NonFinite { rotor: usize, throttle: f64 },
    /// Outside the normalised range [0, 1].
    #[error("rotor {}: throttle {throttle} is outside [0, 1]", rotor + 1)]
    OutOfRange { rotor: usize, throttle: f64 },
}

/// Throttle → rotor speed of one ESC and motor (all six are alike).
#[derive(Debug, Clone, PartialEq)]
pub struct EscModel {
    thrust_n: Vec<f64>,
    throttle: Vec<f64>,
    thrust_coefficient_n_s2_per_rad2: f64,
    max_speed_rad_s: f64,
}

impl EscModel {
    /// From the thrust table (`curve_thrust_n`, `curve_throttle` of esc-bridge.toml).
    pub fn new(
        vehicle: &VehicleParams,
        thrust_n: &[f64],
        throttle: &[f64],
    ) -> Result<Self, EscModelError> {
        if thrust_n.len() != throttle.len() || thrust_n.len() < 2 {
            return Err(EscModelError::Shape {
                thrust: thrust_n.len(),
                throttle: throttle.len(),
            });
        }
        let increasing = |v: &[f64]| v.windows(2).all(|w| w[1] > w[0]);
        let finite = thrust_n.iter().chain(throttle).all(|v| v.is_finite());
        if !finite
            || !increasing(thrust_n)
            || !increasing(throttle)
            || thrust_n[0] != 0.0
            || throttle.iter().any(|u| !(0.0..=1.0).contains(u))
        {
            return Err(EscModelError::NotInvertible);
        }
        let mu = vehicle.thrust_coefficient_n_s2_per_rad2;
        if !(mu.is_finite() && mu > 0.0) {
            return Err(EscModelError::ThrustCoefficient(mu));
        }
        Ok(Self {
            thrust_n: thrust_n.to_vec(),
            throttle: throttle.to_vec(),
            thrust_coefficient_n_s2_per_rad2: mu,
            max_speed_rad_s: vehicle.max_rotor_speed_rad_s(),
        })
    }

    /// Thrust of one rotor at normalised throttle `u` (within [0, 1]), N. Below the table's
    /// first throttle the motor does not turn; above its last, it is at the table's end.
    pub fn thrust_n(&self, u: f64) -> f64 {
        let last = self.throttle.len() - 1;
        if u <= self.throttle[0] {
            return 0.0;
        }
        if u >= self.throttle[last] {
            return self.thrust_n[last];
        }
        // The first point at or above u closes the segment; u is strictly inside the table.
        let upper = self.throttle.partition_point(|&x| x < u).clamp(1, last);
        let (u0, u1) = (self.throttle[upper - 1], self.throttle[upper]);
        let (t0, t1) = (self.thrust_n[upper - 1], self.thrust_n[upper]);
        t0 + (t1 - t0) * (u - u0) / (u1 - u0)
    }

    /// The speed rotor `rotor` (0-based, for the error) turns at with throttle `u`, rad/s. The
    /// motor cannot exceed n_max: a table that extends past the vehicle's maximum thrust (or an
    /// f32-rounded top throttle) saturates there, as the motor would.
    pub fn speed_rad_s(&self, rotor: usize, u: f64) -> Result<f64, ThrottleError> {
        if !u.is_finite() {
            return Err(ThrottleError::NonFinite { rotor, throttle: u });
        }
        if !(0.0..=1.0).contains(&u) {
            return Err(ThrottleError::OutOfRange { rotor, throttle: u });
        }
        let n = (self.thrust_n(u) / self.thrust_coefficient_n_s2_per_rad2).sqrt();
        Ok(n.min(self.max_speed_rad_s))
    }

    /// All six speeds, or the first refusal: an output frame is used whole or not at all.
    pub fn speeds_rad_s(&self, throttle: &[f64; 6]) -> Result<[f64; 6], ThrottleError> {
        let mut out = [0.0; 6];
        for (rotor, (n, &u)) in out.iter_mut().zip(throttle).enumerate() {
            *n = self.speed_rad_s(rotor, u)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use voliro_hardware_config::esc_bridge::{EscBridgeConfig, ThrottleCurve};

    fn shipped_bridge() -> EscBridgeConfig {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/esc-bridge.toml");
        toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn the_bridges_curve_round_trips_through_the_wire_precision() {
        let v = VehicleParams::voliro_2018();
        let c = shipped_bridge();
        let bridge = ThrottleCurve::new(&v, &c.curve_thrust_n, &c.curve_throttle).unwrap();
        let esc = EscModel::new(&v, &c.curve_thrust_n, &c.curve_throttle).unwrap();
        let mu = v.thrust_coefficient_n_s2_per_rad2;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n_max = v.max_rotor_speed_rad_s();
        for _ in 0..5000 {
            let n = rng.random_range(0.0..=n_max);
            // SET_ACTUATOR_CONTROL_TARGET carries float32 controls.
            let u = f64::from(bridge.throttle(0, n).unwrap() as f32);
            let back = esc.speed_rad_s(0, u).unwrap();
            // Compared in thrust, where a float32 throttle step (6e-8) is ~2e-6 N on this curve.
            let (f, f_back) = (mu * n * n, mu * back * back);
            assert!((f - f_back).abs() < 1e-5, "n {n}: {f} N vs {f_back} N");
            assert!(back <= n_max);
        }
        assert_eq!(esc.speed_rad_s(0, 1.0).unwrap(), n_max);
        assert_eq!(esc.speed_rad_s(0, 0.0).unwrap(), 0.0);
    }

    #[test]
    fn table_points_give_their_thrust_and_segments_are_linear() {
        let v = VehicleParams::voliro_2018();
        let thrust = [0.0, 2.0, 10.0, 14.0];
        let throttle = [0.1, 0.3, 0.7, 1.0];
        let esc = EscModel::new(&v, &thrust, &throttle).unwrap();
        for (t, u) in thrust.iter().zip(throttle) {
            assert!((esc.thrust_n(u) - t).abs() < 1e-12);
        }
        // Halfway between 0.3 and 0.7 is halfway between 2 N and 10 N.
        assert!((esc.thrust_n(0.5) - 6.0).abs() < 1e-12);
        // Below the first throttle the motor stands still.
        assert_eq!(esc.thrust_n(0.05), 0.0);
        // 14 N is above the vehicle's 13.7 N: the motor stops at n_max.
        assert_eq!(esc.speed_rad_s(3, 1.0).unwrap(), v.max_rotor_speed_rad_s());
        let n = esc.speed_rad_s(0, 0.5).unwrap();
        let expected = (6.0 / v.thrust_coefficient_n_s2_per_rad2).sqrt();
        assert!((n - expected).abs() < 1e-9);
    }

    #[test]
    fn bad_throttles_and_tables_are_refused() {
        let v = VehicleParams::voliro_2018();
        let esc = EscModel::new(&v, &[0.0, 13.7], &[0.0, 1.0]).unwrap();
        assert!(matches!(
            esc.speed_rad_s(2, f64::NAN),
            Err(ThrottleError::NonFinite { rotor: 2, .. })
        ));
        assert!(matches!(
            esc.speed_rad_s(4, 1.0 + 1e-9),
            Err(ThrottleError::OutOfRange { rotor: 4, .. })
        ));
        let mut frame = [0.5; 6];
        frame[5] = -0.1;
        assert!(matches!(
            esc.speeds_rad_s(&frame),
            Err(ThrottleError::OutOfRange { rotor: 5, .. })
        ));
        assert!(EscModel::new(&v, &[0.0], &[0.0]).is_err());
        assert!(EscModel::new(&v, &[0.5, 13.7], &[0.0, 1.0]).is_err());
        assert!(EscModel::new(&v, &[0.0, 5.0, 5.0], &[0.0, 0.5, 1.0]).is_err());
        assert!(EscModel::new(&v, &[0.0, 13.7], &[0.0, 1.5]).is_err());
    }
}
