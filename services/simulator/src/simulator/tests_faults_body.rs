//! Payload, wind and drag in the whole simulator, against closed forms computed here.

use nalgebra::{Matrix3, Vector3};
use voliro_vehicle::{VehicleParams, GRAVITY_M_S2, ROTOR_COUNT_USIZE as N};

use super::tests_faults_actuators::{command, hover_speed_rad_s, hovering, run};
use super::tests_flight::sim_with;
use super::*;
use crate::VehicleFault as F;

const MASS_KG: f64 = 3.2;
const RHO: f64 = 1.225;

/// The rotor speed at which six untilted rotors carry `mass_kg`.
fn hover_speed_for(mass_kg: f64) -> f64 {
    let mu = VehicleParams::voliro_2018().thrust_coefficient_n_s2_per_rad2;
    (mass_kg * GRAVITY_M_S2 / (N as f64 * mu)).sqrt()
}

fn spin_at(sim: &mut Simulator, speed: f64) {
    sim.state.actuators.rotor_speed_rad_s = [speed; N];
    sim.set_command(&command(speed, [0.0; N])).unwrap();
}

#[test]
fn a_payload_needs_the_hover_thrust_of_the_total_mass() {
    let dm = 0.8;
    let mut sim = hovering();
    sim.start_fault(
        1,
        F::Payload {
            extra_mass_kg: dm,
            cog_offset_m: [0.0, 0.0, 0.1],
        },
    )
    .unwrap();
    // At the old hover speed it sinks at g Δm / (m + Δm).
    let mut sinking = sim.clone();
    run(&mut sinking, 100);
    let expected = GRAVITY_M_S2 * dm / (MASS_KG + dm) * 0.1;
    let v = sinking.truth().velocity_m_s;
    assert!((v.z - expected).abs() < 1e-9, "{v}");
    // At the speed for (m + Δm) g it hovers; a payload straight below makes no moment.
    spin_at(&mut sim, hover_speed_for(MASS_KG + dm));
    let start = sim.truth();
    run(&mut sim, 1000);
    let t = sim.truth();
    assert!(
        (t.position_m - start.position_m).norm() < 1e-9,
        "{}",
        t.position_m
    );
    assert!(t.attitude.angle() < 1e-12);
}

#[test]
fn an_offset_payload_makes_the_moment_of_its_weight_and_turns_with_the_parallel_axis_inertia() {
    let (dm, r) = (0.6, Vector3::new(0.12, -0.05, 0.03));
    let mut sim = hovering();
    sim.start_fault(
        1,
        F::Payload {
            extra_mass_kg: dm,
            cog_offset_m: r.into(),
        },
    )
    .unwrap();
    let m = MASS_KG + dm;
    spin_at(&mut sim, hover_speed_for(m));
    // About the composite CoG c = Δm r / M the thrust T = M g at the rotor plane (at the
    // vehicle's CoG) makes (−c) × F, which is the payload's weight about the vehicle's CoG.
    let weight_moment = r.cross(&Vector3::new(0.0, 0.0, dm * GRAVITY_M_S2));
    let w = sim.wrench();
    assert!((w.force_n - Vector3::new(0.0, 0.0, -m * GRAVITY_M_S2)).norm() < 1e-9);
    assert!(
        (w.moment_n_m - weight_moment).norm() < 1e-12,
        "{} vs {weight_moment}",
        w.moment_n_m
    );
    // The inertia about the composite CoG, the other way round from the simulator's: the
    // payload about the vehicle's CoG, then Steiner back to the composite CoG.
    let steiner =
        |mass: f64, d: &Vector3<f64>| mass * (Matrix3::identity() * d.dot(d) - d * d.transpose());
    let c = dm * r / m;
    let j = VehicleParams::voliro_2018().inertia() + steiner(dm, &r) - steiner(m, &c);
    let expected_rate = j.try_inverse().unwrap() * weight_moment * 1e-3;
    sim.step();
    let rate = sim.truth().body_rate_rad_s;
    assert!(
        // ω × Jω, small after 1 ms, is all that differs.
        (rate - expected_rate).norm() < 1e-4 * expected_rate.norm(),
        "{rate} vs {expected_rate}"
    );
}

#[test]
fn the_body_frame_does_not_jump_when_a_payload_comes_or_goes_and_the_mocap_tracks_it() {
    let dm = 1.0;
    let mut sim = hovering();
    let before = sim.truth();
    sim.start_fault(
        5,
        F::Payload {
            extra_mass_kg: dm,
            cog_offset_m: [0.0, 0.0, 0.1],
        },
    )
    .unwrap();
    // The composite CoG is 24 mm below the vehicle's; the truth and the mocap are not.
    let c = dm * 0.1 / (MASS_KG + dm);
    assert!((sim.state().body.position_m.z - before.position_m.z - c).abs() < 1e-12);
    assert!((sim.truth().position_m - before.position_m).norm() < 1e-12);
    spin_at(&mut sim, hover_speed_for(MASS_KG + dm));
    run(&mut sim, 500);
    while let Some(pose) = sim.take_mocap() {
        let error = (pose.position_m - sim.truth().position_m).norm();
        assert!(error < 5e-3, "{error} m");
    }
    // Dropped: the vehicle alone at the heavier hover thrust climbs at (M/m − 1) g.
    let at_drop = sim.truth();
    assert!(sim.end_fault(5));
    assert!((sim.truth().position_m - at_drop.position_m).norm() < 1e-12);
    run(&mut sim, 100);
    let climb = -sim.truth().velocity_m_s.z;
    let expected = ((MASS_KG + dm) / MASS_KG - 1.0) * GRAVITY_M_S2 * 0.1;
    assert!((climb - expected).abs() < 1e-9, "{climb} vs {expected}");
}

#[test]
fn a_payload_that_would_put_the_cog_below_the_gear_is_refused_and_changes_nothing() {
    let mut sim = sim_with(|_| {});
    let e = sim
        .start_fault(
            1,
            F::Payload {
                extra_mass_kg: 10.0,
                cog_offset_m: [0.0, 0.0, 0.3],
            },
        )
        .unwrap_err();
    assert_eq!((e.fault, e.parameter), ("payload", "cog_offset_m"));
    assert_eq!(sim.active_faults().count(), 0);
    assert!(sim.faults.payload().is_none());
}

#[test]
fn a_steady_wind_on_a_vehicle_hovering_at_rest_pushes_with_half_rho_cda_v_squared() {
    let mut sim = hovering();
    let rotors = sim.wrench();
    let wind = Vector3::new(4.0, -3.0, 0.0);
    sim.start_fault(
        1,
        F::Wind {
            mean_m_s: wind.into(),
            turbulence_std_m_s: 0.0,
        },
    )
    .unwrap();
    // At rest, level, heading north: B's axes are W's, v_rel = −w, F = ½ ρ |w| C_dA w.
    let drag = sim.wrench().force_n - rotors.force_n;
    let cda = Vector3::from(sim.model().aero.drag_area_m2);
    let expected = 0.5 * RHO * wind.norm() * cda.component_mul(&wind);
    assert!((drag - expected).norm() < 1e-12, "{drag} vs {expected}");
    assert_eq!(sim.wrench().moment_n_m, rotors.moment_n_m);
    // Over 10 ms the horizontal velocity grows by drag / m (the drag shrinks by 0.1 % as
    // the vehicle picks up speed).
    run(&mut sim, 10);
    let dv = sim.truth().velocity_m_s.xy();
    let expected_dv = expected.xy() / MASS_KG * 0.01;
    assert!(
        (dv - expected_dv).norm() < 2e-3 * expected_dv.norm(),
        "{dv}"
    );
}

#[test]
fn falling_through_a_steady_wind_the_vehicle_drifts_with_it_at_the_terminal_speed() {
    let mut sim = sim_with(|c| c.initial_position_m = [0.0, 0.0, -3000.0]);
    sim.start_fault(
        1,
        F::Wind {
            mean_m_s: [5.0, 0.0, 0.0],
            turbulence_std_m_s: 0.0,
        },
    )
    .unwrap();
    run(&mut sim, 60_000);
    let cda_z = sim.model().aero.drag_area_m2[2];
    let terminal = (2.0 * MASS_KG * GRAVITY_M_S2 / (RHO * cda_z)).sqrt();
    let v = sim.truth().velocity_m_s;
    assert!(
        (v.z - terminal).abs() < 1e-6 * terminal,
        "{} vs {terminal}",
        v.z
    );
    assert!((v.x - 5.0).abs() < 1e-3 && v.y.abs() < 1e-12, "{v}");
    // Drag makes no moment: it fell level.
    assert!(sim.truth().attitude.angle() < 1e-12);
}

#[test]
fn without_a_wind_drag_acts_only_if_still_air_drag_is_configured() {
    let terminal_fall = |still_air_drag| {
        let mut sim = sim_with(|c| {
            c.initial_position_m = [0.0, 0.0, -10_000.0];
            c.aero.still_air_drag = still_air_drag;
        });
        run(&mut sim, 30_000);
        sim.truth().velocity_m_s.z
    };
    // Off (the default): free fall, 30 s at g.
    assert!((terminal_fall(false) - 30.0 * GRAVITY_M_S2).abs() < 1e-6);
    let cda_z = shipped_config_aero().drag_area_m2[2];
    let terminal = (2.0 * MASS_KG * GRAVITY_M_S2 / (RHO * cda_z)).sqrt();
    assert!((terminal_fall(true) - terminal).abs() < 1e-3, "{terminal}");
}

fn shipped_config_aero() -> crate::AeroConfig {
    super::tests_flight::shipped_config().aero
}

#[test]
fn when_the_wind_ends_the_air_is_still_again() {
    let mut sim = hovering();
    let mut twin = sim.clone();
    sim.start_fault(
        7,
        F::Wind {
            mean_m_s: [0.0, 6.0, -1.0],
            turbulence_std_m_s: 1.0,
        },
    )
    .unwrap();
    run(&mut sim, 300);
    assert!(sim.truth().velocity_m_s.norm() > 1e-3);
    assert!(sim.end_fault(7));
    // Still air, no still-air drag: the wrench is the rotors' alone, as in the twin.
    run(&mut sim, 1);
    run(&mut twin, 301);
    assert_eq!(sim.wrench(), twin.wrench());
}

#[test]
fn turbulence_moves_a_hovering_vehicle_and_repeats_bit_for_bit_for_a_seed() {
    let fly = |seed| {
        let mut config = super::tests_flight::shipped_config();
        config.initial_position_m = [0.0, 0.0, -2.0];
        let mut sim = Simulator::new(&VehicleParams::voliro_2018(), &config, seed).unwrap();
        spin_at(&mut sim, hover_speed_rad_s());
        sim.start_fault(
            1,
            F::Wind {
                mean_m_s: [3.0, 0.0, 0.0],
                turbulence_std_m_s: 1.5,
            },
        )
        .unwrap();
        run(&mut sim, 2000);
        sim.truth()
    };
    let (a, b, c) = (fly(1), fly(1), fly(2));
    assert_eq!(a, b);
    assert_ne!(a.velocity_m_s, c.velocity_m_s);
    // The mean wind alone would push along x only: the turbulence has y and z too.
    assert!(
        a.velocity_m_s.y.abs() > 1e-4 && a.velocity_m_s.z.abs() > 1e-4,
        "{:?}",
        a
    );
}
