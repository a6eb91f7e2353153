//! `voliro alloc`: the allocation of one body wrench, with the constants it used.

use std::path::Path;

use anyhow::{bail, Context};
use nalgebra::Vector3;
use serde::Serialize;
use voliro_allocator::{AllocationMethod, Allocator, AllocatorConfig, PreviousCommand};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

#[derive(Debug, Clone, Serialize)]
pub struct AllocResult {
    pub rotor_speed_rad_s: [f64; 6],
    pub tilt_rad: [f64; 6],
    pub saturated: bool,
    pub saturated_rotor_mask: u32,
    pub achieved_force_body_n: [f64; 3],
    pub achieved_moment_body_n_m: [f64; 3],
    /// Thrust coefficient, N/(rad/s)².
    pub mu: f64,
    /// Drag-torque coefficient, N m/(rad/s)².
    pub kappa: f64,
    pub arm_length_m: f64,
    pub max_rotor_speed_rad_s: f64,
    /// The method of allocator.toml: `pseudo-inverse` or `differential`.
    pub method: &'static str,
    /// Differential only: the 1 ms cycles it took from the start (the measured tilts, or 0,
    /// at zero thrust) until the command stopped changing (the answer is that steady state).
    pub settle_cycles: Option<usize>,
    /// Differential only: the largest tilt change of one cycle on the way, rad.
    pub max_tilt_step_rad: Option<f64>,
}

/// The differential allocation is a step per cycle: it is iterated at most this many cycles
/// (10 s) towards its steady state.
const MAX_SETTLE_CYCLES: usize = 10_000;

pub fn allocate_once(
    config_dir: &Path,
    force: &[f64],
    moment: &[f64],
    measured_tilt: Option<&[f64]>,
) -> anyhow::Result<AllocResult> {
    if force.len() != 3 || moment.len() != 3 {
        bail!("--force and --moment each take three numbers");
    }
    let vehicle: VehicleParams = load_config(config_dir, "vehicle.toml", VehicleParams::validate)?;
    let mut config: AllocatorConfig =
        load_config(config_dir, "allocator.toml", AllocatorConfig::validate)?;
    // Without measured tilts this is the steady state: the tilts have arrived where they were
    // sent, so the speeds are those of the commanded tilts. With `--tilt`, it is the cycle the
    // flying allocator would compute from those measurements.
    if measured_tilt.is_none() {
        config.tilt_aware_speeds = false;
    }
    let allocator = Allocator::new(&vehicle, &config).context("building the allocator")?;
    let mut tilt = [0.0; 6];
    if let Some(measured) = measured_tilt {
        tilt.copy_from_slice(measured);
    }
    let force_body_n = Vector3::new(force[0], force[1], force[2]);
    let moment_body_n_m = Vector3::new(moment[0], moment[1], moment[2]);
    let (allocation, settle_cycles, max_tilt_step_rad) = match config.method {
        AllocationMethod::PseudoInverse => (
            allocator
                .allocate(force_body_n, moment_body_n_m, &tilt)
                .context("allocating the wrench")?,
            None,
            None,
        ),
        AllocationMethod::Differential => {
            // Cycle after cycle, the tilts arriving where they were sent, until the command
            // stops changing: the steady state a constant wrench is flown with.
            let mut previous: Option<PreviousCommand> = None;
            let mut measured = tilt;
            let mut largest_step = 0.0f64;
            let mut cycles = 0;
            let allocation = loop {
                let a = allocator
                    .allocate_differential(
                        force_body_n,
                        moment_body_n_m,
                        &measured,
                        previous.as_ref(),
                    )
                    .context("allocating the wrench")?;
                cycles += 1;
                let moved = previous.map_or(f64::INFINITY, |(speed, tilts)| {
                    (0..6)
                        .map(|i| {
                            largest_step = largest_step.max((a.tilt_rad[i] - tilts[i]).abs());
                            (a.tilt_rad[i] - tilts[i]).abs()
                                + (a.rotor_speed_rad_s[i] - speed[i]).abs() * 1e-3
                        })
                        .fold(0.0, f64::max)
                });
                previous = Some((a.rotor_speed_rad_s, a.tilt_rad));
                measured = a.tilt_rad;
                if moved < 1e-9 || cycles >= MAX_SETTLE_CYCLES {
                    break a;
                }
            };
            (allocation, Some(cycles), Some(largest_step))
        }
    };
    let a = allocation.achieved_force_body_n;
    let m = allocation.achieved_moment_body_n_m;
    Ok(AllocResult {
        rotor_speed_rad_s: allocation.rotor_speed_rad_s,
        tilt_rad: allocation.tilt_rad,
        saturated: allocation.wrench_saturated || allocation.saturated_rotor_mask != 0,
        saturated_rotor_mask: allocation.saturated_rotor_mask,
        achieved_force_body_n: [a.x, a.y, a.z],
        achieved_moment_body_n_m: [m.x, m.y, m.z],
        mu: allocator.thrust_coefficient_n_s2_per_rad2(),
        kappa: allocator.drag_coefficient_n_m_s2_per_rad2(),
        arm_length_m: allocator.arm_length_m(),
        max_rotor_speed_rad_s: allocator.max_rotor_speed_rad_s(),
        method: match config.method {
            AllocationMethod::PseudoInverse => "pseudo-inverse",
            AllocationMethod::Differential => "differential",
        },
        settle_cycles,
        max_tilt_step_rad,
    })
}
