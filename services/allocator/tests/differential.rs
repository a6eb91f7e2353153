//! The differential allocation as the flying allocator calls it (`allocate_next` with the last
//! command), through the cases the pseudo-inverse jumps in, and with actuator faults.

mod common;

use common::*;
use nalgebra::{UnitQuaternion, Vector3};
use voliro_allocator::{
    differential, AllocationMethod, AllocatorConfig, Availability, PreviousCommand,
};

/// The shipped config with the differential allocation (the default is the pseudo-inverse).
fn differential_config() -> AllocatorConfig {
    AllocatorConfig {
        method: AllocationMethod::Differential,
        ..shipped_config()
    }
}

/// The weight in the body frame at roll `roll_rad` (about body x, zxy with yaw and pitch 0).
fn weight_in_body(roll_rad: f64, weight_n: f64) -> Vector3<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad)
        .inverse_transform_vector(&Vector3::new(0.0, 0.0, -weight_n))
}

#[test]
fn the_rule_turns_a_reversed_rotor_and_unwinds_at_most_two_past_the_travel() {
    let travel = 6.18;
    // Rotor 1 points opposite its direction (short way open); rotors 3–6 sit at the travel
    // with their direction just beyond it (the long way round); rotor 2 is fine.
    let tilt = [0.0, 0.5, 6.15, -6.15, 6.1, -6.1];
    let direction = [3.0, 0.6, 0.1 - 0.02, 0.02 - 0.1, 0.05, -0.05];
    let force = [3.0, 5.0, 5.0, 6.0, 4.0, 7.0];
    let targets = differential::reorientation(&tilt, &direction, &force, 0b11_1111, travel, 1.0);
    assert_eq!(targets[0], Some(3.0));
    assert_eq!(targets[1], None);
    // 6.15 → its direction's equivalent within ±6.18 nearest it: 0.08 (not 0.08 + 2π = 6.36).
    let unwinding: Vec<usize> = (2..6).filter(|&i| targets[i].is_some()).collect();
    assert_eq!(unwinding, vec![3, 5], "the two with the largest force");
    assert!((targets[3].unwrap() - (0.02 - 0.1)).abs() < 1e-12);
    assert!((targets[5].unwrap() + 0.05).abs() < 1e-12);
    // A small force leaves the direction undecided; a rotor not free is not touched.
    let weak = differential::reorientation(&tilt, &direction, &[0.5; 6], 0b11_1111, travel, 1.0);
    assert_eq!(weak, [None; 6]);
    let fixed = differential::reorientation(&tilt, &direction, &force, 0b11_1110, travel, 1.0);
    assert_eq!(fixed[0], None);
}

#[test]
fn a_slow_full_roll_never_steps_a_tilt_beyond_the_rate_limit_nor_leaves_the_travel() {
    // 360° in 14 s at 1 kHz, the weight held throughout, then 3 s level: every tilt within one
    // rate-limited step per cycle and ±6.18 rad; the rotors unwind on the way, and level again
    // the wrench is made.
    let config = differential_config();
    let a = allocator(&config);
    let p = params();
    let step_limit = p.max_tilt_rate_rad_s * config.differential.cycle_period_s;
    let weight = weight_n();
    let mut previous: Option<PreviousCommand> = None;
    let mut largest_force_error_n = 0.0f64;
    let roll_cycles = 14_000;
    for k in 0..roll_cycles + 3000 {
        let roll = std::f64::consts::TAU * (k.min(roll_cycles) as f64 / roll_cycles as f64);
        let force = weight_in_body(roll, weight);
        let measured = previous.map_or([0.0; N], |(_, tilt)| tilt);
        let out = a
            .allocate_next(force, Vector3::zeros(), &measured, previous.as_ref())
            .expect("allocates");
        for (i, t) in out.tilt_rad.iter().enumerate() {
            assert!(
                t.abs() <= config.command_travel_limit_rad,
                "rotor {} at {t}",
                i + 1
            );
            if let Some((_, before)) = previous {
                assert!((t - before[i]).abs() <= step_limit * (1.0 + 1e-9));
            }
        }
        let e = (out.achieved_force_body_n - force).norm();
        largest_force_error_n = largest_force_error_n.max(e);
        previous = Some((out.rotor_speed_rad_s, out.tilt_rad));
        if k == roll_cycles + 2999 {
            assert!((out.achieved_force_body_n - force).norm() < 1e-3);
            assert!(out.achieved_moment_body_n_m.norm() < 1e-4);
        }
    }
    // The unwinds cost force: as the roll ends rotors 3–6 all turn back at the floor (two
    // unwinding, the other two pointing past the travel) and for a few cycles rotors 1 and 2
    // are not yet at full speed: measured 20.4 N short of 31.4 N at worst (cycle 13877 of
    // 14000), 3–5 N while 1 and 2 carry alone. A known weakness, the travel's (the flight's
    // figure is in ARCHITECTURE.md); the bar keeps it from growing.
    assert!(
        largest_force_error_n < 0.7 * weight,
        "{largest_force_error_n} N"
    );
}

#[test]
fn a_failed_rotor_and_a_stuck_tilt_are_flown_around() {
    let config = differential_config();
    let mut a = allocator(&config);
    let force = weight_in_body(0.3, weight_n());
    let mut previous: Option<PreviousCommand> = None;
    for _ in 0..500 {
        let measured = previous.map_or([0.0; N], |(_, tilt)| tilt);
        let out = a
            .allocate_next(force, Vector3::zeros(), &measured, previous.as_ref())
            .expect("allocates");
        previous = Some((out.rotor_speed_rad_s, out.tilt_rad));
    }
    // Rotor 1 fails and tilt 3 sticks where it is.
    let (_, tilts) = previous.expect("flown");
    let mut fixed_tilt_rad = [0.0; N];
    fixed_tilt_rad[2] = tilts[2];
    a.set_availability(&Availability {
        excluded_mask: 1,
        fixed_mask: 1 << 2,
        fixed_tilt_rad,
    })
    .expect("a flyable set");
    let mut last = None;
    for _ in 0..2000 {
        let (_, tilt) = previous.expect("flown");
        let out = a
            .allocate_next(
                force,
                Vector3::new(0.05, -0.02, 0.01),
                &tilt,
                previous.as_ref(),
            )
            .expect("allocates");
        assert_eq!(out.rotor_speed_rad_s[0], 0.0);
        assert_eq!(out.excluded_rotor_mask, 1);
        assert_eq!(out.fixed_tilt_mask, 1 << 2);
        assert_eq!(out.tilt_rad[2], tilts[2]);
        previous = Some((out.rotor_speed_rad_s, out.tilt_rad));
        last = Some(out);
    }
    let out = last.expect("flown");
    assert!((out.achieved_force_body_n - force).norm() < 1e-3);
    assert!((out.achieved_moment_body_n_m - Vector3::new(0.05, -0.02, 0.01)).norm() < 1e-4);
}
