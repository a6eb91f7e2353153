//! The runtime loop over real iceoryx2 ports: it runs a cycle per trigger sample, refuses a
//! non-finite sample, flags a missed deadline in health and clears the flag when the input
//! returns.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use voliro_runtime::prelude::*;

use interfaces::{Health, HealthState, ImuSample};

struct Counter {
    cycles: Arc<AtomicU64>,
}

impl Task for Counter {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        self.cycles.fetch_add(1, Ordering::SeqCst);
        // A sample stamped u64::MAX is the test's request to stop.
        Ok(if imu.sample_stamp_ns == u64::MAX {
            Flow::Finish
        } else {
            Flow::Continue
        })
    }
}

fn args(namespace: &str) -> ServiceArgs {
    ServiceArgs::new(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"),
        namespace,
    )
}

/// Waits (bounded, so the test never hangs) until `done` holds.
fn eventually(what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "never happened: {what}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn cycles_deadline_health_and_refusal() {
    let namespace = format!("runtime-loop-{}", std::process::id());
    let cycles = Arc::new(AtomicU64::new(0));
    let task_cycles = cycles.clone();
    let task_ns = namespace.clone();
    let task = std::thread::spawn(move || {
        let bus = Bus::open("counter", &args(&task_ns)).unwrap();
        let mut trigger = bus.waking_subscriber(interfaces::IMU, 4).unwrap();
        let options = RunOptions {
            deadline: Duration::from_millis(50),
            health_period: Duration::from_millis(20),
            deadline_from_start: false,
            trigger_policy: TriggerPolicy::Newest,
        };
        let mut counter = Counter {
            cycles: task_cycles,
        };
        run(&bus, &mut trigger, &mut counter, options).unwrap()
    });

    let bus = Bus::open("tester", &args(&namespace)).unwrap();
    let mut imu = bus.publisher(interfaces::IMU).unwrap();
    let mut health: Subscriber<Health> = bus.subscriber(interfaces::HEALTH, 64).unwrap();
    let mut last_state = HealthState::Starting;
    let mut rejected = 0;
    let mut poll_health = |health: &mut Subscriber<Health>| {
        health
            .receive_each(|h| {
                if h.name.starts_with(b"counter\0") {
                    last_state = h.state;
                    rejected = h.rejected_inputs;
                }
            })
            .unwrap();
        (last_state, rejected)
    };
    eventually("the task reports Running", || {
        poll_health(&mut health).0 == HealthState::Running
    });

    let sample = |stamp| ImuSample {
        sample_stamp_ns: stamp,
        ..Default::default()
    };
    for k in 1..=3 {
        imu.publish(sample(k), k, k).unwrap();
        eventually("a cycle per sample", || cycles.load(Ordering::SeqCst) == k);
    }
    // Silence: the deadline is missed and health says so.
    eventually("the deadline miss is reported", || {
        poll_health(&mut health).0 == HealthState::DeadlineMissed
    });
    // The input returns: back to Running.
    imu.publish(sample(4), 4, 4).unwrap();
    eventually("Running again", || {
        poll_health(&mut health).0 == HealthState::Running
    });

    // The publisher refuses a NaN before it reaches the bus.
    let mut bad = sample(5);
    bad.gyro_rad_s[1] = f64::NAN;
    assert!(imu.publish(bad, 5, 5).is_err());

    imu.publish(sample(u64::MAX), 6, 6).unwrap();
    let summary = task.join().unwrap();
    assert_eq!(summary.cycles, 5);
    assert!(summary.deadline_misses >= 1);
    assert_eq!(cycles.load(Ordering::SeqCst), 5);
}

/// The `duplicate` fault delivers every sample twice, as a second copy would arrive: on a
/// chain topic (one sample per cycle) the copy is refused as an answered cycle and counted, on
/// a stream it is delivered.
#[test]
fn a_duplicated_sample_arrives_twice_and_a_chain_topic_refuses_and_counts_the_copy() {
    let namespace = format!("runtime-duplicate-{}", std::process::id());
    let sender = Bus::open("duplicate-sender", &args(&namespace)).unwrap();
    let mut receiving = args(&namespace);
    receiving.faults = vec![
        "duplicate:sensors/imu".parse().unwrap(),
        "duplicate:sensors/mocap".parse().unwrap(),
    ];
    let receiver = Bus::open("duplicate-receiver", &receiving).unwrap();
    let mut imu_in = receiver.subscriber(interfaces::IMU, 64).unwrap();
    let mut mocap_in = receiver.subscriber(interfaces::MOCAP, 64).unwrap();
    let mut imu_out = sender.publisher(interfaces::IMU).unwrap();
    let mut mocap_out = sender.publisher(interfaces::MOCAP).unwrap();
    for k in 1..=5u64 {
        let stamp_ns = k * 1_000_000;
        imu_out
            .publish(ImuSample::default(), stamp_ns, stamp_ns)
            .unwrap();
        let pose = interfaces::MocapPose {
            attitude_q_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        mocap_out.publish(pose, stamp_ns, stamp_ns).unwrap();
    }
    let (mut imu_seen, mut mocap_seen) = (0, 0);
    eventually("every sample and its copy", || {
        imu_in.receive_each(|_| imu_seen += 1).unwrap();
        mocap_in.receive_each(|_| mocap_seen += 1).unwrap();
        imu_seen + imu_in.duplicates() as usize >= 10 && mocap_seen >= 10
    });
    assert_eq!((imu_seen, imu_in.duplicates()), (5, 5));
    assert_eq!(mocap_seen, 10);
}
