//! The nominal state, the 15-dim error state and the filter state kept in the buffer.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

/// Dimension of the error state.
pub const ERROR_STATE_DIM: usize = 15;
/// Offset of δp (m, W) in the error state.
pub const IDX_POSITION: usize = 0;
/// Offset of δv (m/s, W) in the error state.
pub const IDX_VELOCITY: usize = 3;
/// Offset of δθ (rad, body frame: q = q̂ ⊗ Exp(δθ)) in the error state.
pub const IDX_ATTITUDE: usize = 6;
/// Offset of δb_g (rad/s) in the error state.
pub const IDX_GYRO_BIAS: usize = 9;
/// Offset of δb_a (m/s²) in the error state.
pub const IDX_ACCEL_BIAS: usize = 12;

/// Error-state covariance.
pub type Covariance = SMatrix<f64, ERROR_STATE_DIM, ERROR_STATE_DIM>;
/// An error-state vector.
pub type ErrorVector = SVector<f64, ERROR_STATE_DIM>;

/// The nominal (full) state. W is NED, B is FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalState {
    /// p_W: body origin in W, m.
    pub position_m: Vector3<f64>,
    /// v_W: body-origin velocity in W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// q_wb: rotates body vectors into W.
    pub attitude: UnitQuaternion<f64>,
    /// b_g: gyro bias, rad/s (reading = ω + b_g + noise).
    pub gyro_bias_rad_s: Vector3<f64>,
    /// b_a: accelerometer bias, m/s² (reading = R^T(a − g) + b_a + noise).
    pub accel_bias_m_s2: Vector3<f64>,
}

impl NominalState {
    /// At rest at the origin, level, with zero biases.
    pub fn identity() -> Self {
        Self {
            position_m: Vector3::zeros(),
            velocity_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            gyro_bias_rad_s: Vector3::zeros(),
            accel_bias_m_s2: Vector3::zeros(),
        }
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|c| c.is_finite())
            && self.velocity_m_s.iter().all(|c| c.is_finite())
            && self.attitude.coords.iter().all(|c| c.is_finite())
            && self.gyro_bias_rad_s.iter().all(|c| c.is_finite())
            && self.accel_bias_m_s2.iter().all(|c| c.is_finite())
    }

    /// Adds an error state: x ⊞ δx, with the attitude error on the right (body frame).
    pub fn inject(&self, dx: &ErrorVector) -> Self {
        let dtheta = dx.fixed_rows::<3>(IDX_ATTITUDE).into_owned();
        Self {
            position_m: self.position_m + dx.fixed_rows::<3>(IDX_POSITION),
            velocity_m_s: self.velocity_m_s + dx.fixed_rows::<3>(IDX_VELOCITY),
            attitude: self.attitude * UnitQuaternion::from_scaled_axis(dtheta),
            gyro_bias_rad_s: self.gyro_bias_rad_s + dx.fixed_rows::<3>(IDX_GYRO_BIAS),
            accel_bias_m_s2: self.accel_bias_m_s2 + dx.fixed_rows::<3>(IDX_ACCEL_BIAS),
        }
    }

    /// The error state δx such that `other = self ⊞ δx` (attitude part: Log(q̂⁻¹ q)).
    pub fn error_to(&self, other: &Self) -> ErrorVector {
        let mut dx = ErrorVector::zeros();
        dx.fixed_rows_mut::<3>(IDX_POSITION)
            .copy_from(&(other.position_m - self.position_m));
        dx.fixed_rows_mut::<3>(IDX_VELOCITY)
            .copy_from(&(other.velocity_m_s - self.velocity_m_s));
        dx.fixed_rows_mut::<3>(IDX_ATTITUDE)
            .copy_from(&(self.attitude.inverse() * other.attitude).scaled_axis());
        dx.fixed_rows_mut::<3>(IDX_GYRO_BIAS)
            .copy_from(&(other.gyro_bias_rad_s - self.gyro_bias_rad_s));
        dx.fixed_rows_mut::<3>(IDX_ACCEL_BIAS)
            .copy_from(&(other.accel_bias_m_s2 - self.accel_bias_m_s2));
        dx
    }
}

/// One IMU reading as the filter uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ImuReading {
    pub stamp_ns: u64,
    pub gyro_rad_s: Vector3<f64>,
    pub accel_m_s2: Vector3<f64>,
}

impl ImuReading {
    /// The reading linearly interpolated to `stamp_ns`, with `a.stamp_ns <= stamp_ns <=
    /// b.stamp_ns`. Matches the trapezoidal propagation, which assumes a linear reading.
    pub fn interpolate(a: &Self, b: &Self, stamp_ns: u64) -> Self {
        let span = b.stamp_ns.saturating_sub(a.stamp_ns);
        let s = if span == 0 {
            1.0
        } else {
            stamp_ns.saturating_sub(a.stamp_ns) as f64 / span as f64
        };
        Self {
            stamp_ns,
            gyro_rad_s: a.gyro_rad_s.lerp(&b.gyro_rad_s, s),
            accel_m_s2: a.accel_m_s2.lerp(&b.accel_m_s2, s),
        }
    }
}

/// The filter state at one instant: what the buffer holds after each IMU sample.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FilterState {
    /// The instant this state describes.
    pub stamp_ns: u64,
    pub nominal: NominalState,
    pub covariance: Covariance,
    /// The IMU reading at `stamp_ns` (the start point of the next trapezoidal step). None right
    /// after a reset, when the next step holds its own reading constant instead.
    pub last_imu: Option<ImuReading>,
    /// Variances added at the end of the step that made this state, on top of the process
    /// noise, because its reading was a stand-in (δp m², δv m²/s², δθ rad², per axis). Kept so
    /// that a re-propagation after a pose adds them again.
    pub stand_in_var: [f64; 3],
}

impl FilterState {
    /// True if the nominal state and the covariance diagonal are usable.
    pub fn is_healthy(&self) -> bool {
        self.nominal.is_finite()
            && self
                .covariance
                .diagonal()
                .iter()
                .all(|d| d.is_finite() && *d >= 0.0)
    }
}

/// [v]×, so that [v]× w = v × w.
pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}
