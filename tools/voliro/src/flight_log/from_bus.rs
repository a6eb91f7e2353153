//! A row from the bus message it records: the one conversion both the live recorder
//! (`recorder.rs`) and a recording's reader (`mcap_log/to_log.rs`) use, so that a CSV written
//! live and one rebuilt from an MCAP file cannot drift apart.

use voliro_interfaces as ifc;
use voliro_vehicle::ROTOR_COUNT_USIZE;

use super::{ActuatorRow, EstimateRow, GroundTruthRow, SetpointRow};

/// A row's time: the cycle the message belongs to, s.
pub fn t_s(header: &ifc::Header) -> f64 {
    header.cycle_stamp_ns as f64 * 1e-9
}

impl From<&ifc::GroundTruth> for GroundTruthRow {
    fn from(m: &ifc::GroundTruth) -> Self {
        Self {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            velocity_m_s: m.velocity_m_s,
            body_rate_rad_s: m.body_rate_rad_s,
            on_ground: m.on_ground != 0,
            crashed: m.crashed != 0,
            contact_force_w_n: m.contact_force_w_n,
            in_contact: m.in_contact != 0,
        }
    }
}

impl From<&ifc::PoseSetpoint> for SetpointRow {
    fn from(m: &ifc::PoseSetpoint) -> Self {
        Self {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            scored: m.scored != 0,
            phase: m.phase as u32,
            failsafe: m.failsafe as u32,
            push_direction_w: m.contact_normal_w,
            push_force_n: m.contact_force_n,
        }
    }
}

impl From<&ifc::StateEstimate> for EstimateRow {
    fn from(m: &ifc::StateEstimate) -> Self {
        let c = &m.covariance_diagonal;
        Self {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            velocity_m_s: m.velocity_m_s,
            gyro_bias_rad_s: m.gyro_bias_rad_s,
            accel_bias_m_s2: m.accel_bias_m_s2,
            tracking: m.status == ifc::EstimatorStatus::Tracking,
            status: m.status as u32,
            position_var_m2: [c[0], c[1], c[2]],
            attitude_var_rad2: [c[6], c[7], c[8]],
        }
    }
}

impl ActuatorRow {
    /// A command with the actuators' state measured in its cycle.
    pub fn from_command(
        command: &ifc::ActuatorCommand,
        measured_rotor_speed_rad_s: [f64; ROTOR_COUNT_USIZE],
        measured_tilt_rad: [f64; ROTOR_COUNT_USIZE],
    ) -> Self {
        Self {
            t_s: t_s(&command.header),
            commanded_rotor_speed_rad_s: command.rotor_speed_rad_s,
            commanded_tilt_rad: command.tilt_rad,
            measured_rotor_speed_rad_s,
            measured_tilt_rad,
            saturated_rotor_mask: command.saturated_rotor_mask,
            failed_rotor_mask: command.failed_rotor_mask,
            fixed_tilt_mask: command.fixed_tilt_mask,
        }
    }
}
