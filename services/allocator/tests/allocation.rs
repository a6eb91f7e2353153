//! The allocator end to end, checked against the independent per-rotor physics.

mod common;

use common::*;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voliro_allocator::prelude::*;
use voliro_allocator::{solver::peak, Wrench};

#[test]
fn hover_gives_six_equal_speeds_and_zero_tilt() {
    let a = allocator(&shipped_config());
    let out = a
        .allocate(
            Vector3::new(0.0, 0.0, -weight_n()),
            Vector3::zeros(),
            &[0.0; N],
        )
        .expect("finite");
    let expected = (weight_n() / (6.0 * params().thrust_coefficient_n_s2_per_rad2)).sqrt();
    for i in 0..N {
        assert!(
            (out.rotor_speed_rad_s[i] - expected).abs() < 1e-9 * expected,
            "{out:?}"
        );
        assert!(out.tilt_rad[i].abs() < 1e-12, "{out:?}");
    }
    assert_eq!(out.outcome, SolveOutcome::PseudoInverse);
    assert!(!out.wrench_saturated);
    assert_eq!(out.saturated_rotor_mask, 0);
}

#[test]
fn random_attainable_wrenches_are_reproduced_by_the_rotor_physics() {
    let config = plain_config();
    let a = allocator(&config);
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let mut redistributed = 0;
    let mut held_cases = 0;
    for _ in 0..500 {
        let want = attainable_wrench(&mut rng);
        let measured: [f64; N] = std::array::from_fn(|_| {
            rng.random_range(-std::f64::consts::TAU..std::f64::consts::TAU)
        });
        let out = a
            .allocate(want.force_n, want.moment_n_m, &measured)
            .expect("finite");
        redistributed += usize::from(out.outcome == SolveOutcome::Redistributed);
        assert!(!out.wrench_saturated, "{out:?}");
        assert_limits(&out);
        assert_honest(&out);
        let err = wrench_error(&produced(&out), &want.force_n, &want.moment_n_m);
        let scale = want.force_n.norm() + want.moment_n_m.norm() / params().arm_length_m;
        // A rotor below min_thrust_for_tilt_n keeps its tilt: its force may then err by up
        // to twice the threshold, and its moment by that at the arm plus the drag lever.
        let held = out.tilt_held_mask.count_ones() as f64;
        let lever =
            1.0 + (params().arm_length_m + params().drag_to_thrust_ratio_m) / params().arm_length_m;
        let allowed = 1e-9 * scale + held * 2.0 * config.min_thrust_for_tilt_n * lever;
        held_cases += usize::from(held > 0.0);
        assert!(err < allowed, "error {err} N for {want:?}");
    }
    assert!(redistributed > 50, "{redistributed}");
    assert!(held_cases < 10, "{held_cases}");
}

#[test]
fn a_large_lateral_force_at_hover_is_redistributed_and_met_exactly() {
    // The pseudo-inverse puts F_x/3 laterally on rotors 1 and 2 on top of mg/6: at
    // F_x = 45 N that is 15.9 N > 13.7 N, although the wrench is attainable.
    let a = allocator(&plain_config());
    let force = Vector3::new(45.0, 0.0, -weight_n());
    let mut wrench = Wrench::zeros();
    wrench.fixed_rows_mut::<3>(0).copy_from(&force);
    let plain = a.solver().pseudo_inverse() * wrench;
    assert!(peak(&plain) > 15.0, "{}", peak(&plain));

    let out = a
        .allocate(force, Vector3::zeros(), &[0.0; N])
        .expect("finite");
    assert_eq!(out.outcome, SolveOutcome::Redistributed);
    assert!(!out.wrench_saturated);
    assert_limits(&out);
    assert!(wrench_error(&produced(&out), &force, &Vector3::zeros()) < 1e-9 * force.norm());
    // Rotors 1 and 2 are the ones at the limit.
    assert_eq!(out.saturated_rotor_mask, 0b11);
}

#[test]
fn unattainable_wrenches_stay_within_the_limits_and_say_what_they_make() {
    let a = allocator(&plain_config());
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for k in 0..300 {
        let force = random_vector(&mut rng, 150.0);
        let moment = random_vector(&mut rng, if k % 3 == 0 { 40.0 } else { 2.0 });
        let measured: [f64; N] = std::array::from_fn(|_| rng.random_range(-6.0..6.0));
        let out = a.allocate(force, moment, &measured).expect("finite");
        assert_limits(&out);
        assert_honest(&out);
        let err = wrench_error(&produced(&out), &force, &moment);
        if out.wrench_saturated {
            assert_ne!(out.saturated_rotor_mask, 0, "{out:?}");
            assert!(err > 1e-6);
        }
    }
    // One that cannot be: more than six rotors' worth of thrust.
    let out = a
        .allocate(Vector3::new(0.0, 0.0, -100.0), Vector3::zeros(), &[0.0; N])
        .expect("finite");
    assert!(out.wrench_saturated);
    assert_eq!(out.saturated_rotor_mask, 0b111111);
    let SolveOutcome::ForceReduced { force_scale } = out.outcome else {
        panic!("{:?}", out.outcome)
    };
    assert!(
        (force_scale - 6.0 * 13.7 / 100.0).abs() < 1e-6,
        "{force_scale}"
    );
    assert_honest(&out);
}

#[test]
fn tilt_targets_pick_the_equivalent_nearest_the_measured_tilt() {
    // Pseudo-inverse at hover with a lateral force F_x: rotor 1 gets F_v = mg/6 and
    // F_l = −F_x/3, so F_x = (mg/2) tan 5° aims it at −5°. Commands may use the whole ±360°
    // travel here (the shipped limit is narrower: see the next test).
    let a = allocator(&AllocatorConfig {
        command_travel_limit_rad: params().tilt_travel_rad,
        ..plain_config()
    });
    let force = Vector3::new(0.5 * weight_n() * 5f64.to_radians().tan(), 0.0, -weight_n());
    let mut measured = [0.0; N];
    measured[0] = 350f64.to_radians();
    let out = a
        .allocate(force, Vector3::zeros(), &measured)
        .expect("finite");
    assert!(
        (out.tilt_rad[0].to_degrees() - 355.0).abs() < 1e-9,
        "{:?}",
        out.tilt_rad
    );
    measured[0] = 0.0;
    let out = a
        .allocate(force, Vector3::zeros(), &measured)
        .expect("finite");
    assert!(
        (out.tilt_rad[0].to_degrees() + 5.0).abs() < 1e-9,
        "{:?}",
        out.tilt_rad
    );
}

#[test]
fn commands_stay_within_the_command_travel_limit_and_unwind_before_it() {
    // The same −5° target as above, measured at 350°: +355° (6.196 rad) lies beyond the
    // shipped ±6.18 rad that the tilt drives accept, so the rotor unwinds to −5° instead.
    let config = plain_config();
    let limit = config.command_travel_limit_rad;
    assert!(limit < 355f64.to_radians() && limit >= 350f64.to_radians());
    let a = allocator(&config);
    let force = Vector3::new(0.5 * weight_n() * 5f64.to_radians().tan(), 0.0, -weight_n());
    let mut measured = [0.0; N];
    measured[0] = 350f64.to_radians();
    let out = a
        .allocate(force, Vector3::zeros(), &measured)
        .expect("finite");
    assert!(
        (out.tilt_rad[0].to_degrees() + 5.0).abs() < 1e-9,
        "{:?}",
        out.tilt_rad
    );
    // Whatever the measured tilts (up to the travel plus its margin) and wrench, no command
    // leaves ±limit, not even by rounding: the driver checks it exactly.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let edge = params().tilt_travel_rad + config.measured_tilt_margin_rad;
    for _ in 0..2000 {
        let want = attainable_wrench(&mut rng);
        let measured: [f64; N] = std::array::from_fn(|_| rng.random_range(-edge..=edge));
        let out = a
            .allocate(want.force_n, want.moment_n_m, &measured)
            .expect("finite");
        for (i, t) in out.tilt_rad.iter().enumerate() {
            assert!(t.abs() <= limit, "rotor {i}: {t} rad beyond ±{limit}");
        }
    }
    // A held rotor measured past the limit is held at the limit, not beyond.
    let held = Vector3::new(0.06, -weight_n(), 0.0);
    let out = a
        .allocate(held, Vector3::zeros(), &[6.25, -6.3, 0.0, 0.0, 0.0, 0.0])
        .expect("finite");
    assert_eq!(out.tilt_held_mask & 0b11, 0b11, "{out:?}");
    assert_eq!((out.tilt_rad[0], out.tilt_rad[1]), (limit, -limit));
    // A limit wider than the vehicle's travel is refused when the allocator is built.
    let wide = AllocatorConfig {
        command_travel_limit_rad: params().tilt_travel_rad + 0.01,
        ..plain_config()
    };
    assert!(matches!(
        Allocator::new(&params(), &wide),
        Err(AllocatorBuildError::CommandBeyondTravel { .. })
    ));
}

#[test]
fn a_rotor_with_almost_no_thrust_keeps_its_measured_tilt() {
    // At 90° roll (force −mg along y_B) rotors 1 and 2, whose arms are vertical, have
    // nothing to do; a small F_x leaves them ±F_x/3 of lateral force, under the threshold.
    let config = plain_config();
    let a = allocator(&config);
    let force = Vector3::new(0.06, -weight_n(), 0.0);
    let measured = [1.234, -2.5, 0.0, 0.0, 0.0, 0.0];
    let out = a
        .allocate(force, Vector3::zeros(), &measured)
        .expect("finite");
    assert_eq!(out.tilt_held_mask, 0b11, "{out:?}");
    assert_eq!(out.tilt_rad[0], 1.234);
    assert_eq!(out.tilt_rad[1], -2.5);
    assert_eq!(out.saturated_rotor_mask, 0);
    assert!(!out.wrench_saturated);
    assert!(out.rotor_speed_rad_s[0] > 0.0);
    assert_honest(&out);
    let err = (produced(&out).force_n - force).norm();
    assert!(err <= 2.0 * 2.0 * config.min_thrust_for_tilt_n, "{err}");
}

#[test]
fn non_finite_and_impossible_inputs_are_refused() {
    let a = allocator(&shipped_config());
    let f = Vector3::new(0.0, 0.0, -weight_n());
    assert!(matches!(
        a.allocate(
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros(),
            &[0.0; N]
        ),
        Err(AllocationError::NonFiniteForce(_))
    ));
    assert!(matches!(
        a.allocate(f, Vector3::new(0.0, f64::INFINITY, 0.0), &[0.0; N]),
        Err(AllocationError::NonFiniteMoment(_))
    ));
    let mut tilt = [0.0; N];
    tilt[4] = f64::NAN;
    assert_eq!(
        a.allocate(f, Vector3::zeros(), &tilt),
        Err(AllocationError::NonFiniteTilt { rotor: 4 })
    );
    tilt[4] = 7.0;
    assert!(matches!(
        a.allocate(f, Vector3::zeros(), &tilt),
        Err(AllocationError::TiltOutOfTravel { rotor: 4, .. })
    ));
}

#[test]
fn upside_down_flies_on_half_turned_rotors() {
    let a = allocator(&plain_config());
    let force = Vector3::new(0.0, 0.0, weight_n());
    let measured = [170f64.to_radians(); N];
    let out = a
        .allocate(force, Vector3::zeros(), &measured)
        .expect("finite");
    let expected = (weight_n() / (6.0 * params().thrust_coefficient_n_s2_per_rad2)).sqrt();
    for i in 0..N {
        assert!((out.rotor_speed_rad_s[i] - expected).abs() < 1e-9 * expected);
        assert!(
            (out.tilt_rad[i].to_degrees() - 180.0).abs() < 1e-9,
            "{:?}",
            out.tilt_rad
        );
    }
    assert!(wrench_error(&produced(&out), &force, &Vector3::zeros()) < 1e-9 * weight_n());
}

/// The body force that holds the weight at pitch `pitch_rad` (about y_B), derived from the
/// attitude: F_B = R_WBᵀ (0, 0, −mg) in NED.
fn holding_force(pitch_rad: f64) -> Vector3<f64> {
    let q_wb = UnitQuaternion::from_euler_angles(0.0, pitch_rad, 0.0);
    q_wb.inverse() * Vector3::new(0.0, 0.0, -weight_n())
}

#[test]
fn at_90_degrees_pitch_rotors_one_and_two_carry_the_weight() {
    // Nose up, x_B points up: the force is +mg along x_B. Only the lateral forces make F_x,
    // fully on rotors 1 and 2 (arms along y_B), half on the others: the pseudo-inverse puts
    // mg/3 on rotors 1 and 2 and mg/6 on the rest.
    let force = holding_force(std::f64::consts::FRAC_PI_2);
    assert!((force - Vector3::new(weight_n(), 0.0, 0.0)).norm() < 1e-9);
    let a = allocator(&plain_config());
    let out = a
        .allocate(force, Vector3::zeros(), &[0.0; N])
        .expect("finite");
    let thrust: Vec<f64> = out
        .rotor_speed_rad_s
        .iter()
        .map(|n| a.thrust_coefficient_n_s2_per_rad2() * n * n)
        .collect();
    for (i, t) in thrust.iter().enumerate() {
        let expected = if i < 2 {
            weight_n() / 3.0
        } else {
            weight_n() / 6.0
        };
        assert!((t - expected).abs() < 1e-9, "{thrust:?}");
    }
    // At 3.2 kg that is 10.5 N of 13.7 N: nothing saturates yet.
    assert_eq!(out.saturated_rotor_mask, 0);

    // The paper's two saturated motors: with 4.5 kg (the wall experiment carries a contact
    // module) the pseudo-inverse asks 14.7 N of exactly rotors 1 and 2. The redistribution
    // moves load onto rotors 3–6 and meets the wrench.
    let mut heavy = params();
    heavy.mass_kg = 4.5;
    let a = Allocator::new(&heavy, &plain_config()).expect("valid");
    let force = Vector3::new(heavy.mass_kg * voliro_vehicle::GRAVITY_M_S2, 0.0, 0.0);
    let mut wrench = Wrench::zeros();
    wrench.fixed_rows_mut::<3>(0).copy_from(&force);
    let plain = a.solver().pseudo_inverse() * wrench;
    let over: Vec<usize> = (0..N)
        .filter(|&i| plain.fixed_rows::<2>(2 * i).norm() > heavy.max_thrust_per_rotor_n)
        .collect();
    assert_eq!(over, vec![0, 1]);
    let out = a
        .allocate(force, Vector3::zeros(), &[0.0; N])
        .expect("finite");
    assert_eq!(out.outcome, SolveOutcome::Redistributed);
    assert_eq!(out.saturated_rotor_mask, 0b11);
    assert_limits(&out);
    assert!(wrench_error(&produced(&out), &force, &Vector3::zeros()) < 1e-9 * force.norm());
}

/// Found by injecting garbage into the wrench setpoint of a flying stack: a finite but absurd
/// wrench made the solver's forces NaN, and the tilt's clamp panicked. Now it is refused.
#[test]
fn an_absurd_wrench_is_refused_not_a_panic() {
    let params = params();
    let allocator = allocator(&shipped_config());
    let tilts = [0.0; 6];
    for (force, moment) in [
        (Vector3::new(1e300, -1e300, 1e300), Vector3::zeros()),
        (Vector3::new(0.0, 0.0, -30.0), Vector3::new(1e200, 0.0, 0.0)),
        (
            Vector3::new(f64::MAX, 0.0, 0.0),
            Vector3::new(0.0, f64::MAX, 0.0),
        ),
    ] {
        let result = allocator.allocate(force, moment, &tilts);
        assert!(
            matches!(
                result,
                Err(AllocationError::ImplausibleForce { .. })
                    | Err(AllocationError::ImplausibleMoment { .. })
            ),
            "{force:?} {moment:?}: {result:?}"
        );
    }
    // Five times the largest thrust is still an input, saturated but allocated.
    let big = Vector3::new(0.0, 0.0, -5.0 * 6.0 * params.max_thrust_per_rotor_n);
    assert!(allocator.allocate(big, Vector3::zeros(), &tilts).is_ok());
}
