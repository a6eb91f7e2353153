//! The allocator: wrench in, rotor speeds and tilts out, with an exact account of what the
//! output produces.

use nalgebra::{SVector, Vector2, Vector3};
use voliro_vehicle::{ParamError, VehicleParams, ROTOR_COUNT_USIZE as N};

use crate::config::{AllocationMethod, AllocatorConfig, ConfigError};
use crate::differential::{self, ActuatorPoint, DifferentialSettings, Freedom};
use crate::effectiveness::{Effectiveness, StaticMatrix, Wrench};
use crate::solver::{SolveOutcome, Solver, SolverBuildError};
use crate::{tilt, tilt_aware};

/// Rotor commands and what they produce. The wrenches are in B, about the rotor-plane centre, computed from
/// the commanded speeds (so they include every limit and every held tilt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Commanded rotor speeds, each in [0, n_max], rad/s.
    pub rotor_speed_rad_s: [f64; N],
    /// Commanded tilts, each within ±command_travel_limit_rad (≤ the travel), rad.
    pub tilt_rad: [f64; N],
    /// Force of the commanded speeds at the commanded tilts, N.
    pub achieved_force_body_n: Vector3<f64>,
    /// Moment of the commanded speeds at the commanded tilts, N m.
    pub achieved_moment_body_n_m: Vector3<f64>,
    /// Force of the commanded speeds at the measured tilts: what the rotors make now, N.
    pub force_at_measured_tilt_body_n: Vector3<f64>,
    /// Moment of the commanded speeds at the measured tilts, N m.
    pub moment_at_measured_tilt_body_n_m: Vector3<f64>,
    /// Bit i set: rotor i's thrust is at its limit (≥ saturation_flag_fraction of the maximum).
    pub saturated_rotor_mask: u32,
    /// Bit i set: rotor i's thrust was below min_thrust_for_tilt_n and it kept its measured tilt.
    pub tilt_held_mask: u32,
    /// Bit i set: rotor i was allocated without (failed, or its tilt's angle unknown) and is
    /// commanded 0; also a fixed rotor that would have had to pull, for this cycle.
    pub excluded_rotor_mask: u32,
    /// Bit i set: rotor i's tilt was treated as fixed at its measured angle.
    pub fixed_tilt_mask: u32,
    /// The allocated wrench is less than the requested one (see `outcome`).
    pub wrench_saturated: bool,
    /// How the solver met the limits.
    pub outcome: SolveOutcome,
}

/// Why an allocator cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocatorBuildError {
    /// The vehicle parameters fail their own validation.
    #[error(transparent)]
    Vehicle(#[from] ParamError),
    /// The allocator configuration fails its validation.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The cable travel is shorter than ±π: some thrust directions could not be reached.
    #[error("tilt travel ±{0} rad is shorter than ±π")]
    TiltTravelTooShort(f64),
    /// `command_travel_limit_rad` is wider than the vehicle's travel.
    #[error("command_travel_limit_rad ±{limit_rad} rad exceeds the vehicle's tilt travel ±{travel_rad} rad")]
    CommandBeyondTravel { limit_rad: f64, travel_rad: f64 },
    /// The geometry gives no usable pseudo-inverse.
    #[error(transparent)]
    Solver(#[from] SolverBuildError),
}

/// Why one call to `allocate` was refused. Nothing is commanded then.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocationError {
    /// A component of the requested force is NaN or infinite.
    #[error("requested force {0:?} is not finite")]
    NonFiniteForce([f64; 3]),
    /// A component of the requested moment is NaN or infinite.
    #[error("requested moment {0:?} is not finite")]
    NonFiniteMoment([f64; 3]),
    /// A measured tilt is NaN or infinite.
    #[error("measured tilt of rotor {} is not finite", rotor + 1)]
    NonFiniteTilt { rotor: usize },
    /// A measured tilt lies beyond the cable travel (plus the configured margin).
    #[error("measured tilt of rotor {} = {value_rad} rad is beyond the travel", rotor + 1)]
    TiltOutOfTravel { rotor: usize, value_rad: f64 },
    /// The computation produced a non-finite number (inputs of absurd magnitude).
    #[error("allocation became non-finite (requested wrench too large to represent)")]
    NonFiniteResult,
    /// The requested force is beyond anything a controller could ask for (ten times all rotors
    /// at full thrust): a corrupt input, not a demand to saturate on.
    #[error("requested force of {norm_n} N is beyond ten times the vehicle's total thrust ({limit_n} N): not a plausible input")]
    ImplausibleForce { norm_n: f64, limit_n: f64 },
    /// The requested moment is beyond ten times the largest the rotors can make.
    #[error("requested moment of {norm_n_m} N m is beyond ten times the rotors' largest ({limit_n_m} N m): not a plausible input")]
    ImplausibleMoment { norm_n_m: f64, limit_n_m: f64 },
}

/// Which rotors the allocation may use, and how (the detection's verdict, `monitor`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Availability {
    /// Bit i set: rotor i is not used: it is commanded 0 and its tilt held.
    pub excluded_mask: u32,
    /// Bit i set: rotor i's tilt is fixed at `fixed_tilt_rad[i]`; only its thrust is free.
    pub fixed_mask: u32,
    /// The fixed tilts, rad (read only where `fixed_mask` is set).
    pub fixed_tilt_rad: [f64; N],
}

impl Availability {
    /// Every rotor and every tilt.
    pub const ALL: Self = Self {
        excluded_mask: 0,
        fixed_mask: 0,
        fixed_tilt_rad: [0.0; N],
    };

    fn is_all(&self) -> bool {
        self.excluded_mask == 0 && self.fixed_mask == 0
    }
}

/// The solver for an allocation without some rotors or tilts. In A_static a rotor's two
/// columns are the wrench of one newton of F_v and of F_l. Without the rotor both are zero, so
/// its two forces do nothing and the solver leaves them at zero (the minimum norm), and the
/// other five rotors' ten inputs still give rank 6. With its tilt fixed at alpha, the rotor
/// pushes along one direction only: its F_v column becomes the wrench of one newton along that
/// direction (cos alpha · col_v + sin alpha · col_l, column i of A(alpha)/mu) and its F_l column
/// zero; its F_v is then its thrust, which must not be negative: a rotor cannot pull, so a
/// solution that would need it to is solved again without that rotor (`without_fixed`).
#[derive(Debug, Clone)]
struct Reduced {
    availability: Availability,
    solver: Solver,
    /// The fixed rotors excluded as well; None if that leaves rank below 6.
    without_fixed: Option<Solver>,
}

/// A reduced set of actuators is flown only if its weakest wrench direction (the smallest
/// singular value of its A_static, wrench per newton of rotor force) is at least this fraction
/// of the full vehicle's: at most four times the rotor force for the same wrench. Rank alone is
/// not enough: four tilts fixed near 0 leave rank 6 at a fraction 0.07 (six at 0.001), and the
/// solver would then ask absurd forces of the free rotors. For the reference vehicle any one
/// rotor out leaves 0.77, any two out at least 0.49, one or two tilts fixed at 0 at least 0.77,
/// those of rotors 1–3 fixed at 0 0.76 (`tests/actuator_faults.rs` checks the cases).
pub const MIN_SINGULAR_VALUE_FRACTION: f64 = 0.25;

/// A rotor is turned round (`differential::reorientation`) only for a direction that matters:
/// its minimum-norm force is at least this, N (a fifth of the hover thrust per rotor, 5.2 N).
/// Below it the direction is ill-defined (at 90° roll the force of rotors 1 and 2 passes
/// through zero).
pub const REORIENT_MIN_FORCE_N: f64 = 1.0;

/// Static effectiveness, its solver and the limits; `allocate` is allocation-free.
#[derive(Debug, Clone)]
pub struct Allocator {
    config: AllocatorConfig,
    effectiveness: Effectiveness,
    solver: Solver,
    max_thrust_n: f64,
    max_rotor_speed_rad_s: f64,
    tilt_travel_rad: f64,
    /// Commanded tilts stay within ±this (≤ the travel).
    command_travel_rad: f64,
    /// The solver without failed rotors or with fixed tilts, while there are any.
    reduced: Option<Reduced>,
    /// The differential allocation's settings, with the vehicle's limits.
    differential: DifferentialSettings,
}

/// The last command, the differential allocation's linearisation point: rotor speeds, rad/s,
/// and tilts, rad (what `ActuatorCommand` carried, and the hot-swap state hands over).
pub type PreviousCommand = ([f64; N], [f64; N]);

impl Allocator {
    pub fn new(
        params: &VehicleParams,
        config: &AllocatorConfig,
    ) -> Result<Self, AllocatorBuildError> {
        params.validate()?;
        config.validate()?;
        if params.tilt_travel_rad < std::f64::consts::PI {
            return Err(AllocatorBuildError::TiltTravelTooShort(
                params.tilt_travel_rad,
            ));
        }
        if config.command_travel_limit_rad > params.tilt_travel_rad {
            return Err(AllocatorBuildError::CommandBeyondTravel {
                limit_rad: config.command_travel_limit_rad,
                travel_rad: params.tilt_travel_rad,
            });
        }
        let effectiveness = Effectiveness::from_params(params);
        let solver = Solver::new(effectiveness.matrix(), params.max_thrust_per_rotor_n)?;
        let d = &config.differential;
        if d.min_thrust_n >= 0.1 * params.max_thrust_per_rotor_n {
            return Err(AllocatorBuildError::Config(ConfigError {
                key: "differential.min_thrust_n",
                value: d.min_thrust_n.to_string(),
                reason: "must be below a tenth of the maximum thrust per rotor",
            }));
        }
        let differential = DifferentialSettings {
            moment_weight: d.moment_priority,
            force_weight: 1.0,
            efficiency_weight: d.efficiency_weight,
            efficiency_exponent: d.efficiency_exponent,
            tilt_damping_weight: d.tilt_damping_weight,
            min_thrust_n: d.min_thrust_n,
            max_tilt_step_rad: params.max_tilt_rate_rad_s * d.cycle_period_s,
            travel_rad: config.command_travel_limit_rad,
            max_thrust_n: params.max_thrust_per_rotor_n,
            arm_length_m: params.arm_length_m,
        };
        Ok(Self {
            differential,
            config: config.clone(),
            effectiveness,
            solver,
            max_thrust_n: params.max_thrust_per_rotor_n,
            max_rotor_speed_rad_s: params.max_rotor_speed_rad_s(),
            tilt_travel_rad: params.tilt_travel_rad,
            command_travel_rad: config.command_travel_limit_rad,
            reduced: None,
        })
    }

    /// A_static without the excluded rotors and with the fixed tilts (see [`Reduced`]).
    fn reduced_matrix(
        &self,
        excluded_mask: u32,
        fixed_mask: u32,
        fixed_tilt_rad: &[f64; N],
    ) -> StaticMatrix {
        let mut matrix = *self.effectiveness.matrix();
        let along = self.effectiveness.tilted(fixed_tilt_rad);
        for i in 0..N {
            if excluded_mask & (1 << i) != 0 {
                matrix.column_mut(2 * i).fill(0.0);
                matrix.column_mut(2 * i + 1).fill(0.0);
            } else if fixed_mask & (1 << i) != 0 {
                matrix.set_column(2 * i, &along.column(i));
                matrix.column_mut(2 * i + 1).fill(0.0);
            }
        }
        matrix
    }

    /// Tells the allocator which rotors and tilts it may use. A change builds the solver for
    /// them (an SVD: tens of µs, and only when the set or a fixed angle changes). If that set
    /// leaves fewer than six independent wrench directions, it is refused with the reason and
    /// the allocator keeps the set it had.
    pub fn set_availability(
        &mut self,
        availability: &Availability,
    ) -> Result<(), SolverBuildError> {
        let mut wanted = *availability;
        wanted.fixed_mask &= !wanted.excluded_mask;
        for i in 0..N {
            if wanted.fixed_mask & (1 << i) == 0 {
                wanted.fixed_tilt_rad[i] = 0.0;
            }
        }
        let current = self
            .reduced
            .as_ref()
            .map_or(Availability::ALL, |r| r.availability);
        if wanted == current {
            return Ok(());
        }
        if wanted.is_all() {
            self.reduced = None;
            return Ok(());
        }
        let matrix = self.reduced_matrix(
            wanted.excluded_mask,
            wanted.fixed_mask,
            &wanted.fixed_tilt_rad,
        );
        let solver = self.conditioned(&matrix)?;
        let without_fixed = (wanted.fixed_mask != 0)
            .then(|| {
                let m = self.reduced_matrix(
                    wanted.excluded_mask | wanted.fixed_mask,
                    0,
                    &wanted.fixed_tilt_rad,
                );
                self.conditioned(&m).ok()
            })
            .flatten();
        self.reduced = Some(Reduced {
            availability: wanted,
            solver,
            without_fixed,
        });
        Ok(())
    }

    /// The solver of a reduced matrix, if it is well enough conditioned to fly
    /// ([`MIN_SINGULAR_VALUE_FRACTION`]).
    fn conditioned(&self, matrix: &StaticMatrix) -> Result<Solver, SolverBuildError> {
        let solver = Solver::new(matrix, self.max_thrust_n)?;
        let smallest = solver.singular_values().min();
        let required = MIN_SINGULAR_VALUE_FRACTION * self.solver.singular_values().min();
        if smallest < required {
            return Err(SolverBuildError::IllConditioned { smallest, required });
        }
        Ok(solver)
    }

    /// The rotors and tilts the allocation uses now.
    pub fn availability(&self) -> Availability {
        self.reduced
            .as_ref()
            .map_or(Availability::ALL, |r| r.availability)
    }

    /// Allocates with the configured method (`method` in allocator.toml): the flying
    /// allocator's call. `previous` is the last command sent (None before the first): the
    /// differential allocation starts from it; the pseudo-inverse ignores it.
    pub fn allocate_next(
        &self,
        force_body_n: Vector3<f64>,
        moment_body_n_m: Vector3<f64>,
        measured_tilt_rad: &[f64; N],
        previous: Option<&PreviousCommand>,
    ) -> Result<Allocation, AllocationError> {
        match self.config.method {
            AllocationMethod::PseudoInverse => {
                self.allocate(force_body_n, moment_body_n_m, measured_tilt_rad)
            }
            AllocationMethod::Differential => self.allocate_differential(
                force_body_n,
                moment_body_n_m,
                measured_tilt_rad,
                previous,
            ),
        }
    }

    /// One cycle of the differential allocation (`differential`): from the last command (or,
    /// before the first, from the measured tilts at zero thrust) the increment that makes the
    /// wrench best, the moment first, within the rotor limits, one rate-limited tilt step and
    /// the travel. A failed rotor is held at zero thrust, a fixed tilt at its angle (only its
    /// thrust free), as `set_availability` said; the conditioning check of a reduced set is
    /// the same as for the pseudo-inverse.
    pub fn allocate_differential(
        &self,
        force_body_n: Vector3<f64>,
        moment_body_n_m: Vector3<f64>,
        measured_tilt_rad: &[f64; N],
        previous: Option<&PreviousCommand>,
    ) -> Result<Allocation, AllocationError> {
        self.check_inputs(&force_body_n, &moment_body_n_m, measured_tilt_rad)?;
        let mut wrench = Wrench::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&force_body_n);
        wrench.fixed_rows_mut::<3>(3).copy_from(&moment_body_n_m);
        let available = self.availability();
        let travel = self.command_travel_rad;
        let mu = self.effectiveness.thrust_coefficient_n_s2_per_rad2();
        let mut from = match previous {
            Some((speed, tilt)) => ActuatorPoint {
                thrust_n: speed.map(|n| {
                    let f = mu * n * n;
                    if f.is_finite() {
                        f.clamp(0.0, self.max_thrust_n)
                    } else {
                        0.0
                    }
                }),
                tilt_rad: tilt.map(|t| if t.is_finite() { t } else { 0.0 }),
            },
            None => ActuatorPoint {
                thrust_n: [0.0; N],
                tilt_rad: measured_tilt_rad.map(|t| t.clamp(-travel, travel)),
            },
        };
        for i in 0..N {
            if available.fixed_mask & (1 << i) != 0 {
                // It points where it is stuck, whatever it was sent.
                from.tilt_rad[i] = available.fixed_tilt_rad[i];
            }
        }
        // The minimum-norm direction of each rotor, for the cable-travel decision only.
        let solver = self.reduced.as_ref().map_or(&self.solver, |r| &r.solver);
        let minimum_norm = solver.pseudo_inverse() * wrench;
        let direction_rad: [f64; N] =
            std::array::from_fn(|i| minimum_norm[2 * i + 1].atan2(minimum_norm[2 * i]));
        let force_n: [f64; N] =
            std::array::from_fn(|i| minimum_norm[2 * i].hypot(minimum_norm[2 * i + 1]));
        let free_mask = !(available.excluded_mask | available.fixed_mask) & ((1 << N) - 1);
        let freedom = Freedom {
            excluded_mask: available.excluded_mask,
            fixed_mask: available.fixed_mask,
            reorienting: differential::reorientation(
                &from.tilt_rad,
                &direction_rad,
                &force_n,
                free_mask,
                travel,
                REORIENT_MIN_FORCE_N,
            ),
        };
        let step = differential::step(
            &self.effectiveness,
            &self.differential,
            &from,
            freedom,
            &wrench,
        );
        let mut tilt_rad = step.point.tilt_rad;
        let direction_rad = step.point.tilt_rad;
        let mut rotor_speed_rad_s = [0.0; N];
        let mut produced = SVector::<f64, N>::zeros();
        let mut saturated_rotor_mask = 0;
        for i in 0..N {
            let bit = 1 << i;
            if available.excluded_mask & bit != 0 || available.fixed_mask & bit != 0 {
                // Not ours to choose: sent its own reading, as the pseudo-inverse does.
                tilt_rad[i] = measured_tilt_rad[i].clamp(-travel, travel);
            }
            let speed = (step.point.thrust_n[i] / mu)
                .sqrt()
                .min(self.max_rotor_speed_rad_s);
            rotor_speed_rad_s[i] = speed;
            produced[i] = mu * speed * speed;
            if produced[i] >= self.config.saturation_flag_fraction * self.max_thrust_n {
                saturated_rotor_mask |= bit;
            }
        }
        let at_measured_rad: [f64; N] = std::array::from_fn(|i| {
            if available.fixed_mask & (1 << i) != 0 {
                available.fixed_tilt_rad[i]
            } else {
                measured_tilt_rad[i]
            }
        });
        let achieved = self.effectiveness.tilted(&direction_rad) * produced;
        let now = self.effectiveness.tilted(&at_measured_rad) * produced;
        if achieved.iter().chain(now.iter()).any(|v| !v.is_finite()) {
            return Err(AllocationError::NonFiniteResult);
        }
        let error = achieved - wrench;
        let outcome = SolveOutcome::Differential {
            force_error_n: error.fixed_rows::<3>(0).norm(),
            moment_error_n_m: error.fixed_rows::<3>(3).norm(),
        };
        Ok(Allocation {
            rotor_speed_rad_s,
            tilt_rad,
            achieved_force_body_n: achieved.fixed_rows::<3>(0).into_owned(),
            achieved_moment_body_n_m: achieved.fixed_rows::<3>(3).into_owned(),
            force_at_measured_tilt_body_n: now.fixed_rows::<3>(0).into_owned(),
            moment_at_measured_tilt_body_n_m: now.fixed_rows::<3>(3).into_owned(),
            saturated_rotor_mask,
            tilt_held_mask: 0,
            excluded_rotor_mask: available.excluded_mask,
            fixed_tilt_mask: available.fixed_mask,
            wrench_saturated: outcome.is_reduced(),
            outcome,
        })
    }

    /// Allocates the body wrench (in B, the moment about the rotor-plane centre), given the tilts the rotors have now,
    /// with the pseudo-inverse method (each cycle on its own, whatever `method` says).
    pub fn allocate(
        &self,
        force_body_n: Vector3<f64>,
        moment_body_n_m: Vector3<f64>,
        measured_tilt_rad: &[f64; N],
    ) -> Result<Allocation, AllocationError> {
        self.check_inputs(&force_body_n, &moment_body_n_m, measured_tilt_rad)?;
        let mut wrench = Wrench::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&force_body_n);
        wrench.fixed_rows_mut::<3>(3).copy_from(&moment_body_n_m);
        let (solver, available) = match &self.reduced {
            Some(r) => (&r.solver, r.availability),
            None => (&self.solver, Availability::ALL),
        };
        let mut excluded_mask = available.excluded_mask;
        let mut fixed_mask = available.fixed_mask;
        let mut solution = solver.solve(&wrench);
        let pulls = (0..N).any(|i| fixed_mask & (1 << i) != 0 && solution.forces[2 * i] < 0.0);
        if let (true, Some(without)) = (
            pulls,
            self.reduced.as_ref().and_then(|r| r.without_fixed.as_ref()),
        ) {
            // A fixed rotor would have to pull: this cycle goes without the fixed rotors.
            solution = without.solve(&wrench);
            excluded_mask |= fixed_mask;
            fixed_mask = 0;
        }
        if solution.forces.iter().any(|f| !f.is_finite()) {
            return Err(AllocationError::NonFiniteResult);
        }

        let mut thrust_n = [0.0; N];
        let mut tilt_rad = [0.0; N];
        // Where each rotor's thrust points: its commanded tilt, except for a fixed tilt, which
        // points where it is stuck even if the command it is sent differs (see below).
        let mut direction_rad = [0.0; N];
        let mut tilt_held_mask = 0;
        for i in 0..N {
            let bit = 1 << i;
            if excluded_mask & bit != 0 || fixed_mask & bit != 0 {
                // A tilt that is not ours to choose is sent its own reading: a drive that
                // comes back does not jump. The drives accept only ±command_travel, so a
                // reading in the 0.1 rad beyond it is sent that edge.
                tilt_rad[i] =
                    measured_tilt_rad[i].clamp(-self.command_travel_rad, self.command_travel_rad);
                if excluded_mask & bit != 0 {
                    // Its forces in the solution are the solver's zero (rounding aside).
                    thrust_n[i] = 0.0;
                    direction_rad[i] = tilt_rad[i];
                } else {
                    // Negative only by rounding here (a real pull was solved without it).
                    thrust_n[i] = solution.forces[2 * i].clamp(0.0, self.max_thrust_n);
                    direction_rad[i] = available.fixed_tilt_rad[i];
                }
                continue;
            }
            let pair = Vector2::new(solution.forces[2 * i], solution.forces[2 * i + 1]);
            // The solver keeps every rotor inside the limit; the min only absorbs rounding.
            thrust_n[i] = pair.norm().min(self.max_thrust_n);
            tilt_rad[i] = if thrust_n[i] < self.config.min_thrust_for_tilt_n {
                tilt_held_mask |= 1 << i;
                // A tilt measured beyond the commanded range (overshoot) is held at its edge:
                // the drives refuse anything outside it.
                measured_tilt_rad[i].clamp(-self.command_travel_rad, self.command_travel_rad)
            } else {
                tilt::nearest_equivalent(
                    pair.y.atan2(pair.x),
                    measured_tilt_rad[i],
                    self.command_travel_rad,
                )
            };
            direction_rad[i] = tilt_rad[i];
        }
        let at_measured_rad: [f64; N] = std::array::from_fn(|i| {
            if fixed_mask & (1 << i) != 0 {
                available.fixed_tilt_rad[i]
            } else {
                measured_tilt_rad[i]
            }
        });
        let at_measured = self.effectiveness.tilted(&at_measured_rad);
        if self.config.tilt_aware_speeds {
            let allocated = self.effectiveness.tilted(&direction_rad) * SVector::from(thrust_n);
            let gain = self.config.tilt_aware_max_thrust_gain;
            let upper = thrust_n.map(|f| (gain * f).min(self.max_thrust_n));
            thrust_n = tilt_aware::thrusts(
                &at_measured,
                &allocated,
                &thrust_n,
                &upper,
                self.effectiveness.arm_length_m(),
            );
        }

        let mu = self.effectiveness.thrust_coefficient_n_s2_per_rad2();
        let mut rotor_speed_rad_s = [0.0; N];
        let mut produced = SVector::<f64, N>::zeros();
        let mut saturated_rotor_mask = 0;
        for i in 0..N {
            let speed = (thrust_n[i] / mu).sqrt().min(self.max_rotor_speed_rad_s);
            rotor_speed_rad_s[i] = speed;
            produced[i] = mu * speed * speed;
            if produced[i] >= self.config.saturation_flag_fraction * self.max_thrust_n {
                saturated_rotor_mask |= 1 << i;
            }
        }
        let achieved = self.effectiveness.tilted(&direction_rad) * produced;
        let now = at_measured * produced;
        if achieved.iter().chain(now.iter()).any(|v| !v.is_finite()) {
            return Err(AllocationError::NonFiniteResult);
        }
        Ok(Allocation {
            rotor_speed_rad_s,
            tilt_rad,
            achieved_force_body_n: achieved.fixed_rows::<3>(0).into_owned(),
            achieved_moment_body_n_m: achieved.fixed_rows::<3>(3).into_owned(),
            force_at_measured_tilt_body_n: now.fixed_rows::<3>(0).into_owned(),
            moment_at_measured_tilt_body_n_m: now.fixed_rows::<3>(3).into_owned(),
            saturated_rotor_mask,
            tilt_held_mask,
            excluded_rotor_mask: excluded_mask,
            fixed_tilt_mask: fixed_mask,
            wrench_saturated: solution.outcome.is_reduced(),
            outcome: solution.outcome,
        })
    }

    fn check_inputs(
        &self,
        force: &Vector3<f64>,
        moment: &Vector3<f64>,
        measured_tilt_rad: &[f64; N],
    ) -> Result<(), AllocationError> {
        if force.iter().any(|v| !v.is_finite()) {
            return Err(AllocationError::NonFiniteForce((*force).into()));
        }
        if moment.iter().any(|v| !v.is_finite()) {
            return Err(AllocationError::NonFiniteMoment((*moment).into()));
        }
        // Every rotor at full thrust, along one direction: the most force there is; and at the
        // arm's end, about the centre: the most moment. Ten times those is no demand a
        // controller makes, however saturated; garbage on the wire is far beyond them.
        let total_n = N as f64 * self.max_thrust_n;
        let limit_n = 10.0 * total_n;
        if force.norm() > limit_n {
            return Err(AllocationError::ImplausibleForce {
                norm_n: force.norm(),
                limit_n,
            });
        }
        let e = &self.effectiveness;
        let drag_arm_m =
            e.drag_coefficient_n_m_s2_per_rad2() / e.thrust_coefficient_n_s2_per_rad2();
        let limit_n_m = 10.0 * total_n * (e.arm_length_m() + drag_arm_m);
        if moment.norm() > limit_n_m {
            return Err(AllocationError::ImplausibleMoment {
                norm_n_m: moment.norm(),
                limit_n_m,
            });
        }
        let limit = self.tilt_travel_rad + self.config.measured_tilt_margin_rad;
        for (rotor, &value_rad) in measured_tilt_rad.iter().enumerate() {
            if !value_rad.is_finite() {
                return Err(AllocationError::NonFiniteTilt { rotor });
            }
            if value_rad.abs() > limit {
                return Err(AllocationError::TiltOutOfTravel { rotor, value_rad });
            }
        }
        Ok(())
    }

    /// mu, N/(rad/s)².
    pub fn thrust_coefficient_n_s2_per_rad2(&self) -> f64 {
        self.effectiveness.thrust_coefficient_n_s2_per_rad2()
    }

    /// kappa, N m/(rad/s)².
    pub fn drag_coefficient_n_m_s2_per_rad2(&self) -> f64 {
        self.effectiveness.drag_coefficient_n_m_s2_per_rad2()
    }

    /// l, m.
    pub fn arm_length_m(&self) -> f64 {
        self.effectiveness.arm_length_m()
    }

    /// n_max, rad/s.
    /// Whether a command lies within what the actuators accept: every rotor speed in
    /// [0, n_max] and every tilt within ±`command_travel_limit_rad`. What `allocate` returns
    /// always does; a replacement's output in shadow is checked with it before it may take
    /// over.
    pub fn check_command(
        &self,
        rotor_speed_rad_s: &[f64; N],
        tilt_rad: &[f64; N],
    ) -> Result<(), String> {
        for i in 0..N {
            let speed = rotor_speed_rad_s[i];
            if !(0.0..=self.max_rotor_speed_rad_s).contains(&speed) {
                return Err(format!(
                    "rotor {} speed {speed} rad/s outside [0, {}]",
                    i + 1,
                    self.max_rotor_speed_rad_s
                ));
            }
            if tilt_rad[i].abs() > self.command_travel_rad || !tilt_rad[i].is_finite() {
                return Err(format!(
                    "rotor {} tilt {} rad beyond ±{}",
                    i + 1,
                    tilt_rad[i],
                    self.command_travel_rad
                ));
            }
        }
        Ok(())
    }

    /// Commanded tilts stay within ±this, rad.
    pub fn command_travel_rad(&self) -> f64 {
        self.command_travel_rad
    }

    pub fn max_rotor_speed_rad_s(&self) -> f64 {
        self.max_rotor_speed_rad_s
    }

    pub fn effectiveness(&self) -> &Effectiveness {
        &self.effectiveness
    }

    pub fn solver(&self) -> &Solver {
        &self.solver
    }

    pub fn config(&self) -> &AllocatorConfig {
        &self.config
    }
}
