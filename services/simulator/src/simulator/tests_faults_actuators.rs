//! Rotor and tilt faults in the whole simulator, against per-rotor wrenches computed here from
//! vehicle.md's formulas.

use nalgebra::Vector3;
use voliro_vehicle::{VehicleParams, GRAVITY_M_S2, ROTOR_COUNT_USIZE as N};

use super::tests_flight::sim_with;
use super::*;
use crate::body::BodyWrench;
use crate::VehicleFault as F;

/// mg / (6 mu) per rotor, level, untilted.
pub(super) fn hover_speed_rad_s() -> f64 {
    let p = VehicleParams::voliro_2018();
    (p.mass_kg * GRAVITY_M_S2 / (N as f64 * p.thrust_coefficient_n_s2_per_rad2)).sqrt()
}

pub(super) fn command(speed: f64, tilt_rad: [f64; N]) -> ActuatorInput {
    ActuatorInput {
        rotor_speed_rad_s: [speed; N],
        tilt_rad,
    }
}

/// Hovering at rest 3 m up, the rotors already at hover speed.
pub(super) fn hovering() -> Simulator {
    let mut sim = sim_with(|c| c.initial_position_m = [0.0, 0.0, -3.0]);
    let n = hover_speed_rad_s();
    sim.state.actuators.rotor_speed_rad_s = [n; N];
    sim.set_command(&command(n, [0.0; N])).unwrap();
    sim
}

pub(super) fn run(sim: &mut Simulator, steps: usize) {
    for _ in 0..steps {
        sim.step();
    }
}

/// Rotor `i`'s force and moment about the CoG (the vehicle's rotor plane is at its CoG):
/// F = −μ n² z_R, τ = −c κ n² z_R, z_R = cos α z_B − sin α (z_B × x_R).
fn rotor(i: usize, speed: f64, tilt: f64) -> BodyWrench {
    let p = VehicleParams::voliro_2018();
    let az = p.rotor_azimuth_deg[i].to_radians();
    let arm = Vector3::new(az.cos(), az.sin(), 0.0);
    let (s, c) = tilt.sin_cos();
    let z_r = c * Vector3::z() - s * Vector3::z().cross(&arm);
    let n2 = speed * speed;
    let force_n = -p.thrust_coefficient_n_s2_per_rad2 * n2 * z_r;
    let tau = -p.rotor_drag_sign[i] * p.drag_coefficient_n_m_s2_per_rad2() * n2 * z_r;
    BodyWrench {
        force_n,
        moment_n_m: (arm * p.arm_length_m).cross(&force_n) + tau,
    }
}

/// Σ weight(i) × rotor i's wrench at the readings, rotor i's tilt plus `offset(i)`.
fn wrench_of(
    act: &ActuatorReading,
    weight: impl Fn(usize) -> f64,
    offset: impl Fn(usize) -> f64,
) -> BodyWrench {
    (0..N).fold(BodyWrench::zero(), |acc, i| {
        let w = rotor(i, act.rotor_speed_rad_s[i], act.tilt_rad[i] + offset(i));
        BodyWrench {
            force_n: acc.force_n + weight(i) * w.force_n,
            moment_n_m: acc.moment_n_m + weight(i) * w.moment_n_m,
        }
    })
}

fn assert_wrench_eq(got: &BodyWrench, expected: &BodyWrench) {
    let scale = expected.force_n.norm().max(1.0);
    assert!(
        (got.force_n - expected.force_n).norm() < 1e-12 * scale,
        "force {} vs {}",
        got.force_n,
        expected.force_n
    );
    assert!(
        (got.moment_n_m - expected.moment_n_m).norm() < 1e-12 * scale,
        "moment {} vs {}",
        got.moment_n_m,
        expected.moment_n_m
    );
}

#[test]
fn a_rotor_turned_off_spins_down_with_tau_and_the_other_five_make_the_whole_wrench() {
    let mut sim = hovering();
    let n0 = hover_speed_rad_s();
    sim.start_fault(1, F::RotorOff { rotor: 3 }).unwrap();
    // 25 ms = τ_down: 1/e of the speed is left, whatever the command says.
    run(&mut sim, 25);
    let n = sim.actuators().rotor_speed_rad_s[2];
    assert!((n - n0 * (-1.0f64).exp()).abs() < 1e-9, "{n}");
    assert_eq!(sim.command().rotor_speed_rad_s[2], n0);
    // 20 τ: the thrust of rotor 3 is μ n² ≈ 1e-17 N.
    run(&mut sim, 475);
    let act = sim.actuators();
    let thrust_3 = VehicleParams::voliro_2018().thrust_coefficient_n_s2_per_rad2
        * act.rotor_speed_rad_s[2].powi(2);
    assert!(thrust_3 < 1e-12, "{thrust_3}");
    let five = wrench_of(&act, |i| if i == 2 { 0.0 } else { 1.0 }, |_| 0.0);
    assert_wrench_eq(&sim.wrench(), &five);
    // Five rotors at hover speed carry 5/6 of the weight, and rotor 3's missing moment
    // (its arm and its drag torque) is left over.
    assert!((five.force_n.z + 5.0 / 6.0 * 3.2 * GRAVITY_M_S2).abs() < 1e-9);
    assert!(five.moment_n_m.norm() > 0.1, "{}", five.moment_n_m);
}

#[test]
fn a_rotor_turned_on_again_spins_up_to_its_command() {
    let mut sim = hovering();
    sim.start_fault(4, F::RotorOff { rotor: 6 }).unwrap();
    run(&mut sim, 200);
    assert!(sim.actuators().rotor_speed_rad_s[5] < 0.01 * hover_speed_rad_s());
    assert!(sim.end_fault(4));
    assert_eq!(sim.active_faults().count(), 0);
    // 40 τ_up later it is back at the command.
    run(&mut sim, 500);
    let n = sim.actuators().rotor_speed_rad_s[5];
    assert!((n - hover_speed_rad_s()).abs() < 1e-6, "{n}");
}

#[test]
fn a_weak_rotor_keeps_its_speed_and_scales_its_thrust_and_drag_torque_exactly() {
    let tilts = [0.3, -0.2, 0.5, 0.0, 0.1, -0.4];
    let mut sim = hovering();
    sim.set_command(&command(hover_speed_rad_s(), tilts))
        .unwrap();
    run(&mut sim, 300);
    let mut twin = sim.clone();
    sim.start_fault(
        1,
        F::RotorWeak {
            rotor: 5,
            thrust_scale: 0.7,
        },
    )
    .unwrap();
    run(&mut sim, 10);
    run(&mut twin, 10);
    assert_eq!(sim.actuators(), twin.actuators());
    let act = sim.actuators();
    let expected = wrench_of(&act, |i| if i == 4 { 0.7 } else { 1.0 }, |_| 0.0);
    assert_wrench_eq(&sim.wrench(), &expected);
    assert_wrench_eq(&twin.wrench(), &wrench_of(&act, |_| 1.0, |_| 0.0));
}

#[test]
fn a_stuck_tilt_stays_put_while_commanded_and_moves_again_when_the_fault_ends() {
    let mut sim = sim_with(|_| {});
    sim.set_command(&command(0.0, [1.0; N])).unwrap();
    run(&mut sim, 60);
    sim.start_fault(9, F::TiltStuck { rotor: 2 }).unwrap();
    let stuck_at = sim.actuators().tilt_rad[1];
    assert!(
        stuck_at > 0.1 && stuck_at < 0.9,
        "caught mid-slew: {stuck_at}"
    );
    for _ in 0..1000 {
        sim.step();
        assert_eq!(sim.actuators().tilt_rad[1], stuck_at);
        assert_eq!(sim.actuators().tilt_rate_rad_s[1], 0.0);
    }
    assert!((sim.actuators().tilt_rad[0] - 1.0).abs() < 1e-6);
    assert!(sim.end_fault(9));
    run(&mut sim, 1000);
    assert!((sim.actuators().tilt_rad[1] - 1.0).abs() < 1e-6);
}

#[test]
fn a_slow_tilt_slews_at_the_scaled_rate_limit_and_follows_the_healthy_one_in_stretched_time() {
    let scale = 0.25;
    let mut sim = sim_with(|_| {});
    sim.start_fault(
        2,
        F::TiltSlow {
            rotor: 1,
            rate_scale: scale,
        },
    )
    .unwrap();
    sim.set_command(&command(0.0, [3.0; N])).unwrap();
    let limit = sim.model().actuators.max_tilt_rate_rad_s;
    let (mut slow, mut healthy) = (Vec::new(), Vec::new());
    for _ in 0..2400 {
        sim.step();
        slow.push(sim.actuators().tilt_rad[0]);
        healthy.push(sim.actuators().tilt_rad[1]);
        let rate = sim.actuators().tilt_rate_rad_s[0];
        assert!(rate <= scale * limit + 1e-12, "{rate}");
    }
    // Slewing, once the velocity loop has settled (10 of its time constants), rotor 1 moves at
    // a quarter of the rate limit, the others at the limit.
    let slew_slow = (slow[1199] - slow[799]) / 0.4;
    let slew_healthy = (healthy[299] - healthy[199]) / 0.1;
    assert!(
        (slew_slow - scale * limit).abs() < 1e-4 * limit,
        "{slew_slow}"
    );
    assert!(
        (slew_healthy - limit).abs() < 1e-4 * limit,
        "{slew_healthy}"
    );
    // Where the healthy tilt is at t, the slow one is at t / scale (up to the position
    // loop's hold over a substep, which differs between the two time scales).
    for k in [150, 300, 450, 599] {
        let (a, b) = (slow[(k + 1) * 4 - 1], healthy[k]);
        assert!((a - b).abs() < 2e-3, "at {k} ms: {a} vs {b}");
    }
}

#[test]
fn a_tilt_offset_turns_the_true_thrust_but_not_the_reading() {
    let mut sim = hovering();
    let mut twin = sim.clone();
    sim.start_fault(
        3,
        F::TiltOffset {
            rotor: 4,
            offset_rad: 0.2,
        },
    )
    .unwrap();
    run(&mut sim, 50);
    run(&mut twin, 50);
    assert_eq!(sim.actuators(), twin.actuators());
    let act = sim.actuators();
    let expected = wrench_of(&act, |_| 1.0, |i| if i == 3 { 0.2 } else { 0.0 });
    assert_wrench_eq(&sim.wrench(), &expected);
    // The body feels it, the drive does not: the two vehicles part.
    assert!((sim.truth().position_m - twin.truth().position_m).norm() > 1e-4);
}
