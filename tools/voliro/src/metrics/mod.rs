//! Tracking metrics of one flight, computed from its [`FlightLog`].
//!
//! The scored window is the set of setpoint rows with `scored = true`. Each of them is joined
//! with the ground-truth, estimate and actuator rows of identical `t_s` (the rows of one control
//! cycle share the IMU stamp); a missing partner is an error, never skipped.

mod join;
pub mod safety;

#[cfg(test)]
mod tests;

use crate::euler::{unit_quaternion_wxyz, unwrap_rad, EulerError, EulerZxy};
use crate::flight_log::FlightLog;
use join::{check_times, TimeIndex};
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

/// The streams of a flight log, to name them in errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// `ground_truth`.
    GroundTruth,
    /// `setpoint`.
    Setpoint,
    /// `estimate`.
    Estimate,
    /// `actuators`.
    Actuators,
}

impl std::fmt::Display for Stream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::GroundTruth => "ground_truth",
            Self::Setpoint => "setpoint",
            Self::Estimate => "estimate",
            Self::Actuators => "actuators",
        })
    }
}

/// Why the metrics could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// No setpoint row is marked scored: the metrics would be averages over nothing.
    #[error("no setpoint row is scored")]
    NoScoredSamples,
    /// A row's time is NaN or infinite.
    #[error("{stream} row {row} has a non-finite t_s")]
    NonFiniteTime {
        /// The stream.
        stream: Stream,
        /// 0-based row index.
        row: usize,
    },
    /// A stream's times do not strictly increase (out of order, or a duplicate cycle).
    #[error("{stream}: t_s {t_s} s follows {prev_s} s; rows must strictly increase in time")]
    NotInTimeOrder {
        /// The stream.
        stream: Stream,
        /// The previous row's time.
        prev_s: f64,
        /// The offending time.
        t_s: f64,
    },
    /// A scored cycle has no row of this stream with the same t_s.
    #[error("scored setpoint at t_s = {t_s} s has no {stream} row with the same t_s")]
    MissingRow {
        /// The stream lacking the row.
        stream: Stream,
        /// The scored cycle's time.
        t_s: f64,
    },
    /// A value used by a metric is NaN or infinite.
    #[error("{stream} at t_s = {t_s} s: {field} is not finite")]
    NonFiniteValue {
        /// The stream.
        stream: Stream,
        /// The row's time.
        t_s: f64,
        /// The field.
        field: &'static str,
    },
    /// An attitude is not a valid unit quaternion.
    #[error("{stream} at t_s = {t_s} s: attitude is not a rotation: {source}")]
    BadAttitude {
        /// The stream.
        stream: Stream,
        /// The row's time.
        t_s: f64,
        /// What is wrong with it.
        source: EulerError,
    },
}

/// Summary of one flight; what `voliro sim` writes as JSON. Errors and angles are over the scored
/// window unless a field says otherwise.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightMetrics {
    /// Number of scored cycles.
    pub scored_samples: usize,
    /// Time of the first scored cycle.
    pub scored_start_s: f64,
    /// Time of the last scored cycle.
    pub scored_end_s: f64,
    /// Root mean square of ‖p_gt − p_sp‖.
    pub position_rmse_m: f64,
    /// Largest ‖p_gt − p_sp‖.
    pub position_max_error_m: f64,
    /// Root mean square of the angle of q_sp⁻¹ ⊗ q_gt.
    pub attitude_rmse_deg: f64,
    /// Largest angle of q_sp⁻¹ ⊗ q_gt.
    pub attitude_max_error_deg: f64,
    /// Root mean square of ‖p_est − p_gt‖.
    pub estimate_position_rmse_m: f64,
    /// Root mean square of the angle of q_gt⁻¹ ⊗ q_est.
    pub estimate_attitude_rmse_deg: f64,
    /// Mean normalised estimation error squared of the position, (p_est − p_gt)ᵀ P⁻¹ (…) with
    /// the estimate's reported variances (diagonal), over the scored cycles: 3 when the
    /// reported covariance matches the true error, above when it claims too much.
    pub estimate_position_nees: f64,
    /// The same for the attitude error Log(q_est⁻¹ ⊗ q_gt) (body frame, as the filter's δθ).
    pub estimate_attitude_nees: f64,
    /// Largest change of the estimated position from one cycle to the next, over the scored
    /// cycles (a correction the controllers would see as a step).
    pub estimate_position_max_step_m: f64,
    /// Lowest altitude −z of the truth.
    pub min_altitude_m: f64,
    /// Whether any truth row of the whole flight is marked crashed.
    pub crashed: bool,
    /// Fraction of scored cycles whose actuator row has a non-zero saturation mask.
    pub rotor_saturation_fraction: f64,
    /// Largest |θ| of the truth's zxy Euler pitch in the scored window, θ being unwrapped over
    /// the whole flight (so a flip reads 180°, not a jump to −180°).
    pub max_pitch_deg: f64,
    /// Unwrapped truth pitch at the last scored cycle (≈ 0 after a flip and return).
    pub final_pitch_deg: f64,
    /// Time of the scored cycle with the largest ‖p_gt − p_sp‖ (the first, on a tie): where a
    /// Monte-Carlo table's worst run is plotted.
    pub position_max_error_at_s: f64,
}

impl FlightMetrics {
    /// Whether the truth pitched to `target_deg` within `tolerance_deg` and ended the scored
    /// window back within `tolerance_deg` of level (the paper's flip to upside down and back).
    pub fn pitch_reached_and_returned(&self, target_deg: f64, tolerance_deg: f64) -> bool {
        (self.max_pitch_deg - target_deg.abs()).abs() <= tolerance_deg
            && self.final_pitch_deg.abs() <= tolerance_deg
    }
}

/// Rotation angle of q_a⁻¹ ⊗ q_b in degrees, via atan2 (accurate for small angles, where
/// 2·acos(|q_a · q_b|) loses half its digits).
fn angle_between_deg(q_a: &UnitQuaternion<f64>, q_b: &UnitQuaternion<f64>) -> f64 {
    let e = q_a.inverse() * q_b;
    (2.0 * e.imag().norm().atan2(e.w.abs())).to_degrees()
}

fn finite3(
    v: [f64; 3],
    stream: Stream,
    t_s: f64,
    field: &'static str,
) -> Result<Vector3<f64>, MetricsError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(Vector3::from(v))
    } else {
        Err(MetricsError::NonFiniteValue { stream, t_s, field })
    }
}

fn attitude(q: [f64; 4], stream: Stream, t_s: f64) -> Result<UnitQuaternion<f64>, MetricsError> {
    unit_quaternion_wxyz(q).map_err(|source| MetricsError::BadAttitude {
        stream,
        t_s,
        source,
    })
}

fn rms(sum_sq: f64, n: usize) -> f64 {
    (sum_sq / n as f64).sqrt()
}

/// Computes the metrics; see [`FlightMetrics`] for each field and [`MetricsError`] for what is
/// refused.
pub fn compute(log: &FlightLog) -> Result<FlightMetrics, MetricsError> {
    let truth_index = TimeIndex::new(Stream::GroundTruth, log.ground_truth.iter().map(|r| r.t_s))?;
    let est_index = TimeIndex::new(Stream::Estimate, log.estimate.iter().map(|r| r.t_s))?;
    let act_index = TimeIndex::new(Stream::Actuators, log.actuators.iter().map(|r| r.t_s))?;
    check_times(Stream::Setpoint, log.setpoint.iter().map(|r| r.t_s))?;

    // Pitch is unwrapped over every truth row so that a flip is followed even through unscored
    // stretches.
    let mut pitch_rad = Vec::with_capacity(log.ground_truth.len());
    for row in &log.ground_truth {
        let q = attitude(row.attitude_q_wxyz, Stream::GroundTruth, row.t_s)?;
        pitch_rad.push(EulerZxy::from_quaternion(&q).pitch_rad);
    }
    let pitch_rad = unwrap_rad(&pitch_rad);

    let mut n = 0;
    let (mut pos_sq, mut pos_max, mut att_sq, mut att_max) = (0.0, 0.0_f64, 0.0, 0.0_f64);
    let (mut est_pos_sq, mut est_att_sq) = (0.0, 0.0);
    let (mut nees_pos, mut nees_att, mut n_nees) = (0.0, 0.0, 0_usize);
    let mut max_step_m = 0.0_f64;
    let mut previous_est: Option<usize> = None;
    let mut min_altitude_m = f64::INFINITY;
    let (mut saturated, mut max_pitch_deg, mut final_pitch_deg) = (0_usize, 0.0_f64, 0.0);
    let (mut start_s, mut end_s) = (f64::NAN, f64::NAN);
    let mut pos_max_at_s = f64::NAN;
    for sp in log.setpoint.iter().filter(|r| r.scored) {
        let t_s = sp.t_s;
        let ti = truth_index.row(t_s)?;
        let gt = &log.ground_truth[ti];
        let est = &log.estimate[est_index.row(t_s)?];
        let act = &log.actuators[act_index.row(t_s)?];

        let p_sp = finite3(sp.position_m, Stream::Setpoint, t_s, "position_m")?;
        let p_gt = finite3(gt.position_m, Stream::GroundTruth, t_s, "position_m")?;
        let p_est = finite3(est.position_m, Stream::Estimate, t_s, "position_m")?;
        let q_sp = attitude(sp.attitude_q_wxyz, Stream::Setpoint, t_s)?;
        let q_gt = attitude(gt.attitude_q_wxyz, Stream::GroundTruth, t_s)?;
        let q_est = attitude(est.attitude_q_wxyz, Stream::Estimate, t_s)?;

        let pos_err = (p_gt - p_sp).norm();
        let att_err = angle_between_deg(&q_sp, &q_gt);
        pos_sq += pos_err * pos_err;
        if n == 0 || pos_err > pos_max {
            pos_max = pos_err;
            pos_max_at_s = t_s;
        }
        att_sq += att_err * att_err;
        att_max = att_max.max(att_err);
        est_pos_sq += (p_est - p_gt).norm_squared();
        est_att_sq += angle_between_deg(&q_gt, &q_est).powi(2);
        // Only where the estimator reported a usable covariance (an older log has none).
        let variances_ok = est
            .position_var_m2
            .iter()
            .chain(&est.attitude_var_rad2)
            .all(|v| v.is_finite() && *v > 0.0);
        if variances_ok {
            let dp = p_est - p_gt;
            let dtheta = (q_est.inverse() * q_gt).scaled_axis();
            nees_pos += (0..3)
                .map(|i| dp[i] * dp[i] / est.position_var_m2[i])
                .sum::<f64>();
            nees_att += (0..3)
                .map(|i| dtheta[i] * dtheta[i] / est.attitude_var_rad2[i])
                .sum::<f64>();
            n_nees += 1;
        }
        let ei = est_index.row(t_s)?;
        if let Some(prev) = previous_est.filter(|p| *p + 1 == ei) {
            let step = (p_est - nalgebra::Vector3::from(log.estimate[prev].position_m)).norm();
            max_step_m = max_step_m.max(step);
        }
        previous_est = Some(ei);
        min_altitude_m = min_altitude_m.min(-p_gt.z);
        saturated += usize::from(act.saturated_rotor_mask != 0);
        let pitch_deg = pitch_rad[ti].to_degrees();
        max_pitch_deg = max_pitch_deg.max(pitch_deg.abs());
        final_pitch_deg = pitch_deg;
        if n == 0 {
            start_s = t_s;
        }
        end_s = t_s;
        n += 1;
    }
    if n == 0 {
        return Err(MetricsError::NoScoredSamples);
    }
    Ok(FlightMetrics {
        scored_samples: n,
        scored_start_s: start_s,
        scored_end_s: end_s,
        position_rmse_m: rms(pos_sq, n),
        position_max_error_m: pos_max,
        attitude_rmse_deg: rms(att_sq, n),
        attitude_max_error_deg: att_max,
        estimate_position_rmse_m: rms(est_pos_sq, n),
        estimate_attitude_rmse_deg: rms(est_att_sq, n),
        estimate_position_nees: if n_nees > 0 {
            nees_pos / n_nees as f64
        } else {
            f64::NAN
        },
        estimate_attitude_nees: if n_nees > 0 {
            nees_att / n_nees as f64
        } else {
            f64::NAN
        },
        estimate_position_max_step_m: max_step_m,
        min_altitude_m,
        crashed: log.ground_truth.iter().any(|r| r.crashed),
        rotor_saturation_fraction: saturated as f64 / n as f64,
        max_pitch_deg,
        final_pitch_deg,
        position_max_error_at_s: pos_max_at_s,
    })
}
