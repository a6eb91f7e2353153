//! Refusing a pose setpoint by physics: a unit quaternion, and a feed-forward body rate within
//! `setpoint_max_rate_rad_s`. Garbage on `control/pose_setpoint` is finite in almost every
//! sample; a rate beyond what the loop can follow (`max_body_rate_rad_s`) would otherwise be
//! flown as a spin at the rate limit in a random direction.
//!
//! A refused setpoint is replaced by the newest plausible one, which keeps its own stamp: it
//! ages as it would have, and past `setpoint_max_age_s` the attitude is held at rest
//! (`reference_for_age`). The loop stays closed on the estimate, where holding the last moment
//! open-loop would not. Before any plausible one (a successor started amid refusals) there is
//! nothing to stand in, and the last moment holds for the cycle, as for a malformed estimate.

use nalgebra::Vector3;
use voliro_runtime::convert::is_unit_quaternion;
use voliro_runtime::prelude::interfaces::PoseSetpoint;

/// What one setpoint is judged to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Judged {
    /// Plausible: flown.
    Fly(PoseSetpoint),
    /// Refused: the newest plausible one is flown instead.
    StandIn(PoseSetpoint),
    /// Refused, with no plausible one before it.
    Refused,
}

/// Whether a setpoint passes: a unit quaternion, and a body rate within `max_rate_rad_s`.
pub fn plausible(setpoint: &PoseSetpoint, max_rate_rad_s: f64) -> bool {
    let rate_rad_s = Vector3::from(setpoint.body_rate_rad_s).norm();
    is_unit_quaternion(&setpoint.attitude_q_wxyz) && rate_rad_s <= max_rate_rad_s
}

/// The guard's memory between cycles.
#[derive(Debug, Clone, Default)]
pub struct SetpointGuard {
    last_plausible: Option<PoseSetpoint>,
    /// Setpoints refused so far.
    pub refused: u64,
    /// Whether the newest setpoint was refused.
    pub refusing: bool,
}

impl SetpointGuard {
    /// Judges `setpoint`; the bool says whether refusals began or ended with it (for the log).
    pub fn judge(&mut self, setpoint: &PoseSetpoint, max_rate_rad_s: f64) -> (Judged, bool) {
        let ok = plausible(setpoint, max_rate_rad_s);
        let changed = std::mem::replace(&mut self.refusing, !ok) == ok;
        if ok {
            self.last_plausible = Some(*setpoint);
            return (Judged::Fly(*setpoint), changed);
        }
        self.refused += 1;
        let judged = match self.last_plausible {
            Some(last) => Judged::StandIn(last),
            None => Judged::Refused,
        };
        (judged, changed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setpoint(q: [f64; 4], rate: [f64; 3], cycle_ns: u64) -> PoseSetpoint {
        let mut sp = PoseSetpoint {
            attitude_q_wxyz: q,
            body_rate_rad_s: rate,
            ..Default::default()
        };
        sp.header.cycle_stamp_ns = cycle_ns;
        sp
    }

    const LEVEL: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

    #[test]
    fn a_fast_turn_or_a_non_unit_quaternion_is_refused_and_the_last_plausible_one_stands_in() {
        let mut g = SetpointGuard::default();
        // Before any plausible one: nothing stands in.
        let (j, changed) = g.judge(&setpoint(LEVEL, [5.0, 0.0, 0.0], 1), 3.0);
        assert_eq!((j, changed), (Judged::Refused, true));
        let good = setpoint(LEVEL, [0.0, 0.8, 0.0], 2);
        assert_eq!(g.judge(&good, 3.0), (Judged::Fly(good), true));
        // Just inside the envelope, and just outside.
        let edge = setpoint(LEVEL, [0.0, 0.0, 3.0], 3);
        assert_eq!(g.judge(&edge, 3.0), (Judged::Fly(edge), false));
        let fast = setpoint(LEVEL, [0.0, 2.2, 2.2], 4);
        assert_eq!(g.judge(&fast, 3.0), (Judged::StandIn(edge), true));
        let skewed = setpoint([1.0, 0.1, 0.0, 0.0], [0.0; 3], 5);
        assert_eq!(g.judge(&skewed, 3.0), (Judged::StandIn(edge), false));
        assert_eq!((g.refused, g.refusing), (3, true));
        // The stand-in keeps its own stamp, so it ages.
        let Judged::StandIn(s) = g.judge(&fast, 3.0).0 else {
            panic!()
        };
        assert_eq!(s.header.cycle_stamp_ns, 3);
    }
}
