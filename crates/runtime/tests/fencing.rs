//! The handover's fence over real iceoryx2 ports: a replacement that is late to take over
//! (its restore of the released state takes longer than the old instance's handover timeout)
//! finds that the old instance has taken control back, and gives up before its first output;
//! the old one answers on in a newer epoch, and a consumer never sees the replacement.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use voliro_runtime::prelude::*;

use interfaces::{ForceSetpoint, ImuSample, PositionControlState, Topic};

/// A swappable stage: one force a cycle, its state the number of cycles it answered.
struct Stage {
    out: Publisher<ForceSetpoint>,
    answered: u64,
    /// Replacement only: the restore that takes over (after the shadow's) takes this long.
    slow_takeover: Option<Duration>,
    restores: Arc<AtomicU32>,
    shadow_cycles: u32,
}

impl Task for Stage {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        self.answered += 1;
        let cycle = imu.header.cycle_stamp_ns;
        self.out.publish(
            ForceSetpoint {
                force_body_n: [0.0, 0.0, -(self.answered as f64)],
                ..Default::default()
            },
            cycle,
            cycle,
        )?;
        Ok(if imu.sample_stamp_ns == u64::MAX {
            Flow::Finish
        } else {
            Flow::Continue
        })
    }
}

impl Swappable for Stage {
    type State = PositionControlState;

    fn state_topic() -> Topic<PositionControlState> {
        interfaces::POSITION_CONTROL_STATE
    }

    fn snapshot(&self) -> PositionControlState {
        PositionControlState {
            last_stamp_ns: self.answered,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &PositionControlState) -> Result<(), String> {
        let n = self.restores.fetch_add(1, Ordering::SeqCst) + 1;
        // The shadow restores once a validated cycle; the takeover's restore comes after them.
        if let Some(delay) = self.slow_takeover.filter(|_| n > self.shadow_cycles) {
            std::thread::sleep(delay);
        }
        self.answered = state.last_stamp_ns;
        Ok(())
    }
}

fn args(namespace: &str, instance_id: u32, standby: bool) -> ServiceArgs {
    let mut args = ServiceArgs::new(
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../config"),
        namespace,
    );
    args.instance_id = Some(instance_id);
    args.handover.standby = standby;
    args.handover.shadow_cycles = 5;
    args.handover.handover_timeout_s = 0.3;
    args
}

fn run_stage(
    namespace: String,
    instance_id: u32,
    standby: bool,
    slow_takeover: Option<Duration>,
) -> std::thread::JoinHandle<Result<u64, String>> {
    std::thread::spawn(move || {
        let args = args(&namespace, instance_id, standby);
        let bus = Bus::open("stage", &args).map_err(|e| e.to_string())?;
        let mut trigger = bus.waking_subscriber(interfaces::IMU, 4).unwrap();
        let mut stage = Stage {
            out: bus.publisher(interfaces::FORCE_SETPOINT).unwrap(),
            answered: 0,
            slow_takeover,
            restores: Arc::new(AtomicU32::new(0)),
            shadow_cycles: 5,
        };
        let options = RunOptions {
            deadline: Duration::from_secs(5),
            health_period: Duration::from_millis(50),
            deadline_from_start: false,
            trigger_policy: TriggerPolicy::Newest,
        };
        run_swappable(&bus, &mut trigger, &mut stage, options, &args)
            .map(|summary| summary.cycles)
            .map_err(|e| e.to_string())
    })
}

#[test]
fn a_late_takeover_loses_to_the_reclaim_and_the_consumer_never_sees_it() {
    voliro_runtime::logging::init_tracing("fence-test");
    let namespace = format!("runtime-fence-{}", std::process::id());
    let old = run_stage(namespace.clone(), 1, false, None);
    let tester = Bus::open("fence-tester", &args(&namespace, 99, false)).unwrap();
    let mut imu = tester.publisher(interfaces::IMU).unwrap();
    let mut forces = tester.subscriber(interfaces::FORCE_SETPOINT, 256).unwrap();
    let mut seen: Vec<(u32, u32, u64)> = Vec::new();
    let mut cycle_ns = 0u64;
    let mut step = |imu: &mut Publisher<ImuSample>, stamp: u64| {
        cycle_ns += 1_000_000;
        let sample = ImuSample {
            sample_stamp_ns: stamp,
            ..Default::default()
        };
        imu.publish(sample, cycle_ns, cycle_ns).unwrap();
        std::thread::sleep(Duration::from_millis(2));
    };
    let drain = |forces: &mut Subscriber<ForceSetpoint>, seen: &mut Vec<(u32, u32, u64)>| {
        forces
            .receive_each(|f| {
                seen.push((
                    f.header.instance_id,
                    f.header.epoch,
                    f.header.cycle_stamp_ns,
                ))
            })
            .unwrap();
    };
    // The old instance answers alone for a while.
    for _ in 0..200 {
        step(&mut imu, 1);
        drain(&mut forces, &mut seen);
    }
    // The replacement stands by, shadows, asks; the old one releases; the replacement's
    // restore of the released state takes 3 s, the old one's patience 0.3 s: ten times the
    // margin, so that a loaded machine delaying the old thread does not change who wins.
    let new = run_stage(namespace.clone(), 2, true, Some(Duration::from_secs(3)));
    let start = Instant::now();
    while !new.is_finished() {
        // Bounded: a replacement that won runs on, and the test says so instead of hanging.
        if start.elapsed() > Duration::from_secs(15) {
            step(&mut imu, u64::MAX);
            panic!("the late replacement never gave up: it took over");
        }
        step(&mut imu, 1);
        drain(&mut forces, &mut seen);
    }
    let refused = new.join().unwrap();
    let reason = refused.expect_err("the late replacement took over");
    assert!(
        reason.contains("took control back"),
        "the replacement gave up for another reason: {reason}"
    );
    for _ in 0..100 {
        step(&mut imu, 1);
        drain(&mut forces, &mut seen);
    }
    step(&mut imu, u64::MAX);
    let old_cycles = old.join().unwrap().expect("the old instance failed");
    drain(&mut forces, &mut seen);

    assert!(
        old_cycles > 300,
        "the old instance answered {old_cycles} cycles"
    );
    assert!(
        seen.iter().all(|(instance, _, _)| *instance == 1),
        "the consumer saw an output of the replacement"
    );
    let first_epoch = seen.first().unwrap().1;
    let last_epoch = seen.last().unwrap().1;
    assert!(
        last_epoch > first_epoch,
        "the reclaim raised no epoch: {first_epoch} then {last_epoch}"
    );
    // Epochs never go back, and answers kept coming after the reclaim.
    assert!(seen.windows(2).all(|w| w[1].1 >= w[0].1));
    let after_reclaim = seen.iter().filter(|s| s.1 == last_epoch).count();
    assert!(
        after_reclaim > 100,
        "{after_reclaim} answers after the reclaim"
    );
    let _ = voliro_runtime::doorbell::remove_namespace_bells(&namespace);
}
