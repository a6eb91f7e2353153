use super::*;
use crate::flight_log::sample::{noisy_flip_log, temp_dir, wxyz};
use crate::flight_log::{
    read_csv_dir, write_csv_dir, ActuatorRow, EstimateRow, GroundTruthRow, SetpointRow,
};
use nalgebra::Vector3;

/// One cycle with the given setpoint and truth; the estimate equals the truth.
fn push_cycle(
    log: &mut FlightLog,
    t_s: f64,
    scored: bool,
    sp: ([f64; 3], UnitQuaternion<f64>),
    gt: ([f64; 3], UnitQuaternion<f64>),
) {
    log.setpoint.push(SetpointRow {
        t_s,
        position_m: sp.0,
        attitude_q_wxyz: wxyz(&sp.1),
        scored,
        phase: 1,
        failsafe: 0,
        ..Default::default()
    });
    log.ground_truth.push(GroundTruthRow {
        t_s,
        position_m: gt.0,
        attitude_q_wxyz: wxyz(&gt.1),
        velocity_m_s: [0.0; 3],
        body_rate_rad_s: [0.0; 3],
        on_ground: false,
        crashed: false,
        ..Default::default()
    });
    log.estimate.push(EstimateRow {
        t_s,
        position_m: gt.0,
        attitude_q_wxyz: wxyz(&gt.1),
        velocity_m_s: [0.0; 3],
        gyro_bias_rad_s: [0.0; 3],
        accel_bias_m_s2: [0.0; 3],
        tracking: true,
        status: 1,
        position_var_m2: [1e-6; 3],
        attitude_var_rad2: [1e-6; 3],
    });
    log.actuators.push(ActuatorRow {
        t_s,
        commanded_rotor_speed_rad_s: [500.0; 6],
        commanded_tilt_rad: [0.0; 6],
        measured_rotor_speed_rad_s: [500.0; 6],
        measured_tilt_rad: [0.0; 6],
        saturated_rotor_mask: 0,
        failed_rotor_mask: 0,
        fixed_tilt_mask: 0,
    });
}

fn rx(deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians())
}

/// 20 scored cycles at a tilted reference attitude; truth offset by 3 cm and rotated 2° about
/// body x. Five unscored cycles before them carry large errors that must not count.
fn offset_log() -> FlightLog {
    let q_sp = UnitQuaternion::from_euler_angles(0.3, 2.0, -1.0);
    let p_sp = [1.0, -2.0, -1.5];
    // (0.018, 0.024, 0) has norm 0.03 exactly in real numbers.
    let p_gt = [1.018, -1.976, -1.5];
    let mut log = FlightLog::default();
    for k in 0..25 {
        let t_s = 0.004 * f64::from(k) + 0.0005;
        if k < 5 {
            push_cycle(
                &mut log,
                t_s,
                false,
                (p_sp, q_sp),
                ([9.0, 9.0, 0.0], q_sp * rx(90.0)),
            );
        } else {
            push_cycle(&mut log, t_s, true, (p_sp, q_sp), (p_gt, q_sp * rx(2.0)));
        }
    }
    log
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn constant_offsets_give_their_rmse() {
    let m = compute(&offset_log()).expect("metrics");
    assert_eq!(m.scored_samples, 20);
    assert!(close(m.position_rmse_m, 0.03, 1e-12), "{m:?}");
    assert!(close(m.position_max_error_m, 0.03, 1e-12), "{m:?}");
    assert!(close(m.attitude_rmse_deg, 2.0, 1e-9), "{m:?}");
    assert!(close(m.attitude_max_error_deg, 2.0, 1e-9), "{m:?}");
    assert!(close(m.min_altitude_m, 1.5, 1e-12), "{m:?}");
    assert!(
        m.estimate_position_rmse_m < 1e-15 && m.estimate_attitude_rmse_deg < 1e-6,
        "{m:?}"
    );
    assert!(close(m.scored_start_s, 0.0205, 1e-15) && close(m.scored_end_s, 0.0965, 1e-15));
    // Every scored cycle is 3 cm off: the first of them (not an unscored one, 9 m off).
    assert_eq!(m.position_max_error_at_s, m.scored_start_s, "{m:?}");
    assert!(!m.crashed);
    assert_eq!(m.rotor_saturation_fraction, 0.0);
}

#[test]
fn rmse_is_not_the_mean() {
    // Half the scored cycles exact, half 4 cm off: RMSE √(0.5·0.04²) ≈ 0.0283, mean 0.02.
    let mut log = FlightLog::default();
    let q = UnitQuaternion::identity();
    for k in 0..10 {
        let dx = if k % 2 == 0 { 0.0 } else { 0.04 };
        push_cycle(
            &mut log,
            f64::from(k) * 1e-3,
            true,
            ([0.0; 3], q),
            ([dx, 0.0, 0.0], q),
        );
    }
    let m = compute(&log).expect("metrics");
    assert!(
        close(m.position_rmse_m, (0.5_f64 * 0.04 * 0.04).sqrt(), 1e-15),
        "{m:?}"
    );
    assert!(close(m.position_max_error_m, 0.04, 1e-15), "{m:?}");
    // The first of the equal largest errors: cycle 1, not a later one.
    assert_eq!(m.position_max_error_at_s, 1e-3, "{m:?}");
}

#[test]
fn estimate_saturation_and_crash_are_counted() {
    let mut log = offset_log();
    for (i, est) in log.estimate.iter_mut().enumerate() {
        est.position_m[2] += 0.01;
        let q_gt = unit_quaternion_wxyz(log.ground_truth[i].attitude_q_wxyz).expect("unit");
        est.attitude_q_wxyz =
            wxyz(&(q_gt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians())));
        // Each error exactly 1σ on its own axis, far beyond it on none: NEES 1 (per axis used).
        est.position_var_m2 = [1e-6, 1e-6, 1e-4];
        est.attitude_var_rad2 = [1e-6, 1e-6, 1f64.to_radians().powi(2)];
    }
    // Saturation on 5 of the 20 scored cycles, plus on unscored ones that must not count.
    for (i, act) in log.actuators.iter_mut().enumerate() {
        if i < 5 || i % 4 == 0 {
            act.saturated_rotor_mask = 1 << (i % 6);
        }
    }
    log.ground_truth[1].crashed = true; // unscored: still a crash
    let m = compute(&log).expect("metrics");
    assert!(close(m.estimate_position_rmse_m, 0.01, 1e-12), "{m:?}");
    assert!(close(m.estimate_attitude_rmse_deg, 1.0, 1e-9), "{m:?}");
    assert!(close(m.estimate_position_nees, 1.0, 1e-9), "{m:?}");
    assert!(close(m.estimate_attitude_nees, 1.0, 1e-9), "{m:?}");
    assert!(
        close(m.rotor_saturation_fraction, 5.0 / 20.0, 1e-15),
        "{m:?}"
    );
    assert!(m.crashed);
}

#[test]
fn missing_truth_row_is_an_error_naming_t() {
    let mut log = offset_log();
    let removed = log.ground_truth.remove(12);
    let err = compute(&log).expect_err("missing join");
    assert_eq!(
        err,
        MetricsError::MissingRow {
            stream: Stream::GroundTruth,
            t_s: removed.t_s
        }
    );
    assert!(err.to_string().contains(&removed.t_s.to_string()), "{err}");

    let mut log = offset_log();
    log.actuators.pop();
    assert!(matches!(
        compute(&log),
        Err(MetricsError::MissingRow {
            stream: Stream::Actuators,
            ..
        })
    ));
}

#[test]
fn bad_inputs_are_refused() {
    let mut log = offset_log();
    log.ground_truth[10].position_m[1] = f64::NAN;
    assert!(matches!(
        compute(&log),
        Err(MetricsError::NonFiniteValue {
            stream: Stream::GroundTruth,
            field: "position_m",
            ..
        })
    ));

    let mut log = offset_log();
    log.estimate[7].t_s = log.estimate[6].t_s;
    assert!(matches!(
        compute(&log),
        Err(MetricsError::NotInTimeOrder {
            stream: Stream::Estimate,
            ..
        })
    ));

    let mut log = offset_log();
    log.setpoint[8].attitude_q_wxyz = [0.0; 4];
    assert!(matches!(
        compute(&log),
        Err(MetricsError::BadAttitude {
            stream: Stream::Setpoint,
            ..
        })
    ));

    let mut log = offset_log();
    log.setpoint.iter_mut().for_each(|r| r.scored = false);
    assert_eq!(compute(&log), Err(MetricsError::NoScoredSamples));
}

#[test]
fn flip_reaches_180_and_returns() {
    let m = compute(&noisy_flip_log(2001, 11)).expect("metrics");
    // Truth = setpoint ⊗ (≤ 0.017 rad random rotation), setpoint peaks at exactly 180°.
    assert!(close(m.max_pitch_deg, 180.0, 1.0), "{m:?}");
    assert!(close(m.final_pitch_deg, 0.0, 1.0), "{m:?}");
    assert!(m.pitch_reached_and_returned(180.0, 1.0));
    assert!(!m.pitch_reached_and_returned(90.0, 1.0));
}

#[test]
fn metrics_from_csv_agree_and_serialize() {
    let log = noisy_flip_log(300, 12);
    let dir = temp_dir("metrics-csv");
    write_csv_dir(&log, &dir).expect("write");
    let from_csv = compute(&read_csv_dir(&dir).expect("read")).expect("metrics");
    assert_eq!(from_csv, compute(&log).expect("metrics"));
    let json = serde_json::to_value(&from_csv).expect("json");
    assert_eq!(json["scored_samples"], 270);
    assert!(json["position_rmse_m"]
        .as_f64()
        .is_some_and(|v| v > 0.0 && v < 0.04));
    let _ = std::fs::remove_dir_all(&dir);
}
