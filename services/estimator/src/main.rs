//! The estimator process: on each IMU sample, fuse the mocap poses that have arrived and
//! publish the state.

use anyhow::Context;
use voliro_estimator::{
    Estimator, EstimatorConfig, EstimatorStatus, ImuError, ImuInput, MocapInput, MocapOutcome,
};
use voliro_runtime::convert::{array, quaternion, vector, wxyz};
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
    refused_mocap: u64,
}

fn status(status: EstimatorStatus) -> interfaces::EstimatorStatus {
    match status {
        EstimatorStatus::Initializing => interfaces::EstimatorStatus::Initializing,
        EstimatorStatus::Tracking => interfaces::EstimatorStatus::Tracking,
        EstimatorStatus::MocapTimeout => interfaces::EstimatorStatus::MocapTimeout,
        EstimatorStatus::Fault => interfaces::EstimatorStatus::Fault,
        EstimatorStatus::ImuDegraded => interfaces::EstimatorStatus::ImuDegraded,
        EstimatorStatus::ImuLost => interfaces::EstimatorStatus::ImuLost,
    }
}

impl Task for EstimatorTask {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        let input = ImuInput {
            stamp_ns: imu.sample_stamp_ns,
            gyro_rad_s: vector(&imu.gyro_rad_s),
            accel_m_s2: vector(&imu.accel_m_s2),
        };
        match self.estimator.on_imu(input) {
            Ok(()) => {}
            // Bridged (the sample was used): a report, not a refusal.
            Err(e @ ImuError::Gap { .. }) => {
                tracing::warn!(stamp_ns = imu.sample_stamp_ns, error = %e, "IMU gap bridged")
            }
            Err(e) => {
                self.refused_imu += 1;
                tracing::warn!(
                    stamp_ns = imu.sample_stamp_ns,
                    status = ?self.estimator.status(),
                    error = %e,
                    "IMU sample refused"
                );
            }
        }
        // Poses are fused after the IMU sample of the same cycle, so the state buffer already
        // reaches their capture time's neighbours on both sides.
        let estimator = &mut self.estimator;
        let refused = &mut self.refused_mocap;
        self.mocap.receive_each(|pose| {
            let input = MocapInput {
                capture_stamp_ns: pose.capture_stamp_ns,
                position_m: vector(&pose.position_m),
                attitude: quaternion(&pose.attitude_q_wxyz),
            };
            match estimator.on_mocap(input) {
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
        let e = self.estimator.estimate();
        self.state.publish(
            StateEstimate {
                status: status(e.status),
                position_m: array(&e.position_m),
                velocity_m_s: array(&e.velocity_m_s),
                attitude_q_wxyz: wxyz(&e.attitude),
                body_rate_rad_s: array(&e.body_rate_rad_s),
                gyro_bias_rad_s: array(&e.gyro_bias_rad_s),
                accel_bias_m_s2: array(&e.accel_bias_m_s2),
                covariance_diagonal: e.covariance_diagonal,
                mocap_fused_count: e.mocap_fused_count,
                mocap_rejected_count: e.mocap_rejected_count,
                imu_refused_count: e.imu_refused_count,
                mocap_position_std_m: e.mocap_position_std_m,
                mocap_attitude_std_rad: e.mocap_attitude_std_rad,
                last_fused_capture_ns: e.last_fused_capture_ns.unwrap_or(0),
                propagated_stamp_ns: e.stamp_ns,
                ..Default::default()
            },
            imu.header.stamp_ns,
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
        refused_mocap: 0,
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
