//! `voliro replay`: a recording played back onto the bus, and a process re-run on its
//! recorded inputs.
//!
//! Onto the bus: every recorded message of the chosen topics is published again on a
//! namespace, with its recorded stamps, in the order the flight published them (by cycle, and
//! within a cycle the chain's order), paced by the recorded stamps: real time, N times faster,
//! or as fast as the bus takes them.
//!
//! Through the estimator (`--through estimator`): the recorded IMU samples and mocap poses go
//! into an estimator and its estimates are compared with the recorded ones, field by field.
//! Two ways, both in lockstep (each cycle's estimate before the next cycle's inputs):
//! - `bus` (the default): the real `estimator` binary is started on a namespace of its own,
//!   with the config the flight ran with (attached to the recording), and the replay publishes
//!   each cycle's mocap poses and IMU sample and waits for its estimate. The same binary, the
//!   same middleware, the same order of arrival as in the flight.
//! - `in-process`: the estimator library (`voliro_estimator::Estimator`, what the binary runs)
//!   fed in the service's order: the IMU sample of a cycle, then the poses published by then.
//!   No processes: an offline tool, like `voliro estimate`.
//!
//! A lockstep flight is deterministic, so in lockstep both must reproduce the recorded
//! estimates exactly: the largest difference is 0. A real-time flight's estimator saw its
//! poses at instants no recording keeps exactly, so there the difference measures that.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde::Serialize;
use serde_json::Value;
use voliro_estimator::{bus, Estimator, EstimatorConfig, ImuError};
use voliro_interfaces as ifc;
use voliro_runtime::prelude::*;

use crate::mcap_log::json::JsonField;
use crate::mcap_log::{Recordable, Recording};

/// How the replay is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// The recorded stamps, `speed` times faster (1: real time; infinite: no waiting).
    Stamps { speed: f64 },
    /// Each cycle's outputs awaited before the next cycle's inputs (with `--through`).
    Lockstep,
}

/// Where `--through estimator` runs the estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EstimatorRun {
    /// The real `estimator` binary, on the bus, in lockstep with the replay.
    Bus,
    /// The estimator library in this process.
    InProcess,
}

/// Recorded against re-run estimates, over the cycles both have.
#[derive(Debug, Clone, Serialize, Default)]
pub struct EstimateComparison {
    pub run: String,
    pub recorded_estimates: usize,
    pub replayed_estimates: usize,
    pub compared: usize,
    /// Compared estimates equal in every field, bit for bit.
    pub identical: usize,
    /// The largest absolute difference of any field (positions m, angles as quaternion
    /// components, counts, stamps ns, status).
    pub max_abs_difference: f64,
    pub max_difference_field: Option<String>,
    pub max_difference_cycle_stamp_ns: Option<u64>,
    pub max_position_difference_m: f64,
    /// Angle of q_recorded⁻¹ ⊗ q_replayed, rad.
    pub max_attitude_difference_rad: f64,
}

/// The fields of a message's JSON (its header left out), flattened to (path, number).
fn numbers(value: &Value, path: &str, out: &mut Vec<(String, f64)>) {
    match value {
        Value::Number(n) => out.push((path.to_string(), n.as_f64().unwrap_or(f64::NAN))),
        Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                numbers(item, &format!("{path}[{i}]"), out);
            }
        }
        Value::Object(fields) => {
            for (key, item) in fields {
                if path.is_empty() && key == "header" {
                    continue;
                }
                let sub = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
                numbers(item, &sub, out);
            }
        }
        _ => {}
    }
}

/// The angle of a⁻¹ ⊗ b, from its vector part (exactly 0 for equal quaternions, where acos
/// of their dot product would give ~1e-7 from the norm's rounding).
fn attitude_difference_rad(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let [aw, ax, ay, az] = *a;
    let [bw, bx, by, bz] = *b;
    // conj(a) ⊗ b
    let w = aw * bw + ax * bx + ay * by + az * bz;
    let x = aw * bx - ax * bw - (ay * bz - az * by);
    let y = aw * by - ay * bw - (az * bx - ax * bz);
    let z = aw * bz - az * bw - (ax * by - ay * bx);
    2.0 * (x * x + y * y + z * z).sqrt().atan2(w.abs())
}

/// Compares the estimates of the cycles both lists have.
pub fn compare_estimates(
    run: &str,
    recorded: &[ifc::StateEstimate],
    replayed: &[ifc::StateEstimate],
) -> EstimateComparison {
    let by_cycle: HashMap<u64, &ifc::StateEstimate> = replayed
        .iter()
        .map(|e| (e.header.cycle_stamp_ns, e))
        .collect();
    let mut c = EstimateComparison {
        run: run.to_string(),
        recorded_estimates: recorded.len(),
        replayed_estimates: replayed.len(),
        ..Default::default()
    };
    for old in recorded {
        let Some(new) = by_cycle.get(&old.header.cycle_stamp_ns) else {
            continue;
        };
        c.compared += 1;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        numbers(&old.to_json(), "", &mut a);
        numbers(&new.to_json(), "", &mut b);
        let mut same = a.len() == b.len();
        for ((field, x), (_, y)) in a.iter().zip(&b) {
            same &= x.to_bits() == y.to_bits();
            let d = (x - y).abs();
            if d > c.max_abs_difference || d.is_nan() {
                c.max_abs_difference = d;
                c.max_difference_field = Some(field.clone());
                c.max_difference_cycle_stamp_ns = Some(old.header.cycle_stamp_ns);
            }
        }
        c.identical += same as usize;
        let dp = (0..3)
            .map(|i| (old.position_m[i] - new.position_m[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        c.max_position_difference_m = c.max_position_difference_m.max(dp);
        c.max_attitude_difference_rad = c.max_attitude_difference_rad.max(attitude_difference_rad(
            &old.attitude_q_wxyz,
            &new.attitude_q_wxyz,
        ));
    }
    c
}

/// The estimator library on the recorded IMU and mocap, in the service's order: each IMU
/// sample, then the poses published up to its cycle (the simulator publishes a cycle's poses
/// before its IMU sample, and in lockstep the next cycle only after this one's answer).
pub fn estimator_in_process(
    recording: &Recording,
    config: &EstimatorConfig,
) -> anyhow::Result<Vec<ifc::StateEstimate>> {
    let imu = recording.decode(ifc::IMU)?;
    let mocap = recording.decode(ifc::MOCAP)?;
    let mut estimator = Estimator::new(config)?;
    let mut next_pose = 0;
    let mut out = Vec::with_capacity(imu.len());
    for sample in &imu {
        match estimator.on_imu(bus::imu_input(sample)) {
            Ok(()) | Err(ImuError::Gap { .. }) => {}
            Err(e) => {
                tracing::warn!(stamp_ns = sample.sample_stamp_ns, error = %e, "IMU sample refused")
            }
        }
        while let Some(pose) = mocap
            .get(next_pose)
            .filter(|p| p.header.cycle_stamp_ns <= sample.header.cycle_stamp_ns)
        {
            next_pose += 1;
            if let Err(e) = estimator.on_mocap(bus::mocap_input(pose)) {
                tracing::warn!(capture_ns = pose.capture_stamp_ns, error = %e, "mocap pose refused");
            }
        }
        out.push(ifc::StateEstimate {
            header: ifc::Header {
                stamp_ns: sample.header.stamp_ns,
                cycle_stamp_ns: sample.header.cycle_stamp_ns,
                ..Default::default()
            },
            ..bus::state_estimate(&estimator.estimate())
        });
    }
    Ok(out)
}

/// Writes the recording's attached config into `dir` (a config directory a process can be
/// started with); returns false if the recording has none.
pub fn write_attached_config(recording: &Recording, dir: &Path) -> anyhow::Result<bool> {
    let mut any = false;
    for (name, data) in &recording.attachments {
        let Some(relative) = name.strip_prefix("config/") else {
            continue;
        };
        if relative
            .split('/')
            .any(|part| part == ".." || part.is_empty())
        {
            bail!("the recording's attachment `{name}` is no config file name");
        }
        let path = dir.join(relative);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::write(&path, data).with_context(|| format!("cannot write {}", path.display()))?;
        any = true;
    }
    Ok(any)
}

/// The config directory a re-run uses: the recording's own, written to `scratch`, else
/// `fallback`.
pub fn replay_config_dir(
    recording: &Recording,
    scratch: &Path,
    fallback: &Path,
) -> anyhow::Result<PathBuf> {
    let _ = std::fs::remove_dir_all(scratch);
    std::fs::create_dir_all(scratch)
        .with_context(|| format!("cannot create {}", scratch.display()))?;
    if write_attached_config(recording, scratch)? && scratch.join("estimator.toml").is_file() {
        Ok(scratch.to_path_buf())
    } else {
        tracing::warn!(
            config = %fallback.display(),
            "the recording has no config attached: using this one"
        );
        Ok(fallback.to_path_buf())
    }
}

/// Publishers of the replayed topics, by channel name.
struct Outputs {
    publishers: HashMap<String, Box<dyn Replayer>>,
}

trait Replayer {
    fn publish(&mut self, data: &[u8]) -> anyhow::Result<()>;
}

struct TypedReplayer<T: Recordable> {
    publisher: Publisher<T>,
}

impl<T: Recordable> Replayer for TypedReplayer<T> {
    fn publish(&mut self, data: &[u8]) -> anyhow::Result<()> {
        let value: Value = serde_json::from_slice(data)?;
        let message =
            T::from_json(&value).map_err(|e| anyhow::anyhow!("{}: {e}", T::SCHEMA_NAME))?;
        let header = *message.header();
        // The recorded stamps go out again; the sequence is the replay's own.
        self.publisher
            .publish(message, header.stamp_ns, header.cycle_stamp_ns)?;
        Ok(())
    }
}

fn replayer<T: Recordable + 'static>(
    topic: ifc::Topic<T>,
    bus: &Bus,
) -> Result<Box<dyn Replayer>, BusError> {
    Ok(Box::new(TypedReplayer {
        publisher: bus.status_publisher(topic)?,
    }))
}

impl Outputs {
    fn new(bus: &Bus, topics: &[&str]) -> anyhow::Result<Self> {
        let mut publishers = HashMap::new();
        for name in topics {
            let made = crate::with_recordable_type!(*name, replayer(bus))
                .ok_or_else(|| anyhow::anyhow!("`{name}` is not a recordable topic"))?;
            publishers.insert(crate::mcap_log::channel_topic(name), made?);
        }
        Ok(Self { publishers })
    }
}

/// What a replay onto the bus did.
#[derive(Debug, Clone, Serialize)]
pub struct BusReplaySummary {
    pub published: usize,
    pub topics: Vec<String>,
    /// Recorded time span played, s.
    pub recorded_s: f64,
    pub wall_s: f64,
}

/// Plays `topics` of the recording onto `bus`, paced by the recorded publication stamps
/// (`speed` times faster; infinite: no waiting).
pub fn play(
    recording: &Recording,
    bus: &Bus,
    topics: &[&str],
    speed: f64,
) -> anyhow::Result<BusReplaySummary> {
    if speed.is_nan() || speed <= 0.0 {
        bail!("--speed must be positive (infinity: as fast as possible), not {speed}");
    }
    let mut outputs = Outputs::new(bus, topics)?;
    let ordered = recording.in_cycle_order()?;
    let started = Instant::now();
    let first_ns = ordered.first().map_or(0, |(m, _)| m.log_time_ns);
    let mut last_ns = first_ns;
    let mut published = 0;
    for (message, _cycle) in &ordered {
        if shutdown_requested() {
            break;
        }
        let Some(publisher) = outputs.publishers.get_mut(&message.topic) else {
            continue;
        };
        if speed.is_finite() {
            let due = Duration::from_secs_f64(
                message.log_time_ns.saturating_sub(first_ns) as f64 * 1e-9 / speed,
            );
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        publisher
            .publish(&message.data)
            .with_context(|| format!("replaying {}", message.topic))?;
        last_ns = last_ns.max(message.log_time_ns);
        published += 1;
    }
    Ok(BusReplaySummary {
        published,
        topics: topics.iter().map(|t| t.to_string()).collect(),
        recorded_s: last_ns.saturating_sub(first_ns) as f64 * 1e-9,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The real `estimator` binary on its own namespace, fed the recording in lockstep: each
/// cycle's poses and IMU sample, then its estimate awaited (up to `timeout`).
pub fn estimator_on_bus(
    recording: &Recording,
    estimator_binary: &Path,
    config_dir: &Path,
    namespace: &str,
    log_path: &Path,
    timeout: Duration,
) -> anyhow::Result<Vec<ifc::StateEstimate>> {
    let args = ServiceArgs::new(config_dir.to_path_buf(), namespace);
    let bus = Bus::open("voliro-replay", &args)?;
    let mut imu_out = bus.publisher(ifc::IMU)?;
    let mut mocap_out = bus.publisher(ifc::MOCAP)?;
    let mut estimates =
        bus.waking_subscriber(ifc::STATE_ESTIMATE, crate::mcap_log::live::QUEUE_DEPTH)?;
    let mut health = bus.subscriber(ifc::HEALTH, 64)?;
    let log = std::fs::File::create(log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut child = std::process::Command::new(estimator_binary)
        .arg("--config-dir")
        .arg(config_dir)
        .arg("--namespace")
        .arg(namespace)
        .arg("--lockstep")
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start {}", estimator_binary.display()))?;
    let result = (|| -> anyhow::Result<Vec<ifc::StateEstimate>> {
        // Its subscribers exist once it reports Running: nothing published before is lost.
        let started = Instant::now();
        let mut running = false;
        while !running {
            health.receive_each(|h| {
                running |= voliro_runtime::text::text(&h.name) == "estimator"
                    && h.state == ifc::HealthState::Running
            })?;
            if let Some(status) = child.try_wait()? {
                bail!(
                    "the estimator exited at start ({status}); see {}",
                    log_path.display()
                );
            }
            if started.elapsed() > timeout {
                bail!(
                    "the estimator did not start within {timeout:?}; see {}",
                    log_path.display()
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let imu = recording.decode(ifc::IMU)?;
        let mocap = recording.decode(ifc::MOCAP)?;
        let mut next_pose = 0;
        let mut out = Vec::with_capacity(imu.len());
        for sample in &imu {
            if shutdown_requested() {
                bail!("interrupted");
            }
            let cycle = sample.header.cycle_stamp_ns;
            while let Some(pose) = mocap
                .get(next_pose)
                .filter(|p| p.header.cycle_stamp_ns <= cycle)
            {
                next_pose += 1;
                mocap_out.publish(*pose, pose.header.stamp_ns, pose.header.cycle_stamp_ns)?;
            }
            imu_out.publish(*sample, sample.header.stamp_ns, cycle)?;
            let waited = Instant::now();
            loop {
                let mut answered = false;
                estimates.receive_each(|e| {
                    answered |= e.header.cycle_stamp_ns == cycle;
                    out.push(*e);
                })?;
                if answered {
                    break;
                }
                if let Some(status) = child.try_wait()? {
                    bail!(
                        "the estimator exited ({status}); see {}",
                        log_path.display()
                    );
                }
                if waited.elapsed() > timeout {
                    bail!(
                        "the estimator did not answer cycle {cycle} ns within {timeout:?}; see {}",
                        log_path.display()
                    );
                }
                estimates.wait(Duration::from_millis(10))?;
            }
        }
        Ok(out)
    })();
    // SIGTERM: the estimator stops cleanly.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let stopped = Instant::now();
    while child.try_wait()?.is_none() {
        if stopped.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            let _ = child.wait();
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(k: u64) -> ifc::StateEstimate {
        ifc::StateEstimate {
            header: ifc::Header {
                cycle_stamp_ns: k,
                ..Default::default()
            },
            position_m: [k as f64, 0.5, -1.0],
            attitude_q_wxyz: [1.0, 0.0, 0.0, 0.0],
            covariance_diagonal: [1e-6; 15],
            ..Default::default()
        }
    }

    #[test]
    fn equal_estimates_compare_as_zero_and_a_change_is_named() {
        let recorded: Vec<_> = (0..10).map(estimate).collect();
        let same = compare_estimates("t", &recorded, &recorded);
        assert_eq!((same.compared, same.identical), (10, 10));
        assert_eq!(same.max_abs_difference, 0.0);
        assert_eq!(same.max_attitude_difference_rad, 0.0);
        let mut replayed = recorded.clone();
        replayed[4].covariance_diagonal[7] += 0.25;
        let angle = 0.3f64;
        replayed[6].attitude_q_wxyz = [(angle / 2.0).cos(), 0.0, (angle / 2.0).sin(), 0.0];
        replayed.pop();
        let c = compare_estimates("t", &recorded, &replayed);
        assert_eq!((c.compared, c.identical), (9, 7));
        assert_eq!(
            c.max_difference_field.as_deref(),
            Some("covariance_diagonal[7]")
        );
        assert_eq!(c.max_difference_cycle_stamp_ns, Some(4));
        assert!((c.max_abs_difference - 0.25).abs() < 1e-15);
        // The angle from the vector part against the rotation it was made of.
        assert!((c.max_attitude_difference_rad - angle).abs() < 1e-12);
    }
}
