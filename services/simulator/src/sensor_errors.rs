//! Sensor errors that are not the estimator's own assumption (`[sensor_errors]` in
//! `config/simulator.toml`). simulator.toml's white noise and bias random walks are what the
//! estimator is configured with; these come on top, so that its adaptive noise, its gate and its
//! timeout work in a closed loop. All zero by default: no draw is made and the run is bit for bit
//! the one without them. Every random number comes from a generator stream of their own.
//!
//! - *Vibration*: the rotors shake the IMU at `vibration_frequency_hz` (about the rotors' turning
//!   frequency, n/2π ≈ 125 Hz at hover); each axis A_k sin(2πft + φ_k), its phase φ_k drawn once.
//!   Sampled at the IMU rate without an anti-alias filter it aliases, as on a badly mounted IMU.
//! - *Extra bias random walk*: b ← b + σ_w √Δt η per sample, as simulator.toml's walk.
//! - *IMU outliers*: each sample, with `imu_outlier_probability`, gets a Gaussian spike on all six
//!   axes (a bus glitch, a shock).
//! - *Mocap outliers*: each capture, with `mocap_outlier_probability`, is off by a Gaussian of
//!   `mocap_outlier_std_m` per axis (a marker mismatch, a reflection).

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Deserialize;

use crate::config::{refuse, SimConfigError};
use crate::sensors::ImuReading;

/// The generator stream of the sensor errors (the sensors' own is 0, the faults' 1 and 2, the
/// run's wind 3).
const SENSOR_ERROR_STREAM: u64 = 4;

/// `[sensor_errors]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorErrorConfig {
    /// Vibration amplitude on the accelerometer, per body axis, m/s².
    pub accel_vibration_amplitude_m_s2: [f64; 3],
    /// Vibration amplitude on the gyro, per body axis, rad/s.
    pub gyro_vibration_amplitude_rad_s: [f64; 3],
    /// The vibration's frequency, Hz.
    pub vibration_frequency_hz: f64,
    /// Gyro bias random walk on top of simulator.toml's, rad/s²/√Hz.
    pub extra_gyro_random_walk_rad_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk on top of simulator.toml's, m/s³/√Hz.
    pub extra_accel_random_walk_m_s3_sqrt_hz: f64,
    /// Probability that an IMU sample is an outlier, 0..=1.
    pub imu_outlier_probability: f64,
    /// The outlier's gyro spike, standard deviation per axis, rad/s.
    pub imu_outlier_gyro_std_rad_s: f64,
    /// The outlier's accelerometer spike, standard deviation per axis, m/s².
    pub imu_outlier_accel_std_m_s2: f64,
    /// Probability that a mocap capture is an outlier, 0..=1.
    pub mocap_outlier_probability: f64,
    /// The outlier's position error, standard deviation per axis, m.
    pub mocap_outlier_std_m: f64,
}

impl SensorErrorConfig {
    /// Whether any error is configured.
    pub fn any(&self) -> bool {
        *self != Self::default()
    }

    pub fn validate(&self) -> Result<(), SimConfigError> {
        let non_negative = |key: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(refuse(key, v, "must be finite and >= 0"))
            }
        };
        for a in self.accel_vibration_amplitude_m_s2 {
            non_negative("sensor_errors.accel_vibration_amplitude_m_s2", a)?;
        }
        for a in self.gyro_vibration_amplitude_rad_s {
            non_negative("sensor_errors.gyro_vibration_amplitude_rad_s", a)?;
        }
        non_negative(
            "sensor_errors.vibration_frequency_hz",
            self.vibration_frequency_hz,
        )?;
        non_negative(
            "sensor_errors.extra_gyro_random_walk_rad_s2_sqrt_hz",
            self.extra_gyro_random_walk_rad_s2_sqrt_hz,
        )?;
        non_negative(
            "sensor_errors.extra_accel_random_walk_m_s3_sqrt_hz",
            self.extra_accel_random_walk_m_s3_sqrt_hz,
        )?;
        non_negative(
            "sensor_errors.imu_outlier_gyro_std_rad_s",
            self.imu_outlier_gyro_std_rad_s,
        )?;
        non_negative(
            "sensor_errors.imu_outlier_accel_std_m_s2",
            self.imu_outlier_accel_std_m_s2,
        )?;
        non_negative(
            "sensor_errors.mocap_outlier_std_m",
            self.mocap_outlier_std_m,
        )?;
        for (key, p) in [
            (
                "sensor_errors.imu_outlier_probability",
                self.imu_outlier_probability,
            ),
            (
                "sensor_errors.mocap_outlier_probability",
                self.mocap_outlier_probability,
            ),
        ] {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err(refuse(key, p, "must be a probability, 0..=1"));
            }
        }
        Ok(())
    }
}

fn normal3<R: Rng>(rng: &mut R) -> Vector3<f64> {
    let x: f64 = rng.sample(StandardNormal);
    let y: f64 = rng.sample(StandardNormal);
    let z: f64 = rng.sample(StandardNormal);
    Vector3::new(x, y, z)
}

/// The sensor errors of a run, with their state.
#[derive(Debug, Clone)]
pub struct SensorErrors {
    config: SensorErrorConfig,
    rng: ChaCha8Rng,
    gyro_walk_std_rad_s: f64,
    accel_walk_std_m_s2: f64,
    /// The extra biases' present values, in B.
    gyro_bias_rad_s: Vector3<f64>,
    accel_bias_m_s2: Vector3<f64>,
    /// The vibration's phases: gyro x, y, z, accel x, y, z, rad.
    phase_rad: [f64; 6],
    /// IMU samples and mocap captures made outliers so far.
    pub imu_outliers: u64,
    pub mocap_outliers: u64,
}

impl SensorErrors {
    /// The errors of `config` for a run of `seed` at `imu_rate_hz`, or `None` without any.
    pub fn new(config: &SensorErrorConfig, imu_rate_hz: f64, seed: u64) -> Option<Self> {
        if !config.any() {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(SENSOR_ERROR_STREAM);
        let phase_rad = std::array::from_fn(|_| rng.random_range(0.0..std::f64::consts::TAU));
        let sqrt_dt = (1.0 / imu_rate_hz).sqrt();
        Some(Self {
            config: *config,
            rng,
            gyro_walk_std_rad_s: config.extra_gyro_random_walk_rad_s2_sqrt_hz * sqrt_dt,
            accel_walk_std_m_s2: config.extra_accel_random_walk_m_s3_sqrt_hz * sqrt_dt,
            gyro_bias_rad_s: Vector3::zeros(),
            accel_bias_m_s2: Vector3::zeros(),
            phase_rad,
            imu_outliers: 0,
            mocap_outliers: 0,
        })
    }

    /// The extra biases now, (gyro rad/s, accel m/s²), in B.
    pub fn bias(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.gyro_bias_rad_s, self.accel_bias_m_s2)
    }

    /// One IMU period of the extra bias random walk.
    pub fn walk_bias(&mut self) {
        if self.gyro_walk_std_rad_s > 0.0 {
            self.gyro_bias_rad_s += normal3(&mut self.rng) * self.gyro_walk_std_rad_s;
        }
        if self.accel_walk_std_m_s2 > 0.0 {
            self.accel_bias_m_s2 += normal3(&mut self.rng) * self.accel_walk_std_m_s2;
        }
    }

    /// The reading `r` taken at `t_ns` with the extra bias, the vibration and, sometimes, an
    /// outlier.
    pub fn corrupt_imu(&mut self, mut r: ImuReading, t_ns: u64) -> ImuReading {
        let c = &self.config;
        r.gyro_rad_s += self.gyro_bias_rad_s;
        r.accel_m_s2 += self.accel_bias_m_s2;
        if c.vibration_frequency_hz > 0.0 {
            let wt = std::f64::consts::TAU * c.vibration_frequency_hz * (t_ns as f64 * 1e-9);
            for k in 0..3 {
                r.gyro_rad_s[k] +=
                    c.gyro_vibration_amplitude_rad_s[k] * (wt + self.phase_rad[k]).sin();
                r.accel_m_s2[k] +=
                    c.accel_vibration_amplitude_m_s2[k] * (wt + self.phase_rad[3 + k]).sin();
            }
        }
        if c.imu_outlier_probability > 0.0 && self.rng.random::<f64>() < c.imu_outlier_probability {
            r.gyro_rad_s += normal3(&mut self.rng) * c.imu_outlier_gyro_std_rad_s;
            r.accel_m_s2 += normal3(&mut self.rng) * c.imu_outlier_accel_std_m_s2;
            self.imu_outliers += 1;
        }
        r
    }

    /// The position error of one mocap capture, in W, m: zero unless it is an outlier.
    pub fn mocap_capture_error(&mut self) -> Vector3<f64> {
        let c = &self.config;
        if c.mocap_outlier_probability > 0.0
            && self.rng.random::<f64>() < c.mocap_outlier_probability
        {
            self.mocap_outliers += 1;
            return normal3(&mut self.rng) * c.mocap_outlier_std_m;
        }
        Vector3::zeros()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading() -> ImuReading {
        ImuReading {
            sample_stamp_ns: 0,
            gyro_rad_s: Vector3::new(0.1, 0.2, 0.3),
            accel_m_s2: Vector3::new(0.0, 0.0, -9.8),
        }
    }

    #[test]
    fn no_errors_means_no_generator_and_nothing_changed() {
        assert!(SensorErrors::new(&SensorErrorConfig::default(), 1000.0, 1).is_none());
        assert!(!SensorErrorConfig::default().any());
    }

    #[test]
    fn the_outlier_rate_and_spread_are_the_configured_ones() {
        let config = SensorErrorConfig {
            imu_outlier_probability: 0.01,
            imu_outlier_accel_std_m_s2: 5.0,
            mocap_outlier_probability: 0.2,
            mocap_outlier_std_m: 0.05,
            ..Default::default()
        };
        let mut e = SensorErrors::new(&config, 1000.0, 7).unwrap();
        let samples = 200_000;
        let mut sum_sq = 0.0;
        for k in 0..samples {
            let r = e.corrupt_imu(reading(), k * 1_000_000);
            let d = r.accel_m_s2 - reading().accel_m_s2;
            sum_sq += d.norm_squared();
            assert_eq!(r.gyro_rad_s, reading().gyro_rad_s);
        }
        let rate = e.imu_outliers as f64 / samples as f64;
        // Binomial: σ = √(p(1−p)/N) = 2.2e-4; 5σ.
        assert!((rate - 0.01).abs() < 1.1e-3, "{rate}");
        // Each outlier adds 3 σ² to the squared norm.
        let per_outlier_std = (sum_sq / (3.0 * e.imu_outliers as f64)).sqrt();
        assert!((per_outlier_std - 5.0).abs() < 0.25, "{per_outlier_std}");
        let captures = 20_000;
        let mut mocap_sq = 0.0;
        for _ in 0..captures {
            mocap_sq += e.mocap_capture_error().norm_squared();
        }
        let mocap_rate = e.mocap_outliers as f64 / captures as f64;
        assert!((mocap_rate - 0.2).abs() < 0.015, "{mocap_rate}");
        let mocap_std = (mocap_sq / (3.0 * e.mocap_outliers as f64)).sqrt();
        assert!((mocap_std - 0.05).abs() < 0.003, "{mocap_std}");
    }

    #[test]
    fn the_extra_bias_walks_with_the_configured_density() {
        let config = SensorErrorConfig {
            extra_gyro_random_walk_rad_s2_sqrt_hz: 1e-3,
            ..Default::default()
        };
        // After T seconds a random walk of density σ_w has spread σ_w √T per axis: over many
        // independent runs (seeds) of 1 s.
        let mut sum_sq = 0.0;
        let runs = 400;
        for seed in 0..runs {
            let mut e = SensorErrors::new(&config, 1000.0, seed).unwrap();
            for _ in 0..1000 {
                e.walk_bias();
            }
            sum_sq += e.bias().0.norm_squared();
            assert_eq!(e.bias().1, Vector3::zeros());
        }
        let std = (sum_sq / (3.0 * runs as f64)).sqrt();
        assert!((std - 1e-3).abs() < 0.1e-3, "{std}");
    }

    #[test]
    fn the_vibration_is_a_sine_of_the_configured_amplitude_and_frequency() {
        let config = SensorErrorConfig {
            accel_vibration_amplitude_m_s2: [2.0, 0.0, 1.0],
            vibration_frequency_hz: 125.0,
            ..Default::default()
        };
        let mut e = SensorErrors::new(&config, 1000.0, 3).unwrap();
        // Sampled densely (10 kHz) over 8 periods: the peak is the amplitude, the mean is zero.
        let values: Vec<Vector3<f64>> = (0..640)
            .map(|k| e.corrupt_imu(reading(), k * 100_000).accel_m_s2 - reading().accel_m_s2)
            .collect();
        let peak_x = values.iter().map(|v| v.x.abs()).fold(0.0, f64::max);
        let peak_z = values.iter().map(|v| v.z.abs()).fold(0.0, f64::max);
        assert!(
            (peak_x - 2.0).abs() < 0.01 && (peak_z - 1.0).abs() < 0.01,
            "{peak_x} {peak_z}"
        );
        assert!(values.iter().all(|v| v.y == 0.0));
        let mean_x: f64 = values.iter().map(|v| v.x).sum::<f64>() / values.len() as f64;
        assert!(mean_x.abs() < 1e-9, "{mean_x}");
        // Periodic at 1/f = 8 ms.
        assert!((values[0] - values[80]).norm() < 1e-9);
    }

    #[test]
    fn bad_values_are_refused_by_key() {
        let c = SensorErrorConfig {
            imu_outlier_probability: 1.5,
            ..Default::default()
        };
        assert_eq!(
            c.validate().unwrap_err().key,
            "sensor_errors.imu_outlier_probability"
        );
        let c = SensorErrorConfig {
            mocap_outlier_std_m: -1.0,
            ..Default::default()
        };
        assert_eq!(
            c.validate().unwrap_err().key,
            "sensor_errors.mocap_outlier_std_m"
        );
    }
}
