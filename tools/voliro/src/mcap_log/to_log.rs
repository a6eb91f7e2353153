//! A recording as the flight log `voliro sim --log` writes (the CSVs' rows): the same rows,
//! joined the same way, so `voliro plot` draws the same figures.

use std::collections::{HashMap, HashSet};

use voliro_interfaces as ifc;

use super::Recording;
use crate::flight_log::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};

fn t_s(header: &ifc::Header) -> f64 {
    header.cycle_stamp_ns as f64 * 1e-9
}

/// The rows of the cycles every stream has (as `voliro sim` keeps them), and how many cycles
/// were left out for missing a stream.
pub fn flight_log(recording: &Recording) -> anyhow::Result<(FlightLog, usize)> {
    let truth = recording.decode(ifc::GROUND_TRUTH)?;
    let setpoints = recording.decode(ifc::POSE_SETPOINT)?;
    let estimates = recording.decode(ifc::STATE_ESTIMATE)?;
    let commands = recording.decode(ifc::ACTUATOR_COMMAND)?;
    let truth_at: HashMap<u64, &ifc::GroundTruth> =
        truth.iter().map(|m| (m.header.cycle_stamp_ns, m)).collect();
    let ground_truth = truth
        .iter()
        .map(|m| GroundTruthRow {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            velocity_m_s: m.velocity_m_s,
            body_rate_rad_s: m.body_rate_rad_s,
            on_ground: m.on_ground != 0,
            crashed: m.crashed != 0,
            contact_force_w_n: m.contact_force_w_n,
            in_contact: m.in_contact != 0,
        })
        .collect();
    let setpoint = setpoints
        .iter()
        .map(|m| SetpointRow {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            scored: m.scored != 0,
            phase: m.phase as u32,
            failsafe: m.failsafe as u32,
            push_direction_w: m.contact_normal_w,
            push_force_n: m.contact_force_n,
        })
        .collect();
    let estimate = estimates
        .iter()
        .map(|m| EstimateRow {
            t_s: t_s(&m.header),
            position_m: m.position_m,
            attitude_q_wxyz: m.attitude_q_wxyz,
            velocity_m_s: m.velocity_m_s,
            gyro_bias_rad_s: m.gyro_bias_rad_s,
            accel_bias_m_s2: m.accel_bias_m_s2,
            tracking: m.status == ifc::EstimatorStatus::Tracking,
            status: m.status as u32,
            position_var_m2: [
                m.covariance_diagonal[0],
                m.covariance_diagonal[1],
                m.covariance_diagonal[2],
            ],
            attitude_var_rad2: [
                m.covariance_diagonal[6],
                m.covariance_diagonal[7],
                m.covariance_diagonal[8],
            ],
        })
        .collect();
    // A command's measured side is the truth's actuators of its cycle, as the live recorder
    // joins them.
    let actuators = commands
        .iter()
        .filter_map(|c| {
            let truth = truth_at.get(&c.header.cycle_stamp_ns)?;
            Some(ActuatorRow {
                t_s: t_s(&c.header),
                commanded_rotor_speed_rad_s: c.rotor_speed_rad_s,
                commanded_tilt_rad: c.tilt_rad,
                measured_rotor_speed_rad_s: truth.rotor_speed_rad_s,
                measured_tilt_rad: truth.tilt_rad,
                saturated_rotor_mask: c.saturated_rotor_mask,
                failed_rotor_mask: c.failed_rotor_mask,
                fixed_tilt_mask: c.fixed_tilt_mask,
            })
        })
        .collect();
    Ok(complete_cycles(FlightLog {
        ground_truth,
        setpoint,
        estimate,
        actuators,
    }))
}

/// Keeps the cycles every stream has a row for.
fn complete_cycles(log: FlightLog) -> (FlightLog, usize) {
    let key = |t: f64| t.to_bits();
    let all: Vec<HashSet<u64>> = vec![
        log.ground_truth.iter().map(|r| key(r.t_s)).collect(),
        log.setpoint.iter().map(|r| key(r.t_s)).collect(),
        log.estimate.iter().map(|r| key(r.t_s)).collect(),
        log.actuators.iter().map(|r| key(r.t_s)).collect(),
    ];
    let complete = |t: f64| all.iter().all(|set| set.contains(&key(t)));
    let cycles = all.iter().map(HashSet::len).max().unwrap_or(0);
    let kept = FlightLog {
        ground_truth: log
            .ground_truth
            .into_iter()
            .filter(|r| complete(r.t_s))
            .collect(),
        setpoint: log
            .setpoint
            .into_iter()
            .filter(|r| complete(r.t_s))
            .collect(),
        estimate: log
            .estimate
            .into_iter()
            .filter(|r| complete(r.t_s))
            .collect(),
        actuators: log
            .actuators
            .into_iter()
            .filter(|r| complete(r.t_s))
            .collect(),
    };
    let dropped = cycles - kept.ground_truth.len();
    (kept, dropped)
}
