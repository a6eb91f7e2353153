//! The vehicle's pose in Foxglove's well-known schemas, so that its 3D panel shows it.
//!
//! Foxglove draws a right-handed z-up scene, the bus's world is NED (z down). A static
//! transform `world` → `ned` (180° about (x+y)/√2: x_world = east, y_world = north, z_world =
//! up, i.e. ENU) puts it upright, and the vehicle's frames hang below `ned` with the bus's own
//! numbers: `body` (the estimate: what the vehicle believes, on a real vehicle too) and
//! `body_truth` (the simulator's truth). The poses are also `foxglove.PoseInFrame` in `ned`.

use serde_json::{json, Value};
use voliro_interfaces as ifc;

use super::writer::{McapFile, WriteError};

/// The 3D panel's fixed frame (z up).
pub const WORLD_FRAME: &str = "world";
/// The bus's world frame.
pub const NED_FRAME: &str = "ned";
/// The transforms' channel.
pub const TF_TOPIC: &str = "/tf";
/// q_world_ned as (x, y, z, w): 180° about (1, 1, 0)/√2.
pub const Q_WORLD_NED_XYZW: [f64; 4] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
];
/// How often the static transform is repeated, so a reader that seeks finds one, ns.
const STATIC_TRANSFORM_PERIOD_NS: u64 = 1_000_000_000;

fn timestamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn xyz(v: &[f64; 3]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

/// A (w, x, y, z) quaternion in Foxglove's (x, y, z, w) fields.
fn orientation(q_wxyz: &[f64; 4]) -> Value {
    json!({"x": q_wxyz[1], "y": q_wxyz[2], "z": q_wxyz[3], "w": q_wxyz[0]})
}

fn vector3_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion_schema() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
        "w": {"type": "number"}}})
}

fn time_schema() -> Value {
    json!({"type": "object", "properties": {
        "sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}})
}

/// `foxglove.FrameTransform`'s JSON Schema (the fields of Foxglove's schema of that name).
pub fn frame_transform_schema() -> Value {
    json!({
        "title": "foxglove.FrameTransform",
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3_schema(),
            "rotation": quaternion_schema(),
        }
    })
}

/// `foxglove.PoseInFrame`'s JSON Schema.
pub fn pose_in_frame_schema() -> Value {
    json!({
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {
                "position": vector3_schema(), "orientation": quaternion_schema()}},
        }
    })
}

/// The transform `parent` → `child` at `stamp_ns`: the child's origin at `position` and its
/// attitude `q_wxyz` in the parent.
fn frame_transform(
    stamp_ns: u64,
    parent: &str,
    child: &str,
    position: &[f64; 3],
    q_wxyz: &[f64; 4],
) -> Value {
    json!({
        "timestamp": timestamp(stamp_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": xyz(position),
        "rotation": orientation(q_wxyz),
    })
}

fn write_transform(
    file: &mut McapFile,
    stamp_ns: u64,
    transform: &Value,
) -> Result<(), WriteError> {
    let id = file.channel(TF_TOPIC, "foxglove.FrameTransform", frame_transform_schema)?;
    file.write_json(id, stamp_ns, stamp_ns, transform)
}

fn write_pose(
    file: &mut McapFile,
    topic: &str,
    stamp_ns: u64,
    position: &[f64; 3],
    q_wxyz: &[f64; 4],
) -> Result<(), WriteError> {
    let id = file.channel(topic, "foxglove.PoseInFrame", pose_in_frame_schema)?;
    let pose = json!({
        "timestamp": timestamp(stamp_ns),
        "frame_id": NED_FRAME,
        "pose": {"position": xyz(position), "orientation": orientation(q_wxyz)},
    });
    file.write_json(id, stamp_ns, stamp_ns, &pose)
}

fn write_static_transform(file: &mut McapFile, stamp_ns: u64) -> Result<(), WriteError> {
    let due = file
        .last_static_transform_ns
        .is_none_or(|last| stamp_ns >= last.saturating_add(STATIC_TRANSFORM_PERIOD_NS));
    if !due {
        return Ok(());
    }
    file.last_static_transform_ns = Some(stamp_ns);
    let [x, y, z, w] = Q_WORLD_NED_XYZW;
    let transform = frame_transform(stamp_ns, WORLD_FRAME, NED_FRAME, &[0.0; 3], &[w, x, y, z]);
    write_transform(file, stamp_ns, &transform)
}

/// A message that carries a pose of the vehicle.
pub trait HasPose {
    /// (channel of its PoseInFrame, the frame its transform moves, or none).
    const TOPICS: (&'static str, Option<&'static str>);
    fn pose(&self) -> ([f64; 3], [f64; 4]);
}

impl HasPose for ifc::StateEstimate {
    const TOPICS: (&'static str, Option<&'static str>) = ("/foxglove/pose/estimate", Some("body"));
    fn pose(&self) -> ([f64; 3], [f64; 4]) {
        (self.position_m, self.attitude_q_wxyz)
    }
}

impl HasPose for ifc::GroundTruth {
    const TOPICS: (&'static str, Option<&'static str>) =
        ("/foxglove/pose/truth", Some("body_truth"));
    fn pose(&self) -> ([f64; 3], [f64; 4]) {
        (self.position_m, self.attitude_q_wxyz)
    }
}

impl HasPose for ifc::PoseSetpoint {
    const TOPICS: (&'static str, Option<&'static str>) = ("/foxglove/pose/setpoint", None);
    fn pose(&self) -> ([f64; 3], [f64; 4]) {
        (self.position_m, self.attitude_q_wxyz)
    }
}

/// The pose channels of one message: its PoseInFrame, its frame's transform, and the static
/// transform when it is due.
pub fn write_derived<T: HasPose + voliro_runtime::prelude::Message>(
    message: &T,
    file: &mut McapFile,
) -> Result<(), WriteError> {
    let stamp_ns = message.header().stamp_ns;
    let (position, q) = message.pose();
    let (pose_topic, frame) = T::TOPICS;
    write_static_transform(file, stamp_ns)?;
    write_pose(file, pose_topic, stamp_ns, &position, &q)?;
    if let Some(child) = frame {
        write_transform(
            file,
            stamp_ns,
            &frame_transform(stamp_ns, NED_FRAME, child, &position, &q),
        )?;
    }
    Ok(())
}
