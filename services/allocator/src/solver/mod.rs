//! The solver: from a body wrench to the twelve decomposed forces, within the rotor limits.
//!
//! 1. The paper: the minimum-norm solution x_0 = A⁺ b (it minimises sum n⁴). If every rotor's
//!    |(F_v, F_l)| is within the maximum thrust, that is the answer.
//! 2. Beyond the paper (its limit 1): otherwise move in the 6-dimensional null space of
//!    A_static, x = x_0 + Z w, to the point of least sum n⁴ inside the limits (`MinNorm`). It
//!    joins the paper's solution continuously where the limits start to bite, so the tilt
//!    commands do not jump. Whether such a point exists is decided first, by the largest
//!    attainable fraction of the wrench (`MaxScale`, stopped as soon as the whole is reached).
//! 3. If the wrench is not attainable, reduce it, in this order: keep the moment and scale
//!    the force along its own direction as far down as needed; if the moment alone is not
//!    attainable either, scale the whole wrench. The result is always within the limits.

mod barrier;

use nalgebra::{SMatrix, SVector, Vector2};
use voliro_vehicle::ROTOR_COUNT_USIZE as N;

use crate::effectiveness::{DecomposedForces, StaticMatrix, Wrench};
use barrier::{Ending, Goal, Point, Problem, RotorJacobian, TAU_START};

/// Smallest ratio of the smallest to the largest singular value of A_static accepted as rank 6.
const RANK_TOLERANCE: f64 = 1e-9;
/// The attainability search stops once this much more than the whole wrench is attainable:
/// that leaves the refinement a start strictly inside the limits.
const ATTAINABLE_MARGIN: f64 = 1e-3;

/// How the decomposed forces were found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SolveOutcome {
    /// The paper's pseudo-inverse solution was within the limits.
    PseudoInverse,
    /// Redistributed in the null space to respect the limits; the wrench is exact.
    Redistributed,
    /// Not attainable: the moment is exact and the force is scaled by `force_scale` in [0, 1).
    ForceReduced { force_scale: f64 },
    /// Not even the moment alone is attainable: the whole wrench is scaled by `wrench_scale`.
    WrenchScaled { wrench_scale: f64 },
    /// The differential allocation (`differential`): what the new state misses of the
    /// requested wrench (a tilt slewing at its rate limit, a wrench beyond the rotors).
    Differential {
        force_error_n: f64,
        moment_error_n_m: f64,
    },
}

/// The differential allocation's wrench counts as met within these (rounding and the
/// efficiency term's pull leave about 1e-5 N).
pub const DIFFERENTIAL_FORCE_TOLERANCE_N: f64 = 1e-3;
/// See [`DIFFERENTIAL_FORCE_TOLERANCE_N`].
pub const DIFFERENTIAL_MOMENT_TOLERANCE_N_M: f64 = 1e-4;

impl SolveOutcome {
    /// True when the allocated wrench is less than the requested one.
    pub fn is_reduced(&self) -> bool {
        match self {
            Self::ForceReduced { .. } | Self::WrenchScaled { .. } => true,
            Self::Differential {
                force_error_n,
                moment_error_n_m,
            } => {
                *force_error_n > DIFFERENTIAL_FORCE_TOLERANCE_N
                    || *moment_error_n_m > DIFFERENTIAL_MOMENT_TOLERANCE_N_M
            }
            Self::PseudoInverse | Self::Redistributed => false,
        }
    }
}

/// The solver's answer: F_dec, N, with every rotor's |(F_v, F_l)| within the limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    pub forces: DecomposedForces,
    pub outcome: SolveOutcome,
}

/// Why a solver cannot be built for a matrix.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolverBuildError {
    /// A_static does not have rank 6: some wrench directions cannot be made at all.
    #[error("A_static is rank deficient: singular values {singular_values:?}")]
    RankDeficient { singular_values: [f64; 6] },
    /// The matrix has rank 6, but its weakest wrench direction needs far more rotor force than
    /// the full vehicle's (a set of actuators left after faults, e.g. four tilts fixed near 0).
    #[error("smallest singular value {smallest} is below {required}: the actuators left cannot make every wrench direction with a sensible force")]
    IllConditioned { smallest: f64, required: f64 },
    /// The maximum thrust is not a finite positive number.
    #[error("maximum thrust per rotor {0} N must be finite and > 0")]
    InvalidMaxThrust(f64),
}

/// Pseudo-inverse and null-space basis of A_static, computed once.
#[derive(Debug, Clone)]
pub struct Solver {
    pseudo_inverse: SMatrix<f64, 12, 6>,
    /// Orthonormal columns spanning the null space of A_static.
    null_basis: SMatrix<f64, 12, 6>,
    singular_values: SVector<f64, 6>,
    max_thrust_n: f64,
}

impl Solver {
    pub fn new(matrix: &StaticMatrix, max_thrust_n: f64) -> Result<Self, SolverBuildError> {
        if !(max_thrust_n.is_finite() && max_thrust_n > 0.0) {
            return Err(SolverBuildError::InvalidMaxThrust(max_thrust_n));
        }
        let svd = matrix.svd(true, true);
        let singular_values = svd.singular_values;
        let largest = singular_values.max();
        let rank_deficient = SolverBuildError::RankDeficient {
            singular_values: singular_values.into(),
        };
        if !(largest.is_finite() && singular_values.min() > RANK_TOLERANCE * largest) {
            return Err(rank_deficient);
        }
        let pseudo_inverse = svd
            .pseudo_inverse(0.0)
            .map_err(|_| rank_deficient.clone())?;
        // The projector onto the null space has eigenvalues 1 (six times) and 0 (six times);
        // the eigenvectors of the 1s are an orthonormal basis of the null space.
        let projector = SMatrix::<f64, 12, 12>::identity() - pseudo_inverse * matrix;
        let eigen = projector.symmetric_eigen();
        let mut order: [usize; 12] = std::array::from_fn(|k| k);
        order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
        let mut null_basis = SMatrix::<f64, 12, 6>::zeros();
        for (col, &k) in order.iter().take(6).enumerate() {
            if (eigen.eigenvalues[k] - 1.0).abs() > 1e-6 {
                return Err(rank_deficient);
            }
            null_basis.set_column(col, &eigen.eigenvectors.column(k));
        }
        Ok(Self {
            pseudo_inverse,
            null_basis,
            singular_values,
            max_thrust_n,
        })
    }

    /// A⁺, 12×6.
    pub fn pseudo_inverse(&self) -> &SMatrix<f64, 12, 6> {
        &self.pseudo_inverse
    }

    /// Orthonormal basis of the null space of A_static, 12×6.
    pub fn null_basis(&self) -> &SMatrix<f64, 12, 6> {
        &self.null_basis
    }

    /// Singular values of A_static, in the units of the wrench per newton.
    pub fn singular_values(&self) -> &SVector<f64, 6> {
        &self.singular_values
    }

    /// The decomposed forces for `wrench`, which must be finite.
    pub fn solve(&self, wrench: &Wrench) -> Solution {
        let t = self.max_thrust_n;
        let x0 = self.pseudo_inverse * wrench;
        if peak(&x0) <= t {
            return Solution {
                forces: x0,
                outcome: SolveOutcome::PseudoInverse,
            };
        }
        // From here on in units of the maximum thrust.
        let zero = DecomposedForces::zeros();
        let full = x0 / t;
        let whole = self.max_scale(&zero, &full, Scaled::start(), 1.0 + ATTAINABLE_MARGIN, 1.0);
        if whole.sigma >= 1.0 {
            let start = Point {
                w: whole.w / whole.sigma,
                sigma: 0.0,
            };
            let refined = self
                .problem(&full, &zero)
                .solve(Goal::MinNorm, start, TAU_START);
            return self.solution(&full, &refined.point.w, SolveOutcome::Redistributed);
        }

        let mut moment_only = Wrench::zeros();
        moment_only
            .fixed_rows_mut::<3>(3)
            .copy_from(&wrench.fixed_rows::<3>(3));
        let moment = self.pseudo_inverse * moment_only / t;
        let moment_start = if peak(&moment) < 1.0 {
            Some(SVector::zeros())
        } else {
            let m = self.max_scale(
                &zero,
                &moment,
                Scaled::start(),
                1.0 + ATTAINABLE_MARGIN,
                1.0,
            );
            (m.sigma > 1.0).then(|| m.w / m.sigma)
        };
        let Some(w0) = moment_start else {
            // The first search may have stopped as soon as it proved the whole unattainable:
            // resume it to the largest attainable fraction.
            let scaled = if whole.ending == Ending::TargetOutOfReach {
                self.max_scale(&zero, &full, whole, f64::INFINITY, f64::NEG_INFINITY)
            } else {
                whole
            };
            let x = full * scaled.sigma + self.null_basis * scaled.w;
            return Solution {
                forces: x * t,
                outcome: SolveOutcome::WrenchScaled {
                    wrench_scale: scaled.sigma,
                },
            };
        };
        let force = full - moment;
        if force.norm() == 0.0 {
            return self.solution(&moment, &w0, SolveOutcome::Redistributed);
        }
        let from_moment = Scaled {
            w: w0,
            ..Scaled::start()
        };
        let s = self.max_scale(
            &moment,
            &force,
            from_moment,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        if s.sigma >= 1.0 {
            // The attainability test above was short of the optimum by its tolerance. The
            // segment between two points inside the limits stays inside: take its point at 1.
            let lambda = 1.0 / s.sigma;
            let w = w0 * (1.0 - lambda) + s.w * lambda;
            return self.solution(&full, &w, SolveOutcome::Redistributed);
        }
        let force_scale = s.sigma.max(0.0);
        let x = moment + force * force_scale + self.null_basis * s.w;
        Solution {
            forces: x * t,
            outcome: SolveOutcome::ForceReduced { force_scale },
        }
    }

    fn solution(
        &self,
        offset: &DecomposedForces,
        w: &SVector<f64, 6>,
        outcome: SolveOutcome,
    ) -> Solution {
        Solution {
            forces: (offset + self.null_basis * w) * self.max_thrust_n,
            outcome,
        }
    }

    /// x(w, sigma) = offset + Z w + sigma direction, per rotor.
    fn problem(&self, offset: &DecomposedForces, direction: &DecomposedForces) -> Problem {
        Problem {
            jacobian: std::array::from_fn(|i| {
                let mut j = RotorJacobian::zeros();
                j.fixed_view_mut::<2, 6>(0, 0)
                    .copy_from(&self.null_basis.fixed_view::<2, 6>(2 * i, 0));
                j.fixed_view_mut::<2, 1>(0, 6)
                    .copy_from(&direction.fixed_rows::<2>(2 * i));
                j
            }),
            offset: std::array::from_fn(|i| offset.fixed_rows::<2>(2 * i).into_owned()),
        }
    }

    /// Largest sigma with offset + Z w + sigma direction inside the limits, from `from`
    /// (strictly inside). The direction is normalised for the iteration, and sigma given back
    /// in the caller's units. See [`Goal::MaxScale`] for the two early stops.
    fn max_scale(
        &self,
        offset: &DecomposedForces,
        direction: &DecomposedForces,
        from: Scaled,
        stop_above: f64,
        give_up_below: f64,
    ) -> Scaled {
        let norm = direction.norm();
        let problem = self.problem(offset, &(direction / norm));
        let start = Point {
            w: from.w,
            sigma: from.sigma * norm,
        };
        let goal = Goal::MaxScale {
            stop_above: stop_above * norm,
            give_up_below: give_up_below * norm,
        };
        let end = problem.solve(goal, start, from.tau);
        Scaled {
            w: end.point.w,
            sigma: end.point.sigma / norm,
            tau: end.tau,
            ending: end.ending,
        }
    }
}

/// A point of a `max_scale` search in the caller's units, with where the search stood.
#[derive(Debug, Clone, Copy)]
struct Scaled {
    w: SVector<f64, 6>,
    sigma: f64,
    tau: f64,
    ending: Ending,
}

impl Scaled {
    /// The origin of a fresh search: no null-space motion, nothing of the direction.
    fn start() -> Self {
        Self {
            w: SVector::zeros(),
            sigma: 0.0,
            tau: TAU_START,
            ending: Ending::Converged,
        }
    }
}

/// Largest |(F_v, F_l)_i|.
pub fn peak(forces: &DecomposedForces) -> f64 {
    (0..N)
        .map(|i| Vector2::new(forces[2 * i], forces[2 * i + 1]).norm())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests;
