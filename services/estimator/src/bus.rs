//! The bus messages in and out of the filter: the one conversion that the estimator service and
//! an in-process replay of it (`voliro replay --through estimator --run in-process`) both use,
//! so that a replay compares the library with exactly what the service publishes.

use voliro_interfaces as ifc;
use voliro_runtime::convert::{array, quaternion, vector, wxyz};

use crate::{Estimate, EstimatorStatus, ImuInput, MocapInput};

/// An IMU sample as the filter takes it.
pub fn imu_input(sample: &ifc::ImuSample) -> ImuInput {
    ImuInput {
        stamp_ns: sample.sample_stamp_ns,
        cycle_stamp_ns: sample.header.cycle_stamp_ns,
        gyro_rad_s: vector(&sample.gyro_rad_s),
        accel_m_s2: vector(&sample.accel_m_s2),
    }
}

/// A mocap pose as the filter takes it.
pub fn mocap_input(pose: &ifc::MocapPose) -> MocapInput {
    MocapInput {
        capture_stamp_ns: pose.capture_stamp_ns,
        position_m: vector(&pose.position_m),
        attitude: quaternion(&pose.attitude_q_wxyz),
    }
}

fn status(status: EstimatorStatus) -> ifc::EstimatorStatus {
    match status {
        EstimatorStatus::Initializing => ifc::EstimatorStatus::Initializing,
        EstimatorStatus::Tracking => ifc::EstimatorStatus::Tracking,
        EstimatorStatus::MocapTimeout => ifc::EstimatorStatus::MocapTimeout,
        EstimatorStatus::Fault => ifc::EstimatorStatus::Fault,
        EstimatorStatus::ImuDegraded => ifc::EstimatorStatus::ImuDegraded,
        EstimatorStatus::ImuLost => ifc::EstimatorStatus::ImuLost,
    }
}

/// The estimate as the service publishes it (the header is the publisher's to fill).
pub fn state_estimate(e: &Estimate) -> ifc::StateEstimate {
    ifc::StateEstimate {
        status: status(e.status),
        position_m: array(&e.position_m),
        velocity_m_s: array(&e.velocity_m_s),
        attitude_q_wxyz: wxyz(&e.attitude),
        body_rate_rad_s: array(&e.body_rate_rad_s),
        gyro_bias_rad_s: array(&e.gyro_bias_rad_s),
        accel_bias_m_s2: array(&e.accel_bias_m_s2),
        covariance_diagonal: e.covariance_diagonal,
        mocap_fused_count: e.mocap_fused_count,
        mocap_rejected_count: e.mocap_rejected_count,
        imu_refused_count: e.imu_refused_count,
        mocap_position_std_m: e.mocap_position_std_m,
        mocap_attitude_std_rad: e.mocap_attitude_std_rad,
        last_fused_capture_ns: e.last_fused_capture_ns.unwrap_or(0),
        propagated_stamp_ns: e.stamp_ns,
        ..Default::default()
    }
}
