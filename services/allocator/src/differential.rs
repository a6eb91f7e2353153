//! The differential (incremental) allocation: each cycle, the change of the twelve actuator
//! states (six thrusts, six tilts) from where they were commanded last, with the tilt rate and
//! the cable travel as constraints of the allocation itself.
//!
//! # The model and its Jacobian
//!
//! Rotor i with thrust f_i = mu n_i² at tilt alpha_i makes the wrench f_i c_i(alpha_i), with
//! c_i(alpha) = cos(alpha) a_v,i + sin(alpha) a_l,i, where a_v,i and a_l,i are rotor i's two
//! columns of A_static (`effectiveness`). So
//!
//!   W(f, alpha) = Σ_i f_i c_i(alpha_i),
//!   ∂W/∂f_i     = c_i(alpha_i)                                       (= ∂W/∂(n_i²) / mu),
//!   ∂W/∂alpha_i = f_i c_i'(alpha_i),  c_i'(alpha) = −sin(alpha) a_v,i + cos(alpha) a_l,i.
//!
//! Nothing is approximated except the linearisation: W(u_0 + d) = W(u_0) + J(u_0) d + O(|d|²),
//! and with |dalpha| ≤ 7.85 mrad per 1 ms cycle the second-order term is at most
//! f |dalpha|²/2 ≈ 0.4 mN per rotor at full thrust, and is corrected on the next cycle (the
//! residual is recomputed from the true W at the new state).
//!
//! # The problem of one cycle
//!
//! With u_0 = (f_0, alpha_0) the last command and e = W_req − W(u_0) the wrench still missing,
//! the increment d = (df, dalpha) minimises
//!
//!   w_M ||(J_M d − e_M)/l||² + w_F ||J_F d − e_F||²      the wrench: the moment first
//!   + w_E E(f_0 + df)                                        efficiency (to second order)
//!   + w_alpha Σ_i dalpha_i²                                 tilt damping (a tie-break)
//!
//! subject to the box
//!
//!   f_min ≤ f_0 + df ≤ f_max,  |dalpha| ≤ r_max dt,  |alpha_0 + dalpha| ≤ travel.
//!
//! The moment error is counted as the force at the arm's end l that would make it, and weighted
//! w_M/w_F (1e4 by default) times the force: when the wrench cannot be met the moment (the
//! attitude) is kept and the force (the position) gives way, as the cascade of the paper's
//! controller implies: a position error is recovered once the attitude is right, an attitude
//! error turns the whole force the wrong way. The efficiency weight is tiny against both
//! (1e-6), so it only chooses among the increments that make the wrench, i.e. it moves the
//! state in the wrench's null space.
//!
//! The efficiency is E = Σ f_max² (f_i/f_max)^p (p = `efficiency_exponent`), entered by its
//! second-order (Newton) model at f_0. At a fixed point (d = 0 optimal) the gradient of the
//! whole objective vanishes on the free variables: the iteration settles where E is stationary
//! on the wrench's manifold within the limits. p = 2 is the paper's minimum norm (Σ n⁴, the
//! pseudo-inverse's objective); a larger p shares the load more evenly and keeps headroom on
//! the rotors that the minimum norm loads most (at 90° pitch, rotors 1 and 2). (A reweighted
//! sum of squares, weights frozen at f_0, was tried first: for p = 4 it swaps the loads of
//! the rotors back and forth every cycle instead of converging.)
//!
//! The thrust floor f_min keeps every tilt's Jacobian column non-zero (f_i c_i'): a rotor at
//! zero thrust would have no first-order reason ever to turn, and a rotor that must reverse
//! (1 and 2 rolling through 90°) turns at the rate limit while the others carry the wrench. A
//! requested wrench of exactly zero (the controllers' output on the ground, disarmed) lowers
//! the floor to 0, so that the rotors stop.
//!
//! The box QP is solved by a primal active-set method on the 12×12 Hessian (Cholesky of the
//! free block per step, fixed-size types, no heap, bounded iterations).

use nalgebra::{SMatrix, SVector};
use voliro_vehicle::ROTOR_COUNT_USIZE as N;

use crate::effectiveness::{Effectiveness, Wrench};

/// Twelve increments: df (N) in 0..6, dalpha (rad) in 6..12.
pub type Increment = SVector<f64, 12>;
/// ∂W/∂(f, alpha): 6×12, the thrust columns first.
pub type StateJacobian = SMatrix<f64, 6, 12>;
type M12 = SMatrix<f64, 12, 12>;

/// Active-set iterations: each frees or fixes one bound; twice the variables, with room.
const ACTIVE_SET_MAX_ITERATIONS: usize = 200;
/// A bound's multiplier must be this wrong (in units of the gradient) to release it.
const MULTIPLIER_TOL: f64 = 1e-12;

/// The settings of the differential allocation (`[differential]` in allocator.toml).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DifferentialSettings {
    /// Weight of the moment error (as force at the arm's end), per N².
    pub moment_weight: f64,
    /// Weight of the force error, per N².
    pub force_weight: f64,
    /// Weight of the efficiency term, per N².
    pub efficiency_weight: f64,
    /// p of Σ (f/f_max)^p, ≥ 2.
    pub efficiency_exponent: f64,
    /// Weight of the tilt damping, N² per rad².
    pub tilt_damping_weight: f64,
    /// The thrust floor while a wrench is requested, N.
    pub min_thrust_n: f64,
    /// The largest tilt change in one cycle, rad (the rate limit times the cycle period).
    pub max_tilt_step_rad: f64,
    /// Commanded tilts stay within ±this, rad.
    pub travel_rad: f64,
    /// The maximum thrust per rotor, N.
    pub max_thrust_n: f64,
    /// l, m: the moment error's conversion to force.
    pub arm_length_m: f64,
}

/// Where the actuators were commanded (or, for a fixed tilt, are).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorPoint {
    pub thrust_n: [f64; N],
    pub tilt_rad: [f64; N],
}

/// Which actuators may move: an excluded rotor is held at zero thrust and its tilt where it
/// is; a fixed tilt does not move (its thrust is free).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Freedom {
    pub excluded_mask: u32,
    pub fixed_mask: u32,
    /// Rotors turning round (see [`reorientation`]): each held at the thrust floor while its
    /// tilt turns at the rate limit towards the angle, rad.
    pub reorienting: [Option<f64>; N],
}

/// At most this many rotors unwind at once: any two rotors out leave at least 0.49 of the
/// full vehicle's weakest singular value (`allocator::MIN_SINGULAR_VALUE_FRACTION`'s table);
/// one at a time made the four unwinds of a full roll last 3.2 s.
pub const MAX_UNWINDING: usize = 2;

/// The rotors that must turn round, and the angle each turns to.
///
/// A linearisation cannot see two things coming. (1) A rotor whose force must reverse (rotors
/// 1 and 2 when the vehicle rolls through 90°: their minimum-norm force passes through zero and
/// comes back pointing the other way): at the thrust floor its tilt changes the wrench by
/// almost nothing, so the increments turn it only slowly. (2) The cable travel: a tilt that
/// has followed its thrust round by almost a turn (a full roll winds rotors 3–6 by 2π) stops
/// at ±travel, and the direction it should point next lies just beyond: the short way is
/// closed, and the long way (back by nearly a turn) passes through every direction, which no
/// local step takes.
///
/// So this is decided from each rotor's minimum-norm direction (`direction_rad`, the atan2
/// of its decomposed forces; `force_n` their magnitude). For a rotor whose force matters (at
/// least `min_force_n`, below which the direction is ill-defined) the target is the equivalent
/// of that direction within the travel nearest its tilt. If the target is more than 90° away
/// the rotor is pushing at best sideways: it is held at the thrust floor and turned to the
/// target at the rate limit while the others make the wrench. Where the short way is open
/// (case 1) every such rotor turns; where the target is the long way round (case 2, an unwind
/// of nearly a turn, 0.8 s) at most [`MAX_UNWINDING`] at a time, those with the largest force
/// (four rotors of a full roll unwinding at once would leave two to carry the weight). Past half-way the short way is
/// open again and it counts as case 1 until it is within 90°. Stateless: it depends only on
/// the last command and the wrench, so a successor instance decides the same.
pub fn reorientation(
    tilt_rad: &[f64; N],
    direction_rad: &[f64; N],
    force_n: &[f64; N],
    free_mask: u32,
    travel_rad: f64,
    min_force_n: f64,
) -> [Option<f64>; N] {
    use std::f64::consts::{FRAC_PI_2, TAU};
    let mut targets = [None; N];
    // The unwind candidates, largest force first (at most `MAX_UNWINDING`).
    let mut unwind: [Option<(usize, f64, f64)>; MAX_UNWINDING] = [None; MAX_UNWINDING];
    for i in 0..N {
        if free_mask & (1 << i) == 0
            || force_n[i].is_nan()
            || force_n[i] < min_force_n
            || !direction_rad[i].is_finite()
        {
            continue;
        }
        let target = crate::tilt::nearest_equivalent(direction_rad[i], tilt_rad[i], travel_rad);
        if (target - tilt_rad[i]).abs() <= FRAC_PI_2 {
            continue;
        }
        let nearest = direction_rad[i] + TAU * ((tilt_rad[i] - direction_rad[i]) / TAU).round();
        if nearest.abs() <= travel_rad {
            targets[i] = Some(target);
        } else {
            let mut candidate = Some((i, target, force_n[i]));
            for slot in unwind.iter_mut() {
                if slot.is_none_or(|(_, _, f)| candidate.is_some_and(|(_, _, g)| g > f)) {
                    std::mem::swap(slot, &mut candidate);
                }
            }
        }
    }
    for (i, target, _) in unwind.into_iter().flatten() {
        targets[i] = Some(target);
    }
    targets
}

/// One cycle's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The new state: thrusts within [floor, f_max] (0 for an excluded rotor), tilts within
    /// the travel and at most `max_tilt_step_rad` from the last.
    pub point: ActuatorPoint,
    /// The wrench the new state makes (exactly, not linearised).
    pub wrench: Wrench,
    /// Active-set iterations used.
    pub iterations: usize,
}

/// W(f, alpha) = Σ f_i c_i(alpha_i).
pub fn wrench(effectiveness: &Effectiveness, point: &ActuatorPoint) -> Wrench {
    effectiveness.tilted(&point.tilt_rad) * SVector::<f64, N>::from(point.thrust_n)
}

/// ∂W/∂(f, alpha) at `point` (see the module's derivation).
pub fn jacobian(effectiveness: &Effectiveness, point: &ActuatorPoint) -> StateJacobian {
    let a = effectiveness.matrix();
    let mut j = StateJacobian::zeros();
    for i in 0..N {
        let (s, c) = point.tilt_rad[i].sin_cos();
        let along = a.column(2 * i) * c + a.column(2 * i + 1) * s;
        let turning = a.column(2 * i + 1) * c - a.column(2 * i) * s;
        j.set_column(i, &along);
        j.set_column(N + i, &(turning * point.thrust_n[i]));
    }
    j
}

/// ∂W/∂(n², alpha): the thrust columns times mu (the Jacobian in the rotor speeds squared).
pub fn jacobian_in_speed_squared(
    effectiveness: &Effectiveness,
    point: &ActuatorPoint,
) -> StateJacobian {
    let mut j = jacobian(effectiveness, point);
    let mu = effectiveness.thrust_coefficient_n_s2_per_rad2();
    for i in 0..N {
        j.column_mut(i).scale_mut(mu);
    }
    j
}

/// The box-constrained quadratic program of one cycle: minimise ½ dᵀ H d − gᵀ d, lo ≤ d ≤ hi.
#[derive(Debug, Clone)]
pub struct BoxQp {
    pub hessian: M12,
    pub linear: Increment,
    pub lower: Increment,
    pub upper: Increment,
}

/// The cycle's problem at `from` for the requested wrench (see the module documentation).
pub fn problem(
    effectiveness: &Effectiveness,
    settings: &DifferentialSettings,
    from: &ActuatorPoint,
    freedom: Freedom,
    requested: &Wrench,
) -> BoxQp {
    let s = settings;
    let floor = if requested.iter().all(|v| *v == 0.0) {
        0.0
    } else {
        s.min_thrust_n
    };
    let j = jacobian(effectiveness, from);
    let residual = requested - wrench(effectiveness, from);
    let mut row_weight = Wrench::zeros();
    for k in 0..3 {
        row_weight[k] = s.force_weight;
        row_weight[3 + k] = s.moment_weight / (s.arm_length_m * s.arm_length_m);
    }
    let weighted = SMatrix::<f64, 6, 6>::from_diagonal(&row_weight) * j;
    let mut hessian = j.transpose() * weighted;
    let mut linear = weighted.transpose() * residual;
    let mut lower = Increment::zeros();
    let mut upper = Increment::zeros();
    for i in 0..N {
        let f0 = from.thrust_n[i];
        let a0 = from.tilt_rad[i];
        // E_i = f_max² (f/f_max)^p to second order at f0 (Newton's model; at least the floor,
        // so that the curvature never vanishes): gradient p f_max² (f0/f_max)^(p−1) / f_max,
        // curvature p (p−1) (f0/f_max)^(p−2). Half of each, as the wrench terms above are
        // half of theirs.
        let p = s.efficiency_exponent;
        let ratio = f0.max(s.min_thrust_n) / s.max_thrust_n;
        let gradient = p * s.max_thrust_n * ratio.powf(p - 1.0);
        let curvature = p * (p - 1.0) * ratio.powf(p - 2.0);
        hessian[(i, i)] += 0.5 * s.efficiency_weight * curvature;
        linear[i] -= 0.5 * s.efficiency_weight * gradient;
        // The wrench's own curvature in the tilt, which the Gauss-Newton JᵀWJ leaves out:
        // ∂²W/∂alpha_i² = −f_i c_i, so half the residual term's second derivative is
        // f_i (W e)ᵀ c_i. At a stationary point it is the curvature of the efficiency along the
        // wrench's manifold (the residual balances the efficiency's pull), the only curvature
        // a null-space move of a tilt has; without it the tilts chattered by a full
        // rate-limited step every cycle. Kept where it is positive (the Hessian must stay
        // positive definite).
        let bending = f0 * weighted.column(i).dot(&residual);
        hessian[(N + i, N + i)] += s.tilt_damping_weight + bending.max(0.0);
        let bit = 1 << i;
        if freedom.excluded_mask & bit != 0 {
            lower[i] = -f0;
            upper[i] = -f0;
        } else {
            lower[i] = floor - f0;
            upper[i] = s.max_thrust_n - f0;
        }
        if let (Some(target), false) = (freedom.reorienting[i], freedom.excluded_mask & bit != 0) {
            let toward = (target - a0).clamp(-s.max_tilt_step_rad, s.max_tilt_step_rad);
            lower[i] = floor - f0;
            upper[i] = floor - f0;
            lower[N + i] = toward;
            upper[N + i] = toward;
        } else if freedom.excluded_mask & bit != 0 || freedom.fixed_mask & bit != 0 {
            lower[N + i] = 0.0;
            upper[N + i] = 0.0;
        } else {
            lower[N + i] = (-s.max_tilt_step_rad).max(-s.travel_rad - a0);
            upper[N + i] = s.max_tilt_step_rad.min(s.travel_rad - a0);
        }
        // A start outside its box (a tilt beyond the travel, a thrust above a new maximum) is
        // brought back as fast as the box allows, never held outside.
        if lower[i] > upper[i] {
            upper[i] = lower[i];
        }
        if lower[N + i] > upper[N + i] {
            let toward = (-a0.signum() * s.max_tilt_step_rad).clamp(-a0.abs(), a0.abs());
            lower[N + i] = toward;
            upper[N + i] = toward;
        }
    }
    BoxQp {
        hessian,
        linear,
        lower,
        upper,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Bound {
    Free,
    Lower,
    Upper,
}

impl BoxQp {
    /// ½ dᵀ H d − gᵀ d.
    pub fn cost(&self, d: &Increment) -> f64 {
        0.5 * d.dot(&(self.hessian * d)) - self.linear.dot(d)
    }

    /// The minimiser within the box, and the iterations used. H must be positive definite on
    /// the free variables (the efficiency and damping terms make it so).
    pub fn solve(&self) -> (Increment, usize) {
        let mut d =
            Increment::zeros().zip_zip_map(&self.lower, &self.upper, |v, l, u| v.max(l).min(u));
        let mut bound = [Bound::Free; 12];
        for k in 0..12 {
            if self.lower[k] >= self.upper[k] || d[k] <= self.lower[k] {
                bound[k] = Bound::Lower;
            } else if d[k] >= self.upper[k] {
                bound[k] = Bound::Upper;
            }
        }
        for iteration in 0..ACTIVE_SET_MAX_ITERATIONS {
            let Some(target) = self.equality_solution(&d, &bound) else {
                return (d, iteration);
            };
            // Walk towards the subproblem's minimiser until the first bound blocks.
            let mut step = 1.0;
            let mut blocking = None;
            for k in 0..12 {
                if bound[k] != Bound::Free {
                    continue;
                }
                let delta = target[k] - d[k];
                if delta < 0.0 && target[k] < self.lower[k] {
                    let s = (self.lower[k] - d[k]) / delta;
                    if s < step {
                        step = s;
                        blocking = Some((k, Bound::Lower));
                    }
                } else if delta > 0.0 && target[k] > self.upper[k] {
                    let s = (self.upper[k] - d[k]) / delta;
                    if s < step {
                        step = s;
                        blocking = Some((k, Bound::Upper));
                    }
                }
            }
            d += (target - d) * step.max(0.0);
            if let Some((k, b)) = blocking {
                d[k] = if b == Bound::Lower {
                    self.lower[k]
                } else {
                    self.upper[k]
                };
                bound[k] = b;
                continue;
            }
            // At the subproblem's minimiser: release the bound whose multiplier has the wrong
            // sign the most (the cost would fall by moving off it), or stop.
            let gradient = self.hessian * d - self.linear;
            let mut worst = None;
            let mut worst_value = MULTIPLIER_TOL;
            for k in 0..12 {
                if self.lower[k] >= self.upper[k] {
                    continue;
                }
                let wrong = match bound[k] {
                    Bound::Lower => -gradient[k],
                    Bound::Upper => gradient[k],
                    Bound::Free => continue,
                };
                if wrong > worst_value {
                    worst_value = wrong;
                    worst = Some(k);
                }
            }
            match worst {
                Some(k) => bound[k] = Bound::Free,
                None => return (d, iteration + 1),
            }
        }
        (d, ACTIVE_SET_MAX_ITERATIONS)
    }

    /// The minimiser with the bound variables held at their values, or None if the free block
    /// is not positive definite.
    fn equality_solution(&self, d: &Increment, bound: &[Bound; 12]) -> Option<Increment> {
        // Fixing the bound variables: H_ff d_f = g_f − H_fb d_b. Written on the whole vector
        // with identity rows for the bound ones, so the types stay fixed-size.
        let mut h = self.hessian;
        let mut rhs = self.linear;
        for k in 0..12 {
            if bound[k] != Bound::Free {
                for m in 0..12 {
                    if bound[m] == Bound::Free {
                        rhs[m] -= self.hessian[(m, k)] * d[k];
                    }
                }
            }
        }
        for k in 0..12 {
            if bound[k] != Bound::Free {
                h.row_mut(k).fill(0.0);
                h.column_mut(k).fill(0.0);
                h[(k, k)] = 1.0;
                rhs[k] = d[k];
            }
        }
        let solution = h.cholesky()?.solve(&rhs);
        solution.iter().all(|v| v.is_finite()).then_some(solution)
    }
}

/// One cycle: from the last command `from` towards the requested wrench.
pub fn step(
    effectiveness: &Effectiveness,
    settings: &DifferentialSettings,
    from: &ActuatorPoint,
    freedom: Freedom,
    requested: &Wrench,
) -> Step {
    let qp = problem(effectiveness, settings, from, freedom, requested);
    let (d, iterations) = qp.solve();
    let mut point = *from;
    for i in 0..N {
        // The box is exact in exact arithmetic; the clamps only absorb rounding of the sums.
        point.thrust_n[i] = (from.thrust_n[i] + d[i]).clamp(0.0, settings.max_thrust_n);
        point.tilt_rad[i] =
            (from.tilt_rad[i] + d[N + i]).clamp(-settings.travel_rad, settings.travel_rad);
        if freedom.excluded_mask & (1 << i) != 0 {
            point.thrust_n[i] = 0.0;
        }
    }
    Step {
        wrench: wrench(effectiveness, &point),
        point,
        iterations,
    }
}

#[cfg(test)]
mod tests;
