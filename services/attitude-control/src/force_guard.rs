//! Refusing a force setpoint by physics, not only by finiteness: garbage is finite too, and a
//! second of it once dropped the vehicle from 1.5 m. A force is flown only if it is of the
//! actuators' order (its norm within `max_force_reach_factor` times what six rotors at full
//! thrust give: a request the allocation saturates is a controller's answer to a large error,
//! many times the reach is not) and, armed in the air, if it is not next to nothing (at least
//! `min_force_weight_fraction` of the weight: a request to fall at nearly 1 g). Random bytes
//! read as doubles are huge or tiny in almost every component, so nearly every garbage sample
//! fails one of the two, while a controller's output passes both even far from its setpoint
//! (a strong descent, even a push downwards, is a force of the weight's order).
//!
//! A refused force is replaced by the last good one, held in W (so that it keeps pointing where
//! it pointed while the attitude moves), for `refused_force_hold_s`: a short burst is held
//! over, as every port holds over a refused sample, and needs no failsafe. After that the
//! weight alone, straight up, stands in until good forces come back, and the process reports
//! `InputRefused` with the reason, which the commander takes as a process unhealthy: hold,
//! then land (the landing waits for a vehicle that does not follow).

use nalgebra::{UnitQuaternion, Vector3};

use voliro_runtime::plausibility::{Judged, RefusalStreak};
use voliro_vehicle::GRAVITY_M_S2;

/// The bounds, from the vehicle and `attitude-control.toml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLimits {
    /// The largest force accepted, N: a multiple of what every rotor at full thrust, aligned,
    /// produces.
    pub max_force_n: f64,
    /// The weight, N.
    pub weight_n: f64,
    /// In the air, a force flown is at least this fraction of the weight.
    pub min_weight_fraction: f64,
    /// A refused force is replaced by the last good one for this long, then by the weight, s.
    pub hold_s: f64,
}

/// What the guard makes of one force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Guarded {
    /// Plausible: flown as it is.
    Flown(Vector3<f64>),
    /// Refused: the last good force, held in W, in the body frame now.
    HeldLastGood(Vector3<f64>),
    /// Refused for longer than the hold: the weight, straight up, in the body frame now.
    Weight(Vector3<f64>),
}

impl Guarded {
    pub fn force_body_n(&self) -> Vector3<f64> {
        match *self {
            Self::Flown(f) | Self::HeldLastGood(f) | Self::Weight(f) => f,
        }
    }
}

/// The guard's memory between cycles.
#[derive(Debug, Clone, Default)]
pub struct ForceGuard {
    last_good_w_n: Option<Vector3<f64>>,
    /// Why forces are refused and what stands in, while refusals go on.
    reason: Option<String>,
    /// How long refusals have gone on, and when forces are trusted again; `streak.refused`
    /// counts them, `streak.last_refusal` says why the newest was.
    pub streak: RefusalStreak,
}

impl ForceGuard {
    /// Why forces are refused for longer than the hold, for health; None while they are
    /// flown or held over.
    pub fn degraded(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    /// Forces are refused now (flown again only after enough plausible ones in a row).
    pub fn refusing(&self) -> bool {
        self.streak.refusing()
    }

    /// Judges the force of cycle `cycle_ns` at the estimated `attitude` (None: not known, the
    /// held force stays in the body frame). `in_air`: armed and off the ground, where a force
    /// must carry the vehicle (disarmed or killed, zero is meant).
    pub fn check(
        &mut self,
        limits: &ForceLimits,
        cycle_ns: u64,
        force_body_n: Vector3<f64>,
        attitude: Option<&UnitQuaternion<f64>>,
        in_air: bool,
    ) -> Guarded {
        let refused_s = match self
            .streak
            .judge(cycle_ns, refusal(limits, &force_body_n, in_air))
        {
            Judged::Take => {
                self.last_good_w_n = Some(attitude.map_or(force_body_n, |q| q * force_body_n));
                self.reason = None;
                return Guarded::Flown(force_body_n);
            }
            Judged::Refuse { refused_for_s } => refused_for_s,
        };
        let to_body = |w: Vector3<f64>| attitude.map_or(w, |q| q.inverse() * w);
        match self.last_good_w_n {
            Some(good) if refused_s <= limits.hold_s => Guarded::HeldLastGood(to_body(good)),
            _ if !in_air => {
                self.reason =
                    Some("force setpoints refused by physics: on the ground, no force".into());
                Guarded::Weight(Vector3::zeros())
            }
            _ => {
                self.reason = Some(format!(
                    "force setpoints refused by physics for longer than {} s: carrying the weight",
                    limits.hold_s
                ));
                // NED: up is -z.
                Guarded::Weight(to_body(Vector3::new(0.0, 0.0, -limits.weight_n)))
            }
        }
    }
}

/// Why `force_body_n` cannot be what the position loop meant, if it cannot.
fn refusal(
    limits: &ForceLimits,
    force_body_n: &Vector3<f64>,
    in_air: bool,
) -> Option<&'static str> {
    let norm = force_body_n.norm();
    if !norm.is_finite() {
        return Some("not finite");
    }
    if norm > limits.max_force_n {
        return Some("far beyond what the actuators produce");
    }
    if in_air && norm < limits.min_weight_fraction * limits.weight_n {
        return Some("next to no force in the air");
    }
    None
}

/// The limits of a vehicle of `mass_kg` with `rotors` of `max_thrust_per_rotor_n`.
pub fn limits(
    mass_kg: f64,
    max_thrust_per_rotor_n: f64,
    rotors: usize,
    reach_factor: f64,
    min_weight_fraction: f64,
    hold_s: f64,
) -> ForceLimits {
    ForceLimits {
        max_force_n: reach_factor * max_thrust_per_rotor_n * rotors as f64,
        weight_n: mass_kg * GRAVITY_M_S2,
        min_weight_fraction,
        hold_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use voliro_runtime::plausibility::TRUSTED_AFTER;

    const MS: u64 = 1_000_000;

    fn shipped() -> ForceLimits {
        limits(3.2, 10.0, 6, 2.0, 0.05, 0.5)
    }

    #[test]
    fn a_hovering_force_is_flown_and_garbage_is_refused_with_its_reason() {
        let l = shipped();
        let mut g = ForceGuard::default();
        let level = UnitQuaternion::identity();
        let hover = Vector3::new(0.0, 0.0, -l.weight_n);
        assert_eq!(
            g.check(&l, MS, hover, Some(&level), true),
            Guarded::Flown(hover)
        );
        assert_eq!(g.degraded(), None);
        for garbage in [
            Vector3::new(1e200, -3e150, 7.0),
            Vector3::new(0.0, 0.0, 1e-300),
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::new(3e-5, -1e-200, 1e-9),
        ] {
            let out = g.check(&l, 2 * MS, garbage, Some(&level), true);
            assert_eq!(out, Guarded::HeldLastGood(hover), "{garbage}");
            // Held over: no failsafe yet.
            assert!(g.refusing() && g.degraded().is_none(), "{garbage}");
        }
        assert_eq!(g.streak.refused, 4);
    }

    #[test]
    fn a_request_the_allocation_saturates_is_flown_many_times_the_reach_is_not() {
        let l = shipped();
        let mut g = ForceGuard::default();
        let level = UnitQuaternion::identity();
        let saturating = Vector3::new(0.0, 0.0, -61.0);
        assert_eq!(
            g.check(&l, 0, saturating, Some(&level), true),
            Guarded::Flown(saturating)
        );
        let absurd = Vector3::new(0.0, 0.0, -121.0);
        assert!(matches!(
            g.check(&l, MS, absurd, Some(&level), true),
            Guarded::HeldLastGood(_)
        ));
    }

    #[test]
    fn a_held_force_stays_put_in_the_world_then_gives_way_to_the_weight() {
        let l = shipped();
        let mut g = ForceGuard::default();
        let level = UnitQuaternion::identity();
        let good = Vector3::new(2.0, 0.0, -l.weight_n);
        g.check(&l, 0, good, Some(&level), true);
        // The body rolls by 30°: the held force is the same in W.
        let rolled = UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0);
        let Guarded::HeldLastGood(held) = g.check(&l, MS, Vector3::zeros(), Some(&rolled), true)
        else {
            panic!("not held")
        };
        assert!((rolled * held - good).norm() < 1e-12);
        // Past the hold: the weight alone, straight up.
        let out = g.check(&l, 502 * MS, Vector3::zeros(), Some(&rolled), true);
        let Guarded::Weight(w) = out else {
            panic!("{out:?}")
        };
        assert!((rolled * w - Vector3::new(0.0, 0.0, -l.weight_n)).norm() < 1e-12);
        assert!(g.degraded().unwrap().contains("carrying the weight"));
        // Good again: flown once good for TRUSTED_AFTER cycles in a row, and health clears.
        let mut now = 503 * MS;
        for _ in 1..TRUSTED_AFTER {
            let out = g.check(&l, now, good, Some(&level), true);
            assert!(matches!(out, Guarded::Weight(_)), "{out:?}");
            now += MS;
        }
        assert_eq!(
            g.check(&l, now, good, Some(&level), true),
            Guarded::Flown(good)
        );
        assert_eq!(g.degraded(), None);
    }

    #[test]
    fn garbage_that_is_plausible_by_chance_is_neither_flown_nor_held() {
        let l = shipped();
        let mut g = ForceGuard::default();
        let level = UnitQuaternion::identity();
        let hover = Vector3::new(0.0, 0.0, -l.weight_n);
        g.check(&l, 0, hover, Some(&level), true);
        g.check(&l, MS, Vector3::new(1e200, 0.0, 0.0), Some(&level), true);
        // A random value that happens to be a strong upward force: not flown...
        let lucky = Vector3::new(0.0, 0.0, -110.0);
        assert_eq!(
            g.check(&l, 2 * MS, lucky, Some(&level), true),
            Guarded::HeldLastGood(hover)
        );
        // ...and the force held is still the one from before the garbage.
        assert_eq!(
            g.check(
                &l,
                3 * MS,
                Vector3::new(0.0, 0.0, 1e-300),
                Some(&level),
                true
            ),
            Guarded::HeldLastGood(hover)
        );
    }

    #[test]
    fn on_the_ground_zero_force_is_plausible_and_a_refusal_never_lifts() {
        let l = shipped();
        let mut g = ForceGuard::default();
        let level = UnitQuaternion::identity();
        assert_eq!(
            g.check(&l, 0, Vector3::zeros(), Some(&level), false),
            Guarded::Flown(Vector3::zeros())
        );
        let out = g.check(
            &l,
            600 * MS,
            Vector3::new(1e9, 0.0, 0.0),
            Some(&level),
            false,
        );
        assert!(
            matches!(out, Guarded::HeldLastGood(f) if f == Vector3::zeros()),
            "{out:?}"
        );
        let out = g.check(
            &l,
            1_200 * MS,
            Vector3::new(1e9, 0.0, 0.0),
            Some(&level),
            false,
        );
        assert_eq!(out, Guarded::Weight(Vector3::zeros()));
    }
}
