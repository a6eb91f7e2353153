//! The harder world in the whole simulator (`[wind]`, `[plant]` CoG and tilt errors,
//! `[rotor_aero]`, `[sensor_errors]`), against closed forms computed here.

use nalgebra::Vector3;
use voliro_vehicle::{VehicleParams, GRAVITY_M_S2, ROTOR_COUNT_USIZE as N};

use super::tests_faults_actuators::{command, hover_speed_rad_s, run};
use super::tests_flight::sim_with;
use super::*;
use crate::VehicleFault as F;

fn hovering_with(edit: impl FnOnce(&mut SimConfig)) -> Simulator {
    let mut sim = sim_with(|c| {
        c.initial_position_m = [0.0, 0.0, -3.0];
        edit(c);
    });
    let n = hover_speed_rad_s();
    sim.state.actuators.rotor_speed_rad_s = [n; N];
    sim.set_command(&command(n, [0.0; N])).unwrap();
    sim
}

#[test]
fn the_run_s_wind_is_the_wind_fault_s_model_from_the_start() {
    let wind = [3.0, -1.5, 0.2];
    let mut by_config = hovering_with(|c| c.wind.mean_m_s = wind);
    let mut by_fault = hovering_with(|_| {});
    by_fault
        .start_fault(
            1,
            F::Wind {
                mean_m_s: wind,
                turbulence_std_m_s: 0.0,
            },
        )
        .unwrap();
    assert_eq!(by_config.wrench(), by_fault.wrench());
    run(&mut by_config, 500);
    run(&mut by_fault, 500);
    let (a, b) = (by_config.truth(), by_fault.truth());
    assert!(
        (a.position_m - b.position_m).norm() < 1e-12,
        "{a:?} vs {b:?}"
    );
    // Drag ½ρ|w| C_dA w ≈ 0.25 N along x: about 0.04 m/s after 0.5 s.
    assert!(
        a.position_m.x > 0.0 && a.velocity_m_s.x > 0.02,
        "it drifts with the wind: {a:?}"
    );
    // The accelerometer feels the drag too: the same readings but for the noise stream, which
    // is the same (stream 0) in both.
    assert!((by_config.imu().accel_m_s2 - by_fault.imu().accel_m_s2).norm() < 1e-9);
}

#[test]
fn a_turbulent_run_wind_repeats_for_a_seed_and_leaves_the_sensor_noise_alone() {
    let gusty = |c: &mut SimConfig| {
        c.wind.mean_m_s = [2.0, 0.0, 0.0];
        c.wind.turbulence_std_m_s = 1.0;
    };
    let mut a = hovering_with(gusty);
    let mut b = hovering_with(gusty);
    let mut steady = hovering_with(|c| c.wind.mean_m_s = [2.0, 0.0, 0.0]);
    run(&mut a, 300);
    run(&mut b, 300);
    run(&mut steady, 300);
    assert_eq!(a.truth(), b.truth());
    assert_ne!(a.truth().position_m, steady.truth().position_m);
    // The gyro sees the same noise draws with and without turbulence: its bias walk and white
    // noise come from stream 0, untouched by the turbulence's stream.
    assert_eq!(a.imu_bias(), steady.imu_bias());
}

#[test]
fn a_cog_error_leaves_the_body_frame_where_configured_and_the_thrust_tips_the_vehicle() {
    let c = Vector3::new(0.02, -0.01, 0.01);
    let start = [0.5, -0.25, -3.0];
    let mut sim = hovering_with(|cfg| {
        cfg.plant.cog_offset_m = c.into();
        cfg.initial_position_m = start;
    });
    assert!((sim.truth().position_m - Vector3::from(start)).norm() < 1e-15);
    // The physics' CoG is c from the body frame; the untilted rotors' thrust −mg z_B acts at
    // the rotor plane (vehicle.toml: at the body frame's origin), −c from the true CoG:
    // M = (−c) × F.
    let p = VehicleParams::voliro_2018();
    let thrust = Vector3::new(0.0, 0.0, -p.mass_kg * GRAVITY_M_S2);
    let expected = (-c).cross(&thrust);
    let w = sim.wrench();
    assert!((w.force_n - thrust).norm() < 1e-9, "{}", w.force_n);
    assert!(
        (w.moment_n_m - expected).norm() < 1e-9,
        "{} vs {expected}",
        w.moment_n_m
    );
    // After 20 ms the body rate is J⁻¹ M t (the rate is still small: ω × Jω is negligible).
    run(&mut sim, 20);
    let rate = sim.truth().body_rate_rad_s;
    let jinv = p.inertia().try_inverse().unwrap();
    let expected_rate = jinv * expected * 0.02;
    assert!(
        (rate - expected_rate).norm() < 1e-3 * expected_rate.norm(),
        "{rate} vs {expected_rate}"
    );
}

#[test]
fn a_cog_error_starts_the_body_frame_on_the_ground_at_the_configured_height() {
    let sim = sim_with(|c| c.plant.cog_offset_m = [0.0, 0.0, 0.02]);
    let t = sim.truth();
    assert!((t.position_m.z + 0.15).abs() < 1e-15, "{}", t.position_m);
    assert!(t.on_ground);
}

#[test]
fn a_tilt_zero_error_turns_the_thrust_but_not_the_reading() {
    let offset = 0.1;
    let mut tilt_zero = [0.0; N];
    tilt_zero[2] = offset;
    let sim = hovering_with(|c| c.plant.tilt_zero_offset_rad = tilt_zero);
    let mut twin = hovering_with(|_| {});
    twin.start_fault(
        1,
        F::TiltOffset {
            rotor: 3,
            offset_rad: offset,
        },
    )
    .unwrap();
    assert_eq!(sim.actuators().tilt_rad, [0.0; N]);
    let (a, b) = (sim.wrench(), twin.wrench());
    assert!((a.force_n - b.force_n).norm() < 1e-12 && (a.moment_n_m - b.moment_n_m).norm() < 1e-12);
    assert!(a.force_n.x.abs() + a.force_n.y.abs() > 0.1, "{}", a.force_n);
}

#[test]
fn slower_motors_follow_their_commands_later() {
    let mut slow = sim_with(|c| c.plant.rotor_time_constant_scale = 2.0);
    let mut nominal = sim_with(|_| {});
    let cmd = command(1000.0, [0.0; N]);
    slow.set_command(&cmd).unwrap();
    nominal.set_command(&cmd).unwrap();
    // τ_up = 12.5 ms: after 12.5 ms the nominal rotor is at 1 − 1/e, the slowed one at 1 − e^−½.
    for _ in 0..12 {
        slow.step();
        nominal.step();
    }
    let tau_s = VehicleParams::voliro_2018().rotor_time_constant_up_s;
    let at = |scale: f64| 1000.0 * (1.0 - (-0.012 / (scale * tau_s)).exp());
    assert!((nominal.actuators().rotor_speed_rad_s[0] - at(1.0)).abs() < 1e-6);
    assert!((slow.actuators().rotor_speed_rad_s[0] - at(2.0)).abs() < 1e-6);
}

#[test]
fn a_hub_climbing_through_the_air_loses_thrust_with_the_inflow_model() {
    let mut sim = hovering_with(|c| c.rotor_aero.inflow = true);
    let still = sim.wrench();
    assert!((still.force_n.z + VehicleParams::voliro_2018().mass_kg * GRAVITY_M_S2).abs() < 1e-9);
    // Climbing at 1 m/s: every rotor loses the inflow model's fraction of its thrust.
    sim.state.body.velocity_m_s = Vector3::new(0.0, 0.0, -1.0);
    let climbing = sim.wrench();
    let rotor = crate::rotor_aero::RotorAero::new(
        &VehicleParams::voliro_2018(),
        &crate::rotor_aero::RotorAeroConfig {
            inflow: true,
            ..Default::default()
        },
        1.225,
    )
    .unwrap();
    let factor = rotor.inflow(hover_speed_rad_s(), 1.0).thrust_factor;
    assert!(factor < 0.97);
    assert!(
        (climbing.force_n.z - factor * still.force_n.z).abs() < 1e-9,
        "{}",
        climbing.force_n
    );
}

#[test]
fn sensor_errors_change_the_readings_not_the_physics_and_repeat_for_a_seed() {
    let errors = |c: &mut SimConfig| {
        c.sensor_errors.imu_outlier_probability = 0.05;
        c.sensor_errors.imu_outlier_accel_std_m_s2 = 10.0;
        c.sensor_errors.mocap_outlier_probability = 0.5;
        c.sensor_errors.mocap_outlier_std_m = 0.1;
    };
    let mut a = hovering_with(errors);
    let mut b = hovering_with(errors);
    let mut clean = hovering_with(|_| {});
    let (mut imu_differs, mut mocap_differs) = (0, 0);
    for _ in 0..2000 {
        a.step();
        b.step();
        clean.step();
        assert_eq!(a.imu(), b.imu());
        imu_differs += usize::from(a.imu() != clean.imu());
        while let (Some(pa), Some(pc)) = (a.take_mocap(), clean.take_mocap()) {
            assert_eq!(Some(pa), b.take_mocap());
            mocap_differs += usize::from((pa.position_m - pc.position_m).norm() > 1e-9);
        }
    }
    assert_eq!(a.truth(), clean.truth(), "the physics is untouched");
    let (imu_outliers, mocap_outliers) = a.sensor_outlier_counts();
    assert_eq!(imu_differs as u64, imu_outliers);
    // The last outlier may still be in flight (30 ms of latency) when the loop ends.
    assert!(
        mocap_differs as u64 <= mocap_outliers && mocap_differs as u64 + 1 >= mocap_outliers,
        "{mocap_differs} delivered of {mocap_outliers}"
    );
    assert!(
        imu_outliers > 50 && mocap_outliers > 3,
        "{imu_outliers} {mocap_outliers}"
    );
}
