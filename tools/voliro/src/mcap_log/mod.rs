//! Flight recordings in MCAP: `voliro record`, `voliro sim --log` (`flight.mcap`), read back by
//! `voliro replay` and `voliro plot`, and by Foxglove and the Python `mcap` reader.
//!
//! Encoding: every bus topic is a channel with a JSON Schema (`jsonschema`) and JSON messages
//! (`json`). Both are MCAP well-known encodings that Foxglove and the Python reader decode with
//! no generated code, and the fields keep the bus's own names and units. f64s are written in
//! their shortest round-trip form (and read back with serde_json's `float_roundtrip`), so a
//! replay sees bit for bit what the stack published. The pose is also written in Foxglove's
//! well-known `foxglove.FrameTransform` and `foxglove.PoseInFrame` (JSON is accepted for
//! them), so that the 3D panel shows the vehicle (see [`foxglove`]).

pub mod foxglove;
pub mod json;
pub mod live;
pub mod read;
pub mod to_log;
pub mod writer;

#[cfg(test)]
mod tests;

use voliro_interfaces as ifc;
use voliro_runtime::prelude::Message;

use json::JsonField;
pub use live::{LiveRecorder, RecordingSummary, TopicCount};
pub use read::{RecordedMessage, Recording};
pub use writer::McapFile;

/// A bus message that is recorded: its schema's name and what it is.
pub trait Recordable: Message + JsonField {
    /// The schema's name in the file, e.g. `voliro.ImuSample`.
    const SCHEMA_NAME: &'static str;
    /// The type's one-line description (the schema's `description`).
    const DESCRIPTION: &'static str;
    /// Further channels derived from this message (Foxglove's well-known pose schemas).
    fn write_derived(&self, _file: &mut McapFile) -> Result<(), writer::WriteError> {
        Ok(())
    }
}

macro_rules! recordable {
    ($ty:ty, $name:literal, $description:literal) => {
        impl Recordable for $ty {
            const SCHEMA_NAME: &'static str = $name;
            const DESCRIPTION: &'static str = $description;
        }
    };
    ($ty:ty, $name:literal, $description:literal, derived) => {
        impl Recordable for $ty {
            const SCHEMA_NAME: &'static str = $name;
            const DESCRIPTION: &'static str = $description;
            fn write_derived(&self, file: &mut McapFile) -> Result<(), writer::WriteError> {
                foxglove::write_derived(self, file)
            }
        }
    };
}

recordable!(
    ifc::ImuSample,
    "voliro.ImuSample",
    "One IMU sample in the body frame FRD: rad/s, m/s² (specific force)."
);
recordable!(
    ifc::MocapPose,
    "voliro.MocapPose",
    "A motion-capture pose of the marker frame in the world frame NED, q_wm (w, x, y, z)."
);
recordable!(
    ifc::StateEstimate,
    "voliro.StateEstimate",
    "The estimator's state: world NED, q_wb (w, x, y, z), body FRD rates and biases.",
    derived
);
recordable!(
    ifc::PoseSetpoint,
    "voliro.PoseSetpoint",
    "The commander's pose setpoint with feed-forward, world NED, q_wb (w, x, y, z).",
    derived
);
recordable!(
    ifc::ForceSetpoint,
    "voliro.ForceSetpoint",
    "The position controller's body force, FRD, N."
);
recordable!(
    ifc::WrenchSetpoint,
    "voliro.WrenchSetpoint",
    "The attitude controller's body wrench, FRD, N and N m about the rotor plane's centre."
);
recordable!(
    ifc::ActuatorCommand,
    "voliro.ActuatorCommand",
    "The allocator's rotor speeds (rad/s) and tilts (rad), rotors 1..6."
);
recordable!(
    ifc::ActuatorState,
    "voliro.ActuatorState",
    "The measured rotor speeds (rad/s), tilts (rad) and tilt rates (rad/s), rotors 1..6."
);
recordable!(
    ifc::GroundTruth,
    "voliro.GroundTruth",
    "The simulator's true state (scoring only): world NED, q_wb (w, x, y, z), actuators.",
    derived
);
recordable!(
    ifc::Health,
    "voliro.Health",
    "A process's health report: state, cycles, deadline misses, refused and lost inputs."
);

/// Every bus topic a recording can hold, in the order a control cycle publishes them (the
/// simulator's mocap, actuator state and truth, then the IMU that starts the chain, then the
/// chain's stages): a replay of one cycle keeps this order.
pub const RECORDABLE_TOPICS: [&str; 10] = [
    ifc::MOCAP.name,
    ifc::ACTUATOR_STATE.name,
    ifc::GROUND_TRUTH.name,
    ifc::IMU.name,
    ifc::STATE_ESTIMATE.name,
    ifc::POSE_SETPOINT.name,
    ifc::FORCE_SETPOINT.name,
    ifc::WRENCH_SETPOINT.name,
    ifc::ACTUATOR_COMMAND.name,
    ifc::HEALTH.name,
];

/// A bus topic's channel name in the file: `/` and its name below the namespace.
pub fn channel_topic(bus_topic: &str) -> String {
    format!("/{bus_topic}")
}

/// Where a bus topic comes in a control cycle's order ([`RECORDABLE_TOPICS`]).
pub fn cycle_rank(bus_topic: &str) -> usize {
    RECORDABLE_TOPICS
        .iter()
        .position(|t| *t == bus_topic)
        .unwrap_or(RECORDABLE_TOPICS.len())
}

/// Calls `$f::<T>(topic)` with the payload type of a recordable topic's name; `None` for a name
/// that is not recordable.
#[macro_export]
macro_rules! with_recordable_type {
    ($name:expr, $f:ident ( $($arg:expr),* )) => {{
        use voliro_interfaces as ifc;
        match $name {
            n if n == ifc::IMU.name => Some($f(ifc::IMU, $($arg),*)),
            n if n == ifc::MOCAP.name => Some($f(ifc::MOCAP, $($arg),*)),
            n if n == ifc::STATE_ESTIMATE.name => Some($f(ifc::STATE_ESTIMATE, $($arg),*)),
            n if n == ifc::POSE_SETPOINT.name => Some($f(ifc::POSE_SETPOINT, $($arg),*)),
            n if n == ifc::FORCE_SETPOINT.name => Some($f(ifc::FORCE_SETPOINT, $($arg),*)),
            n if n == ifc::WRENCH_SETPOINT.name => Some($f(ifc::WRENCH_SETPOINT, $($arg),*)),
            n if n == ifc::ACTUATOR_COMMAND.name => Some($f(ifc::ACTUATOR_COMMAND, $($arg),*)),
            n if n == ifc::ACTUATOR_STATE.name => Some($f(ifc::ACTUATOR_STATE, $($arg),*)),
            n if n == ifc::GROUND_TRUTH.name => Some($f(ifc::GROUND_TRUTH, $($arg),*)),
            n if n == ifc::HEALTH.name => Some($f(ifc::HEALTH, $($arg),*)),
            _ => None,
        }
    }};
}

/// The topics `--topics` names, checked: each must be recordable.
pub fn parse_topics(names: &[String]) -> anyhow::Result<Vec<&'static str>> {
    if names.is_empty() {
        return Ok(RECORDABLE_TOPICS.to_vec());
    }
    names
        .iter()
        .map(|n| {
            let n = n.trim_start_matches('/');
            RECORDABLE_TOPICS
                .iter()
                .find(|t| **t == n)
                .copied()
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "`{n}` is not a recordable topic; these are: {}",
                        RECORDABLE_TOPICS.join(", ")
                    )
                })
        })
        .collect()
}
