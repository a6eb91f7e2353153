//! The allocator's configuration (`config/allocator.toml`), declared once with units and
//! validated on load. The vehicle's own limits (n_max, tilt travel) come from `VehicleParams`.

use serde::Deserialize;

/// Settings of the allocator that are not properties of the vehicle.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AllocatorConfig {
    /// Below this commanded thrust the rotor's direction is ill-defined (atan2 of two near-zero
    /// numbers): the rotor keeps its measured tilt and spins at the small commanded speed, N.
    pub min_thrust_for_tilt_n: f64,
    /// After choosing the tilts, recompute the rotor speeds so that the wrench made with the
    /// tilts the rotors have now (the measured ones) is as close as possible to the allocated
    /// one (bounded least squares on the thrusts). See `tilt_aware`.
    pub tilt_aware_speeds: bool,
    /// The tilt-aware pass may raise a rotor's thrust to at most this multiple of what the
    /// first pass gave it (never above the maximum). 1 only slows rotors that point the wrong
    /// way; see `tilt_aware` for why more is risky with real motor lag. Must be ≥ 1.
    pub tilt_aware_max_thrust_gain: f64,
    /// A measured tilt may lie this far outside the travel (sensor noise, overshoot) before
    /// it is refused as impossible, rad.
    pub measured_tilt_margin_rad: f64,
    /// A rotor is flagged saturated when its thrust reaches this fraction of the maximum.
    pub saturation_flag_fraction: f64,
    /// Commanded tilts stay within ±this, rad: the tilt equivalents α + 2πk are chosen inside
    /// it, and a held tilt is brought inside it. At most the vehicle's travel, at least π (so
    /// that every thrust direction has an equivalent), and no wider than the range every tilt
    /// drive accepts (tilt-driver.toml `min_rad`/`max_rad`), or the driver refuses the command.
    pub command_travel_limit_rad: f64,
    /// Fault detection (see `monitor`): a healthy actuator's time constants may be off by up
    /// to this factor (≥ 1) from vehicle.toml's. The rotors' speed floor rises with K tau_up
    /// and falls with tau_down / K; a tilt's distance to its command closes at 1/K of the
    /// drive's nominal rate.
    pub actuator_lag_tolerance_factor: f64,
    /// A rotor's measured speed may lie this fraction below its floor before it counts as
    /// missing: the measurement's own error (telemetry resolution, the ESC's steady-state
    /// error), in (0, 1).
    pub rotor_speed_tolerance_fraction: f64,
    /// A tilt may be this far from where a healthy drive would be (encoder resolution,
    /// backlash, the drive's steady-state error) before it counts as not following, rad.
    pub tilt_tracking_tolerance_rad: f64,
    /// A tilt reading older than this is stale: the drive is treated as fixed at it, s.
    pub max_tilt_reading_age_s: f64,
    /// A drive that was faulted or stale must be healthy this long before it is used again, s.
    pub tilt_readmit_s: f64,
    /// Which allocation flies: `pseudo-inverse` (the paper's, with the limits, stateless) or
    /// `differential` (incremental, the tilt rate and travel as constraints; `differential`).
    pub method: AllocationMethod,
    /// The differential allocation's settings (read whichever method flies).
    pub differential: DifferentialConfig,
    /// A wrench is refused by physics when its force exceeds this multiple of what six rotors
    /// at full thrust give, or its moment this multiple of what they give at the arm's end
    /// (`wrench_guard`). ≥ 1.
    pub max_wrench_reach_factor: f64,
    /// Refused wrenches are answered with the last command; after this long the allocator
    /// reports itself Degraded (the commander holds, then lands), s. > 0.
    pub refused_wrench_hold_s: f64,
    /// What flies once wrenches have been refused that long (`fallback.rs`).
    pub fallback: crate::fallback::FallbackConfig,
}

/// The allocation method (`method` in allocator.toml).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AllocationMethod {
    /// Each cycle on its own: the pseudo-inverse, the null-space redistribution within the
    /// rotor limits, the tilt as the atan2 of the decomposed forces (its nearest equivalent).
    PseudoInverse,
    /// Each cycle an increment from the last command, solved as a box-constrained least
    /// squares with the tilt rate and the travel as bounds (`differential.rs`).
    Differential,
}

/// `[differential]` in allocator.toml; see `differential.rs` for the problem they weigh.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DifferentialConfig {
    /// The moment error's weight, as the force at the arm's end that makes it, relative to
    /// the force error's (1): how much the attitude comes before the position. ≥ 1.
    pub moment_priority: f64,
    /// The efficiency term's weight relative to the force error's, > 0 and ≤ 1e-3 (it must
    /// only choose among the increments that make the wrench).
    pub efficiency_weight: f64,
    /// p of the efficiency Σ (f/f_max)^p: 2 is the paper's minimum norm (Σ n⁴), larger
    /// shares the load more evenly. In [2, 8].
    pub efficiency_exponent: f64,
    /// Weight of Σ dalpha², N² per rad², relative to the force error's: a tie-break for tilts
    /// that do not matter. > 0 and ≤ 1e-3.
    pub tilt_damping_weight: f64,
    /// The thrust floor of every rotor in use while a wrench is requested, N: it keeps each
    /// tilt's effect on the wrench non-zero, so that a rotor that must reverse turns. > 0 and
    /// below a tenth of the maximum thrust.
    pub min_thrust_n: f64,
    /// The allocation's period, s: a tilt moves at most max_tilt_rate_rad_s times this per
    /// cycle. In (0, 0.1].
    pub cycle_period_s: f64,
}

/// A configuration value the allocator cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("allocator config `{key}` = {value}: {reason}")]
pub struct ConfigError {
    /// The offending key, as spelled in the TOML file.
    pub key: &'static str,
    /// The value that was given.
    pub value: String,
    /// Why it is refused.
    pub reason: &'static str,
}

/// Why a configuration file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigLoadError {
    /// The text is not TOML, misses a key, has an unknown key or a value of the wrong type.
    #[error("allocator config: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value is out of range.
    #[error(transparent)]
    Invalid(#[from] ConfigError),
}

impl AllocatorConfig {
    /// Parses and validates the text of `config/allocator.toml`.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigLoadError> {
        let config: Self = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value, naming the key that fails.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let refuse = |key, value: f64, reason| ConfigError {
            key,
            value: value.to_string(),
            reason,
        };
        let r = self.max_wrench_reach_factor;
        if !(r.is_finite() && r >= 1.0) {
            return Err(refuse(
                "max_wrench_reach_factor",
                r,
                "must be finite and ≥ 1",
            ));
        }
        self.fallback.validate()?;
        let h = self.refused_wrench_hold_s;
        if !(h.is_finite() && h > 0.0) {
            return Err(refuse("refused_wrench_hold_s", h, "must be finite and > 0"));
        }
        let t = self.min_thrust_for_tilt_n;
        if !(t.is_finite() && t > 0.0) {
            return Err(refuse("min_thrust_for_tilt_n", t, "must be finite and > 0"));
        }
        let g = self.tilt_aware_max_thrust_gain;
        if !(g.is_finite() && g >= 1.0) {
            return Err(refuse(
                "tilt_aware_max_thrust_gain",
                g,
                "must be finite and >= 1",
            ));
        }
        let m = self.measured_tilt_margin_rad;
        if !(m.is_finite() && m >= 0.0) {
            return Err(refuse(
                "measured_tilt_margin_rad",
                m,
                "must be finite and >= 0",
            ));
        }
        let f = self.saturation_flag_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return Err(refuse("saturation_flag_fraction", f, "must be in (0, 1]"));
        }
        let c = self.command_travel_limit_rad;
        if !(c.is_finite() && c >= std::f64::consts::PI) {
            return Err(refuse(
                "command_travel_limit_rad",
                c,
                "must be finite and >= pi, so that every thrust direction can be commanded",
            ));
        }
        let k = self.actuator_lag_tolerance_factor;
        if !(k.is_finite() && k >= 1.0) {
            return Err(refuse(
                "actuator_lag_tolerance_factor",
                k,
                "must be finite and >= 1",
            ));
        }
        let r = self.rotor_speed_tolerance_fraction;
        if !(r > 0.0 && r < 1.0) {
            return Err(refuse(
                "rotor_speed_tolerance_fraction",
                r,
                "must be in (0, 1)",
            ));
        }
        for (key, v) in [
            (
                "tilt_tracking_tolerance_rad",
                self.tilt_tracking_tolerance_rad,
            ),
            ("max_tilt_reading_age_s", self.max_tilt_reading_age_s),
            ("tilt_readmit_s", self.tilt_readmit_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(refuse(key, v, "must be finite and > 0"));
            }
        }
        let d = &self.differential;
        let checks: [(&'static str, f64, bool, &'static str); 6] = [
            (
                "differential.moment_priority",
                d.moment_priority,
                d.moment_priority >= 1.0 && d.moment_priority <= 1e6,
                "must be in [1, 1e6]",
            ),
            (
                "differential.efficiency_weight",
                d.efficiency_weight,
                d.efficiency_weight > 0.0 && d.efficiency_weight <= 1e-3,
                "must be in (0, 1e-3]",
            ),
            (
                "differential.efficiency_exponent",
                d.efficiency_exponent,
                (2.0..=8.0).contains(&d.efficiency_exponent),
                "must be in [2, 8]",
            ),
            (
                "differential.tilt_damping_weight",
                d.tilt_damping_weight,
                d.tilt_damping_weight > 0.0 && d.tilt_damping_weight <= 1e-3,
                "must be in (0, 1e-3]",
            ),
            (
                "differential.min_thrust_n",
                d.min_thrust_n,
                d.min_thrust_n > 0.0 && d.min_thrust_n.is_finite(),
                "must be finite and > 0 (and below a tenth of the maximum thrust)",
            ),
            (
                "differential.cycle_period_s",
                d.cycle_period_s,
                d.cycle_period_s > 0.0 && d.cycle_period_s <= 0.1,
                "must be in (0, 0.1]",
            ),
        ];
        for (key, value, ok, reason) in checks {
            if !ok {
                return Err(refuse(key, value, reason));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_text() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/allocator.toml"
        ))
        .expect("config/allocator.toml is readable")
    }

    #[test]
    fn shipped_config_loads() {
        AllocatorConfig::from_toml_str(&shipped_text()).expect("shipped config is valid");
    }

    #[test]
    fn unknown_keys_are_refused() {
        let text = shipped_text() + "\nsurprise = 1\n";
        assert!(matches!(
            AllocatorConfig::from_toml_str(&text),
            Err(ConfigLoadError::Parse(_))
        ));
    }

    #[test]
    fn validation_names_the_bad_key() {
        let good = AllocatorConfig::from_toml_str(&shipped_text()).expect("valid");
        let mut c = good.clone();
        c.min_thrust_for_tilt_n = 0.0;
        assert_eq!(c.validate().unwrap_err().key, "min_thrust_for_tilt_n");
        let mut c = good.clone();
        c.measured_tilt_margin_rad = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "measured_tilt_margin_rad");
        let mut c = good.clone();
        c.tilt_aware_max_thrust_gain = 0.5;
        assert_eq!(c.validate().unwrap_err().key, "tilt_aware_max_thrust_gain");
        let mut c = good.clone();
        c.saturation_flag_fraction = 1.5;
        assert_eq!(c.validate().unwrap_err().key, "saturation_flag_fraction");
        let mut c = good.clone();
        c.command_travel_limit_rad = 3.0;
        assert_eq!(c.validate().unwrap_err().key, "command_travel_limit_rad");
        let mut c = good.clone();
        c.actuator_lag_tolerance_factor = 0.9;
        assert_eq!(
            c.validate().unwrap_err().key,
            "actuator_lag_tolerance_factor"
        );
        let mut c = good.clone();
        c.rotor_speed_tolerance_fraction = 1.0;
        assert_eq!(
            c.validate().unwrap_err().key,
            "rotor_speed_tolerance_fraction"
        );
        let mut c = good.clone();
        c.differential.efficiency_exponent = 1.5;
        assert_eq!(
            c.validate().unwrap_err().key,
            "differential.efficiency_exponent"
        );
        let mut c = good.clone();
        c.differential.cycle_period_s = 0.0;
        assert_eq!(c.validate().unwrap_err().key, "differential.cycle_period_s");
        let mut c = good;
        c.max_tilt_reading_age_s = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "max_tilt_reading_age_s");
    }
}
