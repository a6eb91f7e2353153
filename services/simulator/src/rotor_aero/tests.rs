use nalgebra::{UnitQuaternion, Vector3};
use voliro_vehicle::{RotorGeometry, VehicleParams, GRAVITY_M_S2, ROTOR_COUNT_USIZE as N};

use super::*;

const RHO: f64 = 1.225;

fn all_on() -> RotorAeroConfig {
    RotorAeroConfig {
        inflow: true,
        wake_interference: true,
        gyroscopic_moment: true,
        ..RotorAeroConfig::default()
    }
}

fn model() -> RotorAero {
    RotorAero::new(&VehicleParams::voliro_2018(), &all_on(), RHO).unwrap()
}

fn hover_speed_rad_s() -> f64 {
    let p = VehicleParams::voliro_2018();
    (p.mass_kg * GRAVITY_M_S2 / (N as f64 * p.thrust_coefficient_n_s2_per_rad2)).sqrt()
}

#[test]
fn in_still_air_the_rotor_makes_exactly_vehicle_toml_s_thrust_and_torque() {
    let m = model();
    for n in [200.0, hover_speed_rad_s(), 1200.0] {
        let f = m.inflow(n, 0.0);
        assert!((f.thrust_factor - 1.0).abs() < 1e-12, "{f:?}");
        assert!((f.torque_factor - 1.0).abs() < 1e-12, "{f:?}");
        // Momentum theory's hover induced velocity, √(T / 2ρA), computed from the thrust.
        let p = VehicleParams::voliro_2018();
        let r = RotorAeroConfig::default().rotor_radius_m;
        let area = std::f64::consts::PI * r * r;
        let v_h = (p.thrust_coefficient_n_s2_per_rad2 * n * n / (2.0 * RHO * area)).sqrt();
        assert!(
            (f.induced_velocity_m_s - v_h).abs() < 1e-9 * v_h,
            "{f:?} vs {v_h}"
        );
    }
}

#[test]
fn the_inflow_solution_satisfies_momentum_theory_blade_elements_and_the_power_balance() {
    let m = model();
    let p = VehicleParams::voliro_2018();
    let r = m.config.rotor_radius_m;
    let area = std::f64::consts::PI * r * r;
    let n = hover_speed_rad_s();
    let hover = m.inflow(n, 0.0);
    let kappa = p.drag_coefficient_n_m_s2_per_rad2();
    // Profile power at hover: shaft power minus the ideal induced power T v_h.
    let thrust0 = p.thrust_coefficient_n_s2_per_rad2 * n * n;
    let profile_power = kappa * n * n * n - thrust0 * hover.induced_velocity_m_s;
    assert!(profile_power > 0.0);
    for climb in [-2.0, -0.5, 0.3, 1.0, 3.0, 6.0] {
        let f = m.inflow(n, climb);
        let thrust = f.thrust_factor * thrust0;
        let v_i = f.induced_velocity_m_s;
        // Momentum: T = 2 ρ A (V_c + v_i) v_i.
        let momentum = 2.0 * RHO * area * (climb + v_i) * v_i;
        assert!(
            (thrust - momentum).abs() < 1e-9 * thrust0,
            "{climb}: {thrust} vs {momentum}"
        );
        // Energy: the shaft power Q n goes into the flow, T (V_c + v_i), and the profile
        // drag, which at a fixed speed does not depend on the climb.
        let shaft = f.torque_factor * kappa * n * n * n;
        let into_flow = thrust * (climb + v_i);
        assert!(
            (shaft - into_flow - profile_power).abs() < 1e-9 * shaft,
            "{climb}: {shaft} vs {into_flow} + {profile_power}"
        );
        // Climbing costs thrust, descending gains it.
        assert_eq!(f.thrust_factor < 1.0, climb > 0.0, "{climb}: {f:?}");
    }
}

#[test]
fn the_thrust_slope_matches_the_first_order_formula_by_finite_differences() {
    let m = model();
    let n = hover_speed_rad_s();
    let v_h = m.hover_induced_velocity_m_s(n);
    let h = 1e-4;
    let slope_fd = (m.inflow(n, h).thrust_factor - m.inflow(n, -h).thrust_factor) / (2.0 * h / v_h);
    let slope = m.first_order_thrust_slope();
    assert!((slope_fd - slope).abs() < 1e-6, "{slope_fd} vs {slope}");
    // The docs' figure: −k/(1+k) with k = 0.49 for the shipped rotor, 4.6 % at 1 m/s.
    assert!((slope + 0.329).abs() < 0.005, "{slope}");
    let loss_1ms = 1.0 - m.inflow(n, 1.0).thrust_factor;
    assert!((loss_1ms - 0.046).abs() < 0.003, "{loss_1ms}");
}

#[test]
fn circle_overlap_matches_counting_grid_points() {
    let (r1, r2) = (0.08, 0.114);
    for d in [0.0, 0.02, 0.05, 0.1, 0.15, 0.19, 0.2] {
        let exact = circle_overlap_area(r1, r2, d);
        // Independently: count the points of a fine grid inside both circles.
        let step = 5e-4;
        let mut inside = 0u64;
        let mut x = -r1;
        while x <= r1 {
            let mut y = -r1;
            while y <= r1 {
                if x * x + y * y <= r1 * r1 && (x - d).powi(2) + y * y <= r2 * r2 {
                    inside += 1;
                }
                y += step;
            }
            x += step;
        }
        let counted = inside as f64 * step * step;
        assert!(
            (exact - counted).abs() < 2e-5,
            "d {d}: {exact} vs {counted}"
        );
    }
}

#[test]
fn untilted_rotors_never_interfere_and_a_tilted_rotor_s_wake_reaches_its_neighbour() {
    let m = model();
    let g = RotorGeometry::new(&VehicleParams::voliro_2018());
    let down = Vector3::z();
    for i in 0..N {
        for j in (0..N).filter(|&j| j != i) {
            assert_eq!(
                m.immersed_fraction(&g.hub_position_m[i], &down, &g.hub_position_m[j]),
                0.0
            );
        }
    }
    // Rotor 1 (azimuth 90°, hub (0, 0.3, 0), tilt axis y) tilted by −90°: z_R = −x, its wake
    // flows along −x. The hub of rotor 4 (azimuth 150°) lies 0.3 cos 30° = 0.26 m downstream
    // and 0.3 sin 30° = 0.15 m to the side: tube (R/√2) and disk (R) overlap.
    let z1 = g
        .rotor_frame(0, -std::f64::consts::FRAC_PI_2)
        .column(2)
        .into_owned();
    assert!((z1 + Vector3::x()).norm() < 1e-12, "{z1}");
    let f = m.immersed_fraction(&g.hub_position_m[0], &z1, &g.hub_position_m[3]);
    let r = m.config.rotor_radius_m;
    let expected = circle_overlap_area(r / 2f64.sqrt(), r, 0.15) / (std::f64::consts::PI * r * r);
    assert!(expected > 0.0);
    assert!((f - expected).abs() < 1e-9, "{f} vs {expected}");
    // Rotor 5 (azimuth 30°) is upstream.
    assert_eq!(
        m.immersed_fraction(&g.hub_position_m[0], &z1, &g.hub_position_m[4]),
        0.0
    );
}

#[test]
fn a_rotor_in_its_neighbours_wake_loses_thrust() {
    let params = VehicleParams::voliro_2018();
    let g = RotorGeometry::new(&params);
    let only_wake = RotorAeroConfig {
        wake_interference: true,
        ..RotorAeroConfig::default()
    };
    let m = RotorAero::new(&params, &only_wake, RHO).unwrap();
    let body = RigidBodyState::at_rest(Vector3::zeros(), UnitQuaternion::identity());
    let n = hover_speed_rad_s();
    // Rotor 1's wake along −x; rotor 4 tilted so that its axis leans the same way.
    let mut tilt = [0.0; N];
    tilt[0] = -std::f64::consts::FRAC_PI_2;
    tilt[3] = -1.0;
    let act = ActuatorReading {
        rotor_speed_rad_s: [n; N],
        tilt_rad: tilt,
        tilt_rate_rad_s: [0.0; N],
    };
    let z: Vec<Vector3<f64>> = (0..N)
        .map(|i| g.rotor_frame(i, tilt[i]).column(2).into_owned())
        .collect();
    let alignment = z[0].dot(&z[3]);
    assert!(alignment > 0.3, "{alignment}");
    let f = m.immersed_fraction(&g.hub_position_m[0], &z[0], &g.hub_position_m[3]);
    let v_i = m.hover_induced_velocity_m_s(n);
    let expected_thrust = m.inflow(n, f * 2.0 * v_i * alignment).thrust_factor
        * params.thrust_coefficient_n_s2_per_rad2
        * n
        * n;
    let with = m.rotor_wrench(
        &g,
        &Vector3::zeros(),
        &body,
        &Vector3::zeros(),
        &act,
        &tilt,
        &[1.0; N],
    );
    let healthy = g.total_wrench(&act.rotor_speed_rad_s, &tilt);
    // Only rotor 4 changes: the difference is its thrust deficit along its axis.
    let deficit = params.thrust_coefficient_n_s2_per_rad2 * n * n - expected_thrust;
    assert!(deficit > 0.01, "{deficit}");
    let expected_force = healthy.force_n + deficit * z[3];
    assert!(
        (with.force_n - expected_force).norm() < 1e-9,
        "{} vs {}",
        with.force_n,
        expected_force
    );
}

#[test]
fn with_every_effect_off_but_gyroscopic_the_wrench_is_the_geometry_s_in_still_air() {
    let params = VehicleParams::voliro_2018();
    let g = RotorGeometry::new(&params);
    let gyro_only = RotorAeroConfig {
        gyroscopic_moment: true,
        ..RotorAeroConfig::default()
    };
    let m = RotorAero::new(&params, &gyro_only, RHO).unwrap();
    let body = RigidBodyState::at_rest(Vector3::zeros(), UnitQuaternion::identity());
    let act = ActuatorReading {
        rotor_speed_rad_s: [800.0, 900.0, 1000.0, 700.0, 850.0, 950.0],
        tilt_rad: [0.3, -0.5, 1.0, 0.0, -1.2, 2.0],
        tilt_rate_rad_s: [0.0; N],
    };
    let w = m.rotor_wrench(
        &g,
        &Vector3::zeros(),
        &body,
        &Vector3::zeros(),
        &act,
        &act.tilt_rad,
        &[1.0; N],
    );
    let reference = g.total_wrench(&act.rotor_speed_rad_s, &act.tilt_rad);
    assert!((w.force_n - reference.force_n).norm() < 1e-12);
    assert!((w.moment_n_m - reference.moment_n_m).norm() < 1e-12);
}

#[test]
fn the_gyroscopic_moment_is_minus_the_rate_of_the_rotors_angular_momentum() {
    let params = VehicleParams::voliro_2018();
    let g = RotorGeometry::new(&params);
    let m = model();
    let j_r = m.config.rotor_inertia_kg_m2;
    let speeds = [800.0, 900.0, 1000.0, 700.0, 850.0, 950.0];
    let tilt0 = [0.3, -0.5, 1.0, 0.0, -1.2, 2.0];
    let tilt_rate = [7.85, -3.0, 0.0, 1.0, 5.0, -7.85];
    let omega = Vector3::new(0.7, -1.2, 0.4);
    let q0 = UnitQuaternion::from_euler_angles(0.2, -0.4, 1.0);
    // Independently: the rotors' angular momentum in W along the motion
    // (q(t) = q0 Exp(ω t), α(t) = α0 + α̇ t), differentiated numerically. The body feels
    // −dH/dt, expressed in B.
    let momentum_w = |t: f64| -> Vector3<f64> {
        let q = q0 * UnitQuaternion::from_scaled_axis(omega * t);
        (0..N)
            .map(|i| {
                let z = g
                    .rotor_frame(i, tilt0[i] + tilt_rate[i] * t)
                    .column(2)
                    .into_owned();
                q * (j_r * g.drag_sign[i] * speeds[i] * z)
            })
            .sum()
    };
    let h = 1e-6;
    let dh_dt_w = (momentum_w(h) - momentum_w(-h)) / (2.0 * h);
    let expected_b = q0.inverse_transform_vector(&(-dh_dt_w));
    let act = ActuatorReading {
        rotor_speed_rad_s: speeds,
        tilt_rad: tilt0,
        tilt_rate_rad_s: tilt_rate,
    };
    let z: [Vector3<f64>; N] =
        std::array::from_fn(|i| g.rotor_frame(i, tilt0[i]).column(2).into_owned());
    let got = m.gyroscopic_moment(&g, &omega, &act, &z);
    assert!((got - expected_b).norm() < 1e-7, "{got} vs {expected_b}");
}

#[test]
fn a_tilt_slewing_at_its_limit_in_hover_puts_the_issue_s_0_39_n_m_on_the_body() {
    let params = VehicleParams::voliro_2018();
    let g = RotorGeometry::new(&params);
    let m = model();
    let n = hover_speed_rad_s();
    let mut act = ActuatorReading {
        rotor_speed_rad_s: [0.0; N],
        tilt_rad: [0.0; N],
        tilt_rate_rad_s: [0.0; N],
    };
    act.rotor_speed_rad_s[0] = n;
    act.tilt_rate_rad_s[0] = params.max_tilt_rate_rad_s;
    let z: [Vector3<f64>; N] =
        std::array::from_fn(|i| g.rotor_frame(i, 0.0).column(2).into_owned());
    let moment = m.gyroscopic_moment(&g, &Vector3::zeros(), &act, &z).norm();
    // J n α̇ = 6e-5 × 782 × 7.85 = 0.37 N m at hover speed; the issue's 0.39 N m is the same
    // product at 828 rad/s, 6 % faster.
    let by_hand = 6.0e-5 * n * 7.85;
    assert!((moment - by_hand).abs() < 1e-12, "{moment} vs {by_hand}");
    assert!((moment - 0.39).abs() < 0.03, "{moment}");
    assert!((6.0e-5_f64 * 828.0 * 7.85 - 0.39).abs() < 0.001);
}

#[test]
fn bad_rotor_values_are_refused_by_key() {
    let mut c = all_on();
    c.rotor_radius_m = 0.0;
    assert_eq!(c.validate().unwrap_err().key, "rotor_aero.rotor_radius_m");
    let mut c = all_on();
    c.blade_solidity = 1.5;
    assert_eq!(c.validate().unwrap_err().key, "rotor_aero.blade_solidity");
    let mut c = all_on();
    c.rotor_inertia_kg_m2 = f64::NAN;
    assert_eq!(
        c.validate().unwrap_err().key,
        "rotor_aero.rotor_inertia_kg_m2"
    );
    // A rotor far too small for vehicle.toml's μ and κ: its induced torque alone exceeds κ n².
    let mut c = all_on();
    c.rotor_radius_m = 0.01;
    assert!(RotorAero::new(&VehicleParams::voliro_2018(), &c, RHO).is_err());
}
