//! The pre-arm checks (after PX4's commander `PreFlightCheck`): what must hold before the
//! vehicle may arm, each failure with its reason. The first that fails is the answer to a
//! refused arm (COMMAND_ACK DENIED with a STATUSTEXT on the ground link, a non-zero exit on the
//! command line), and `CommanderStatus.prearm_failure` while the vehicle is disarmed.
//!
//! In order:
//! 1. on the ground, disarmed, and no emergency stop pending;
//! 2. every process the stack needs reports Running (the estimator is judged by its estimate);
//! 3. the estimate is fresh and Tracking (mocap fused, no IMU stand-in), and has been for
//!    `estimate_tracking_s` (the scenario's own arm in `voliro sim` waives the dwell: its
//!    ground keyframes are its dwell, and the lockstep flights keep their bytes);
//! 4. the tilt drives, when the stack drives them, are homed and not faulted;
//! 5. the flight controller's link, when the stack has one, is up;
//! 6. no failsafe is active: no actuator given up, no process unhealthy.

use serde::Deserialize;

use super::{seconds, EstimateQuality, EstimateView, Flight, FlightConfigError, Observation};

/// `config/commander.toml`'s `[prearm]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrearmConfig {
    /// The estimate must have been Tracking without a break for this long, s.
    pub estimate_tracking_s: f64,
}

impl PrearmConfig {
    pub fn validate(&self) -> Result<(), FlightConfigError> {
        let value = self.estimate_tracking_s;
        if !(value.is_finite() && value >= 0.0) {
            return Err(FlightConfigError {
                key: "prearm.estimate_tracking_s",
                value,
                expected: "must be finite and >= 0",
            });
        }
        Ok(())
    }
}

/// What the checks need of the rest of the stack, gathered by the service from the bus.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StackFacts {
    /// The first required process that does not report Running: which, and what it reports.
    pub process_not_running: Option<String>,
    /// The tilt drives (with hardware): what is wrong with them, if anything.
    pub drives_not_ready: Option<String>,
    /// The flight controller's link (with hardware): what is wrong with it, if anything.
    pub fc_link_down: Option<String>,
}

/// Who presses the arm button.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmSource {
    Operator,
    /// The scenario's `arm_at_s` (`voliro sim`).
    Scenario,
}

impl Flight {
    /// Every pre-arm check for an arm pressed by `source`: the first failure, with its reason.
    pub(super) fn prearm_check(
        &self,
        source: ArmSource,
        now_ns: u64,
        estimate: Option<&EstimateView>,
        quality: EstimateQuality,
        seen: &Observation,
    ) -> Result<(), String> {
        if self.state.armed {
            return Err(super::ALREADY_ARMED.into());
        }
        if self.state.in_air {
            return Err("the vehicle is in the air".into());
        }
        if let Some(what) = &seen.stack.process_not_running {
            return Err(what.clone());
        }
        let Some(e) = estimate else {
            return Err(match quality {
                EstimateQuality::Stale => "the estimate is stale".into(),
                _ => "no estimate".into(),
            });
        };
        if !e.tracking {
            return Err(format!(
                "the estimate is not tracking ({})",
                match e.quality {
                    EstimateQuality::DeadReckoning => "mocap is not fresh",
                    EstimateQuality::Usable => "the IMU is degraded",
                    _ => "not initialised",
                }
            ));
        }
        let tracked_s = self
            .tracking_since_ns
            .map_or(0.0, |since| seconds(now_ns.saturating_sub(since)));
        let dwell_s = match source {
            ArmSource::Operator => self.prearm.estimate_tracking_s,
            ArmSource::Scenario => 0.0,
        };
        if tracked_s < dwell_s {
            return Err(format!(
                "the estimate has been tracking for {tracked_s:.2} s of {dwell_s} s"
            ));
        }
        if let Some(what) = &seen.stack.drives_not_ready {
            return Err(what.clone());
        }
        if let Some(what) = &seen.stack.fc_link_down {
            return Err(what.clone());
        }
        if let Some(what) = &seen.actuator_failed {
            return Err(format!("failsafe active: {what}"));
        }
        if let Some(what) = &seen.unhealthy {
            return Err(format!("failsafe active: {what}"));
        }
        Ok(())
    }
}
