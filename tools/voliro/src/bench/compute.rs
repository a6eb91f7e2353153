//! Compute per cycle: each stage's library call, timed in this process (no bus), with the
//! stack's own config. A documented harness rather than criterion, so that its figures land in
//! the same report as the baselines they are compared with: each call is timed in batches of
//! 100, and the median batch gives the time per call.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

#[derive(Debug, Clone, Serialize)]
pub struct ComputeResult {
    pub name: String,
    /// Median over batches of the time per call, ns.
    pub ns_per_call: f64,
    /// The fastest batch's time per call, ns.
    pub min_ns_per_call: f64,
    pub calls: usize,
    /// What the calls did (e.g. that the constrained case saturated).
    pub note: String,
}

const BATCH: usize = 100;

/// Times `call` in batches; `call` gets the running index.
fn time(name: &str, iterations: usize, note: String, mut call: impl FnMut(usize)) -> ComputeResult {
    let batches = (iterations / BATCH).max(3);
    // Warm the caches and the branch predictors first.
    for i in 0..BATCH {
        call(i);
    }
    let mut per_call = Vec::with_capacity(batches);
    for b in 0..batches {
        let start = Instant::now();
        for i in 0..BATCH {
            call(BATCH + b * BATCH + i);
        }
        per_call.push(start.elapsed().as_nanos() as f64 / BATCH as f64);
    }
    per_call.sort_by(f64::total_cmp);
    ComputeResult {
        name: name.into(),
        ns_per_call: per_call[per_call.len() / 2],
        min_ns_per_call: per_call[0],
        calls: batches * BATCH,
        note,
    }
}

pub fn run(config_dir: &Path, iterations: usize) -> anyhow::Result<Vec<ComputeResult>> {
    let vehicle: VehicleParams = load_config(config_dir, "vehicle.toml", VehicleParams::validate)?;
    let mut results = Vec::new();
    results.extend(allocation(config_dir, &vehicle, iterations)?);
    results.extend(estimator(config_dir, iterations)?);
    results.extend(controllers(config_dir, &vehicle, iterations)?);
    Ok(results)
}

fn allocation(
    config_dir: &Path,
    vehicle: &VehicleParams,
    iterations: usize,
) -> anyhow::Result<Vec<ComputeResult>> {
    use voliro_allocator::{Allocator, AllocatorConfig};
    let config: AllocatorConfig =
        load_config(config_dir, "allocator.toml", AllocatorConfig::validate)?;
    let allocator = Allocator::new(vehicle, &config).context("building the allocator")?;
    let weight_n = vehicle.mass_kg * 9.81;
    let tilt = [0.0; 6];
    let mut cases = Vec::new();
    // Hover (the weight, no moment): inside the limits, the unconstrained solution.
    // Then a wrench beyond them (twice the weight and a large moment): the constrained solve.
    for (name, force, moment) in [
        (
            "allocation, unconstrained (hover wrench)",
            Vector3::new(0.0, 0.0, -weight_n),
            Vector3::zeros(),
        ),
        (
            "allocation, constrained (beyond the rotor limits)",
            Vector3::new(0.3 * weight_n, 0.0, -2.0 * weight_n),
            Vector3::new(4.0, -4.0, 1.5),
        ),
    ] {
        let probe = allocator.allocate(force, moment, &tilt);
        let note = match &probe {
            Ok(a) => format!(
                "saturated rotors {:#08b}, wrench saturated: {}",
                a.saturated_rotor_mask, a.wrench_saturated
            ),
            Err(e) => format!("refused: {e}"),
        };
        cases.push(time(name, iterations, note, |i| {
            // A tiny change per call, so that nothing is computed once and reused.
            let f = force + Vector3::new(0.0, 0.0, (i % 7) as f64 * 1e-6);
            let _ = std::hint::black_box(allocator.allocate(f, moment, &tilt));
        }));
    }
    Ok(cases)
}

fn estimator(config_dir: &Path, iterations: usize) -> anyhow::Result<Vec<ComputeResult>> {
    use voliro_estimator::{Estimator, EstimatorConfig, ImuInput, MocapInput, MocapOutcome};
    let config: EstimatorConfig =
        load_config(config_dir, "estimator.toml", EstimatorConfig::validate)?;
    let mut estimator = Estimator::new(&config)?;
    let level = UnitQuaternion::identity();
    let imu = |stamp_ns: u64| ImuInput {
        stamp_ns,
        cycle_stamp_ns: stamp_ns,
        gyro_rad_s: Vector3::new(1e-4, -2e-4, 5e-5),
        accel_m_s2: Vector3::new(0.01, -0.02, -9.81),
    };
    let mocap = |capture_stamp_ns: u64| MocapInput {
        capture_stamp_ns,
        position_m: Vector3::new(0.0, 0.0, -1.5),
        attitude: level,
    };
    // Start it: IMU for a second with a pose every 100 ms, 30 ms late, as in the simulator.
    let period_ns = 1_000_000u64;
    let latency_ns = 30_000_000u64;
    let mut stamp = 1_000_000_000u64;
    let mut initialized = false;
    for k in 0..2000u64 {
        stamp += period_ns;
        let _ = estimator.on_imu(imu(stamp));
        if k % 100 == 99 && stamp > latency_ns {
            if let Ok(MocapOutcome::Initialized | MocapOutcome::Fused(_)) =
                estimator.on_mocap(mocap(stamp - latency_ns))
            {
                initialized = true;
            }
        }
    }
    let mut results = Vec::new();
    let start_stamp = stamp;
    let mut last_stamp = stamp;
    results.push(time(
        "EKF propagation (one IMU sample)",
        iterations,
        format!("estimator initialized: {initialized}"),
        |i| {
            last_stamp = start_stamp + (i as u64 + 1) * period_ns;
            let _ = std::hint::black_box(estimator.on_imu(imu(last_stamp)));
        },
    ));
    // Continue the stream where the propagation left it; time only the pose, whose capture is
    // 30 samples back: the update at the capture and the re-propagation to now.
    let mut stamp = last_stamp;
    let mut fused = 0usize;
    let mut timed = 0usize;
    let mut per_call = Vec::new();
    let rounds = (iterations / 10).clamp(50, 2000);
    for _ in 0..rounds {
        // 100 samples between poses, as at 10 Hz.
        for _ in 0..100 {
            stamp += period_ns;
            let _ = estimator.on_imu(imu(stamp));
        }
        let pose = mocap(stamp - latency_ns);
        let started = Instant::now();
        let outcome = estimator.on_mocap(pose);
        per_call.push(started.elapsed().as_nanos() as f64);
        timed += 1;
        fused += matches!(outcome, Ok(MocapOutcome::Fused(_))) as usize;
    }
    per_call.sort_by(f64::total_cmp);
    results.push(ComputeResult {
        name: "EKF update with re-propagation (a pose 30 ms late)".into(),
        ns_per_call: per_call[per_call.len() / 2],
        min_ns_per_call: per_call[0],
        calls: timed,
        note: format!(
            "{fused} of {timed} fused; each call timed alone (its clock read adds ~20-50 ns)"
        ),
    });
    Ok(results)
}

fn controllers(
    config_dir: &Path,
    vehicle: &VehicleParams,
    iterations: usize,
) -> anyhow::Result<Vec<ComputeResult>> {
    use voliro_attitude_control::{
        AttitudeControlConfig, AttitudeController, AttitudeReference, AttitudeState, MeasuredWrench,
    };
    use voliro_position_control::{
        PositionControlConfig, PositionController, PositionReference, PositionState,
    };
    let position_config: PositionControlConfig = load_config(
        config_dir,
        "position-control.toml",
        PositionControlConfig::validate,
    )?;
    let attitude_config: AttitudeControlConfig = load_config(
        config_dir,
        "attitude-control.toml",
        AttitudeControlConfig::validate,
    )?;
    let mut position = PositionController::new(position_config, vehicle.mass_kg);
    let mut attitude = AttitudeController::new(
        attitude_config,
        vehicle.inertia(),
        Vector3::from(vehicle.com_offset_m),
    );
    let reference = PositionReference {
        position_m: Vector3::new(0.0, 0.0, -1.5),
        velocity_m_s: Vector3::zeros(),
        acceleration_m_s2: Vector3::zeros(),
    };
    let tilted = UnitQuaternion::from_euler_angles(0.01, -0.02, 0.3);
    let mut results = vec![time(
        "position control (one cycle)",
        iterations,
        String::new(),
        |i| {
            let state = PositionState {
                stamp_ns: 1_000_000 * (i as u64 + 1),
                position_m: Vector3::new(0.001, -0.002, -1.49),
                velocity_m_s: Vector3::new(0.0, 0.01, 0.0),
                attitude: tilted,
            };
            // Inputs through black_box too: constant inputs would let the compiler hoist the
            // work out of the loop.
            std::hint::black_box(position.update(
                std::hint::black_box(&state),
                std::hint::black_box(&reference),
                true,
            ));
        },
    )];
    let state = AttitudeState {
        attitude: tilted,
        body_rate_rad_s: Vector3::new(0.01, 0.0, -0.02),
    };
    let attitude_reference = AttitudeReference {
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        body_rate_rad_s: Vector3::zeros(),
    };
    let force = Vector3::new(0.0, 0.0, -vehicle.mass_kg * 9.81);
    let measured = MeasuredWrench {
        force_body_n: force,
        moment_body_n_m: Vector3::new(0.01, -0.02, 0.0),
    };
    results.push(time(
        "attitude control (one cycle)",
        iterations,
        "with its external-moment observer, as configured".into(),
        |i| {
            std::hint::black_box(attitude.update_observed(
                std::hint::black_box(&state),
                std::hint::black_box(&attitude_reference),
                std::hint::black_box(&force),
                Some(1_000_000 * (i as u64 + 1)),
                Some(std::hint::black_box(&measured)),
            ));
        },
    ));
    Ok(results)
}
