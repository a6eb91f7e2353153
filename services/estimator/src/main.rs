//! The estimator process: on each IMU sample, fuse the mocap poses that have arrived and
//! publish the state.

use anyhow::Context;
use voliro_estimator::{bus, Estimator, EstimatorConfig, ImuError, MocapOutcome};
use voliro_runtime::logging::Throttle;
use voliro_runtime::prelude::*;

use interfaces::{EstimatorState, ImuSample, MocapPose, StateEstimate, Topic};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

struct EstimatorTask {
    estimator: Estimator,
    mocap: Subscriber<MocapPose>,
    state: Publisher<StateEstimate>,
    refused_imu: u64,
    /// A stream of refusals (a sensor fault, garbage) is logged once a second, with the count.
    imu_refusal_log: Throttle,
    refused_mocap: u64,
    /// Lockstep: the stack clock is simulated time, and a message's publication stamp is its
    /// cycle's. In real time it is `CLOCK_MONOTONIC` at publication.
    lockstep: bool,
}

impl Task for EstimatorTask {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        match self.estimator.on_imu(bus::imu_input(imu)) {
            Ok(()) => {}
            // Bridged (the sample was used): a report, not a refusal.
            Err(e @ ImuError::Gap { .. }) => {
                tracing::warn!(stamp_ns = imu.sample_stamp_ns, error = %e, "IMU gap bridged")
            }
            Err(e) => {
                self.refused_imu += 1;
                if let Some(held_back) = self.imu_refusal_log.allow(imu.header.cycle_stamp_ns) {
                    tracing::warn!(
                        stamp_ns = imu.sample_stamp_ns,
                        status = ?self.estimator.status(),
                        error = %e,
                        held_back,
                        refused_in_all = self.refused_imu,
                        "IMU sample refused"
                    );
                }
            }
        }
        // Poses are fused after the IMU sample of the same cycle, so the state buffer already
        // reaches their capture time's neighbours on both sides.
        let estimator = &mut self.estimator;
        let refused = &mut self.refused_mocap;
        self.mocap.receive_each(|pose| {
            match estimator.on_mocap(bus::mocap_input(pose)) {
                Ok(MocapOutcome::Rejected(reason)) => {
                    tracing::warn!(capture_ns = pose.capture_stamp_ns, ?reason, "mocap pose rejected")
                }
                Ok(_) => {}
                Err(e) => {
                    *refused += 1;
                    tracing::warn!(capture_ns = pose.capture_stamp_ns, error = %e, "mocap pose refused");
                }
            }
        })?;
        // Stamped when it is published, on the stack clock, never with the sample's own
        // stamps: a skewed sensor clock, which the estimator refuses, must not reach the
        // consumers' time (attitude-control's observer once waited 5 s for an actuator command
        // of a cycle 1 s in the future, and stalled the lockstep). Nor with the cycle's
        // instant in real time: on hardware that is the FC's sampling instant, tens of ms
        // before the stack publishes, and the ESC bridge, which judges a command's age by the
        // stamp the chain forwards, then refused every command as stale and the rotors never
        // spun (every emulated-hardware flight of `tests/tests/hardware.rs`).
        let stamp_ns = if self.lockstep {
            imu.header.cycle_stamp_ns
        } else {
            voliro_runtime::clock::monotonic_ns()
        };
        self.state.publish(
            bus::state_estimate(&self.estimator.estimate()),
            stamp_ns,
            imu.header.cycle_stamp_ns,
        )?;
        Ok(Flow::Continue)
    }

    fn rejected_inputs(&self) -> u64 {
        self.refused_imu + self.refused_mocap + self.mocap.rejected()
    }

    fn lost_messages(&self) -> u64 {
        self.mocap.lost()
    }

    fn degraded(&self) -> Option<String> {
        self.estimator.degraded_reason()
    }
}

impl Swappable for EstimatorTask {
    type State = EstimatorState;

    fn state_topic() -> Topic<EstimatorState> {
        interfaces::ESTIMATOR_STATE
    }

    fn snapshot(&self) -> EstimatorState {
        self.estimator.snapshot()
    }

    fn restore(&mut self, state: &EstimatorState) -> Result<(), String> {
        self.estimator.restore(state)
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let config: EstimatorConfig = load_config(
        &args.service.config_dir,
        "estimator.toml",
        EstimatorConfig::validate,
    )?;
    let estimator = Estimator::new(&config)?;
    let bus = Bus::open("estimator", &args.service)?;
    // Deep enough that a late wake-up on a loaded machine loses no sample.
    let mut imu = bus.waking_subscriber(interfaces::IMU, 64)?;
    let mut task = EstimatorTask {
        estimator,
        mocap: bus.subscriber(interfaces::MOCAP, 16)?,
        state: bus.publisher(interfaces::STATE_ESTIMATE)?,
        refused_imu: 0,
        imu_refusal_log: Throttle::default(),
        refused_mocap: 0,
        lockstep: args.service.lockstep_wait().is_some(),
    };
    // Every IMU sample is integrated: a skipped one would be a gap in the state.
    let options = RunOptions {
        trigger_policy: TriggerPolicy::EverySample,
        ..Default::default()
    };
    run_swappable(&bus, &mut imu, &mut task, options, &args.service).context("estimator loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("estimator", run_service)
}
