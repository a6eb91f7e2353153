//! Test fixtures: a synthetic flight log and unique temporary directories.

use super::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A fresh, empty directory under the system temp dir, unique per process and call.
pub fn temp_dir(name: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("voliro-{name}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

pub fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// A 1 kHz flight of `cycles` cycles that pitches about body y to 180° and back (at the midpoint), with
/// random noise on every field so that the CSV round trip sees arbitrary bit patterns.
pub fn noisy_flip_log(cycles: usize, seed: u64) -> FlightLog {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut log = FlightLog::default();
    let n = cycles.max(2) as f64;
    for k in 0..cycles {
        let t_s = k as f64 * 1e-3;
        let phase = k as f64 / (n - 1.0);
        let pitch =
            std::f64::consts::FRAC_PI_2 * (1.0 - (2.0 * std::f64::consts::PI * phase).cos());
        let q_sp = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch);
        let q_gt = q_sp
            * UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
            ));
        let p_sp = [0.0, 0.0, -1.0];
        let mut noise3 = || -> [f64; 3] { std::array::from_fn(|_| rng.random_range(-0.02..0.02)) };
        let p_gt = {
            let e = noise3();
            [p_sp[0] + e[0], p_sp[1] + e[1], p_sp[2] + e[2]]
        };
        let scored = k >= cycles / 10;
        log.setpoint.push(SetpointRow {
            t_s,
            position_m: p_sp,
            attitude_q_wxyz: wxyz(&q_sp),
            scored,
            phase: 1,
            failsafe: 0,
            ..Default::default()
        });
        log.ground_truth.push(GroundTruthRow {
            t_s,
            position_m: p_gt,
            attitude_q_wxyz: wxyz(&q_gt),
            velocity_m_s: noise3(),
            body_rate_rad_s: noise3(),
            on_ground: k == 0,
            crashed: false,
            ..Default::default()
        });
        log.estimate.push(EstimateRow {
            t_s,
            position_m: noise3(),
            attitude_q_wxyz: wxyz(&q_gt),
            velocity_m_s: noise3(),
            gyro_bias_rad_s: noise3(),
            accel_bias_m_s2: noise3(),
            tracking: k % 7 != 0,
            status: (k % 6) as u32,
            position_var_m2: noise3().map(f64::abs),
            attitude_var_rad2: noise3().map(f64::abs),
        });
        let n_meas: [f64; 6] = std::array::from_fn(|_| rng.random_range(300.0..1200.0));
        let tilt_cmd: [f64; 6] =
            std::array::from_fn(|i| pitch * if i % 2 == 0 { 1.0 } else { -1.0 });
        log.actuators.push(ActuatorRow {
            t_s,
            commanded_rotor_speed_rad_s: n_meas.map(|v| v + 10.0),
            commanded_tilt_rad: tilt_cmd,
            measured_rotor_speed_rad_s: n_meas,
            measured_tilt_rad: tilt_cmd.map(|v| 0.9 * v),
            saturated_rotor_mask: if k % 5 == 0 { 0b100001 } else { 0 },
            failed_rotor_mask: if k > 40 { 0b1 } else { 0 },
            fixed_tilt_mask: if k % 3 == 0 { 0b100 } else { 0 },
        });
    }
    log
}
