//! Refusing a wrench setpoint by physics, not only by finiteness: one second of finite garbage
//! on `control/wrench_setpoint` once crashed the hover from 1.5 m (1.35 m off, seed 7), because
//! the allocation saturates whatever it is given and flies it. A wrench is allocated only if
//! it is of the actuators' order: its force within `max_wrench_reach_factor` times what six
//! rotors at full thrust give, its moment within that factor times what they give at the arm's
//! end (the lever of a rotor's thrust, plus its drag torque and the centre-of-mass offset).
//! Random bytes read as doubles are astronomically large in almost every sample.
//!
//! A refused wrench is answered with the last command (the allocator's `hold`): the actuators
//! keep doing what they did, never zero thrust. After `refused_wrench_hold_s` of refusals the
//! allocator reports `InputRefused` with the reason (the wrench's producer is at fault, not an
//! actuator), and the commander holds, then lands; the allocator flies that hold and landing
//! itself, on the estimate (`fallback.rs`), since holding the last command is open-loop. After
//! refusals a wrench is allocated again only once enough plausible ones came in a row
//! (`voliro_runtime::plausibility`).

use nalgebra::Vector3;
use voliro_runtime::plausibility::{Judged, RefusalStreak};
use voliro_vehicle::VehicleParams;

/// The bounds, from the vehicle and `allocator.toml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchLimits {
    pub max_force_n: f64,
    pub max_moment_n_m: f64,
    pub hold_s: f64,
}

/// The limits of `vehicle` with `reach_factor` and `hold_s`.
pub fn limits(vehicle: &VehicleParams, reach_factor: f64, hold_s: f64) -> WrenchLimits {
    let rotors = voliro_vehicle::ROTOR_COUNT_USIZE as f64;
    let thrust_n = rotors * vehicle.max_thrust_per_rotor_n;
    let com_offset_m = Vector3::from(vehicle.com_offset_m).norm();
    let lever_m = vehicle.arm_length_m + com_offset_m + vehicle.drag_to_thrust_ratio_m;
    WrenchLimits {
        max_force_n: reach_factor * thrust_n,
        max_moment_n_m: reach_factor * thrust_n * lever_m,
        hold_s,
    }
}

/// What to do with one wrench.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Allocate,
    /// Refused: answer with the last command.
    HoldLastCommand,
}

/// The guard's memory between cycles.
#[derive(Debug, Clone, Default)]
pub struct WrenchGuard {
    pub streak: RefusalStreak,
    /// Why wrenches are refused for longer than the hold, for health.
    reason: Option<String>,
}

impl WrenchGuard {
    pub fn degraded(&self) -> Option<&str> {
        self.reason.as_deref()
    }

    pub fn check(
        &mut self,
        limits: &WrenchLimits,
        cycle_ns: u64,
        force_body_n: &Vector3<f64>,
        moment_body_n_m: &Vector3<f64>,
    ) -> Verdict {
        match self
            .streak
            .judge(cycle_ns, refusal(limits, force_body_n, moment_body_n_m))
        {
            Judged::Take => {
                self.reason = None;
                Verdict::Allocate
            }
            Judged::Refuse { refused_for_s } => {
                if refused_for_s > limits.hold_s {
                    self.reason = Some(format!(
                        "wrench setpoints refused by physics for longer than {} s: holding the last command",
                        limits.hold_s
                    ));
                }
                Verdict::HoldLastCommand
            }
        }
    }
}

/// Whether a wrench is of the actuators' order (what the guard takes, cycle by cycle).
pub fn within_reach(
    limits: &WrenchLimits,
    force_body_n: &Vector3<f64>,
    moment_body_n_m: &Vector3<f64>,
) -> bool {
    refusal(limits, force_body_n, moment_body_n_m).is_none()
}

/// Why a wrench cannot be what attitude control meant, if it cannot.
fn refusal(
    limits: &WrenchLimits,
    force_body_n: &Vector3<f64>,
    moment_body_n_m: &Vector3<f64>,
) -> Option<&'static str> {
    let (force, moment) = (force_body_n.norm(), moment_body_n_m.norm());
    if !(force.is_finite() && moment.is_finite()) {
        return Some("not finite");
    }
    if force > limits.max_force_n {
        return Some("a force far beyond what the actuators produce");
    }
    if moment > limits.max_moment_n_m {
        return Some("a moment far beyond what the actuators produce");
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn shipped() -> WrenchLimits {
        limits(&VehicleParams::voliro_2018(), 2.0, 0.5)
    }

    #[test]
    fn the_reach_is_computed_from_the_vehicle() {
        let v = VehicleParams::voliro_2018();
        let l = shipped();
        let thrust = 6.0 * v.max_thrust_per_rotor_n;
        assert!((l.max_force_n - 2.0 * thrust).abs() < 1e-9);
        // At least the thrust at the arm's end, and not absurdly more.
        assert!(l.max_moment_n_m >= 2.0 * thrust * v.arm_length_m);
        assert!(l.max_moment_n_m <= 2.0 * thrust * (v.arm_length_m + 0.2));
    }

    #[test]
    fn a_hover_wrench_and_a_saturating_one_are_allocated_and_garbage_is_held_then_degraded() {
        let v = VehicleParams::voliro_2018();
        let l = shipped();
        let mut g = WrenchGuard::default();
        let weight = Vector3::new(0.0, 0.0, -v.mass_kg * voliro_vehicle::GRAVITY_M_S2);
        assert_eq!(
            g.check(&l, MS, &weight, &Vector3::zeros()),
            Verdict::Allocate
        );
        // Every rotor at full thrust, all of it as a moment at the arm's end: the most a
        // controller can ask and be right to.
        let full = 6.0 * v.max_thrust_per_rotor_n;
        let saturating = Vector3::new(0.0, 0.0, -full);
        let moment = Vector3::new(full * v.arm_length_m, 0.0, 0.0);
        assert_eq!(g.check(&l, 2 * MS, &saturating, &moment), Verdict::Allocate);
        for (k, (f, m)) in [
            (Vector3::new(1e200, 0.0, 1.0), Vector3::zeros()),
            (weight, Vector3::new(0.0, -3e40, 0.0)),
            (Vector3::new(f64::INFINITY, 0.0, 0.0), Vector3::zeros()),
        ]
        .into_iter()
        .enumerate()
        {
            assert_eq!(
                g.check(&l, (3 + k as u64) * MS, &f, &m),
                Verdict::HoldLastCommand
            );
            assert!(g.degraded().is_none());
        }
        // Refused for longer than the hold: refusing (health's InputRefused), still held.
        assert_eq!(
            g.check(
                &l,
                600 * MS,
                &Vector3::new(1e300, 0.0, 0.0),
                &Vector3::zeros()
            ),
            Verdict::HoldLastCommand
        );
        assert!(g.degraded().unwrap().contains("refused by physics"));
        assert_eq!(g.streak.refused, 4);
    }
}
