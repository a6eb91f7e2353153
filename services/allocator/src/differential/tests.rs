use super::*;
use crate::solver::Solver;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use voliro_vehicle::{RotorGeometry, VehicleParams, GRAVITY_M_S2};

fn params() -> VehicleParams {
    VehicleParams::voliro_2018()
}

fn settings(p: &VehicleParams, exponent: f64) -> DifferentialSettings {
    DifferentialSettings {
        moment_weight: 1e4,
        force_weight: 1.0,
        efficiency_weight: 1e-6,
        efficiency_exponent: exponent,
        tilt_damping_weight: 1e-4,
        min_thrust_n: 0.2,
        max_tilt_step_rad: p.max_tilt_rate_rad_s * 1e-3,
        travel_rad: 6.18,
        max_thrust_n: p.max_thrust_per_rotor_n,
        arm_length_m: p.arm_length_m,
    }
}

fn random_point(rng: &mut ChaCha8Rng) -> ActuatorPoint {
    ActuatorPoint {
        thrust_n: std::array::from_fn(|_| rng.random_range(0.0..13.7)),
        tilt_rad: std::array::from_fn(|_| rng.random_range(-6.0..6.0)),
    }
}

/// The weight in the body frame of a vehicle at roll `roll_rad` about body x and pitch
/// `pitch_rad` about body y (zxy, yaw 0): the force the rotors must make to hold it.
fn hold_wrench(roll_rad: f64, pitch_rad: f64, weight_n: f64) -> Wrench {
    let q = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad)
        * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_rad);
    // NED: gravity along +z of the world; the rotors push against it.
    let force_body = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -weight_n));
    Wrench::new(force_body.x, force_body.y, force_body.z, 0.0, 0.0, 0.0)
}

fn hover_point(p: &VehicleParams) -> ActuatorPoint {
    ActuatorPoint {
        thrust_n: [p.mass_kg * GRAVITY_M_S2 / 6.0; N],
        tilt_rad: [0.0; N],
    }
}

#[test]
fn the_wrench_model_is_the_per_rotor_physics() {
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let geometry = RotorGeometry::new(&p);
    let mu = p.thrust_coefficient_n_s2_per_rad2;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..500 {
        let point = random_point(&mut rng);
        let speed = point.thrust_n.map(|f| (f / mu).sqrt());
        let expected = geometry.total_wrench(&speed, &point.tilt_rad);
        let w = wrench(&eff, &point);
        assert!((w.fixed_rows::<3>(0) - expected.force_n).norm() < 1e-9);
        assert!((w.fixed_rows::<3>(3) - expected.moment_n_m).norm() < 1e-9);
    }
}

#[test]
fn the_jacobian_matches_central_finite_differences() {
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let mu = p.thrust_coefficient_n_s2_per_rad2;
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for _ in 0..200 {
        let point = random_point(&mut rng);
        let j = jacobian(&eff, &point);
        let js = jacobian_in_speed_squared(&eff, &point);
        for k in 0..12 {
            let h = if k < N { 1e-4 } else { 1e-6 };
            let (mut plus, mut minus) = (point, point);
            if k < N {
                plus.thrust_n[k] += h;
                minus.thrust_n[k] -= h;
            } else {
                plus.tilt_rad[k - N] += h;
                minus.tilt_rad[k - N] -= h;
            }
            let fd = (wrench(&eff, &plus) - wrench(&eff, &minus)) / (2.0 * h);
            let err = (fd - j.column(k)).norm();
            assert!(err < 1e-7 * (1.0 + fd.norm()), "column {k}: {err}");
            // In n²: the same difference taken in the speed squared of the rotor.
            if k < N {
                let n2 = point.thrust_n[k] / mu;
                let hn = 1e-3 * (n2 + 1.0);
                let (mut a, mut b) = (point, point);
                a.thrust_n[k] = mu * (n2 + hn);
                b.thrust_n[k] = mu * (n2 - hn).max(0.0);
                let fd_n2 = (wrench(&eff, &a) - wrench(&eff, &b))
                    / (mu * (n2 + hn) / mu - (b.thrust_n[k] / mu));
                assert!((fd_n2 - js.column(k)).norm() < 1e-9 * (1.0 + fd_n2.norm()));
            }
        }
    }
}

/// Every KKT condition of the box QP: a free variable's gradient is zero, one at its lower
/// bound has a gradient ≥ 0, one at its upper bound ≤ 0. For a convex QP they are sufficient.
fn assert_kkt(qp: &BoxQp, d: &Increment) {
    let g = qp.hessian * d - qp.linear;
    let scale = qp.linear.abs().max() + qp.hessian.abs().max() + 1.0;
    for k in 0..12 {
        assert!(
            d[k] >= qp.lower[k] - 1e-12 && d[k] <= qp.upper[k] + 1e-12,
            "{k} outside"
        );
        let at_lower = d[k] <= qp.lower[k] + 1e-12;
        let at_upper = d[k] >= qp.upper[k] - 1e-12;
        let tol = 1e-8 * scale;
        if !at_lower && !at_upper {
            assert!(g[k].abs() < tol, "free {k}: gradient {}", g[k]);
        } else if at_lower && !at_upper {
            assert!(g[k] > -tol, "lower {k}: gradient {}", g[k]);
        } else if at_upper && !at_lower {
            assert!(g[k] < tol, "upper {k}: gradient {}", g[k]);
        }
    }
}

/// An independent solver: projected gradient with the step 1/L, run long.
fn projected_gradient(qp: &BoxQp) -> Increment {
    let lipschitz = qp.hessian.symmetric_eigenvalues().max();
    let mut d = Increment::zeros().zip_zip_map(&qp.lower, &qp.upper, |v, l, u| v.max(l).min(u));
    for _ in 0..200_000 {
        let g = qp.hessian * d - qp.linear;
        d = (d - g / lipschitz).zip_zip_map(&qp.lower, &qp.upper, |v, l, u| v.max(l).min(u));
    }
    d
}

#[test]
fn the_box_qp_meets_kkt_and_agrees_with_projected_gradient() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for case in 0..60 {
        let m = SMatrix::<f64, 12, 12>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let hessian = m.transpose() * m + M12::identity() * 0.5;
        let linear = Increment::from_fn(|_, _| rng.random_range(-5.0..5.0));
        let lower = Increment::from_fn(|_, _| rng.random_range(-1.0..0.0));
        let mut upper = Increment::from_fn(|_, _| rng.random_range(0.0..1.0));
        if case % 3 == 0 {
            upper[case % 12] = lower[case % 12]; // a fixed variable
        }
        let qp = BoxQp {
            hessian,
            linear,
            lower,
            upper,
        };
        let (d, iterations) = qp.solve();
        assert!(iterations < ACTIVE_SET_MAX_ITERATIONS, "case {case}");
        assert_kkt(&qp, &d);
        let reference = projected_gradient(&qp);
        assert!((qp.cost(&d) - qp.cost(&reference)).abs() < 1e-9 * (1.0 + qp.cost(&d).abs()));
        assert!(
            (d - reference).norm() < 1e-6,
            "case {case}: {}",
            (d - reference).norm()
        );
    }
}

#[test]
fn every_cycle_problem_meets_kkt() {
    // The allocation's own problems, badly scaled as they are (the wrench weighs 1e8 times the
    // efficiency): the active-set answer still meets the optimality conditions.
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for _ in 0..300 {
        let point = random_point(&mut rng);
        let requested = Wrench::from_fn(|k, _| {
            if k < 3 {
                rng.random_range(-40.0..40.0)
            } else {
                rng.random_range(-3.0..3.0)
            }
        });
        let qp = problem(&eff, &s, &point, Freedom::default(), &requested);
        let (d, iterations) = qp.solve();
        assert!(iterations < ACTIVE_SET_MAX_ITERATIONS);
        assert_kkt(&qp, &d);
    }
}

/// Runs the allocation cycle after cycle on a constant wrench.
fn settle(
    eff: &Effectiveness,
    s: &DifferentialSettings,
    from: ActuatorPoint,
    freedom: Freedom,
    requested: &Wrench,
    cycles: usize,
) -> ActuatorPoint {
    let mut point = from;
    for _ in 0..cycles {
        point = step(eff, s, &point, freedom, requested).point;
    }
    point
}

#[test]
fn with_exponent_two_it_settles_on_the_pseudo_inverse_solution() {
    // The paper's minimum-norm solution, by an SVD (the old solver), against the incremental
    // allocation left to settle from hover: the same thrusts, tilts equal modulo 2π.
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 2.0);
    let solver = Solver::new(eff.matrix(), p.max_thrust_per_rotor_n).expect("rank 6");
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let weight = p.mass_kg * GRAVITY_M_S2;
    for _ in 0..20 {
        let roll = rng.random_range(-1.2..1.2);
        let pitch = rng.random_range(-1.2..1.2);
        let mut requested = hold_wrench(roll, pitch, weight);
        for k in 3..6 {
            requested[k] = rng.random_range(-0.5..0.5);
        }
        let x = solver.pseudo_inverse() * requested;
        // The wrench is made within a few cycles; the efficiency, second, converges over
        // seconds (a rate-limited Newton step along the wrench's manifold per cycle).
        let point = settle(
            &eff,
            &s,
            hover_point(&p),
            Freedom::default(),
            &requested,
            10_000,
        );
        let made = wrench(&eff, &point);
        assert!(
            (made - requested).norm() < 1e-3,
            "{}",
            (made - requested).norm()
        );
        for i in 0..N {
            let pair = (x[2 * i], x[2 * i + 1]);
            let thrust = pair.0.hypot(pair.1);
            assert!(
                (point.thrust_n[i] - thrust).abs() < 2e-3 * (1.0 + thrust),
                "rotor {}: {} vs {thrust}",
                i + 1,
                point.thrust_n[i]
            );
            if thrust > 1.0 {
                let angle = pair.1.atan2(pair.0);
                let off = (point.tilt_rad[i] - angle).rem_euclid(TAU);
                assert!(
                    off.min(TAU - off) < 1e-3,
                    "rotor {} tilt off by {off}",
                    i + 1
                );
            }
        }
    }
}

#[test]
fn each_cycle_moves_a_tilt_at_most_one_rate_limited_step_and_stays_in_the_travel() {
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 4.0);
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let mut point = hover_point(&p);
    point.tilt_rad = [6.1, -6.1, 0.0, 3.0, -3.0, 6.18];
    for _ in 0..3000 {
        let requested = Wrench::from_fn(|k, _| {
            if k < 3 {
                rng.random_range(-40.0..40.0)
            } else {
                rng.random_range(-3.0..3.0)
            }
        });
        let next = step(&eff, &s, &point, Freedom::default(), &requested).point;
        for i in 0..N {
            let moved = (next.tilt_rad[i] - point.tilt_rad[i]).abs();
            assert!(moved <= s.max_tilt_step_rad * (1.0 + 1e-12), "{moved}");
            assert!(next.tilt_rad[i].abs() <= s.travel_rad);
            assert!((0.0..=s.max_thrust_n).contains(&next.thrust_n[i]));
        }
        point = next;
    }
}

#[test]
fn an_unattainable_wrench_keeps_the_moment_and_gives_up_force() {
    // Far more force than six rotors make, with a moment: once settled the moment is made
    // (to within 1 % of what is asked) and the force is what is short.
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 2.0);
    let requested = Wrench::new(0.0, 60.0, -60.0, 1.0, -0.5, 0.8);
    let point = settle(
        &eff,
        &s,
        hover_point(&p),
        Freedom::default(),
        &requested,
        3000,
    );
    let made = wrench(&eff, &point);
    let moment_error = (made.fixed_rows::<3>(3) - requested.fixed_rows::<3>(3)).norm();
    let force_error = (made.fixed_rows::<3>(0) - requested.fixed_rows::<3>(0)).norm();
    assert!(force_error > 10.0, "{force_error}");
    assert!(
        moment_error < 0.01 * 1.37,
        "moment error {moment_error} N m"
    );
}

#[test]
fn rolling_slowly_through_90_degrees_turns_rotors_1_and_2_at_the_rate_limit_only() {
    // A quasi-static roll 0 → 120° → 0 in 12 s (1 kHz): the pseudo-inverse flips rotors 1 and
    // 2 by about 180° in one cycle; here no tilt moves more than one rate-limited step, and
    // the wrench is made throughout up to a small error while the two turn.
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 2.0);
    let weight = p.mass_kg * GRAVITY_M_S2;
    let mut point = settle(
        &eff,
        &s,
        hover_point(&p),
        Freedom::default(),
        &hold_wrench(0.0, 0.0, weight),
        200,
    );
    let (mut worst_force_n, mut worst_moment_n_m) = (0.0f64, 0.0f64);
    let cycles = 12_000;
    for k in 0..=cycles {
        let phase = k as f64 / cycles as f64;
        let roll = 2.0 * PI / 3.0 * (1.0 - (2.0 * phase - 1.0).abs());
        let requested = hold_wrench(roll, 0.0, weight);
        let next = step(&eff, &s, &point, Freedom::default(), &requested);
        for i in 0..N {
            assert!(
                (next.point.tilt_rad[i] - point.tilt_rad[i]).abs()
                    <= s.max_tilt_step_rad * (1.0 + 1e-12)
            );
        }
        worst_force_n = worst_force_n.max((next.wrench - requested).fixed_rows::<3>(0).norm());
        worst_moment_n_m =
            worst_moment_n_m.max((next.wrench - requested).fixed_rows::<3>(3).norm());
        point = next.point;
    }
    assert!(worst_force_n < 0.05, "force error {worst_force_n} N");
    assert!(
        worst_moment_n_m < 0.01,
        "moment error {worst_moment_n_m} N m"
    );
}

#[test]
fn at_90_degrees_pitch_an_exponent_of_four_keeps_headroom_the_minimum_norm_does_not() {
    // Quasi-statically at 90° pitch the minimum norm loads rotors 1 and 2 with 0.76 of the
    // maximum thrust at 3.2 kg; a vehicle 1.35 times as heavy needs 1.03: saturated. Σ f⁴
    // shares it (closed form for the pure force: rotors 3–6 at 2^(−1/3) of rotors 1 and 2, whose
    // thrust is m g / (2 + 4 · 2^(−1/3) / 2) = 0.279 m g).
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let weight = 1.35 * p.mass_kg * GRAVITY_M_S2;
    let requested = hold_wrench(0.0, FRAC_PI_2, weight);
    let solver = Solver::new(eff.matrix(), p.max_thrust_per_rotor_n).expect("rank 6");
    let pinv = solver.pseudo_inverse() * requested;
    assert!(crate::solver::peak(&pinv) > p.max_thrust_per_rotor_n);
    let point = settle(
        &eff,
        &settings(&p, 4.0),
        hover_point(&p),
        Freedom::default(),
        &requested,
        4000,
    );
    let made = wrench(&eff, &point);
    assert!(
        (made - requested).norm() < 1e-3,
        "{}",
        (made - requested).norm()
    );
    let closed_form = weight / (2.0 + 2.0 * 2f64.powf(-1.0 / 3.0));
    for i in 0..N {
        let expected = if i < 2 {
            closed_form
        } else {
            closed_form * 2f64.powf(-1.0 / 3.0)
        };
        assert!(
            (point.thrust_n[i] - expected).abs() < 0.01 * expected,
            "rotor {}: {} vs {expected}",
            i + 1,
            point.thrust_n[i]
        );
    }
    let peak = point.thrust_n.iter().fold(0.0f64, |a, b| a.max(*b));
    assert!(peak < 0.9 * p.max_thrust_per_rotor_n, "{peak}");
}

#[test]
fn an_excluded_rotor_stays_off_and_a_fixed_tilt_stays_put() {
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 2.0);
    let weight = p.mass_kg * GRAVITY_M_S2;
    let freedom = Freedom {
        excluded_mask: 1 << 0,
        fixed_mask: 1 << 2,
        reorienting: [None; N],
    };
    let requested = hold_wrench(0.3, -0.2, weight);
    let mut start = hover_point(&p);
    start.tilt_rad[2] = 0.1;
    let point = settle(&eff, &s, start, freedom, &requested, 3000);
    assert_eq!(point.thrust_n[0], 0.0);
    assert_eq!(point.tilt_rad[0], start.tilt_rad[0]);
    assert_eq!(point.tilt_rad[2], 0.1);
    let made = wrench(&eff, &point);
    assert!(
        (made - requested).norm() < 1e-3,
        "{}",
        (made - requested).norm()
    );
}

#[test]
fn a_zero_wrench_stops_the_rotors() {
    let p = params();
    let eff = Effectiveness::from_params(&p);
    let s = settings(&p, 2.0);
    let next = step(
        &eff,
        &s,
        &hover_point(&p),
        Freedom::default(),
        &Wrench::zeros(),
    );
    for f in next.point.thrust_n {
        assert!(f < 1e-9, "{f}");
    }
}
