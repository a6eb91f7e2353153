//! Allocation without a failed rotor or with a fixed tilt, and the detection that decides it.
//! Every wrench is recomputed independently from the commanded speeds and tilts with
//! `RotorGeometry` (the per-rotor physics the simulator uses); the actuators the detection
//! judges are modelled here from vehicle.md, not with the allocator's code.

mod common;

use common::*;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voliro_allocator::prelude::*;
use voliro_allocator::{DriveReport, Monitor, RotorSpeeds, SolverBuildError, TiltReadings};
use voliro_vehicle::RotorGeometry;

fn without(rotor: usize) -> Availability {
    Availability {
        excluded_mask: 1 << rotor,
        ..Availability::ALL
    }
}

fn fixed(rotor: usize, tilt_rad: f64) -> Availability {
    let mut a = Availability::ALL;
    a.fixed_mask = 1 << rotor;
    a.fixed_tilt_rad[rotor] = tilt_rad;
    a
}

/// Allocates until the tilts have arrived (each allocation's tilts fed back as the measured
/// ones), as in a steady hover: the tilt-aware pass then changes nothing.
fn settled(
    a: &Allocator,
    force: Vector3<f64>,
    moment: Vector3<f64>,
    start: [f64; N],
) -> Allocation {
    let mut measured = start;
    let mut out = a.allocate(force, moment, &measured).expect("allocates");
    for _ in 0..20 {
        measured = out.tilt_rad;
        out = a.allocate(force, moment, &measured).expect("allocates");
    }
    out
}

#[test]
fn without_any_one_rotor_the_other_five_make_the_hover_wrench_exactly() {
    let force = Vector3::new(0.0, 0.0, -weight_n());
    let moment = Vector3::zeros();
    let n_max = params().max_rotor_speed_rad_s();
    for config in [plain_config(), shipped_config()] {
        for rotor in 0..N {
            let mut a = allocator(&config);
            a.set_availability(&without(rotor))
                .expect("rank 6 without one rotor");
            let out = settled(&a, force, moment, [0.0; N]);
            assert_eq!(
                out.rotor_speed_rad_s[rotor],
                0.0,
                "rotor {} still spins",
                rotor + 1
            );
            assert_eq!(out.excluded_rotor_mask, 1 << rotor);
            assert!(!out.wrench_saturated, "{out:?}");
            assert_limits(&out);
            assert_honest(&out);
            // Independently: what the commanded speeds and tilts make.
            let w = produced(&out);
            let err = wrench_error(&w, &force, &moment);
            assert!(
                err < 1e-6 * weight_n(),
                "rotor {} out: error {err} N",
                rotor + 1
            );
            // Feasible with margin: no rotor at its limit, five carry more than a sixth each.
            for i in (0..N).filter(|&i| i != rotor) {
                let s = out.rotor_speed_rad_s[i];
                assert!(s > 0.0 && s < n_max, "rotor {}: {s}", i + 1);
            }
        }
    }
}

#[test]
fn without_any_one_rotor_random_attainable_wrenches_are_made_or_honestly_reduced() {
    let mut rng = ChaCha8Rng::seed_from_u64(81);
    let geometry = RotorGeometry::new(&params());
    let mut exact = 0;
    for k in 0..600 {
        let rotor = k % N;
        let mut a = allocator(&shipped_config());
        a.set_availability(&without(rotor)).unwrap();
        let force = Vector3::new(0.0, 0.0, -weight_n()) + random_vector(&mut rng, 8.0);
        let moment = random_vector(&mut rng, 1.0);
        let out = settled(&a, force, moment, [0.0; N]);
        assert_eq!(out.rotor_speed_rad_s[rotor], 0.0);
        assert_limits(&out);
        let w = geometry.total_wrench(&out.rotor_speed_rad_s, &out.tilt_rad);
        assert!((w.force_n - out.achieved_force_body_n).norm() < 1e-9 * (1.0 + w.force_n.norm()));
        if !out.wrench_saturated {
            assert!(
                wrench_error(&w, &force, &moment) < 1e-6 * weight_n(),
                "{out:?}"
            );
            exact += 1;
        }
    }
    // Ten inputs for six degrees of freedom: most of these are attainable with five rotors.
    assert!(exact > 500, "only {exact} of 600 made exactly");
}

#[test]
fn with_one_tilt_fixed_the_rotor_pushes_only_along_it_and_the_hover_wrench_is_made() {
    let force = Vector3::new(0.0, 0.0, -weight_n());
    let moment = Vector3::zeros();
    let geometry = RotorGeometry::new(&params());
    for rotor in 0..N {
        for stuck_rad in [0.0, 0.4, -0.9, 1.4] {
            let mut a = allocator(&shipped_config());
            a.set_availability(&fixed(rotor, stuck_rad))
                .expect("rank 6");
            let mut start = [0.0; N];
            start[rotor] = stuck_rad;
            let mut measured = start;
            let mut out = a.allocate(force, moment, &measured).unwrap();
            for _ in 0..20 {
                measured = out.tilt_rad;
                measured[rotor] = stuck_rad; // it does not move
                out = a.allocate(force, moment, &measured).unwrap();
            }
            assert_eq!(
                out.tilt_rad[rotor], stuck_rad,
                "a fixed tilt is sent its reading"
            );
            assert_eq!(out.fixed_tilt_mask, 1 << rotor);
            assert_limits(&out);
            let w = geometry.total_wrench(&out.rotor_speed_rad_s, &measured);
            let err = wrench_error(&w, &force, &moment);
            assert!(
                err < 1e-6 * weight_n(),
                "tilt {} at {stuck_rad}: error {err} N",
                rotor + 1
            );
            assert!(
                out.rotor_speed_rad_s[rotor] > 0.0,
                "its speed is still used"
            );
        }
    }
}

#[test]
fn a_fixed_tilt_that_would_have_to_pull_is_left_out_and_the_others_make_the_wrench() {
    // Stuck pointing down (π): at hover it would have to pull.
    let force = Vector3::new(0.0, 0.0, -weight_n());
    let mut a = allocator(&shipped_config());
    a.set_availability(&fixed(2, std::f64::consts::PI)).unwrap();
    let mut measured = [0.0; N];
    measured[2] = std::f64::consts::PI;
    let mut out = a.allocate(force, Vector3::zeros(), &measured).unwrap();
    for _ in 0..20 {
        measured = out.tilt_rad;
        measured[2] = std::f64::consts::PI;
        out = a.allocate(force, Vector3::zeros(), &measured).unwrap();
    }
    assert_eq!(out.rotor_speed_rad_s[2], 0.0);
    assert_eq!(out.excluded_rotor_mask, 1 << 2);
    let w = RotorGeometry::new(&params()).total_wrench(&out.rotor_speed_rad_s, &measured);
    assert!(wrench_error(&w, &force, &Vector3::zeros()) < 1e-6 * weight_n());
}

#[test]
fn a_set_too_weak_to_fly_is_refused_and_the_previous_one_kept() {
    let mut a = allocator(&shipped_config());
    // Any two rotors out, or up to three tilts fixed at 0: still flown.
    for i in 0..N {
        for j in (i + 1)..N {
            let two_out = Availability {
                excluded_mask: (1 << i) | (1 << j),
                ..Availability::ALL
            };
            a.set_availability(&two_out).expect("two rotors out");
        }
    }
    let mut three = Availability::ALL;
    three.fixed_mask = 0b000111;
    a.set_availability(&three).expect("three tilts fixed");
    // Four or six tilts fixed near 0 (drives not ready at start-up, readings stale): rank 6
    // but the free rotors would have to make the lateral force alone. Refused, and the
    // allocator keeps the set it had.
    for mask in [0b001111, 0b111111] {
        let mut many = Availability::ALL;
        many.fixed_mask = mask;
        many.fixed_tilt_rad = [0.01, -0.01, 0.01, 0.02, -0.01, 0.0];
        let e = a.set_availability(&many).unwrap_err();
        assert!(matches!(e, SolverBuildError::IllConditioned { .. }), "{e}");
        assert_eq!(a.availability(), three);
    }
}

#[test]
fn availability_back_to_all_restores_the_six_rotor_allocation_exactly() {
    let force = Vector3::new(1.0, -0.5, -weight_n());
    let moment = Vector3::new(0.1, 0.0, -0.05);
    let mut a = allocator(&shipped_config());
    let before = a.allocate(force, moment, &[0.1; N]).unwrap();
    a.set_availability(&without(4)).unwrap();
    a.set_availability(&Availability::ALL).unwrap();
    assert_eq!(a.allocate(force, moment, &[0.1; N]).unwrap(), before);
}

// ---- detection ----

/// The ideal motor of vehicle.md, with its time constants scaled: n → c with tau.
fn motor(n: f64, c: f64, up_s: f64, down_s: f64, dt_s: f64) -> f64 {
    let tau = if c > n { up_s } else { down_s };
    c + (n - c) * (-dt_s / tau).exp()
}

fn healthy_tilts(tilt: [f64; N], stamp_ns: u64) -> TiltReadings {
    TiltReadings {
        tilt_rad: tilt,
        read_stamp_ns: [stamp_ns; N],
        report: [DriveReport::Ok; N],
    }
}

const DT_NS: u64 = 1_000_000;

/// Flies the monitor against motors with scaled time constants, one of which stops at
/// `stop_at_s`; returns when each rotor was found failed.
fn run_rotors(
    commands: impl Fn(u64, usize) -> f64,
    lag_scale: f64,
    stop: Option<(usize, f64)>,
    seconds: f64,
) -> [Option<f64>; N] {
    let p = params();
    let mut monitor = Monitor::new(&p, &shipped_config());
    let (up, down) = (
        p.rotor_time_constant_up_s * lag_scale,
        p.rotor_time_constant_down_s * lag_scale,
    );
    let mut speed = [0.0; N];
    let mut last: Option<([f64; N], [f64; N])> = None;
    let mut found = [None; N];
    let steps = (seconds * 1e3) as u64;
    for k in 0..steps {
        let t_ns = k * DT_NS;
        // The measurement of t_k: the motors' answer to the command of the cycle before.
        let out = monitor.observe(
            t_ns,
            Some(&RotorSpeeds {
                speed_rad_s: speed,
                stamp_ns: t_ns,
            }),
            &healthy_tilts([0.0; N], t_ns),
            last.as_ref(),
        );
        for (i, f) in found.iter_mut().enumerate() {
            if out.excluded_mask & (1 << i) != 0 && f.is_none() {
                *f = Some(t_ns as f64 * 1e-9);
            }
        }
        let cmd: [f64; N] = std::array::from_fn(|i| {
            if out.excluded_mask & (1 << i) != 0 {
                0.0
            } else {
                commands(k, i)
            }
        });
        for i in 0..N {
            let off = stop.is_some_and(|(r, at)| r == i && t_ns as f64 * 1e-9 >= at);
            speed[i] = motor(speed[i], if off { 0.0 } else { cmd[i] }, up, down, 1e-3);
        }
        last = Some((cmd, [0.0; N]));
    }
    found
}

fn hover_speed() -> f64 {
    (weight_n() / 6.0 / params().thrust_coefficient_n_s2_per_rad2).sqrt()
}

#[test]
fn a_rotor_that_stops_at_hover_is_found_within_its_time_constant_and_stays_failed() {
    let n = hover_speed();
    let found = run_rotors(|_, _| n, 1.0, Some((0, 1.0)), 3.0);
    let tau_down = params().rotor_time_constant_down_s;
    let tol = shipped_config().rotor_speed_tolerance_fraction;
    // Below the tolerance after −tau ln(1 − tol), then confirmed for one tau, ±1 cycle.
    let expected = 1.0 + 1e-3 - tau_down * (1.0 - tol).ln() + tau_down;
    let at = found[0].expect("rotor 1 found failed");
    assert!(
        (at - expected).abs() <= 2e-3,
        "found at {at} s, expected {expected} s"
    );
    assert_eq!(found[1..], [None; 5], "{found:?}");
}

#[test]
fn healthy_motors_up_to_the_tolerated_lag_are_never_failed_under_random_commands() {
    let n_max = params().max_rotor_speed_rad_s();
    let k = shipped_config().actuator_lag_tolerance_factor;
    let mut rng = ChaCha8Rng::seed_from_u64(82);
    // A new random command every 5–50 ms, anywhere in [0, n_max], including steps to 0.
    let mut table = vec![[0.0; N]; 4000];
    let mut current = [0.0; N];
    for row in table.iter_mut() {
        for c in current.iter_mut() {
            if rng.random_range(0..30) == 0 {
                *c = if rng.random_bool(0.2) {
                    0.0
                } else {
                    rng.random_range(0.0..n_max)
                };
            }
        }
        *row = current;
    }
    for scale in [1.0 / k * 1.01, 1.0, 0.99 * k] {
        let found = run_rotors(|t, i| table[t as usize][i], scale, None, 4.0);
        assert_eq!(found, [None; N], "time constants × {scale}");
    }
    // The same motors 1.5 times slower than tolerated are caught: the rule is not vacuous.
    let found = run_rotors(|t, i| table[t as usize][i], 1.5 * k, None, 4.0);
    assert!(found.iter().any(|f| f.is_some()), "{found:?}");
}

#[test]
fn a_rotor_commanded_zero_is_not_judged() {
    let n = hover_speed();
    // Rotor 2 commanded 0 throughout, and its (stopped) motor reads 0.
    let found = run_rotors(
        |_, i| if i == 1 { 0.0 } else { n },
        1.0,
        Some((1, 0.5)),
        2.0,
    );
    assert_eq!(found, [None; N]);
}

/// A tilt drive as vehicle.md models it (position loop into a rate-limited first-order
/// velocity loop), simulated with small Euler steps here.
fn drive(alpha: f64, rate: f64, target: f64, dt_s: f64) -> (f64, f64) {
    let p = params();
    let mut a = alpha;
    let mut r = rate;
    let sub = 20;
    let h = dt_s / sub as f64;
    for _ in 0..sub {
        let cmd = (p.tilt_position_gain_per_s * (target - a))
            .clamp(-p.max_tilt_rate_rad_s, p.max_tilt_rate_rad_s);
        r += (cmd - r) / p.tilt_time_constant_s * h;
        a += r * h;
    }
    (a, r)
}

/// Commands random tilt targets; tilt `stuck` stops moving at `stuck_at_s`. Returns the first
/// time each tilt was fixed.
fn run_tilts(
    seed: u64,
    step_every_ms: u32,
    stuck: Option<(usize, f64)>,
    seconds: f64,
) -> [Option<f64>; N] {
    let p = params();
    let mut monitor = Monitor::new(&p, &shipped_config());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut alpha, mut rate) = ([0.0; N], [0.0; N]);
    let mut target = [0.0; N];
    let mut last: Option<([f64; N], [f64; N])> = None;
    let mut found = [None; N];
    for k in 0..(seconds * 1e3) as u64 {
        let t_ns = k * DT_NS;
        let t_s = t_ns as f64 * 1e-9;
        let out = monitor.observe(t_ns, None, &healthy_tilts(alpha, t_ns), last.as_ref());
        for (i, f) in found.iter_mut().enumerate() {
            if out.fixed_mask & (1 << i) != 0 && f.is_none() {
                *f = Some(t_s);
            }
        }
        for tg in target.iter_mut() {
            // Steps of up to 6 rad, and small dithering in between.
            if rng.random_range(0..step_every_ms) == 0 {
                *tg = rng.random_range(-3.0..3.0);
            } else {
                *tg += rng.random_range(-0.002..0.002);
            }
        }
        let cmd: [f64; N] = std::array::from_fn(|i| {
            if out.fixed_mask & (1 << i) != 0 {
                alpha[i]
            } else {
                target[i]
            }
        });
        for i in 0..N {
            if stuck.is_some_and(|(s, at)| s == i && t_s >= at) {
                rate[i] = 0.0;
                continue;
            }
            (alpha[i], rate[i]) = drive(alpha[i], rate[i], cmd[i], 1e-3);
        }
        last = Some(([hover_speed(); N], cmd));
    }
    found
}

#[test]
fn healthy_tilt_drives_following_random_steps_are_never_fixed() {
    // Steps every 0.3 s on average (faster than a 6 rad step can be followed) or every 1 s.
    for seed in 0..3 {
        for every_ms in [300, 1000] {
            let found = run_tilts(100 + seed, every_ms, None, 10.0);
            assert_eq!(found, [None; N], "seed {seed}, steps every {every_ms} ms");
        }
    }
}

#[test]
fn a_stuck_tilt_is_fixed_once_the_command_leaves_it() {
    let found = run_tilts(7, 1000, Some((2, 2.0)), 10.0);
    let at = found[2].expect("tilt 3 found stuck");
    assert!(at > 2.0 && at < 6.0, "{at}");
    // Only tilt 3; the others are healthy.
    for (i, f) in found.iter().enumerate() {
        if i != 2 {
            assert_eq!(*f, None, "tilt {}", i + 1);
        }
    }
}

#[test]
fn a_fault_flag_or_a_stale_reading_fixes_the_tilt_until_it_has_been_healthy_long_enough() {
    let config = shipped_config();
    let mut monitor = Monitor::new(&params(), &config);
    let cmd = ([hover_speed(); N], [0.2; N]);
    let readmit_ms = (config.tilt_readmit_s * 1e3) as u64;
    let stale_ms = (config.max_tilt_reading_age_s * 1e3) as u64;
    for k in 0..3000 + readmit_ms {
        let t = k * DT_NS;
        let mut tilts = healthy_tilts([0.2; N], t);
        // Tilt 4 times out from 1 s to 1.1 s; tilt 5's readings stop at 1.5 s for 0.2 s.
        if (1000..1100).contains(&k) {
            tilts.report[3] = DriveReport::Faulted("timeout");
        }
        if (1500..1700).contains(&k) {
            tilts.read_stamp_ns[4] = 1500 * DT_NS;
        }
        let out = monitor.observe(t, None, &tilts, Some(&cmd));
        let fixed_4 = out.fixed_mask & (1 << 3) != 0;
        let fixed_5 = out.fixed_mask & (1 << 4) != 0;
        assert_eq!(
            fixed_4,
            (1000..1100 + readmit_ms).contains(&k),
            "tilt 4 at {k} ms"
        );
        assert_eq!(
            fixed_5,
            (1501 + stale_ms..1700 + readmit_ms).contains(&k),
            "tilt 5 at {k} ms"
        );
        assert_eq!(out.excluded_mask, 0);
        if fixed_4 {
            assert_eq!(out.fixed_tilt_rad[3], 0.2);
            let reason = monitor.degraded_reason().unwrap();
            assert!(
                reason.starts_with("tilt 4") && reason.ends_with("fixed"),
                "{reason}"
            );
        }
    }
    assert_eq!(monitor.degraded_reason(), None);
}

#[test]
fn a_reading_that_is_no_angle_excludes_that_rotor_and_the_others_still_fly() {
    let config = shipped_config();
    let mut monitor = Monitor::new(&params(), &config);
    let mut a = allocator(&config);
    let force = Vector3::new(0.0, 0.0, -weight_n());
    let geometry = RotorGeometry::new(&params());
    for (bad, value) in [(5, f64::NAN), (0, 2.0 * std::f64::consts::TAU), (3, 0.0)] {
        let mut tilts = healthy_tilts([0.0; N], 0);
        tilts.tilt_rad[bad] = value;
        if bad == 3 {
            tilts.report[3] = DriveReport::PositionUnknown("needs homing");
        }
        let out = monitor.observe(0, None, &tilts, None);
        assert_eq!(out.excluded_mask & (1 << bad), 1 << bad);
        a.set_availability(&out).unwrap();
        let mut measured = tilts.tilt_rad;
        measured[bad] = 0.0; // what the allocator's main gives an excluded rotor
        let mut alloc = a.allocate(force, Vector3::zeros(), &measured).unwrap();
        for _ in 0..20 {
            measured = alloc.tilt_rad;
            alloc = a.allocate(force, Vector3::zeros(), &measured).unwrap();
        }
        assert_eq!(alloc.rotor_speed_rad_s[bad], 0.0);
        let w = geometry.total_wrench(&alloc.rotor_speed_rad_s, &alloc.tilt_rad);
        assert!(wrench_error(&w, &force, &Vector3::zeros()) < 1e-6 * weight_n());
        monitor = Monitor::new(&params(), &config);
    }
}

#[test]
fn the_state_handed_over_makes_a_successor_judge_exactly_alike() {
    let p = params();
    let config = shipped_config();
    let mut a = Monitor::new(&p, &config);
    let mut speed = [0.0; N];
    let n = hover_speed();
    let mut last: Option<([f64; N], [f64; N])> = None;
    let mut b: Option<Monitor> = None;
    for k in 0..400u64 {
        let t = k * DT_NS;
        if k == 200 {
            let mut successor = Monitor::new(&p, &config);
            successor.restore(a.state());
            b = Some(successor);
        }
        let speeds = RotorSpeeds {
            speed_rad_s: speed,
            stamp_ns: t,
        };
        let tilts = healthy_tilts([0.0; N], t);
        let out_a = a.observe(t, Some(&speeds), &tilts, last.as_ref());
        if let Some(b) = b.as_mut() {
            assert_eq!(b.observe(t, Some(&speeds), &tilts, last.as_ref()), out_a);
            assert_eq!(b.state(), a.state());
        }
        for (i, s) in speed.iter_mut().enumerate() {
            let c = if i == 0 && k >= 250 { 0.0 } else { n };
            *s = motor(
                *s,
                c,
                p.rotor_time_constant_up_s,
                p.rotor_time_constant_down_s,
                1e-3,
            );
        }
        last = Some(([n; N], [0.0; N]));
    }
    assert_eq!(a.excluded_mask(), 1);
}
