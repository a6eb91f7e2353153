//! The estimator's inputs, outputs and errors.

use nalgebra::{UnitQuaternion, Vector3};

/// One IMU sample, in B (FRD).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    /// Sample stamp, ns. Must increase strictly from sample to sample.
    pub stamp_ns: u64,
    /// The stamp of the cycle the sample runs, ns: the sample's instant as the chain's clock
    /// has it. Off the sample's own by more than `imu.max_stamp_offset_s`, the sample is
    /// refused and the state carried to this instant instead.
    pub cycle_stamp_ns: u64,
    /// Gyro reading: ω + b_g + noise, rad/s.
    pub gyro_rad_s: Vector3<f64>,
    /// Accelerometer reading (specific force): R^T (a_W − g_W) + b_a + noise, m/s².
    pub accel_m_s2: Vector3<f64>,
}

/// One mocap pose of the marker frame M in W (NED).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapInput {
    /// When the pose was captured (not when it arrived), ns, on the IMU's clock.
    pub capture_stamp_ns: u64,
    /// Marker origin in W, m.
    pub position_m: Vector3<f64>,
    /// q_wm: rotates marker-frame vectors into W.
    pub attitude: UnitQuaternion<f64>,
}

/// The estimator's health.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimatorStatus {
    /// No valid mocap pose yet: the estimate is meaningless.
    Initializing,
    /// Fusing poses.
    Tracking,
    /// No pose fused for `mocap_timeout_s`: the estimate is IMU dead reckoning.
    MocapTimeout,
    /// The filter diverged (`max_consecutive_rejections` gate rejections in a row) or became
    /// numerically unusable. The estimate is frozen; the next valid pose starts the gated
    /// re-initialisation.
    Fault,
    /// IMU samples missing for less than `imu_timeout_s` (refused: `imu_refused_timeout_s`),
    /// or the state carried over
    /// such an outage and not yet corrected by a pose captured after it: propagated on a
    /// stand-in (the last good sample) with inflated process noise. Usable, not Tracking.
    ImuDegraded,
    /// IMU samples missing for longer than `imu_timeout_s` (refused: longer than
    /// `imu_refused_timeout_s`): the state is not
    /// propagated. Not usable; once samples are back, the next pose re-initialises (gated).
    ImuLost,
}

/// The estimator's output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The instant the estimate describes (the newest IMU sample), ns.
    pub stamp_ns: u64,
    /// p_W, m.
    pub position_m: Vector3<f64>,
    /// v_W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// q_wb.
    pub attitude: UnitQuaternion<f64>,
    /// Newest gyro reading minus the estimated bias, in B, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
    /// b_g, rad/s.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// b_a, m/s².
    pub accel_bias_m_s2: Vector3<f64>,
    /// Variances of δp, δv, δθ, δb_g, δb_a (SI units squared).
    pub covariance_diagonal: [f64; 15],
    /// Health.
    pub status: EstimatorStatus,
    /// Poses used (initialisations included).
    pub mocap_fused_count: u64,
    /// Poses answered with `MocapOutcome::Rejected`.
    pub mocap_rejected_count: u64,
    /// IMU samples refused (non-finite, beyond full scale).
    pub imu_refused_count: u64,
    /// The mocap measurement noise in use, 1σ per axis: the configured values, or the measured
    /// ones where larger. Position m, attitude rad.
    pub mocap_position_std_m: f64,
    pub mocap_attitude_std_rad: f64,
    /// Capture stamp of the last pose fused (initialisations included), ns.
    pub last_fused_capture_ns: Option<u64>,
    /// The part of the last large correction the published position has not yet taken (see
    /// `correction_step_limit_m`), m; included in the position variances.
    pub slide_offset_m: Vector3<f64>,
}

/// Why `Estimator::on_imu` refused or flagged a sample.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ImuError {
    /// A reading is NaN or infinite. Refused: the state is unchanged.
    #[error("IMU sample at {stamp_ns} ns is not finite")]
    NonFinite {
        /// The sample's stamp.
        stamp_ns: u64,
    },
    /// A reading exceeds the sensor's full scale, so it is corrupt. Refused.
    #[error("IMU sample at {stamp_ns} ns exceeds full scale (|gyro| {gyro_rad_s} rad/s, |accel| {accel_m_s2} m/s²)")]
    OutOfRange {
        /// The sample's stamp.
        stamp_ns: u64,
        /// Largest gyro component, rad/s.
        gyro_rad_s: f64,
        /// Largest accelerometer component, m/s².
        accel_m_s2: f64,
    },
    /// A reading within range, but too soon after a refused one: fewer than the configured
    /// number have come in a row since (see `imu_trust`). Refused.
    #[error("IMU sample at {stamp_ns} ns is in range, but only {in_a_row} of the {required} in a row that restore trust after a refusal")]
    NotYetTrusted {
        /// The sample's stamp.
        stamp_ns: u64,
        /// In-range samples since the last refusal, this one included.
        in_a_row: u32,
        /// How many restore trust (`imu.trusted_after_samples`).
        required: u32,
    },
    /// The sample's own stamp is off its cycle's by more than `imu.max_stamp_offset_s`: its
    /// clock is corrupt or skewed. Refused; the state is carried to the cycle's instant.
    #[error("IMU sample stamp {stamp_ns} ns is {offset_s} s off its cycle's {cycle_stamp_ns} ns")]
    StampOffCycle {
        stamp_ns: u64,
        cycle_stamp_ns: u64,
        /// stamp − cycle, s.
        offset_s: f64,
    },
    /// The stamp is not after the previous accepted one (duplicate or reordered). Refused.
    #[error("IMU stamp {stamp_ns} ns is not after the previous {previous_ns} ns")]
    NonMonotonicStamp {
        /// The refused stamp.
        stamp_ns: u64,
        /// The previous accepted stamp.
        previous_ns: u64,
    },
    /// The sample comes more than `max_imu_gap_s` after the previous one. It WAS accepted
    /// and propagated over the whole gap (the readings are the only motion information there
    /// is, and the covariance grows with dt); this is a report for the caller to count.
    #[error("IMU gap of {gap_s} s exceeds {max_s} s (sample propagated)")]
    Gap {
        /// The gap, s.
        gap_s: f64,
        /// The configured limit, s.
        max_s: f64,
    },
    /// Propagation produced a non-finite state or covariance; status is now Fault.
    #[error("IMU propagation became non-finite: estimator in Fault")]
    NumericalFault,
}

/// Why `Estimator::on_mocap` refused a pose as input (not counted as a rejection).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MocapError {
    /// The position or the quaternion is NaN or infinite. The state is unchanged.
    #[error("mocap pose at {capture_stamp_ns} ns is not finite")]
    NonFinite {
        /// The pose's capture stamp.
        capture_stamp_ns: u64,
    },
    /// The attitude quaternion is not of unit norm (built unchecked upstream).
    #[error("mocap attitude at {capture_stamp_ns} ns has norm {norm}, not 1")]
    NotUnitQuaternion {
        /// The pose's capture stamp.
        capture_stamp_ns: u64,
        /// Its norm.
        norm: f64,
    },
    /// The update produced a non-finite or non-positive-definite result; status is now Fault.
    #[error("mocap update became numerically invalid: estimator in Fault")]
    NumericalFault,
}

/// Why a valid pose was not fused. Each one increments `mocap_rejected_count`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MocapRejection {
    /// No IMU sample yet: the filter has no time base to start from.
    AwaitingImu,
    /// The capture is not after the last fused capture (reordered or duplicated).
    OutOfOrder {
        /// This pose's capture stamp, ns.
        capture_stamp_ns: u64,
        /// The last fused capture stamp, ns.
        last_fused_ns: u64,
    },
    /// The capture is older than the state buffer reaches.
    TooOld {
        /// Newest IMU stamp minus the capture stamp, s.
        age_s: f64,
        /// How far back the buffer reached, s.
        buffer_s: f64,
    },
    /// The capture is more than `max_imu_gap_s` after the newest IMU sample: the IMU is
    /// missing or the clocks disagree.
    AheadOfImu {
        /// Capture stamp minus the newest IMU stamp, s.
        lead_s: f64,
    },
    /// The innovation failed the Mahalanobis gate.
    Gate {
        /// r^T S^-1 r.
        mahalanobis_sq: f64,
        /// The configured chi² threshold.
        threshold: f64,
    },
}

/// Details of a fused pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedPose {
    /// r^T S^-1 r of the innovation.
    pub mahalanobis_sq: f64,
    /// Position innovation in W, m.
    pub position_residual_m: Vector3<f64>,
    /// Attitude innovation (marker-frame rotation vector), rad.
    pub attitude_residual_rad: Vector3<f64>,
    /// IMU samples re-propagated after the capture stamp.
    pub replayed_samples: usize,
    /// 1 for a pose inside the gate; λ > 1 for one beyond it that was fused down-weighted
    /// (its innovation covariance scaled by λ, see `robust_after_rejections`). A
    /// down-weighted pose counts as a rejection for the run that means a Fault and does not
    /// end a mocap timeout.
    pub noise_scale: f64,
}

/// What `Estimator::on_mocap` did with a valid pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MocapOutcome {
    /// The pose initialised the filter (first pose, or first after a Fault).
    Initialized,
    /// The pose was fused.
    Fused(FusedPose),
    /// The pose was not used (counted).
    Rejected(MocapRejection),
}

/// Why `Estimator::reset_to` refused a state.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ResetError {
    /// A component of the state is NaN or infinite.
    #[error("reset state is not finite")]
    NonFinite,
}
