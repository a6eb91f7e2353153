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

/// Writes `{"x":..,"y":..,"z":..}` (and `"w"`): Rust prints an f64 in its shortest
/// round-trip form, as serde_json does.
fn write_xyz(out: &mut Vec<u8>, v: &[f64; 3]) {
    use std::io::Write;
    let _ = write!(out, "{{\"x\":{},\"y\":{},\"z\":{}}}", v[0], v[1], v[2]);
}

/// A (w, x, y, z) quaternion in Foxglove's (x, y, z, w) fields.
fn write_orientation(out: &mut Vec<u8>, q: &[f64; 4]) {
    use std::io::Write;
    let _ = write!(
        out,
        "{{\"x\":{},\"y\":{},\"z\":{},\"w\":{}}}",
        q[1], q[2], q[3], q[0]
    );
}

fn write_timestamp(out: &mut Vec<u8>, ns: u64) {
    use std::io::Write;
    let _ = write!(
        out,
        "{{\"sec\":{},\"nsec\":{}}}",
        ns / 1_000_000_000,
        ns % 1_000_000_000
    );
}

/// The transform `parent` → `child` at `stamp_ns`: the child's origin at `position` and its
/// attitude `q_wxyz` in the parent.
fn write_transform(
    file: &mut McapFile,
    stamp_ns: u64,
    parent: &str,
    child: &str,
    position: &[f64; 3],
    q_wxyz: &[f64; 4],
) -> Result<(), WriteError> {
    let id = file.channel(TF_TOPIC, "foxglove.FrameTransform", frame_transform_schema)?;
    let mut out = Vec::with_capacity(256);
    out.extend_from_slice(b"{\"timestamp\":");
    write_timestamp(&mut out, stamp_ns);
    out.extend_from_slice(
        format!(
            ",\"parent_frame_id\":\"{parent}\",\"child_frame_id\":\"{child}\",\"translation\":"
        )
        .as_bytes(),
    );
    write_xyz(&mut out, position);
    out.extend_from_slice(b",\"rotation\":");
    write_orientation(&mut out, q_wxyz);
    out.push(b'}');
    file.write_bytes(id, stamp_ns, stamp_ns, &out)
}

fn write_pose(
    file: &mut McapFile,
    topic: &str,
    stamp_ns: u64,
    position: &[f64; 3],
    q_wxyz: &[f64; 4],
) -> Result<(), WriteError> {
    let id = file.channel(topic, "foxglove.PoseInFrame", pose_in_frame_schema)?;
    let mut out = Vec::with_capacity(256);
    out.extend_from_slice(b"{\"timestamp\":");
    write_timestamp(&mut out, stamp_ns);
    out.extend_from_slice(
        format!(",\"frame_id\":\"{NED_FRAME}\",\"pose\":{{\"position\":").as_bytes(),
    );
    write_xyz(&mut out, position);
    out.extend_from_slice(b",\"orientation\":");
    write_orientation(&mut out, q_wxyz);
    out.extend_from_slice(b"}}");
    file.write_bytes(id, stamp_ns, stamp_ns, &out)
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
    write_transform(
        file,
        stamp_ns,
        WORLD_FRAME,
        NED_FRAME,
        &[0.0; 3],
        &[w, x, y, z],
    )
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
        write_transform(file, stamp_ns, NED_FRAME, child, &position, &q)?;
    }
    Ok(())
}
