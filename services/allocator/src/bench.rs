//! The allocation's solve time per cycle, for `cargo bench -p voliro-allocator` and for any
//! tool that wants the figure (`voliro bench`): a plain function, no harness.
//!
//! It flies a scripted sequence of wrenches through the allocator, one call per simulated
//! 1 ms cycle, each timed with the monotonic clock: the weight of the reference vehicle
//! (optionally scaled) held while rolling through 90° and back and pitching to 90°, with a
//! small moment that changes every cycle, so the tilts slew and the box constraints bind. The
//! per-call times give p50, p99 and max. Wall-clock figures: load on the machine changes them,
//! never what is computed.

use std::time::Instant;

use nalgebra::{UnitQuaternion, Vector3};
use voliro_vehicle::{VehicleParams, GRAVITY_M_S2, ROTOR_COUNT_USIZE as N};

use crate::allocator::{Allocator, PreviousCommand};
use crate::config::AllocatorConfig;

/// Solve times of one method over a run, µs.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SolveTimes {
    pub cycles: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// The same cycles, each solved `REPEATS` times and the fastest kept: the cost of the
    /// computation without the preemptions of a loaded machine (the work is deterministic, so
    /// every repeat does the same). p50 and max, µs.
    pub best_of_repeats_p50_us: f64,
    pub best_of_repeats_max_us: f64,
    /// The largest tilt change between consecutive commands over the run, rad.
    pub max_tilt_step_rad: f64,
}

/// The wrench of cycle `k` of `cycles`: hold the weight through a roll 0 → 120° → 0 in the
/// first half and a pitch 0 → 90° → 0 in the second, with a dithering moment.
fn scripted_wrench(k: usize, cycles: usize, weight_n: f64) -> (Vector3<f64>, Vector3<f64>) {
    let phase = k as f64 / cycles as f64;
    let (roll, pitch) = if phase < 0.5 {
        let x = 1.0 - (4.0 * phase - 1.0).abs();
        (x * 120f64.to_radians(), 0.0)
    } else {
        let x = 1.0 - (4.0 * (phase - 0.5) - 1.0).abs();
        (0.0, x * 90f64.to_radians())
    };
    let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
    let force = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -weight_n));
    let t = k as f64 * 1e-3;
    let moment = Vector3::new(
        0.3 * (37.0 * t).sin(),
        0.3 * (23.0 * t).cos(),
        0.1 * (11.0 * t).sin(),
    );
    (force, moment)
}

/// Each cycle is solved this many times for `best_of_repeats_*`.
pub const REPEATS: usize = 5;

/// Runs `cycles` allocations with `config`'s method on the reference vehicle with its mass
/// scaled by `mass_scale` (the allocator knows the scaled mass only through the wrench).
pub fn solve_times(
    config: &AllocatorConfig,
    cycles: usize,
    mass_scale: f64,
) -> Result<SolveTimes, String> {
    let params = VehicleParams::voliro_2018();
    let allocator = Allocator::new(&params, config).map_err(|e| e.to_string())?;
    let weight_n = mass_scale * params.mass_kg * GRAVITY_M_S2;
    let mut previous: Option<PreviousCommand> = None;
    let mut times_us = Vec::with_capacity(cycles);
    let mut best_us = Vec::with_capacity(cycles);
    let mut max_tilt_step_rad = 0.0f64;
    for k in 0..cycles {
        let (force, moment) = scripted_wrench(k, cycles, weight_n);
        let measured = previous.map_or([0.0; N], |(_, tilt)| tilt);
        let start = Instant::now();
        let allocation = allocator
            .allocate_next(force, moment, &measured, previous.as_ref())
            .map_err(|e| e.to_string())?;
        let first_us = start.elapsed().as_secs_f64() * 1e6;
        times_us.push(first_us);
        let mut best = first_us;
        for _ in 1..REPEATS {
            let start = Instant::now();
            let again = allocator.allocate_next(force, moment, &measured, previous.as_ref());
            best = best.min(start.elapsed().as_secs_f64() * 1e6);
            if again.as_ref().ok() != Some(&allocation) {
                return Err("a repeated solve gave another answer".into());
            }
        }
        best_us.push(best);
        if let Some((_, tilt)) = previous {
            for (now, before) in allocation.tilt_rad.iter().zip(tilt) {
                max_tilt_step_rad = max_tilt_step_rad.max((now - before).abs());
            }
        }
        previous = Some((allocation.rotor_speed_rad_s, allocation.tilt_rad));
    }
    times_us.sort_by(f64::total_cmp);
    best_us.sort_by(f64::total_cmp);
    let at = |v: &[f64], q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Ok(SolveTimes {
        cycles,
        p50_us: at(&times_us, 0.5),
        p99_us: at(&times_us, 0.99),
        max_us: at(&times_us, 1.0),
        best_of_repeats_p50_us: at(&best_us, 0.5),
        best_of_repeats_max_us: at(&best_us, 1.0),
        max_tilt_step_rad,
    })
}
