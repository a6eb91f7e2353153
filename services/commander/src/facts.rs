//! What the commander reads off the bus besides the estimate and health: the newest tilt-drive
//! readings and the ESC bridge's view of the flight-controller link for the pre-arm checks,
//! judged into a reason or none ([`crate::StackFacts`]; only with hardware: a stack without the
//! drivers never asks), and the IMU with the rotors' measured force for the ground-contact
//! detector ([`crate::InertialView`]).

use nalgebra::Vector3;
use voliro_runtime::prelude::interfaces::{
    ActuatorCommand, DriveFault, EscStatus, ImuSample, TiltState,
};

use crate::InertialView;

/// A measured rotor force older than this is not paired with an IMU sample, s: the allocator
/// measures every 1 ms cycle.
pub const MAX_MEASURED_FORCE_AGE_S: f64 = 0.05;

/// A driver's newest status older than this (on the stack clock) is not trusted, s: both
/// publish at tens of Hz.
pub const MAX_DRIVER_STATUS_AGE_S: f64 = 0.5;

/// A command older than this says nothing about the rotors now, s.
pub const MAX_COMMAND_AGE_S: f64 = 1.0;

/// A rotor commanded faster than this is turning, rad/s (idle is 0).
pub const TURNING_RAD_S: f64 = 1.0;

fn age_s(now_ns: u64, stamp_ns: u64) -> f64 {
    now_ns.saturating_sub(stamp_ns) as f64 * 1e-9
}

/// The tilt drives are homed and not faulted, per their newest reading at `now_ns`.
pub fn drives_not_ready(newest: Option<&TiltState>, now_ns: u64) -> Option<String> {
    let Some(t) = newest else {
        return Some("no tilt-drive reading yet".into());
    };
    let age = age_s(now_ns, t.header.stamp_ns);
    if age > MAX_DRIVER_STATUS_AGE_S {
        return Some(format!("the newest tilt-drive reading is {age:.2} s old"));
    }
    t.fault
        .iter()
        .enumerate()
        .find(|(_, f)| **f != DriveFault::None)
        .map(|(i, f)| match f {
            DriveFault::NeedsHoming => format!("tilt drive {} is not homed", i + 1),
            other => format!("tilt drive {} is faulted: {other:?}", i + 1),
        })
}

/// The flight controller's link is up, per the ESC bridge's newest status at `now_ns`.
pub fn fc_link_down(newest: Option<&EscStatus>, now_ns: u64) -> Option<String> {
    let Some(s) = newest else {
        return Some("no word from the ESC bridge yet".into());
    };
    let age = age_s(now_ns, s.header.stamp_ns);
    if age > MAX_DRIVER_STATUS_AGE_S {
        return Some(format!("the ESC bridge's newest status is {age:.2} s old"));
    }
    (s.link_alive == 0).then(|| {
        format!(
            "the flight controller's link is down (last heartbeat {} ms ago)",
            s.heartbeat_age_ms
        )
    })
}

/// The newest actuator command at `now_ns` turns a rotor: the vehicle may be flying.
pub fn rotors_turning(newest: Option<&ActuatorCommand>, now_ns: u64) -> bool {
    newest.is_some_and(|c| {
        age_s(now_ns, c.header.cycle_stamp_ns) <= MAX_COMMAND_AGE_S
            && c.rotor_speed_rad_s.iter().any(|n| *n > TURNING_RAD_S)
    })
}

/// The IMU's `sample` with the rotors' force as the newest command measured it, if that
/// measurement is fresh at the sample's instant.
pub fn inertial_view(sample: &ImuSample, newest: Option<&ActuatorCommand>) -> Option<InertialView> {
    let c = newest?;
    let stamp_ns = sample.sample_stamp_ns;
    let fresh = c.measured_wrench_stamp_ns != 0
        && age_s(stamp_ns, c.measured_wrench_stamp_ns) <= MAX_MEASURED_FORCE_AGE_S;
    fresh.then(|| InertialView {
        stamp_ns,
        specific_force_body_m_s2: Vector3::from(sample.accel_m_s2),
        rate_body_rad_s: Vector3::from(sample.gyro_rad_s),
        rotor_force_body_n: Vector3::from(c.measured_force_body_n),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use voliro_runtime::prelude::interfaces::Header;

    const S: u64 = 1_000_000_000;

    fn header(stamp_ns: u64) -> Header {
        Header {
            stamp_ns,
            cycle_stamp_ns: stamp_ns,
            ..Default::default()
        }
    }

    #[test]
    fn drives_are_ready_only_fresh_homed_and_unfaulted() {
        assert!(drives_not_ready(None, S).is_some());
        let mut t = TiltState {
            header: header(10 * S),
            ..Default::default()
        };
        assert_eq!(drives_not_ready(Some(&t), 10 * S), None);
        assert!(drives_not_ready(Some(&t), 11 * S).unwrap().contains("old"));
        t.fault[2] = DriveFault::NeedsHoming;
        assert_eq!(
            drives_not_ready(Some(&t), 10 * S).as_deref(),
            Some("tilt drive 3 is not homed")
        );
        t.fault[2] = DriveFault::Timeout;
        assert!(drives_not_ready(Some(&t), 10 * S)
            .unwrap()
            .contains("Timeout"));
    }

    #[test]
    fn the_link_is_up_only_on_a_fresh_status_that_says_so() {
        assert!(fc_link_down(None, S).is_some());
        let mut s = EscStatus {
            header: header(10 * S),
            link_alive: 1,
            ..Default::default()
        };
        assert_eq!(fc_link_down(Some(&s), 10 * S), None);
        assert!(fc_link_down(Some(&s), 11 * S).is_some());
        s.link_alive = 0;
        assert!(fc_link_down(Some(&s), 10 * S).unwrap().contains("down"));
    }

    #[test]
    fn rotors_turn_on_a_recent_command_above_idle() {
        assert!(!rotors_turning(None, S));
        let mut c = ActuatorCommand {
            header: header(10 * S),
            ..Default::default()
        };
        assert!(!rotors_turning(Some(&c), 10 * S));
        c.rotor_speed_rad_s[4] = 800.0;
        assert!(rotors_turning(Some(&c), 10 * S));
        assert!(!rotors_turning(Some(&c), 12 * S), "too old to say");
    }
}
