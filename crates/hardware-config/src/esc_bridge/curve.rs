//! Rotor speed → thrust → normalised ESC throttle.
//!
//! The allocator commands rotor speeds `n`. A rotor makes `F = mu n²` (the vehicle model's
//! thrust coefficient); the ESC's measured thrust curve, a table of (thrust, throttle) points,
//! says which throttle makes that thrust. Between points the curve is interpolated linearly,
//! so a table measured on a thrust stand can be used as it is.

use voliro_vehicle::{VehicleParams, ROTOR_COUNT_USIZE as ROTOR_COUNT};

use super::config::{check_curve, EscConfigError};

/// Why a throttle curve could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CurveError {
    /// The table itself is unusable (the message names the key).
    #[error(transparent)]
    Table(#[from] EscConfigError),
    /// The table stops below the thrust the vehicle model allows: the top commands would
    /// have no throttle.
    #[error(
        "`curve_thrust_n` ends at {last_n} N, below the vehicle's max_thrust_per_rotor_n \
         {needed_n} N"
    )]
    DoesNotReachMaxThrust { last_n: f64, needed_n: f64 },
    /// The vehicle's thrust coefficient is not usable.
    #[error("thrust coefficient {0} N/(rad/s)² must be finite and > 0")]
    ThrustCoefficient(f64),
}

/// A rotor speed that must not reach the ESCs.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SpeedError {
    /// NaN or infinite.
    #[error("rotor {rotor}: speed {speed_rad_s} rad/s is not finite")]
    NonFinite { rotor: usize, speed_rad_s: f64 },
    /// Below zero: the ESCs turn one way only.
    #[error("rotor {rotor}: speed {speed_rad_s} rad/s is negative")]
    Negative { rotor: usize, speed_rad_s: f64 },
    /// Above the vehicle's n_max.
    #[error("rotor {rotor}: speed {speed_rad_s} rad/s exceeds n_max {max_rad_s} rad/s")]
    AboveMax {
        rotor: usize,
        speed_rad_s: f64,
        max_rad_s: f64,
    },
}

/// The map from rotor speed to normalised throttle.
#[derive(Debug, Clone, PartialEq)]
pub struct ThrottleCurve {
    thrust_coefficient_n_s2_per_rad2: f64,
    max_speed_rad_s: f64,
    thrust_n: Vec<f64>,
    throttle: Vec<f64>,
}

impl ThrottleCurve {
    /// The curve for `vehicle`, from the table's points.
    pub fn new(
        vehicle: &VehicleParams,
        thrust_n: &[f64],
        throttle: &[f64],
    ) -> Result<Self, CurveError> {
        check_curve(thrust_n, throttle)?;
        let mu = vehicle.thrust_coefficient_n_s2_per_rad2;
        if !(mu.is_finite() && mu > 0.0) {
            return Err(CurveError::ThrustCoefficient(mu));
        }
        let last_n = thrust_n[thrust_n.len() - 1];
        if last_n < vehicle.max_thrust_per_rotor_n {
            return Err(CurveError::DoesNotReachMaxThrust {
                last_n,
                needed_n: vehicle.max_thrust_per_rotor_n,
            });
        }
        Ok(Self {
            thrust_coefficient_n_s2_per_rad2: mu,
            max_speed_rad_s: vehicle.max_rotor_speed_rad_s(),
            thrust_n: thrust_n.to_vec(),
            throttle: throttle.to_vec(),
        })
    }

    pub fn max_speed_rad_s(&self) -> f64 {
        self.max_speed_rad_s
    }

    /// The throttle that makes rotor `rotor` (0-based, for the error) turn at `speed_rad_s`.
    pub fn throttle(&self, rotor: usize, speed_rad_s: f64) -> Result<f64, SpeedError> {
        if !speed_rad_s.is_finite() {
            return Err(SpeedError::NonFinite { rotor, speed_rad_s });
        }
        if speed_rad_s < 0.0 {
            return Err(SpeedError::Negative { rotor, speed_rad_s });
        }
        if speed_rad_s > self.max_speed_rad_s {
            return Err(SpeedError::AboveMax {
                rotor,
                speed_rad_s,
                max_rad_s: self.max_speed_rad_s,
            });
        }
        let thrust_n = self.thrust_coefficient_n_s2_per_rad2 * speed_rad_s * speed_rad_s;
        Ok(self.throttle_for_thrust(thrust_n))
    }

    /// All six throttles, or the first refusal: a command is used whole or not at all.
    pub fn throttles(
        &self,
        speed_rad_s: &[f64; ROTOR_COUNT],
    ) -> Result<[f64; ROTOR_COUNT], SpeedError> {
        let mut out = [0.0; ROTOR_COUNT];
        for (rotor, (u, &n)) in out.iter_mut().zip(speed_rad_s).enumerate() {
            *u = self.throttle(rotor, n)?;
        }
        Ok(out)
    }

    /// `thrust_n` must be within the table, which `new` checked for every allowed speed.
    fn throttle_for_thrust(&self, thrust_n: f64) -> f64 {
        let last = self.thrust_n.len() - 1;
        // The first point whose thrust is >= the demand closes the segment.
        let upper = self
            .thrust_n
            .partition_point(|&t| t < thrust_n)
            .clamp(1, last);
        let (t0, t1) = (self.thrust_n[upper - 1], self.thrust_n[upper]);
        let (u0, u1) = (self.throttle[upper - 1], self.throttle[upper]);
        u0 + (u1 - u0) * (thrust_n - t0) / (t1 - t0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn vehicle() -> VehicleParams {
        VehicleParams::voliro_2018()
    }

    /// PX4's thrust model `F/F_max = f u² + (1 − f) u` with f = 0.5: the shipped table.
    fn shipped_table() -> (Vec<f64>, Vec<f64>) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/esc-bridge.toml");
        let config: crate::esc_bridge::EscBridgeConfig =
            toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        (config.curve_thrust_n, config.curve_throttle)
    }

    #[test]
    fn a_linear_table_gives_throttle_proportional_to_speed_squared() {
        // With throttle = F / F_max the interpolation is exact everywhere, so the curve must
        // reproduce mu n² / F_max, computed here independently.
        let v = vehicle();
        let f_max = v.max_thrust_per_rotor_n;
        let curve = ThrottleCurve::new(
            &v,
            &[0.0, 2.0, 7.0, f_max],
            &[0.0, 2.0 / f_max, 7.0 / f_max, 1.0],
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..1000 {
            let n = rng.random_range(0.0..=v.max_rotor_speed_rad_s());
            let expected = v.thrust_coefficient_n_s2_per_rad2 * n * n / f_max;
            let u = curve.throttle(0, n).unwrap();
            assert!((u - expected).abs() < 1e-12, "n {n}: {u} vs {expected}");
        }
        assert!((curve.throttle(0, v.max_rotor_speed_rad_s()).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(curve.throttle(0, 0.0).unwrap(), 0.0);
    }

    #[test]
    fn table_points_are_hit_exactly_and_segments_interpolate() {
        let v = vehicle();
        let (thrust, throttle) = shipped_table();
        let curve = ThrottleCurve::new(&v, &thrust, &throttle).unwrap();
        let mu = v.thrust_coefficient_n_s2_per_rad2;
        for (&t, &u) in thrust.iter().zip(&throttle) {
            if t > v.max_thrust_per_rotor_n {
                continue;
            }
            let n = (t / mu).sqrt();
            assert!((curve.throttle(0, n).unwrap() - u).abs() < 1e-9, "{t} N");
        }
        // Halfway in thrust between two points is halfway in throttle.
        let (t_mid, u_mid) = (
            (thrust[3] + thrust[4]) / 2.0,
            (throttle[3] + throttle[4]) / 2.0,
        );
        let u = curve.throttle(0, (t_mid / mu).sqrt()).unwrap();
        assert!((u - u_mid).abs() < 1e-9);
        // Hover, 3.2 kg on six rotors, needs about half throttle on this model.
        let hover_n = (v.mass_kg * voliro_vehicle::GRAVITY_M_S2 / 6.0 / mu).sqrt();
        let u_hover = curve.throttle(0, hover_n).unwrap();
        assert!((0.45..0.55).contains(&u_hover), "{u_hover}");
    }

    #[test]
    fn the_curve_is_monotone() {
        let v = vehicle();
        let (thrust, throttle) = shipped_table();
        let curve = ThrottleCurve::new(&v, &thrust, &throttle).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut speeds: Vec<f64> = (0..2000)
            .map(|_| rng.random_range(0.0..=v.max_rotor_speed_rad_s()))
            .collect();
        speeds.sort_by(f64::total_cmp);
        let throttles: Vec<f64> = speeds
            .iter()
            .map(|&n| curve.throttle(0, n).unwrap())
            .collect();
        assert!(throttles.windows(2).all(|w| w[1] >= w[0]));
        assert!(throttles.iter().all(|u| (0.0..=1.0).contains(u)));
    }

    #[test]
    fn bad_speeds_are_refused_with_the_rotor_named() {
        let v = vehicle();
        let (thrust, throttle) = shipped_table();
        let curve = ThrottleCurve::new(&v, &thrust, &throttle).unwrap();
        let n_max = v.max_rotor_speed_rad_s();
        assert!(matches!(
            curve.throttle(2, f64::NAN),
            Err(SpeedError::NonFinite { rotor: 2, .. })
        ));
        assert!(matches!(
            curve.throttle(0, f64::INFINITY),
            Err(SpeedError::NonFinite { .. })
        ));
        assert!(matches!(
            curve.throttle(1, -1e-9),
            Err(SpeedError::Negative { rotor: 1, .. })
        ));
        assert!(matches!(
            curve.throttle(5, n_max * (1.0 + 1e-12)),
            Err(SpeedError::AboveMax { rotor: 5, .. })
        ));
        let mut speeds = [600.0; 6];
        speeds[4] = n_max + 1.0;
        assert!(matches!(
            curve.throttles(&speeds),
            Err(SpeedError::AboveMax { rotor: 4, .. })
        ));
    }

    #[test]
    fn a_table_that_stops_short_of_max_thrust_is_refused() {
        let v = vehicle();
        let e = ThrottleCurve::new(&v, &[0.0, 10.0], &[0.0, 1.0]).unwrap_err();
        assert!(matches!(e, CurveError::DoesNotReachMaxThrust { .. }), "{e}");
    }
}
