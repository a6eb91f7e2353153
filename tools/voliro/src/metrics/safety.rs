//! What a flight with faults is judged by: how far the vehicle strayed over the whole time it
//! was in the air (not only the scored window), whether any cycle in the air commanded zero
//! thrust, and whether the flight ended on the ground.

use serde::Serialize;

use super::join::TimeIndex;
use super::{angle_between_deg, attitude, finite3, MetricsError, Stream};
use crate::flight_log::FlightLog;

/// A rotor command below this is "stopped", rad/s (n_max is about 1100 rad/s).
const STOPPED_ROTOR_RAD_S: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SafetyMetrics {
    /// Largest ‖p_true − p_setpoint‖ over every cycle the truth was off the ground, m.
    pub in_air_max_position_error_m: f64,
    /// Largest angle of q_sp⁻¹ ⊗ q_true over the same cycles, degrees.
    pub in_air_max_attitude_error_deg: f64,
    /// Cycles off the ground whose actuator command stopped every rotor.
    pub zero_thrust_cycles_in_air: usize,
    /// Cycles off the ground.
    pub in_air_cycles: usize,
    /// The flight ended resting on the ground, not crashed.
    pub ended_on_ground: bool,
}

pub fn compute(log: &FlightLog) -> Result<SafetyMetrics, MetricsError> {
    let setpoint_index = TimeIndex::new(Stream::Setpoint, log.setpoint.iter().map(|r| r.t_s))?;
    let act_index = TimeIndex::new(Stream::Actuators, log.actuators.iter().map(|r| r.t_s))?;
    let (mut pos_max, mut att_max) = (0.0_f64, 0.0_f64);
    let (mut zero_thrust, mut in_air) = (0, 0);
    for gt in log.ground_truth.iter().filter(|r| !r.on_ground) {
        let t_s = gt.t_s;
        // The last truth row may have no answer yet (the run ended on it).
        let (Ok(si), Ok(ai)) = (setpoint_index.row(t_s), act_index.row(t_s)) else {
            continue;
        };
        let sp = &log.setpoint[si];
        let p_sp = finite3(sp.position_m, Stream::Setpoint, t_s, "position_m")?;
        let p_gt = finite3(gt.position_m, Stream::GroundTruth, t_s, "position_m")?;
        let q_sp = attitude(sp.attitude_q_wxyz, Stream::Setpoint, t_s)?;
        let q_gt = attitude(gt.attitude_q_wxyz, Stream::GroundTruth, t_s)?;
        pos_max = pos_max.max((p_gt - p_sp).norm());
        att_max = att_max.max(angle_between_deg(&q_sp, &q_gt));
        let stopped = log.actuators[ai]
            .commanded_rotor_speed_rad_s
            .iter()
            .all(|&n| n.abs() < STOPPED_ROTOR_RAD_S);
        zero_thrust += usize::from(stopped);
        in_air += 1;
    }
    let ended_on_ground = log
        .ground_truth
        .last()
        .is_some_and(|r| r.on_ground && !r.crashed);
    Ok(SafetyMetrics {
        in_air_max_position_error_m: pos_max,
        in_air_max_attitude_error_deg: att_max,
        zero_thrust_cycles_in_air: zero_thrust,
        in_air_cycles: in_air,
        ended_on_ground,
    })
}
