//! The recording's encoding against its own schemas, files written and read back (whole, cut,
//! and as a killed recorder leaves them), and the Foxglove frame.

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use voliro_interfaces as ifc;

use super::json::JsonField;
use super::{McapFile, Recordable, Recording};
use crate::flight_log::sample::temp_dir;

/// A random value of `schema`: arbitrary finite f64 bit patterns, integers over their range,
/// enum members, short strings.
fn random_of(schema: &Value, rng: &mut ChaCha8Rng) -> Value {
    if let Some(members) = schema["enum"].as_array() {
        return members[rng.random_range(0..members.len())].clone();
    }
    match schema["type"].as_str().expect("every schema has a type") {
        "integer" => {
            let max = schema["maximum"].as_u64().unwrap_or(u64::MAX);
            json!(rng.random_range(0..=max))
        }
        "number" => loop {
            let x = f64::from_bits(rng.random());
            if x.is_finite() {
                break json!(x);
            }
        },
        "string" => json!("estimator"),
        "array" => {
            let n = schema["minItems"].as_u64().expect("fixed-size arrays") as usize;
            Value::Array((0..n).map(|_| random_of(&schema["items"], rng)).collect())
        }
        "object" => Value::Object(
            schema["properties"]
                .as_object()
                .expect("properties")
                .iter()
                .map(|(k, s)| (k.clone(), random_of(s, rng)))
                .collect(),
        ),
        other => panic!("unexpected schema type {other}"),
    }
}

fn round_trips<T: Recordable + std::fmt::Debug + PartialEq>() {
    let schema = super::json::schema_document::<T>(T::SCHEMA_NAME, T::DESCRIPTION);
    assert_eq!(schema["title"], T::SCHEMA_NAME);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..200 {
        let value = random_of(&schema, &mut rng);
        let message = T::from_json(&value).unwrap_or_else(|e| panic!("{}: {e}", T::SCHEMA_NAME));
        // Every field the schema names comes back as it was: the schema describes the JSON.
        assert_eq!(message.to_json(), value, "{}", T::SCHEMA_NAME);
        // The recorder's direct writer says the same.
        let mut direct = Vec::new();
        message.write_json(&mut direct);
        let direct: Value = serde_json::from_slice(&direct).expect("direct JSON parses");
        assert_eq!(direct, value, "{}", T::SCHEMA_NAME);
        // And through the bytes of a file, bit for bit.
        let bytes = serde_json::to_vec(&message.to_json()).expect("encode");
        let parsed: Value = serde_json::from_slice(&bytes).expect("decode");
        assert_eq!(T::from_json(&parsed).expect("decode"), message);
    }
}

#[test]
fn every_recorded_type_round_trips_through_its_schema_bit_for_bit() {
    round_trips::<ifc::ImuSample>();
    round_trips::<ifc::MocapPose>();
    round_trips::<ifc::StateEstimate>();
    round_trips::<ifc::PoseSetpoint>();
    round_trips::<ifc::ForceSetpoint>();
    round_trips::<ifc::WrenchSetpoint>();
    round_trips::<ifc::ActuatorCommand>();
    round_trips::<ifc::ActuatorState>();
    round_trips::<ifc::GroundTruth>();
    round_trips::<ifc::Health>();
}

#[test]
fn bad_json_is_refused_naming_the_field() {
    let mut value = ifc::ImuSample::default().to_json();
    value["gyro_rad_s"] = json!([0.0, 1.0]);
    let e = ifc::ImuSample::from_json(&value).unwrap_err();
    assert!(e.contains("gyro_rad_s"), "{e}");
    value.as_object_mut().unwrap().remove("gyro_rad_s");
    assert!(ifc::ImuSample::from_json(&value)
        .unwrap_err()
        .contains("gyro_rad_s"));
    let mut estimate = ifc::StateEstimate::default().to_json();
    estimate["status"] = json!(9);
    assert!(ifc::StateEstimate::from_json(&estimate)
        .unwrap_err()
        .contains("status"));
}

fn imu(k: u64) -> ifc::ImuSample {
    ifc::ImuSample {
        header: ifc::Header {
            stamp_ns: k * 1_000_000,
            cycle_stamp_ns: k * 1_000_000,
            seq: k,
            ..Default::default()
        },
        sample_stamp_ns: k * 1_000_000,
        gyro_rad_s: [0.1 * k as f64, -1.0 / 3.0, 1e-300],
        accel_m_s2: [0.0, std::f64::consts::PI, -9.81],
    }
}

fn truth(k: u64) -> ifc::GroundTruth {
    ifc::GroundTruth {
        header: imu(k).header,
        position_m: [k as f64, 2.0, -1.5],
        attitude_q_wxyz: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn write_flight(path: &std::path::Path, cycles: u64) -> McapFile {
    let attachments = vec![("config/estimator.toml".to_string(), b"x = 1\n".to_vec())];
    let mut file = McapFile::create(path, &attachments, BTreeMap::new()).expect("create");
    for k in 0..cycles {
        file.write_bus(ifc::GROUND_TRUTH.name, &truth(k))
            .expect("write");
        file.write_bus(ifc::IMU.name, &imu(k)).expect("write");
    }
    file
}

#[test]
fn a_file_reads_back_with_its_messages_config_and_pose_channels() {
    let dir = temp_dir("mcap-roundtrip");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("f.mcap");
    write_flight(&path, 3000).finish().expect("finish");
    let recording = Recording::read(&path).expect("read");
    assert_eq!(recording.truncated, None);
    assert_eq!(
        recording.config_file("estimator.toml"),
        Some(&b"x = 1\n"[..])
    );
    let imus = recording.decode(ifc::IMU).expect("decode");
    assert_eq!(imus, (0..3000).map(imu).collect::<Vec<_>>());
    let counts = recording.counts();
    assert_eq!(counts["/sim/ground_truth"], 3000);
    assert_eq!(counts["/foxglove/pose/truth"], 3000);
    // One body transform per truth, and the static world → NED one once per second.
    assert_eq!(counts["/tf"], 3000 + 3);
    // The chain's order within a cycle: truth before the IMU sample.
    let ordered = recording.in_cycle_order().expect("order");
    assert_eq!(ordered[0].0.topic, "/sim/ground_truth");
    assert_eq!(ordered[1].0.topic, "/sensors/imu");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_recorder_leaves_every_flushed_message_readable() {
    let dir = temp_dir("mcap-killed");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("f.mcap");
    let mut file = write_flight(&path, 500);
    file.flush().expect("flush");
    // What is on disk now is what a SIGKILL leaves: no summary, no footer.
    let on_disk = std::fs::read(&path).unwrap();
    for k in 500..600 {
        file.write_bus(ifc::IMU.name, &imu(k)).expect("write");
    }
    let recording = Recording::parse(&on_disk).expect("still opens");
    assert!(recording.truncated.is_some());
    assert_eq!(
        recording.decode(ifc::IMU).unwrap(),
        (0..500).map(imu).collect::<Vec<_>>()
    );
    // Cut in the middle of a chunk: every message before it is there, in order.
    file.finish().expect("finish");
    let whole = std::fs::read(&path).unwrap();
    let cut = Recording::parse(&whole[..whole.len() / 2]).expect("still opens");
    assert!(cut.truncated.is_some());
    let got = cut.decode(ifc::IMU).unwrap();
    assert!(!got.is_empty() && got.len() < 600);
    assert_eq!(got, (0..got.len() as u64).map(imu).collect::<Vec<_>>());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_world_frame_shows_ned_upright() {
    use nalgebra::{Quaternion, UnitQuaternion, Vector3};
    let [x, y, z, w] = super::foxglove::Q_WORLD_NED_XYZW;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    // NED → ENU by hand: east is x, north is y, up is −down.
    let ned = Vector3::new(1.0, 2.0, 3.0);
    let expected = Vector3::new(ned.y, ned.x, -ned.z);
    assert!((q * ned - expected).norm() < 1e-15, "{}", q * ned);
}

/// A disk that is full (`/dev/full` refuses every write with ENOSPC) is an error that says
/// why, not a panic in the MCAP writer's cleanup. (Mid-flight, a full tmpfs gave the same
/// error, and `finish` then refused with "attempted another write after a write method
/// failed"; a test cannot mount one on CI.)
#[test]
fn a_full_disk_is_an_error_not_a_panic() {
    let full = std::path::Path::new("/dev/full");
    let attachments = vec![("config/estimator.toml".to_string(), vec![b'x'; 100_000])];
    let created = McapFile::create(full, &attachments, BTreeMap::new());
    let error = created.err().expect("a full disk refuses the file");
    assert!(error.to_string().contains("No space"), "{error}");
}
