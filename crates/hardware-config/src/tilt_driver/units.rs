//! Tilt angle ↔ drive counts, and the limits a command must respect before it is sent.

use std::f64::consts::TAU;

/// Hall counts per motor revolution of the MCBL with the 1226…B motor.
pub const HALL_COUNTS_PER_MOTOR_REV: f64 = 3000.0;
/// The cable allows ±360° around the cable-neutral position (paper).
pub const CABLE_TRAVEL_RAD: f64 = TAU;

/// One tilt's mapping: `alpha = zero_offset + direction · 2π · counts / counts_per_rev`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltConversion {
    counts_per_rev: f64,
    zero_offset_rad: f64,
    direction: f64,
}

impl TiltConversion {
    /// `direction` is +1 or −1; the config validation guarantees both arguments make sense.
    pub fn new(counts_per_rev: f64, zero_offset_rad: f64, direction: f64) -> Self {
        Self {
            counts_per_rev,
            zero_offset_rad,
            direction: direction.signum(),
        }
    }

    /// Counts for a tilt angle, before rounding.
    pub fn counts_exact(&self, tilt_rad: f64) -> f64 {
        self.direction * (tilt_rad - self.zero_offset_rad) / TAU * self.counts_per_rev
    }

    /// The count the drive is sent for `tilt_rad` (nearest integer).
    pub fn to_counts(&self, tilt_rad: f64) -> i64 {
        self.counts_exact(tilt_rad).round() as i64
    }

    pub fn to_rad(&self, counts: i64) -> f64 {
        self.zero_offset_rad + self.direction * TAU * counts as f64 / self.counts_per_rev
    }

    /// Counts per second for an output rate, rad/s.
    pub fn counts_per_s(&self, rate_rad_s: f64) -> f64 {
        rate_rad_s / TAU * self.counts_per_rev
    }
}

/// Why a tilt command is refused before any byte is sent.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LimitError {
    /// NaN or infinite.
    #[error("{0} rad is not finite")]
    NotFinite(f64),
    /// Beyond the ±2π the cable allows.
    #[error("{0} rad is beyond the ±{CABLE_TRAVEL_RAD:.4} rad cable travel")]
    BeyondCable(f64),
    /// Outside the configured range of this tilt.
    #[error("{value} rad is outside the configured [{min}, {max}] rad")]
    OutsideLimits { value: f64, min: f64, max: f64 },
}

/// The range a tilt command must lie in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltLimits {
    pub min_rad: f64,
    pub max_rad: f64,
    /// The vehicle's cable travel, ≤ 2π.
    pub travel_rad: f64,
}

impl TiltLimits {
    pub fn check(&self, tilt_rad: f64) -> Result<(), LimitError> {
        if !tilt_rad.is_finite() {
            return Err(LimitError::NotFinite(tilt_rad));
        }
        if tilt_rad.abs() > self.travel_rad.min(CABLE_TRAVEL_RAD) {
            return Err(LimitError::BeyondCable(tilt_rad));
        }
        if tilt_rad < self.min_rad || tilt_rad > self.max_rad {
            return Err(LimitError::OutsideLimits {
                value: tilt_rad,
                min: self.min_rad,
                max: self.max_rad,
            });
        }
        Ok(())
    }

    /// The `LL` values (lower, upper) in counts: the limits as the drive enforces them.
    pub fn counts(&self, conversion: &TiltConversion) -> (i64, i64) {
        let a = conversion.to_counts(self.min_rad);
        let b = conversion.to_counts(self.max_rad);
        (a.min(b), a.max(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_follow_gear_offset_and_direction() {
        // 256:1 gear: one output revolution is 3000 · 256 Hall counts.
        let cpr = HALL_COUNTS_PER_MOTOR_REV * 256.0;
        let forward = TiltConversion::new(cpr, 0.0, 1.0);
        assert_eq!(forward.to_counts(std::f64::consts::FRAC_PI_2), 192_000);
        let reversed = TiltConversion::new(cpr, 0.5, -1.0);
        // 0.5 rad maps to zero; 0.5 + π maps to minus half a revolution.
        assert_eq!(reversed.to_counts(0.5), 0);
        assert_eq!(reversed.to_counts(0.5 + std::f64::consts::PI), -384_000);
        for counts in [-768_000, -1, 0, 12_345, 768_000] {
            assert_eq!(reversed.to_counts(reversed.to_rad(counts)), counts);
        }
        assert!((forward.counts_per_s(TAU) - cpr).abs() < 1e-9);
    }

    #[test]
    fn limits_refuse_nan_cable_and_configured_range() {
        let limits = TiltLimits {
            min_rad: -3.0,
            max_rad: 6.0,
            travel_rad: TAU,
        };
        assert!(matches!(
            limits.check(f64::NAN),
            Err(LimitError::NotFinite(_))
        ));
        assert!(matches!(limits.check(6.3), Err(LimitError::BeyondCable(_))));
        assert!(matches!(
            limits.check(-3.01),
            Err(LimitError::OutsideLimits { .. })
        ));
        assert!(limits.check(6.0).is_ok() && limits.check(-3.0).is_ok());
        let narrower = TiltLimits {
            travel_rad: 1.0,
            ..limits
        };
        assert!(matches!(
            narrower.check(1.5),
            Err(LimitError::BeyondCable(_))
        ));
        let reversed = TiltConversion::new(1000.0, 0.0, -1.0);
        let (lo, hi) = limits.counts(&reversed);
        assert_eq!((lo, hi), (-955, 477));
    }
}
