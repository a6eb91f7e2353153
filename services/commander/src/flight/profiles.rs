//! The setpoint profiles of the phases the commander flies on its own: the landing (level,
//! then descend, slowing near the ground), the operator's take-off (a minimum-jerk climb) and
//! return to launch (a minimum-jerk straight line). Each gives position, velocity and acceleration that are each other's derivatives, so the
//! controllers' feed-forward never steps.

use nalgebra::{UnitQuaternion, Vector3};

use super::{FlightConfig, Pose};
use crate::trajectory::PoseSample;

/// The level attitude with the same heading: for the paper's zxy angles, the yaw is read off
/// the body y axis, which no pitch moves; at 90° roll, off the body x axis.
pub fn level_attitude(attitude: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let y_w = attitude * Vector3::y();
    let yaw_rad = if y_w.xy().norm() > 1e-3 {
        (-y_w.x).atan2(y_w.y)
    } else {
        let x_w = attitude * Vector3::x();
        x_w.y.atan2(x_w.x)
    };
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad)
}

/// A landing `t_s` after it began from `start`: first the attitude levels on a minimum-jerk
/// slerp at the mean rate `level_rate_rad_s`, holding the position; then the setpoint descends,
/// its speed rising to `land_speed_m_s` on a smoothstep ramp (so the acceleration feed-forward
/// starts at zero), and on for as long as the landing lasts.
///
/// The descent is fast down to `land_slow_height_m` above `ground_z_m` (where the vehicle
/// armed) and slow from there, as PX4's MPC_LAND_ALT: the touchdown at `land_slow_speed_m_s`
/// is an impulse the IMU must see within its range (0.1 m/s in a 1 ms sample is 100 m/s², the
/// accelerometer reads up to 157).
pub fn landing_sample(config: &FlightConfig, start: Pose, ground_z_m: f64, t_s: f64) -> PoseSample {
    let level = level_attitude(&start.attitude);
    let delta = start.attitude.inverse() * level;
    let angle_rad = delta.angle();
    let level_s = angle_rad / config.level_rate_rad_s;
    let (attitude, body_rate_rad_s) = if t_s < level_s {
        let tau = t_s / level_s;
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let ds = 30.0 * tau * tau * (1.0 - 2.0 * tau + tau * tau) / level_s;
        let axis = delta.axis().unwrap_or(Vector3::z_axis());
        // The slerp turns about one body axis: its body rate is that axis times the angle's
        // rate.
        (
            start.attitude * UnitQuaternion::from_axis_angle(&axis, s * angle_rad),
            axis.into_inner() * angle_rad * ds,
        )
    } else {
        (level, Vector3::zeros())
    };
    let descent_s = (t_s - level_s).max(0.0);
    // NED: the slow-down height above the ground the vehicle armed on.
    let fast_m = ((ground_z_m - config.land_slow_height_m) - start.position_m.z).max(0.0);
    let (down_m, speed_m_s, accel_m_s2) = descent_profile(config, fast_m, descent_s);
    PoseSample {
        position_m: start.position_m + Vector3::new(0.0, 0.0, down_m),
        velocity_m_s: Vector3::new(0.0, 0.0, speed_m_s),
        acceleration_m_s2: Vector3::new(0.0, 0.0, accel_m_s2),
        attitude,
        body_rate_rad_s,
        scored: false,
        finished: false,
        contact: None,
    }
}

/// A smoothstep change of speed from `from` to `to` over `ramp_s`, then `to` on: `t_s` into
/// it, the distance covered, the speed and the acceleration.
fn speed_ramp(from: f64, to: f64, ramp_s: f64, t_s: f64) -> (f64, f64, f64) {
    let x = (t_s / ramp_s).clamp(0.0, 1.0);
    let dv = to - from;
    // ∫₀ˣ (3u² − 2u³) du = x³ − x⁴/2.
    let distance = from * t_s.min(ramp_s)
        + dv * ramp_s * (x * x * x - 0.5 * x * x * x * x)
        + to * (t_s - ramp_s).max(0.0);
    (
        distance,
        from + dv * x * x * (3.0 - 2.0 * x),
        dv * 6.0 * x * (1.0 - x) / ramp_s,
    )
}

/// The descent `t_s` after it began: the distance down, the speed and the acceleration. The
/// speed ramps up to `land_speed_m_s`, cruises, and ramps down to `land_slow_speed_m_s` so
/// that the slow part begins after `fast_m`; a descent too short for the fast speed ramps to
/// a lower one.
pub fn descent_profile(config: &FlightConfig, fast_m: f64, t_s: f64) -> (f64, f64, f64) {
    let (slow, ramp_s) = (config.land_slow_speed_m_s, config.land_ramp_s);
    // Ramping up to v and down to the slow speed covers v r / 2 + (v + slow) r / 2.
    let peak = config
        .land_speed_m_s
        .min(fast_m / ramp_s - 0.5 * slow)
        .max(slow);
    let ramps_m = 0.5 * peak * ramp_s + 0.5 * (peak + slow) * ramp_s;
    let cruise_s = ((fast_m - ramps_m) / peak).max(0.0);
    if peak <= slow {
        return speed_ramp(0.0, slow, ramp_s, t_s);
    }
    if t_s < ramp_s {
        return speed_ramp(0.0, peak, ramp_s, t_s);
    }
    let up_m = 0.5 * peak * ramp_s;
    if t_s < ramp_s + cruise_s {
        return (up_m + peak * (t_s - ramp_s), peak, 0.0);
    }
    let (d, v, a) = speed_ramp(peak, slow, ramp_s, t_s - ramp_s - cruise_s);
    (up_m + peak * cruise_s + d, v, a)
}

/// A take-off `t_s` after it began at `start`: the position climbs (or descends) along z to
/// `target_z_m` on [`line_sample`]'s profile, the attitude stays. Returns the sample and
/// whether the climb is over.
pub fn climb_sample(start: Pose, target_z_m: f64, speed_m_s: f64, t_s: f64) -> (PoseSample, bool) {
    let target_m = Vector3::new(start.position_m.x, start.position_m.y, target_z_m);
    line_sample(start, target_m, speed_m_s, t_s)
}

/// A straight flight `t_s` after it began at `start` to `target_m` (a climb, a return to
/// launch), on a minimum-jerk profile whose peak speed is `speed_m_s`; the attitude stays.
/// Returns the sample and whether the flight is over.
///
/// Minimum jerk over T: p = p0 + Δ (10τ³ − 15τ⁴ + 6τ⁵), τ = t/T, peaks at 1.875 |Δ|/T in speed
/// and 5.77 |Δ|/T² in acceleration; T = 1.875 |Δ| / speed_m_s puts the peak speed where asked
/// (1.35 m at 0.5 m/s: 5.1 s, 0.31 m/s²).
pub fn line_sample(
    start: Pose,
    target_m: Vector3<f64>,
    speed_m_s: f64,
    t_s: f64,
) -> (PoseSample, bool) {
    let delta_m = target_m - start.position_m;
    let duration_s = 1.875 * delta_m.norm() / speed_m_s;
    let (position_m, velocity_m_s, acceleration_m_s2, done) =
        if duration_s <= 0.0 || t_s >= duration_s {
            (target_m, Vector3::zeros(), Vector3::zeros(), true)
        } else {
            let tau = t_s / duration_s;
            let (t2, t3) = (tau * tau, tau * tau * tau);
            let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
            let ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2) / duration_s;
            let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2) / (duration_s * duration_s);
            (
                start.position_m + delta_m * s,
                delta_m * ds,
                delta_m * dds,
                false,
            )
        };
    let sample = PoseSample {
        position_m,
        velocity_m_s,
        acceleration_m_s2,
        attitude: start.attitude,
        body_rate_rad_s: Vector3::zeros(),
        scored: false,
        finished: false,
        contact: None,
    };
    (sample, done)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::euler_zxy_to_quaternion;

    fn config() -> FlightConfig {
        toml::from_str::<crate::CommanderConfig>(include_str!("../../../../config/commander.toml"))
            .expect("the shipped commander.toml parses")
            .flight
    }

    #[test]
    fn the_descent_is_smooth_and_slows_where_it_should() {
        let c = config();
        let fast_m = 1.05;
        let dt = 1e-4;
        let mut slow_from_m = None;
        let mut previous = descent_profile(&c, fast_m, 0.0);
        assert_eq!(previous, (0.0, 0.0, 0.0));
        for k in 1..200_000 {
            let t = k as f64 * dt;
            let now = descent_profile(&c, fast_m, t);
            // Speed is the distance's derivative, acceleration the speed's.
            assert!(((now.0 - previous.0) / dt - 0.5 * (now.1 + previous.1)).abs() < 1e-6);
            assert!(((now.1 - previous.1) / dt - 0.5 * (now.2 + previous.2)).abs() < 1e-3);
            assert!(now.1 <= c.land_speed_m_s + 1e-12);
            if slow_from_m.is_none() && (now.1 - c.land_slow_speed_m_s).abs() < 1e-12 && t > 1.5 {
                slow_from_m = Some(now.0);
            }
            previous = now;
        }
        let slow_from_m = slow_from_m.expect("it reaches the slow speed");
        assert!((slow_from_m - fast_m).abs() < 1e-3, "{slow_from_m}");
        // A descent shorter than the ramps: never faster than it can slow from.
        let short = descent_profile(&c, 0.05, 10.0);
        assert!((short.1 - c.land_slow_speed_m_s).abs() < 1e-12);
    }

    #[test]
    fn the_climb_is_smooth_peaks_at_its_speed_and_ends_at_rest_on_its_height() {
        let start = Pose {
            position_m: Vector3::new(0.3, -0.2, -0.15),
            attitude: UnitQuaternion::identity(),
        };
        let dt = 1e-4;
        let (mut previous, _) = climb_sample(start, -1.15, 0.5, 0.0);
        let mut peak_m_s: f64 = 0.0;
        let mut t = dt;
        loop {
            let (now, done) = climb_sample(start, -1.15, 0.5, t);
            let dz = now.position_m.z - previous.position_m.z;
            let mean_v = 0.5 * (now.velocity_m_s.z + previous.velocity_m_s.z);
            assert!((dz / dt - mean_v).abs() < 1e-6, "at {t} s");
            let dv = now.velocity_m_s.z - previous.velocity_m_s.z;
            let mean_a = 0.5 * (now.acceleration_m_s2.z + previous.acceleration_m_s2.z);
            assert!((dv / dt - mean_a).abs() < 1e-5, "at {t} s");
            assert!(now.velocity_m_s.z <= 1e-12, "NED: a climb only goes up");
            assert_eq!(now.position_m.xy(), start.position_m.xy());
            peak_m_s = peak_m_s.max(-now.velocity_m_s.z);
            previous = now;
            if done {
                break;
            }
            t += dt;
        }
        assert!((previous.position_m.z + 1.15).abs() < 1e-12);
        assert!(previous.velocity_m_s.norm() < 1e-12);
        assert!((peak_m_s - 0.5).abs() < 1e-3, "{peak_m_s}");
        assert!((t - 1.875 * 1.0 / 0.5).abs() < 2.0 * dt, "{t} s");
    }

    #[test]
    fn a_straight_flight_is_smooth_stays_on_its_line_and_ends_at_rest_on_its_target() {
        let start = Pose {
            position_m: Vector3::new(0.5, -0.3, -1.2),
            attitude: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4),
        };
        let target = Vector3::new(-0.1, 0.2, -1.2);
        let line = (target - start.position_m).normalize();
        let dt = 1e-4;
        let (mut previous, _) = line_sample(start, target, 0.5, 0.0);
        let mut peak_m_s: f64 = 0.0;
        let mut t = dt;
        loop {
            let (now, done) = line_sample(start, target, 0.5, t);
            // Each the other's derivative (up to the step that lands on the target, which
            // the end's own checks below cover).
            if !done {
                let dp = (now.position_m - previous.position_m) / dt;
                assert!((dp - 0.5 * (now.velocity_m_s + previous.velocity_m_s)).norm() < 1e-6);
                let dv = (now.velocity_m_s - previous.velocity_m_s) / dt;
                let mean_a = 0.5 * (now.acceleration_m_s2 + previous.acceleration_m_s2);
                assert!((dv - mean_a).norm() < 1e-5, "at {t} s: {dv} vs {mean_a}");
            }
            // On the line from the start to the target, and the attitude kept.
            let off = now.position_m - start.position_m;
            assert!((off - line * off.dot(&line)).norm() < 1e-12, "at {t} s");
            assert_eq!(now.attitude, start.attitude);
            peak_m_s = peak_m_s.max(now.velocity_m_s.norm());
            previous = now;
            if done {
                break;
            }
            t += dt;
        }
        assert_eq!(previous.position_m, target);
        assert_eq!(previous.velocity_m_s, Vector3::zeros());
        assert!((peak_m_s - 0.5).abs() < 1e-3, "{peak_m_s}");
        let distance_m = (target - start.position_m).norm();
        assert!((t - 1.875 * distance_m / 0.5).abs() < 2.0 * dt, "{t} s");
    }

    #[test]
    fn levelling_keeps_the_heading() {
        for (yaw, roll, pitch) in [(0.7, 0.4, 1.2), (-2.0, -0.3, 3.0), (1.0, 0.0, -1.5)] {
            let q = euler_zxy_to_quaternion(yaw, roll, pitch);
            let level = level_attitude(&q);
            let expected = euler_zxy_to_quaternion(yaw, 0.0, 0.0);
            assert!(level.angle_to(&expected) < 1e-9, "{yaw} {roll} {pitch}");
        }
    }
}
