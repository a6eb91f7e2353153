//! A recording as the flight log `voliro sim --log` writes (the CSVs' rows): the same rows,
//! joined the same way, so `voliro plot` draws the same figures.

use std::collections::{HashMap, HashSet};

use voliro_interfaces as ifc;

use super::Recording;
use crate::flight_log::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};

/// The rows of the cycles every stream has (as `voliro sim` keeps them), and how many cycles
/// were left out for missing a stream.
pub fn flight_log(recording: &Recording) -> anyhow::Result<(FlightLog, usize)> {
    let truth = recording.decode(ifc::GROUND_TRUTH)?;
    let setpoints = recording.decode(ifc::POSE_SETPOINT)?;
    let estimates = recording.decode(ifc::STATE_ESTIMATE)?;
    let commands = recording.decode(ifc::ACTUATOR_COMMAND)?;
    let truth_at: HashMap<u64, &ifc::GroundTruth> =
        truth.iter().map(|m| (m.header.cycle_stamp_ns, m)).collect();
    let ground_truth = truth.iter().map(GroundTruthRow::from).collect();
    let setpoint = setpoints.iter().map(SetpointRow::from).collect();
    let estimate = estimates.iter().map(EstimateRow::from).collect();
    // A command's measured side is the truth's actuators of its cycle, as the live recorder
    // joins them.
    let actuators = commands
        .iter()
        .filter_map(|c| {
            let truth = truth_at.get(&c.header.cycle_stamp_ns)?;
            Some(ActuatorRow::from_command(
                c,
                truth.rotor_speed_rad_s,
                truth.tilt_rad,
            ))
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
