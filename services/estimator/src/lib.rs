//! The estimator: an error-state EKF fusing the IMU with latency-compensated mocap.
//!
//! # Model
//! Nominal state p_W, v_W (W is NED), q_wb, b_g, b_a; 15-dim error state δp, δv, δθ, δb_g, δb_a
//! with the attitude error in the body frame, q = q̂ ⊗ Exp(δθ). The IMU reads
//! gyro = ω + b_g + n_g and accel = R^T (a_W − g_W) + b_a + n_a with g_W = (0, 0, +9.80665);
//! Kalibr's continuous densities give the discrete process noise (PSD × dt). With
//! `imu.adaptive_noise`, the white-noise densities are raised per axis to the level measured in
//! the readings themselves (vibration in flight; see `noise`). Propagation is trapezoidal on
//! consecutive samples, with dt from their stamps.
//!
//! The mocap measures the marker frame M: p_meas = p + R(q_wb) p_bm, q_meas = q_wb ⊗ q_bm. The
//! residual is the position difference in W and Log(q_pred⁻¹ ⊗ q_meas); the update is gated on
//! the Mahalanobis distance and uses the Joseph form, followed by the error-state reset.
//!
//! # Latency compensation
//! The filter state after every IMU sample is kept for `buffer_length_s`. A pose captured at
//! t_c (it arrives later) is applied at t_c exactly: the buffered step that contains t_c is
//! split by propagating from the state before t_c with the reading interpolated to t_c
//! (readings are linear in time in the trapezoidal model, so this is consistent); after the
//! update every later buffered sample is re-propagated up to the newest. Poses must come in
//! capture order; a reordered one is rejected.
//!
//! # Faults
//! A refused IMU sample (non-finite, beyond full scale) is replaced by a stand-in, the last
//! good sample, and the state is carried over with the process noise inflated by what a held
//! reading misses (`[imu] stand_in_*`): ImuDegraded. A gap between good samples is bridged the
//! same way. After a refusal, in-range samples are trusted only once
//! `imu.trusted_after_samples` came in a row (`imu_trust`: garbage is in range by chance).
//! Beyond `imu_timeout_s` of missing samples, or `imu_refused_timeout_s` of refused ones, the
//! state is not propagated: ImuLost. The mocap noise is
//! measured from the innovations (`mocap_noise`). (Re-)initialisation runs a candidate filter
//! from a pose at its capture instant and calls it Tracking only after
//! `init_consistent_poses` poses in a row passed its gate; the biases are kept across a fault.
//! A correction larger than `correction_step_limit_m` is slid into the published estimate.
//!
//! # Time
//! All time comes from sample stamps (u64 ns), so the same code runs live and on recorded
//! data. The mocap timeout is measured on the IMU stamps.

mod buffer;
pub mod bus;
pub mod config;
mod estimator;
mod handover;
pub mod imu_trust;
mod mocap_noise;
mod noise;
mod propagation;
pub mod state;
pub mod synthetic;
mod types;
mod update;

pub use config::{
    ConfigError, EstimatorConfig, ImuNoiseConfig, InitialStdConfig, MarkerConfig, MocapNoiseConfig,
};
pub use estimator::Estimator;
pub use propagation::GRAVITY_W_M_S2;
pub use state::{Covariance, NominalState, ERROR_STATE_DIM};
pub use types::{
    Estimate, EstimatorStatus, FusedPose, ImuError, ImuInput, MocapError, MocapInput, MocapOutcome,
    MocapRejection, ResetError,
};

/// The types a user of the estimator needs.
pub mod prelude {
    pub use crate::{
        Estimate, Estimator, EstimatorConfig, EstimatorStatus, ImuError, ImuInput, MocapError,
        MocapInput, MocapOutcome, MocapRejection, NominalState,
    };
}
