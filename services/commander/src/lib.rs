//! The commander: plays a scenario, described in `config/scenarios/<name>.toml`, as a stream of
//! pose setpoints with their derivatives as feed-forward.
//!
//! A scenario is a list of keyframes: a time, a position (NED) and an attitude given as the
//! paper's zxy Euler angles. Between two keyframes the position and the Euler angles move on a
//! quintic (minimum-jerk) profile that starts and ends at rest, so velocity and acceleration
//! are continuous and zero at every keyframe. Interpolating the Euler angles rather than
//! slerping lets a keyframe pair describe a rotation of 180° or more about one axis (the flip)
//! without ambiguity.

pub mod scenario;
pub mod trajectory;

pub use scenario::{Keyframe, Scenario, ScenarioError, ScenarioFault};
pub use trajectory::{euler_zxy_to_quaternion, PoseSample, Trajectory};
