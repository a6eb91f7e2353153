//! The estimator's parameters, loaded from `config/estimator.toml`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The TOML text did not parse into the expected structure (unknown key, wrong type, …).
    #[error("estimator config does not parse: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value parsed but is outside its physical or logical range.
    #[error("estimator config key `{key}`: {reason}")]
    Invalid {
        /// The dotted TOML key, e.g. `imu.gyroscope_noise_density`.
        key: &'static str,
        /// What is wrong with it.
        reason: String,
    },
}

/// IMU noise model, with Kalibr's continuous-time names so that a Kalibr `imu.yaml` maps 1:1.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuNoiseConfig {
    /// Gyro white noise density, rad/s/√Hz.
    pub gyroscope_noise_density: f64,
    /// Gyro bias random walk, rad/s²/√Hz.
    pub gyroscope_random_walk: f64,
    /// Accelerometer white noise density, m/s²/√Hz.
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk, m/s³/√Hz.
    pub accelerometer_random_walk: f64,
    /// Gyro full scale, rad/s. A reading beyond it cannot come from the sensor and is refused.
    pub gyro_range_rad_s: f64,
    /// Accelerometer full scale, m/s². A reading beyond it is refused.
    pub accel_range_m_s2: f64,
    /// After a refused reading, in-range ones are integrated only once this many have come in
    /// a row (≥ 1): garbage has single readings in range by chance (`imu_trust`).
    pub trusted_after_samples: u32,
    /// Measure the white noise of the readings in flight (vibration) and use it, per axis,
    /// where it exceeds the densities above (which then act as a floor).
    pub adaptive_noise: bool,
    /// Averaging window of that measurement, s.
    pub adaptive_noise_window_s: f64,
    /// A sample whose own stamp is further than this from its cycle's is refused, s: every
    /// producer of the chain stamps the IMU's cycle with the sample's instant, so a sampling
    /// stamp off its cycle is a corrupt or skewed clock, and time is not taken from it.
    pub max_stamp_offset_s: f64,
    /// 1σ of the angular acceleration that a held stand-in reading misses, rad/s²: while
    /// samples are refused or missing, the attitude error of the stand-in grows as σ τ²/2.
    pub stand_in_angular_acceleration_rad_s2: f64,
    /// 1σ of the rate of change of the specific force that a held stand-in reading misses,
    /// m/s³: the velocity error grows as σ τ²/2 and the position error as σ τ³/6.
    pub stand_in_jerk_m_s3: f64,
}

/// Mocap measurement noise (1σ, isotropic).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MocapNoiseConfig {
    /// Position noise per axis, in W, m.
    pub position_std_m: f64,
    /// Attitude noise per axis of the marker-frame rotation vector, rad.
    pub attitude_std_rad: f64,
    /// Measure the noise from the innovations in flight and use it where it exceeds the two
    /// values above (which then act as the floor).
    pub adaptive_noise: bool,
    /// Window of that measurement, in poses (2..=32).
    pub adaptive_noise_poses: u32,
    /// A measured 1σ this many times the configured one is reported as degraded health.
    pub degraded_noise_ratio: f64,
}

/// Pose of the mocap marker frame M in the body frame B.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerConfig {
    /// q_bm as [w, x, y, z] (Hamilton): rotates marker-frame vectors into B. Must be unit norm.
    pub rotation_wxyz: [f64; 4],
    /// p_bm_m: the marker origin in B, m.
    pub lever_arm_m: [f64; 3],
}

impl MarkerConfig {
    /// q_bm. Only meaningful after `EstimatorConfig::validate`, which checks the norm.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.rotation_wxyz;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }

    /// p_bm in B, m.
    pub fn lever_arm(&self) -> Vector3<f64> {
        Vector3::from(self.lever_arm_m)
    }
}

/// Initial 1σ of the error state, used at initialisation and by `Estimator::reset_to`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialStdConfig {
    /// Position, m, per axis.
    pub position_m: f64,
    /// Velocity, m/s, per axis.
    pub velocity_m_s: f64,
    /// Attitude error (body-frame rotation vector), rad, per axis.
    pub attitude_rad: f64,
    /// Gyro bias, rad/s, per axis.
    pub gyro_bias_rad_s: f64,
    /// Accelerometer bias, m/s², per axis.
    pub accel_bias_m_s2: f64,
}

impl InitialStdConfig {
    /// The diagonal of the initial error-state covariance, in error-state order.
    pub fn covariance_diagonal(&self) -> [f64; 15] {
        let stds = [
            self.position_m,
            self.velocity_m_s,
            self.attitude_rad,
            self.gyro_bias_rad_s,
            self.accel_bias_m_s2,
        ];
        let mut diag = [0.0; 15];
        for (i, d) in diag.iter_mut().enumerate() {
            *d = stds[i / 3] * stds[i / 3];
        }
        diag
    }
}

/// Everything the estimator needs. See `config/estimator.toml` for the meaning and source of
/// each value.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Restore the state at the capture stamp, update there, and re-propagate. `false` applies
    /// each pose as if captured at the newest IMU sample (for comparison only).
    pub latency_compensation: bool,
    /// How far back the state buffer reaches, s. Older captures are rejected.
    pub buffer_length_s: f64,
    /// Hard cap on buffered IMU samples (bounds memory if the IMU runs faster than expected).
    pub max_buffer_samples: usize,
    /// Status becomes MocapTimeout when no pose was fused for this long, s.
    pub mocap_timeout_s: f64,
    /// Longer IMU gaps are reported (and still propagated), s.
    pub max_imu_gap_s: f64,
    /// Mahalanobis gate on the 6-dim pose innovation (chi² quantile, 6 degrees of freedom).
    pub mocap_gate_chi2: f64,
    /// This many gate rejections in a row mean the filter has diverged: status Fault.
    pub max_consecutive_rejections: u32,
    /// From this many gate rejections in a row on (the pose being one of them), a pose beyond
    /// the gate is fused down-weighted onto the gate instead of refused (0: never).
    pub robust_after_rejections: u32,
    /// IMU samples refused or missing for up to this long, s: the state is carried over on
    /// the last good sample (status ImuDegraded); longer: not propagated (ImuLost).
    pub imu_timeout_s: f64,
    /// The same for samples that come but are refused (≤ `imu_timeout_s`): the chain then
    /// flies every cycle on the stand-in, so its budget is shorter.
    pub imu_refused_timeout_s: f64,
    /// (Re-)initialisation: this many poses in a row must pass the gate of the candidate
    /// filter started from the first of them before the estimate is called Tracking.
    pub init_consistent_poses: u32,
    /// A correction that moves the current position by more than this, m, is slid in
    /// (the published estimate follows it with `correction_slide_time_constant_s`).
    pub correction_step_limit_m: f64,
    /// Time constant of that slide, s.
    pub correction_slide_time_constant_s: f64,
    /// IMU noise model.
    pub imu: ImuNoiseConfig,
    /// Mocap noise model.
    pub mocap: MocapNoiseConfig,
    /// Marker-to-body transform.
    pub marker: MarkerConfig,
    /// Initial error-state standard deviations.
    pub initial_std: InitialStdConfig,
}

impl Default for EstimatorConfig {
    /// The values shipped in `config/estimator.toml` (see the comments there).
    fn default() -> Self {
        Self {
            latency_compensation: true,
            buffer_length_s: 0.5,
            max_buffer_samples: 2000,
            mocap_timeout_s: 0.5,
            max_imu_gap_s: 0.05,
            mocap_gate_chi2: 22.46,
            max_consecutive_rejections: 20,
            robust_after_rejections: 2,
            imu_timeout_s: 0.5,
            imu_refused_timeout_s: 0.1,
            init_consistent_poses: 3,
            correction_step_limit_m: 0.01,
            correction_slide_time_constant_s: 0.5,
            imu: ImuNoiseConfig {
                gyroscope_noise_density: 1.7e-4,
                gyroscope_random_walk: 2.0e-5,
                accelerometer_noise_density: 2.0e-3,
                accelerometer_random_walk: 3.0e-3,
                gyro_range_rad_s: 34.9,
                accel_range_m_s2: 156.9,
                trusted_after_samples: 5,
                adaptive_noise: true,
                adaptive_noise_window_s: 1.0,
                max_stamp_offset_s: 0.001,
                stand_in_angular_acceleration_rad_s2: 20.0,
                stand_in_jerk_m_s3: 30.0,
            },
            mocap: MocapNoiseConfig {
                position_std_m: 0.001,
                attitude_std_rad: 0.002,
                adaptive_noise: true,
                adaptive_noise_poses: 20,
                degraded_noise_ratio: 2.0,
            },
            marker: MarkerConfig {
                rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
                lever_arm_m: [0.0, 0.0, 0.0],
            },
            initial_std: InitialStdConfig {
                position_m: 0.5,
                velocity_m_s: 1.0,
                attitude_rad: 0.2,
                gyro_bias_rad_s: 0.1,
                accel_bias_m_s2: 0.2,
            },
        }
    }
}

fn positive(key: &'static str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            key,
            reason: format!("must be finite and > 0, got {value}"),
        })
    }
}

impl EstimatorConfig {
    /// Parses TOML text and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Self = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value; the error names the first offending key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("buffer_length_s", self.buffer_length_s)?;
        positive("mocap_timeout_s", self.mocap_timeout_s)?;
        positive("max_imu_gap_s", self.max_imu_gap_s)?;
        positive("mocap_gate_chi2", self.mocap_gate_chi2)?;
        positive("imu_timeout_s", self.imu_timeout_s)?;
        positive("imu_refused_timeout_s", self.imu_refused_timeout_s)?;
        if self.imu_refused_timeout_s > self.imu_timeout_s {
            return Err(ConfigError::Invalid {
                key: "imu_refused_timeout_s",
                reason: format!(
                    "{} s is longer than imu_timeout_s ({} s)",
                    self.imu_refused_timeout_s, self.imu_timeout_s
                ),
            });
        }
        positive("correction_step_limit_m", self.correction_step_limit_m)?;
        positive(
            "correction_slide_time_constant_s",
            self.correction_slide_time_constant_s,
        )?;
        if self.init_consistent_poses == 0 {
            return Err(ConfigError::Invalid {
                key: "init_consistent_poses",
                reason: "must be >= 1".into(),
            });
        }
        let max_poses = crate::mocap_noise::MAX_WINDOW_POSES as u32;
        if !(2..=max_poses).contains(&self.mocap.adaptive_noise_poses) {
            return Err(ConfigError::Invalid {
                key: "mocap.adaptive_noise_poses",
                reason: format!(
                    "must be in 2..={max_poses} (the handover state holds that many), got {}",
                    self.mocap.adaptive_noise_poses
                ),
            });
        }
        if !(self.mocap.degraded_noise_ratio.is_finite() && self.mocap.degraded_noise_ratio >= 1.0)
        {
            return Err(ConfigError::Invalid {
                key: "mocap.degraded_noise_ratio",
                reason: format!(
                    "must be finite and >= 1, got {}",
                    self.mocap.degraded_noise_ratio
                ),
            });
        }
        if self.max_buffer_samples < 2 {
            return Err(ConfigError::Invalid {
                key: "max_buffer_samples",
                reason: format!("must be >= 2, got {}", self.max_buffer_samples),
            });
        }
        if self.max_consecutive_rejections == 0 {
            return Err(ConfigError::Invalid {
                key: "max_consecutive_rejections",
                reason: "must be >= 1".into(),
            });
        }
        let imu = &self.imu;
        positive("imu.gyroscope_noise_density", imu.gyroscope_noise_density)?;
        positive("imu.gyroscope_random_walk", imu.gyroscope_random_walk)?;
        positive(
            "imu.accelerometer_noise_density",
            imu.accelerometer_noise_density,
        )?;
        positive(
            "imu.accelerometer_random_walk",
            imu.accelerometer_random_walk,
        )?;
        positive("imu.gyro_range_rad_s", imu.gyro_range_rad_s)?;
        positive("imu.accel_range_m_s2", imu.accel_range_m_s2)?;
        if imu.trusted_after_samples == 0 {
            return Err(ConfigError::Invalid {
                key: "imu.trusted_after_samples",
                reason: "must be at least 1 (1: the first in-range sample after a refusal)".into(),
            });
        }
        positive("imu.adaptive_noise_window_s", imu.adaptive_noise_window_s)?;
        positive("imu.max_stamp_offset_s", imu.max_stamp_offset_s)?;
        positive(
            "imu.stand_in_angular_acceleration_rad_s2",
            imu.stand_in_angular_acceleration_rad_s2,
        )?;
        positive("imu.stand_in_jerk_m_s3", imu.stand_in_jerk_m_s3)?;
        positive("mocap.position_std_m", self.mocap.position_std_m)?;
        positive("mocap.attitude_std_rad", self.mocap.attitude_std_rad)?;
        let q = self.marker.rotation_wxyz;
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() > 1e-6 {
            return Err(ConfigError::Invalid {
                key: "marker.rotation_wxyz",
                reason: format!("must be a unit quaternion, norm is {norm}"),
            });
        }
        if self.marker.lever_arm_m.iter().any(|c| !c.is_finite()) {
            return Err(ConfigError::Invalid {
                key: "marker.lever_arm_m",
                reason: "must be finite".into(),
            });
        }
        let s = &self.initial_std;
        positive("initial_std.position_m", s.position_m)?;
        positive("initial_std.velocity_m_s", s.velocity_m_s)?;
        positive("initial_std.attitude_rad", s.attitude_rad)?;
        positive("initial_std.gyro_bias_rad_s", s.gyro_bias_rad_s)?;
        positive("initial_std.accel_bias_m_s2", s.accel_bias_m_s2)?;
        Ok(())
    }

    /// The buffer length in ns (rounded down).
    pub(crate) fn buffer_length_ns(&self) -> u64 {
        seconds_to_ns(self.buffer_length_s)
    }
}

/// Converts a validated (finite, positive) duration to ns.
pub(crate) fn seconds_to_ns(seconds: f64) -> u64 {
    // Saturating float-to-int cast: a validated duration is finite and positive.
    (seconds * 1e9) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/estimator.toml"
    ));

    #[test]
    fn shipped_config_parses_and_validates() {
        let config = EstimatorConfig::from_toml_str(SHIPPED).expect("shipped config");
        assert!(config.latency_compensation);
        assert_eq!(config.buffer_length_s, 0.5);
        assert_eq!(config.imu.gyroscope_noise_density, 1.7e-4);
    }

    #[test]
    fn default_matches_shipped_file() {
        let config = EstimatorConfig::from_toml_str(SHIPPED).expect("shipped config");
        assert_eq!(config, EstimatorConfig::default());
    }

    #[test]
    fn unknown_key_is_refused() {
        let text = format!("{SHIPPED}\nnot_a_key = 1.0\n");
        assert!(matches!(
            EstimatorConfig::from_toml_str(&text),
            Err(ConfigError::Parse(_))
        ));
    }

    #[test]
    fn invalid_values_name_their_key() {
        let mut c = EstimatorConfig::default();
        c.imu.accelerometer_noise_density = -1.0;
        match c.validate() {
            Err(ConfigError::Invalid { key, .. }) => {
                assert_eq!(key, "imu.accelerometer_noise_density")
            }
            other => panic!("expected Invalid, got {other:?}"),
        }
        let mut c = EstimatorConfig::default();
        c.marker.rotation_wxyz = [1.0, 1.0, 0.0, 0.0];
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Invalid {
                key: "marker.rotation_wxyz",
                ..
            })
        ));
        let c = EstimatorConfig {
            buffer_length_s: f64::NAN,
            ..EstimatorConfig::default()
        };
        assert!(matches!(
            c.validate(),
            Err(ConfigError::Invalid {
                key: "buffer_length_s",
                ..
            })
        ));
    }
}
