//! Seeded synthetic IMU and mocap data from a known analytic trajectory, with the truth.
//!
//! The IMU readings are derived exactly from the trajectory (analytic derivatives, body-frame
//! rate and specific force), then corrupted with white noise and constant + random-walk biases
//! discretised at the IMU rate; mocap poses of the marker frame are sampled at their capture
//! instants, with noise, and arrive `mocap_latency_s` later. Same seed, same data.

mod trajectory;

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::EstimatorConfig;
use crate::types::{ImuInput, MocapInput};

pub use trajectory::{Harmonic, Trajectory, TruthSample};

/// What to generate. Noise densities use Kalibr's names and units.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    /// RNG seed.
    pub seed: u64,
    /// Stamp of the first IMU sample (trajectory time 0), ns.
    pub start_stamp_ns: u64,
    /// Length of the data, s.
    pub duration_s: f64,
    /// IMU rate, Hz.
    pub imu_rate_hz: f64,
    /// rad/s/√Hz.
    pub gyroscope_noise_density: f64,
    /// rad/s²/√Hz.
    pub gyroscope_random_walk: f64,
    /// m/s²/√Hz.
    pub accelerometer_noise_density: f64,
    /// m/s³/√Hz.
    pub accelerometer_random_walk: f64,
    /// Gyro bias at time 0, rad/s.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Accelerometer bias at time 0, m/s².
    pub accel_bias_m_s2: Vector3<f64>,
    /// Mocap rate, Hz.
    pub mocap_rate_hz: f64,
    /// Time of the first capture after time 0, s (off the IMU grid exercises interpolation).
    pub mocap_phase_s: f64,
    /// From capture to arrival, s.
    pub mocap_latency_s: f64,
    /// Position noise per axis, m.
    pub mocap_position_std_m: f64,
    /// Attitude noise per axis (marker-frame rotation vector), rad.
    pub mocap_attitude_std_rad: f64,
    /// q_bm: marker frame in B.
    pub marker_rotation: UnitQuaternion<f64>,
    /// p_bm: marker origin in B, m.
    pub marker_lever_arm_m: Vector3<f64>,
}

impl SyntheticConfig {
    /// 1 kHz IMU and 10 Hz mocap with 30 ms latency; noise as in `estimator` (so the filter's
    /// model is right), marker transform as in `estimator`, and MEMS-sized turn-on biases.
    pub fn matching(estimator: &EstimatorConfig, seed: u64, duration_s: f64) -> Self {
        Self {
            seed,
            start_stamp_ns: 1_000_000_000,
            duration_s,
            imu_rate_hz: 1000.0,
            gyroscope_noise_density: estimator.imu.gyroscope_noise_density,
            gyroscope_random_walk: estimator.imu.gyroscope_random_walk,
            accelerometer_noise_density: estimator.imu.accelerometer_noise_density,
            accelerometer_random_walk: estimator.imu.accelerometer_random_walk,
            gyro_bias_rad_s: Vector3::new(0.01, -0.008, 0.012),
            accel_bias_m_s2: Vector3::new(0.05, -0.04, 0.06),
            mocap_rate_hz: 10.0,
            mocap_phase_s: 0.012_345,
            mocap_latency_s: 0.030,
            mocap_position_std_m: estimator.mocap.position_std_m,
            mocap_attitude_std_rad: estimator.mocap.attitude_std_rad,
            marker_rotation: estimator.marker.rotation(),
            marker_lever_arm_m: estimator.marker.lever_arm(),
        }
    }

    fn validate(&self) -> Result<(), SyntheticError> {
        let checks: [(&'static str, f64, bool); 11] = [
            ("duration_s", self.duration_s, false),
            ("imu_rate_hz", self.imu_rate_hz, false),
            ("mocap_rate_hz", self.mocap_rate_hz, false),
            (
                "gyroscope_noise_density",
                self.gyroscope_noise_density,
                true,
            ),
            ("gyroscope_random_walk", self.gyroscope_random_walk, true),
            (
                "accelerometer_noise_density",
                self.accelerometer_noise_density,
                true,
            ),
            (
                "accelerometer_random_walk",
                self.accelerometer_random_walk,
                true,
            ),
            ("mocap_phase_s", self.mocap_phase_s, true),
            ("mocap_latency_s", self.mocap_latency_s, true),
            ("mocap_position_std_m", self.mocap_position_std_m, true),
            ("mocap_attitude_std_rad", self.mocap_attitude_std_rad, true),
        ];
        for (key, value, zero_ok) in checks {
            let ok = value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0));
            if !ok {
                return Err(SyntheticError::Invalid { key, value });
            }
        }
        let vectors = self
            .gyro_bias_rad_s
            .iter()
            .chain(self.accel_bias_m_s2.iter())
            .chain(self.marker_lever_arm_m.iter())
            .chain(self.marker_rotation.coords.iter());
        if vectors.clone().any(|c| !c.is_finite()) {
            return Err(SyntheticError::NonFiniteVector);
        }
        Ok(())
    }
}

/// Why `generate` refused a configuration.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SyntheticError {
    /// A scalar is non-finite, negative, or zero where it must be positive.
    #[error("synthetic config `{key}` = {value} is out of range")]
    Invalid {
        /// The field name.
        key: &'static str,
        /// Its value.
        value: f64,
    },
    /// A bias, lever arm or rotation has a non-finite component.
    #[error("synthetic config has a non-finite vector")]
    NonFiniteVector,
}

/// One IMU sample with the truth at its stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRecord {
    /// What the estimator receives.
    pub input: ImuInput,
    /// The true state at `input.stamp_ns`.
    pub truth: TruthSample,
    /// The gyro bias in this reading, rad/s.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// The accelerometer bias in this reading, m/s².
    pub accel_bias_m_s2: Vector3<f64>,
}

/// One mocap pose with its arrival time and the body truth at capture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapRecord {
    /// What the estimator receives (the noisy marker pose).
    pub input: MocapInput,
    /// When it reaches the estimator: capture + latency, ns.
    pub arrival_stamp_ns: u64,
    /// The true body state at `input.capture_stamp_ns`.
    pub truth: TruthSample,
}

/// A generated data set.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticData {
    /// IMU samples in stamp order.
    pub imu: Vec<ImuRecord>,
    /// Mocap poses in capture order.
    pub mocap: Vec<MocapRecord>,
}

/// One input in arrival order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SyntheticEvent<'a> {
    /// An IMU sample (arrives at its stamp).
    Imu(&'a ImuRecord),
    /// A mocap pose (arrives at `arrival_stamp_ns`).
    Mocap(&'a MocapRecord),
}

impl SyntheticData {
    /// Every input in arrival order; at equal times the IMU sample comes first.
    pub fn events(&self) -> impl Iterator<Item = SyntheticEvent<'_>> + '_ {
        let mut imu = self.imu.iter().peekable();
        let mut mocap = self.mocap.iter().peekable();
        std::iter::from_fn(move || match (imu.peek(), mocap.peek()) {
            (Some(i), Some(m)) if i.input.stamp_ns <= m.arrival_stamp_ns => {
                imu.next().map(SyntheticEvent::Imu)
            }
            (_, Some(_)) => mocap.next().map(SyntheticEvent::Mocap),
            (Some(_), None) => imu.next().map(SyntheticEvent::Imu),
            (None, None) => None,
        })
    }
}

fn gaussian3(rng: &mut ChaCha8Rng, std: f64) -> Vector3<f64> {
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(n(), n(), n()) * std
}

fn seconds_to_ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

/// Generates IMU and mocap data along `trajectory`.
pub fn generate(
    trajectory: &Trajectory,
    config: &SyntheticConfig,
) -> Result<SyntheticData, SyntheticError> {
    config.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let imu_period_ns = seconds_to_ns(1.0 / config.imu_rate_hz).max(1);
    let dt_s = imu_period_ns as f64 * 1e-9;
    let duration_ns = seconds_to_ns(config.duration_s);
    // Discrete white noise of a continuous density σ over a sample period dt: σ / √dt.
    let gyro_std = config.gyroscope_noise_density / dt_s.sqrt();
    let accel_std = config.accelerometer_noise_density / dt_s.sqrt();
    let gyro_walk_std = config.gyroscope_random_walk * dt_s.sqrt();
    let accel_walk_std = config.accelerometer_random_walk * dt_s.sqrt();
    let mut gyro_bias = config.gyro_bias_rad_s;
    let mut accel_bias = config.accel_bias_m_s2;
    let mut imu = Vec::with_capacity((duration_ns / imu_period_ns + 1) as usize);
    let mut offset_ns = 0;
    while offset_ns <= duration_ns {
        let truth = trajectory.sample(offset_ns as f64 * 1e-9);
        let gyro = truth.body_rate_rad_s + gyro_bias + gaussian3(&mut rng, gyro_std);
        let accel = truth.specific_force_m_s2 + accel_bias + gaussian3(&mut rng, accel_std);
        imu.push(ImuRecord {
            input: ImuInput {
                stamp_ns: config.start_stamp_ns + offset_ns,
                cycle_stamp_ns: config.start_stamp_ns + offset_ns,
                gyro_rad_s: gyro,
                accel_m_s2: accel,
            },
            truth,
            gyro_bias_rad_s: gyro_bias,
            accel_bias_m_s2: accel_bias,
        });
        gyro_bias += gaussian3(&mut rng, gyro_walk_std);
        accel_bias += gaussian3(&mut rng, accel_walk_std);
        offset_ns += imu_period_ns;
    }
    let latency_ns = seconds_to_ns(config.mocap_latency_s);
    let mocap_period_s = 1.0 / config.mocap_rate_hz;
    let mut mocap = Vec::new();
    for k in 0u64.. {
        let capture_offset_ns = seconds_to_ns(config.mocap_phase_s + k as f64 * mocap_period_s);
        if capture_offset_ns > duration_ns {
            break;
        }
        let truth = trajectory.sample(capture_offset_ns as f64 * 1e-9);
        let position_m = truth.position_m
            + truth.attitude * config.marker_lever_arm_m
            + gaussian3(&mut rng, config.mocap_position_std_m);
        let attitude = truth.attitude
            * config.marker_rotation
            * UnitQuaternion::from_scaled_axis(gaussian3(&mut rng, config.mocap_attitude_std_rad));
        let capture_stamp_ns = config.start_stamp_ns + capture_offset_ns;
        mocap.push(MocapRecord {
            input: MocapInput {
                capture_stamp_ns,
                position_m,
                attitude,
            },
            arrival_stamp_ns: capture_stamp_ns + latency_ns,
            truth,
        });
    }
    Ok(SyntheticData { imu, mocap })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(seed: u64) -> SyntheticConfig {
        SyntheticConfig::matching(&EstimatorConfig::default(), seed, 5.0)
    }

    #[test]
    fn same_seed_same_data_other_seed_other_data() {
        let traj = Trajectory::lively();
        let a = generate(&traj, &config(7)).expect("valid");
        let b = generate(&traj, &config(7)).expect("valid");
        let c = generate(&traj, &config(8)).expect("valid");
        assert_eq!(a, b);
        assert_ne!(a.imu[100].input, c.imu[100].input);
        assert_eq!(a.imu.len(), 5001);
        assert_eq!(a.mocap.len(), 50);
    }

    /// The sample noise has the density the config asks for (σ/√dt per sample).
    #[test]
    fn imu_noise_has_the_configured_density() {
        let traj = Trajectory::lively();
        let mut cfg = config(3);
        cfg.gyroscope_random_walk = 0.0;
        cfg.accelerometer_random_walk = 0.0;
        let data = generate(&traj, &cfg).expect("valid");
        let (mut sg, mut sa, mut n) = (0.0, 0.0, 0.0);
        for r in &data.imu {
            let eg = r.input.gyro_rad_s - r.truth.body_rate_rad_s - r.gyro_bias_rad_s;
            let ea = r.input.accel_m_s2 - r.truth.specific_force_m_s2 - r.accel_bias_m_s2;
            sg += eg.norm_squared();
            sa += ea.norm_squared();
            n += 3.0;
        }
        let gyro_std = (sg / n).sqrt();
        let accel_std = (sa / n).sqrt();
        let expected_gyro = 1.7e-4 * 1000f64.sqrt();
        let expected_accel = 2e-3 * 1000f64.sqrt();
        assert!((gyro_std / expected_gyro - 1.0).abs() < 0.03, "{gyro_std}");
        assert!(
            (accel_std / expected_accel - 1.0).abs() < 0.03,
            "{accel_std}"
        );
    }

    #[test]
    fn events_arrive_in_order_with_latency() {
        let data = generate(&Trajectory::lively(), &config(1)).expect("valid");
        let mut last = 0;
        let mut mocap_seen = 0;
        for e in data.events() {
            let t = match e {
                SyntheticEvent::Imu(r) => r.input.stamp_ns,
                SyntheticEvent::Mocap(m) => {
                    mocap_seen += 1;
                    assert_eq!(m.arrival_stamp_ns - m.input.capture_stamp_ns, 30_000_000);
                    m.arrival_stamp_ns
                }
            };
            assert!(t >= last);
            last = t;
        }
        assert_eq!(mocap_seen, data.mocap.len());
    }

    #[test]
    fn bad_config_is_refused() {
        let mut cfg = config(1);
        cfg.imu_rate_hz = 0.0;
        assert!(matches!(
            generate(&Trajectory::lively(), &cfg),
            Err(SyntheticError::Invalid {
                key: "imu_rate_hz",
                ..
            })
        ));
    }
}
