//! Each recorded bus message as JSON, with a JSON Schema naming every field.
//!
//! The fields keep the bus's names and units (`position_m`, `stamp_ns`, q_wb as `[w, x, y, z]`),
//! so a reader sees exactly what the processes saw. Enums are their discriminants (integers:
//! plottable), with the names in the schema's description. `reserved` fields are left out.

use serde_json::{json, Map, Value};
use voliro_interfaces as ifc;

/// A value that has a JSON form and a JSON Schema.
pub trait JsonField: Sized {
    fn to_json(&self) -> Value;
    /// The same JSON as [`Self::to_json`], written straight into `out` (no allocation per
    /// field: the recorder's hot path).
    fn write_json(&self, out: &mut Vec<u8>);
    fn from_json(value: &Value) -> Result<Self, String>;
    fn schema() -> Value;
}

/// Writes a serializable scalar as serde_json does.
fn write_scalar<T: serde::Serialize>(value: &T, out: &mut Vec<u8>) {
    // Writing into a Vec cannot fail for numbers and strings.
    let _ = serde_json::to_writer(out, value);
}

impl JsonField for u64 {
    fn to_json(&self) -> Value {
        json!(self)
    }
    fn write_json(&self, out: &mut Vec<u8>) {
        write_scalar(self, out)
    }
    fn from_json(value: &Value) -> Result<Self, String> {
        value
            .as_u64()
            .ok_or_else(|| format!("{value} is not an unsigned integer"))
    }
    fn schema() -> Value {
        json!({"type": "integer", "minimum": 0})
    }
}

impl JsonField for u32 {
    fn to_json(&self) -> Value {
        json!(self)
    }
    fn write_json(&self, out: &mut Vec<u8>) {
        write_scalar(self, out)
    }
    fn from_json(value: &Value) -> Result<Self, String> {
        value
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| format!("{value} is not a u32"))
    }
    fn schema() -> Value {
        json!({"type": "integer", "minimum": 0, "maximum": u32::MAX})
    }
}

impl JsonField for f64 {
    fn to_json(&self) -> Value {
        // The bus carries finite values only (publishers refuse others); JSON has no NaN, so a
        // non-finite one would become null and fail to read back, loudly.
        json!(self)
    }
    fn write_json(&self, out: &mut Vec<u8>) {
        if self.is_finite() {
            write_scalar(self, out)
        } else {
            out.extend_from_slice(b"null")
        }
    }
    fn from_json(value: &Value) -> Result<Self, String> {
        value
            .as_f64()
            .ok_or_else(|| format!("{value} is not a number"))
    }
    fn schema() -> Value {
        json!({"type": "number"})
    }
}

impl<T: JsonField, const N: usize> JsonField for [T; N] {
    fn to_json(&self) -> Value {
        Value::Array(self.iter().map(JsonField::to_json).collect())
    }
    fn write_json(&self, out: &mut Vec<u8>) {
        out.push(b'[');
        for (i, item) in self.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            item.write_json(out);
        }
        out.push(b']');
    }
    fn from_json(value: &Value) -> Result<Self, String> {
        let items = value
            .as_array()
            .filter(|a| a.len() == N)
            .ok_or_else(|| format!("{value} is not an array of {N}"))?;
        let parsed: Vec<T> = items.iter().map(T::from_json).collect::<Result<_, _>>()?;
        parsed
            .try_into()
            .map_err(|_| format!("not an array of {N}"))
    }
    fn schema() -> Value {
        json!({"type": "array", "items": T::schema(), "minItems": N, "maxItems": N})
    }
}

/// NUL-padded ASCII names (health): a string.
impl JsonField for [u8; 32] {
    fn to_json(&self) -> Value {
        json!(voliro_runtime::text::text(self))
    }
    fn write_json(&self, out: &mut Vec<u8>) {
        write_scalar(&voliro_runtime::text::text(self), out)
    }
    fn from_json(value: &Value) -> Result<Self, String> {
        let text = value
            .as_str()
            .ok_or_else(|| format!("{value} is not a string"))?;
        if !voliro_runtime::text::fits::<32>(text) {
            return Err(format!("`{text}` does not fit 32 bytes"));
        }
        Ok(voliro_runtime::text::fixed(text))
    }
    fn schema() -> Value {
        json!({"type": "string", "maxLength": 31})
    }
}

/// The schema of the field `pick` selects (its type, inferred).
pub fn field_schema<M, F: JsonField>(_pick: fn(&M) -> &F) -> Value {
    F::schema()
}

macro_rules! json_enum {
    ($ty:ty { $($variant:ident = $n:literal),* $(,)? }) => {
        impl JsonField for $ty {
            fn to_json(&self) -> Value {
                json!(*self as u32)
            }
            fn write_json(&self, out: &mut Vec<u8>) {
                write_scalar(&(*self as u32), out)
            }
            fn from_json(value: &Value) -> Result<Self, String> {
                match value.as_u64() {
                    $(Some($n) => Ok(<$ty>::$variant),)*
                    _ => Err(format!("{value} is no {}", stringify!($ty))),
                }
            }
            fn schema() -> Value {
                let names: Vec<String> = vec![$(format!("{} {}", $n, stringify!($variant))),*];
                json!({
                    "type": "integer",
                    "enum": [$($n),*],
                    "description": format!("{}: {}", stringify!($ty), names.join(", ")),
                })
            }
        }
    };
}

macro_rules! json_struct {
    ($ty:ty { $($field:ident),* $(,)? }) => {
        impl JsonField for $ty {
            fn to_json(&self) -> Value {
                let mut object = Map::new();
                $(object.insert(stringify!($field).into(), self.$field.to_json());)*
                Value::Object(object)
            }
            fn write_json(&self, out: &mut Vec<u8>) {
                // Each field as `,"name":value`; the first comma then becomes the brace.
                let start = out.len();
                $(
                    out.extend_from_slice(concat!(",\"", stringify!($field), "\":").as_bytes());
                    self.$field.write_json(out);
                )*
                out[start] = b'{';
                out.push(b'}');
            }
            // `reserved` fields are left out of the JSON and come back as their default.
            #[allow(clippy::needless_update)]
            fn from_json(value: &Value) -> Result<Self, String> {
                let object = value
                    .as_object()
                    .ok_or_else(|| format!("not an object: {value}"))?;
                Ok(Self {
                    $($field: JsonField::from_json(
                        object
                            .get(stringify!($field))
                            .ok_or_else(|| format!("`{}` is missing", stringify!($field)))?,
                    )
                    .map_err(|e| format!("`{}`: {e}", stringify!($field)))?,)*
                    ..Default::default()
                })
            }
            fn schema() -> Value {
                let mut properties = Map::new();
                $(properties.insert(
                    stringify!($field).into(),
                    field_schema(|m: &$ty| &m.$field),
                );)*
                json!({
                    "type": "object",
                    "properties": properties,
                    "required": [$(stringify!($field)),*],
                })
            }
        }
    };
}

json_enum!(ifc::EstimatorStatus {
    Initializing = 0,
    Tracking = 1,
    MocapTimeout = 2,
    Fault = 3,
    ImuDegraded = 4,
    ImuLost = 5,
});
json_enum!(ifc::FlightPhase {
    Disarmed = 0,
    Mission = 1,
    Hold = 2,
    Land = 3,
});
json_enum!(ifc::FailsafeCause {
    None = 0,
    MissionFinished = 1,
    MocapLost = 2,
    EstimateUnusable = 3,
    ActuatorFailed = 4,
    ProcessUnhealthy = 5,
    Commanded = 6,
});
json_enum!(ifc::HealthState {
    Starting = 0,
    Running = 1,
    DeadlineMissed = 2,
    Degraded = 3,
    Stopping = 4,
});
json_enum!(ifc::InstanceRole {
    Active = 0,
    Standby = 1,
    Released = 2,
});

json_struct!(ifc::Header {
    stamp_ns,
    cycle_stamp_ns,
    seq,
    instance_id,
    epoch
});
json_struct!(ifc::ImuSample {
    header,
    sample_stamp_ns,
    gyro_rad_s,
    accel_m_s2
});
json_struct!(ifc::MocapPose {
    header,
    capture_stamp_ns,
    position_m,
    attitude_q_wxyz
});
json_struct!(ifc::StateEstimate {
    header,
    status,
    position_m,
    velocity_m_s,
    attitude_q_wxyz,
    body_rate_rad_s,
    gyro_bias_rad_s,
    accel_bias_m_s2,
    covariance_diagonal,
    mocap_fused_count,
    mocap_rejected_count,
    imu_refused_count,
    mocap_position_std_m,
    mocap_attitude_std_rad,
    last_fused_capture_ns,
    propagated_stamp_ns,
});
json_struct!(ifc::PoseSetpoint {
    header,
    position_m,
    velocity_m_s,
    acceleration_m_s2,
    attitude_q_wxyz,
    body_rate_rad_s,
    scored,
    finished,
    phase,
    failsafe,
    armed,
    in_air,
    contact_normal_w,
    contact_force_n,
});
json_struct!(ifc::ForceSetpoint {
    header,
    force_body_n
});
json_struct!(ifc::WrenchSetpoint {
    header,
    force_body_n,
    moment_body_n_m
});
json_struct!(ifc::ActuatorCommand {
    header,
    rotor_speed_rad_s,
    tilt_rad,
    achieved_force_body_n,
    achieved_moment_body_n_m,
    saturated_rotor_mask,
    wrench_saturated,
    failed_rotor_mask,
    fixed_tilt_mask,
    measured_force_body_n,
    measured_moment_body_n_m,
    measured_wrench_stamp_ns,
});
json_struct!(ifc::ActuatorState {
    header,
    measured_stamp_ns,
    rotor_speed_rad_s,
    tilt_rad,
    tilt_rate_rad_s,
});
json_struct!(ifc::GroundTruth {
    header,
    position_m,
    velocity_m_s,
    attitude_q_wxyz,
    body_rate_rad_s,
    rotor_speed_rad_s,
    tilt_rad,
    on_ground,
    crashed,
    contact_force_w_n,
    in_contact,
});
json_struct!(ifc::Health {
    header,
    name,
    pid,
    state,
    cycles,
    deadline_misses,
    rejected_inputs,
    lost_messages,
    max_cycle_compute_us,
    role,
    skipped_triggers,
    duplicate_inputs,
    resumed_after_cycle_ns,
    detail,
});

/// A message's JSON Schema document, titled with its schema name.
pub fn schema_document<T: JsonField>(schema_name: &str, description: &str) -> Value {
    let mut schema = T::schema();
    let object = schema.as_object_mut().expect("structs have object schemas");
    object.insert(
        "$schema".into(),
        json!("https://json-schema.org/draft/2020-12/schema"),
    );
    object.insert("title".into(), json!(schema_name));
    object.insert("description".into(), json!(description));
    schema
}
