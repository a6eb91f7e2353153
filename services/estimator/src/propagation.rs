//! IMU propagation of the nominal state and the error-state covariance.
//!
//! The reading is taken as linear in time between two samples (trapezoidal integration), which
//! makes the integration second-order accurate and lets a step be split at any instant (the
//! latency compensation does that at a pose's capture stamp).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::config::ImuNoiseConfig;
use crate::noise::MeasuredNoise;
use crate::state::{
    skew, Covariance, FilterState, ImuReading, NominalState, IDX_ACCEL_BIAS, IDX_ATTITUDE,
    IDX_GYRO_BIAS, IDX_POSITION, IDX_VELOCITY,
};

/// Gravity in W (NED), m/s².
pub const GRAVITY_W_M_S2: Vector3<f64> = Vector3::new(0.0, 0.0, 9.80665);

/// Continuous-time power spectral densities of the IMU noise (the squares of Kalibr's
/// densities), white noise per body axis. A step of length dt adds `psd * dt` to the matching
/// error-state variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ProcessNoise {
    gyro_psd: Vector3<f64>,
    gyro_walk_psd: f64,
    accel_psd: Vector3<f64>,
    accel_walk_psd: f64,
}

impl ProcessNoise {
    pub fn from_config(imu: &ImuNoiseConfig) -> Self {
        Self {
            gyro_psd: Vector3::repeat(imu.gyroscope_noise_density.powi(2)),
            gyro_walk_psd: imu.gyroscope_random_walk.powi(2),
            accel_psd: Vector3::repeat(imu.accelerometer_noise_density.powi(2)),
            accel_walk_psd: imu.accelerometer_random_walk.powi(2),
        }
    }

    /// These densities raised, per axis, to the measured in-flight white noise where it is
    /// larger (see `noise`).
    pub fn raised_to(&self, measured: &MeasuredNoise) -> Self {
        Self {
            gyro_psd: self.gyro_psd.sup(&measured.gyro_psd),
            accel_psd: self.accel_psd.sup(&measured.accel_psd),
            ..*self
        }
    }
}

/// The bias-corrected reading pair and step length of one propagation step.
struct Step {
    dt_s: f64,
    rate0_rad_s: Vector3<f64>,
    rate1_rad_s: Vector3<f64>,
    force0_m_s2: Vector3<f64>,
    force1_m_s2: Vector3<f64>,
}

impl Step {
    fn new(state: &FilterState, next: &ImuReading) -> Self {
        let start = state.last_imu.unwrap_or(*next);
        let bg = state.nominal.gyro_bias_rad_s;
        let ba = state.nominal.accel_bias_m_s2;
        Self {
            dt_s: next.stamp_ns.saturating_sub(state.stamp_ns) as f64 * 1e-9,
            rate0_rad_s: start.gyro_rad_s - bg,
            rate1_rad_s: next.gyro_rad_s - bg,
            force0_m_s2: start.accel_m_s2 - ba,
            force1_m_s2: next.accel_m_s2 - ba,
        }
    }

    fn mean_rate(&self) -> Vector3<f64> {
        0.5 * (self.rate0_rad_s + self.rate1_rad_s)
    }
}

/// Integrates the nominal state over one step.
fn propagate_nominal(x: &NominalState, step: &Step) -> NominalState {
    let dt = step.dt_s;
    let rot0 = x.attitude.to_rotation_matrix();
    let attitude = x.attitude * UnitQuaternion::from_scaled_axis(step.mean_rate() * dt);
    let rot1 = attitude.to_rotation_matrix();
    let accel_w = 0.5 * (rot0 * step.force0_m_s2 + rot1 * step.force1_m_s2) + GRAVITY_W_M_S2;
    NominalState {
        position_m: x.position_m + x.velocity_m_s * dt + 0.5 * accel_w * dt * dt,
        velocity_m_s: x.velocity_m_s + accel_w * dt,
        attitude,
        gyro_bias_rad_s: x.gyro_bias_rad_s,
        accel_bias_m_s2: x.accel_bias_m_s2,
    }
}

/// The error-state transition matrix of one step (local attitude error, Solà 2017, §5.3),
/// linearised exactly through the trapezoidal rule: v⁺ = v + ½ (R₀ f₀ + R₁ f₁) dt with
/// R₁ = R₀ Exp(ω̄ dt), with J_r(ω̄ dt) ≈ I − ½[ω̄ dt]× in the gyro-bias terms.
fn transition(x: &NominalState, step: &Step) -> Covariance {
    let dt = step.dt_s;
    let rot0 = x.attitude.to_rotation_matrix().into_inner();
    let step_rotation = UnitQuaternion::from_scaled_axis(step.mean_rate() * dt)
        .to_rotation_matrix()
        .into_inner();
    let rot1 = rot0 * step_rotation;
    let r1_f1x = rot1 * skew(&step.force1_m_s2);
    // ∂Δv/∂δθ, ∂Δv/∂δb_a, ∂Δv/∂δb_g; the position increment is ½ dt of each.
    let dv_dtheta =
        -0.5 * dt * (rot0 * skew(&step.force0_m_s2) + r1_f1x * step_rotation.transpose());
    let dv_dba = -0.5 * dt * (rot0 + rot1);
    let right_jacobian = Matrix3::identity() - 0.5 * skew(&(step.mean_rate() * dt));
    let dv_dbg = 0.5 * dt * dt * r1_f1x * right_jacobian;
    let mut f = Covariance::identity();
    f.fixed_view_mut::<3, 3>(IDX_POSITION, IDX_VELOCITY)
        .copy_from(&(Matrix3::identity() * dt));
    f.fixed_view_mut::<3, 3>(IDX_POSITION, IDX_ATTITUDE)
        .copy_from(&(0.5 * dt * dv_dtheta));
    f.fixed_view_mut::<3, 3>(IDX_POSITION, IDX_GYRO_BIAS)
        .copy_from(&(0.5 * dt * dv_dbg));
    f.fixed_view_mut::<3, 3>(IDX_POSITION, IDX_ACCEL_BIAS)
        .copy_from(&(0.5 * dt * dv_dba));
    f.fixed_view_mut::<3, 3>(IDX_VELOCITY, IDX_ATTITUDE)
        .copy_from(&dv_dtheta);
    f.fixed_view_mut::<3, 3>(IDX_VELOCITY, IDX_GYRO_BIAS)
        .copy_from(&dv_dbg);
    f.fixed_view_mut::<3, 3>(IDX_VELOCITY, IDX_ACCEL_BIAS)
        .copy_from(&dv_dba);
    f.fixed_view_mut::<3, 3>(IDX_ATTITUDE, IDX_ATTITUDE)
        .copy_from(&step_rotation.transpose());
    f.fixed_view_mut::<3, 3>(IDX_ATTITUDE, IDX_GYRO_BIAS)
        .copy_from(&(-dt * right_jacobian));
    f
}

/// Propagates `state` to `next.stamp_ns` with the reading `next`. The caller guarantees
/// `next.stamp_ns >= state.stamp_ns`.
pub(crate) fn propagate(
    state: &FilterState,
    next: &ImuReading,
    noise: &ProcessNoise,
) -> FilterState {
    let step = Step::new(state, next);
    let nominal = propagate_nominal(&state.nominal, &step);
    let f = transition(&state.nominal, &step);
    let mut covariance = f * state.covariance * f.transpose();
    let dt = step.dt_s;
    // Velocity noise is R n_a with n_a white per body axis: R Q_a R^T in W.
    let rot0 = state.nominal.attitude.to_rotation_matrix().into_inner();
    let velocity_noise = rot0 * Matrix3::from_diagonal(&noise.accel_psd) * rot0.transpose() * dt;
    let mut velocity_block = covariance.fixed_view_mut::<3, 3>(IDX_VELOCITY, IDX_VELOCITY);
    velocity_block += velocity_noise;
    for i in 0..3 {
        covariance[(IDX_ATTITUDE + i, IDX_ATTITUDE + i)] += noise.gyro_psd[i] * dt;
        covariance[(IDX_GYRO_BIAS + i, IDX_GYRO_BIAS + i)] += noise.gyro_walk_psd * dt;
        covariance[(IDX_ACCEL_BIAS + i, IDX_ACCEL_BIAS + i)] += noise.accel_walk_psd * dt;
    }
    // Round-off makes the product drift from symmetry over thousands of steps.
    let covariance = 0.5 * (covariance + covariance.transpose());
    FilterState {
        stamp_ns: next.stamp_ns,
        nominal,
        covariance,
        last_imu: Some(*next),
        stand_in_var: [0.0; 3],
    }
}

/// [`propagate`], then `stand_in_var` (δp, δv, δθ variances per axis) added to the result:
/// the error of a stand-in reading (see `Estimator::stand_in_variance`).
pub(crate) fn propagate_with(
    state: &FilterState,
    next: &ImuReading,
    noise: &ProcessNoise,
    stand_in_var: [f64; 3],
) -> FilterState {
    let mut out = propagate(state, next, noise);
    if stand_in_var != [0.0; 3] {
        for i in 0..3 {
            out.covariance[(IDX_POSITION + i, IDX_POSITION + i)] += stand_in_var[0];
            out.covariance[(IDX_VELOCITY + i, IDX_VELOCITY + i)] += stand_in_var[1];
            out.covariance[(IDX_ATTITUDE + i, IDX_ATTITUDE + i)] += stand_in_var[2];
        }
        out.stand_in_var = stand_in_var;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{ErrorVector, ERROR_STATE_DIM};

    fn reading(stamp_ns: u64, gyro: [f64; 3], accel: [f64; 3]) -> ImuReading {
        ImuReading {
            stamp_ns,
            gyro_rad_s: Vector3::from(gyro),
            accel_m_s2: Vector3::from(accel),
        }
    }

    fn moving_state() -> FilterState {
        FilterState {
            stamp_ns: 1_000_000,
            nominal: NominalState {
                position_m: Vector3::new(0.3, -0.2, -1.0),
                velocity_m_s: Vector3::new(1.2, -0.7, 0.4),
                attitude: UnitQuaternion::from_euler_angles(0.4, -0.3, 1.1),
                gyro_bias_rad_s: Vector3::new(0.01, -0.02, 0.005),
                accel_bias_m_s2: Vector3::new(0.05, 0.03, -0.04),
            },
            covariance: Covariance::identity() * 1e-4,
            last_imu: Some(reading(1_000_000, [0.8, -1.1, 0.5], [1.0, 2.0, -9.0])),
            stand_in_var: [0.0; 3],
        }
    }

    /// The transition matrix against central differences of the nominal propagation: a
    /// wrong sign or frame in any block shows up here.
    #[test]
    fn transition_matches_numerical_jacobian() {
        let state = moving_state();
        // A 10 ms step so that the dt² position terms are visible above the tolerance.
        let next = reading(11_000_000, [0.9, -1.0, 0.6], [1.2, 1.8, -9.3]);
        let step = Step::new(&state, &next);
        let f = transition(&state.nominal, &step);
        let base = propagate_nominal(&state.nominal, &step);
        let h = 1e-6;
        for j in 0..ERROR_STATE_DIM {
            let mut dx = ErrorVector::zeros();
            dx[j] = h;
            let column = |sign: f64| {
                let perturbed = FilterState {
                    nominal: state.nominal.inject(&(dx * sign)),
                    ..state.clone()
                };
                let s = Step::new(&perturbed, &next);
                base.error_to(&propagate_nominal(&perturbed.nominal, &s))
            };
            let numerical = (column(1.0) - column(-1.0)) / (2.0 * h);
            for i in 0..ERROR_STATE_DIM {
                // Exact but for the truncated J_r in the bias columns: O((ω dt)²) there.
                let tol = 1e-7 + 1e-2 * f[(i, j)].abs();
                assert!(
                    (numerical[i] - f[(i, j)]).abs() < tol,
                    "F[{i},{j}] = {} but numerically {}",
                    f[(i, j)],
                    numerical[i]
                );
            }
        }
    }

    /// A body at rest, level, reads −g on the accelerometer and must stay put.
    #[test]
    fn rest_stays_at_rest() {
        let mut state = FilterState {
            stamp_ns: 0,
            nominal: NominalState::identity(),
            covariance: Covariance::zeros(),
            last_imu: None,
            stand_in_var: [0.0; 3],
        };
        let noise = ProcessNoise::from_config(&crate::EstimatorConfig::default().imu);
        for k in 1..=1000u64 {
            let r = reading(k * 1_000_000, [0.0; 3], [0.0, 0.0, -9.80665]);
            state = propagate(&state, &r, &noise);
        }
        assert!(state.nominal.position_m.norm() < 1e-12);
        assert!(state.nominal.velocity_m_s.norm() < 1e-12);
        // After 1 s the attitude variance grows by the gyro PSD times 1 s (plus nothing else
        // at rest with zero initial covariance, except the bias walk's tiny integral).
        let var = state.covariance[(IDX_ATTITUDE, IDX_ATTITUDE)];
        let expected = 1.7e-4f64.powi(2);
        assert!(
            (var - expected).abs() < 0.01 * expected,
            "{var} vs {expected}"
        );
    }

    /// Per-axis accelerometer noise enters the velocity in W through the attitude: a body
    /// x-axis noise on a body yawed by 90° shows up on W's y axis.
    #[test]
    fn per_axis_accel_noise_is_rotated_into_w() {
        let mut noise = ProcessNoise::from_config(&crate::EstimatorConfig::default().imu);
        noise.accel_psd = Vector3::new(1.0, 1e-6, 1e-6);
        let state = FilterState {
            stamp_ns: 0,
            nominal: NominalState {
                attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2),
                ..NominalState::identity()
            },
            covariance: Covariance::zeros(),
            last_imu: None,
            stand_in_var: [0.0; 3],
        };
        let next = propagate(
            &state,
            &reading(10_000_000, [0.0; 3], [0.0, 0.0, -9.80665]),
            &noise,
        );
        let p = next.covariance;
        let (vx, vy) = (
            p[(IDX_VELOCITY, IDX_VELOCITY)],
            p[(IDX_VELOCITY + 1, IDX_VELOCITY + 1)],
        );
        assert!((vy - 0.01).abs() < 1e-9, "{vy}");
        assert!(vx < 1e-7, "{vx}");
    }
}
