//! The commander: flies a mission, described in `config/scenarios/<name>.toml`, as a stream of
//! pose setpoints with their derivatives as feed-forward, inside a flight state machine that
//! arms on an operator's command (or, in simulation, the scenario's), takes off, lands,
//! disarms and reacts to faults (`flight`, `health`; the policy's numbers are in
//! `config/commander.toml`).
//!
//! A scenario is a list of keyframes: a time, a position (NED) and an attitude given as the
//! paper's zxy Euler angles. Between two keyframes the position and the Euler angles move on a
//! quintic (minimum-jerk) profile that starts and ends at rest, so velocity and acceleration
//! are continuous and zero at every keyframe. Interpolating the Euler angles rather than
//! slerping lets a keyframe pair describe a rotation of 180° or more about one axis (the flip)
//! without ambiguity.

pub mod facts;
pub mod flight;
pub mod health;
pub mod offboard;
pub mod scenario;
pub mod trajectory;

pub use flight::{
    Answer, ArmSource, Arming, Cause, Contact, EstimateQuality, EstimateView, Flight, FlightConfig,
    FlightOutput, FlightState, GroundContact, GroundContactConfig, InertialView, Observation,
    OperatorCommand, Phase, Pose, PrearmConfig, StackFacts, Transition,
};
pub use health::{HealthWatch, HealthWatchConfig, Report, Verdict};
pub use offboard::{Offboard, OffboardConfig, OffboardCounters, Refusal};
pub use scenario::{Keyframe, Scenario, ScenarioError, ScenarioFault};
pub use trajectory::{euler_zxy_to_quaternion, PoseSample, Trajectory};

/// `config/commander.toml`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommanderConfig {
    pub flight: FlightConfig,
    pub prearm: PrearmConfig,
    pub ground_contact: GroundContactConfig,
    pub health: HealthWatchConfig,
    pub offboard: OffboardConfig,
}

impl CommanderConfig {
    pub fn validate(&self) -> Result<(), flight::FlightConfigError> {
        self.flight.validate()?;
        self.prearm.validate()?;
        self.ground_contact.validate()?;
        self.offboard.validate()?;
        let silent_after_s = self.health.silent_after_s;
        if !(silent_after_s.is_finite() && silent_after_s > 0.0) {
            return Err(flight::FlightConfigError {
                key: "health.silent_after_s",
                value: silent_after_s,
                expected: "must be finite and > 0",
            });
        }
        Ok(())
    }
}
