//! Attitude control: the paper's cascade. An outer loop turns the quaternion error into a body
//! rate, an inner loop turns the rate error into a moment, and the output is the full wrench.
//!
//! The paper writes the error as `q_des ⊗ q̂*`, which is the error expressed in the world frame,
//! and then uses it as a body rate. Here the error is taken in the body frame,
//! `q_err = q̂* ⊗ q_des`, so that its vector part is a body-frame rotation and can be compared
//! with the gyro; `sign(q_w,err)` picks the shorter way round, as in the paper, to avoid
//! unwinding. The rate loop is `M = J k_r (ω_des − ω̂) + ω̂ × J ω̂ − r_off × F` with `k_r` in 1/s,
//! the paper's `k_r` scaled by the inertia so that each axis has the same bandwidth.
//!
//! **The external-moment observer** ([`ExternalMomentObserver`], `external_moment_observer` in
//! attitude-control.toml). Euler's equation about the CoG, in B: `J ω̇ + ω × J ω = M + M_ext`,
//! `M` the moment the rotors were asked for about the CoG and `M_ext` everything else (an
//! inertia or rotor-drag error, a CoG that is not where the model says, a contact force's
//! lever, the rotors' gyroscopic moments). With the body angular momentum `L = J ω`, the
//! residual `M̂ = K (L(t) − L(0) − ∫₀ᵗ (M − ω × J ω + M̂) dτ)` obeys `dM̂/dt = K (M_ext − M̂)`:
//! first order, time constant `1/K`, from the estimated body rate alone (the gyro less its
//! bias; no differentiated rate). The rate loop subtracts `M̂`.
//!
//! **What `M` is** (`external_moment_source`). The observer is a disturbance observer, and a
//! disturbance observer takes every difference between the moment it integrates and the one
//! that acts for an external moment. With `"command"` it integrates the moment commanded, put
//! through a first-order lag (`external_moment_actuator_lag_s`): the rotors' spin-down (25 ms
//! against 12.5 ms up), the tilts' lag and 7.85 rad/s rate limit and any saturation are then
//! model error inside its loop, and the loop `M_cmd = M_pid − F(s) ΔG(s) M_cmd` (`F` the
//! observer's first-order filter, `ΔG` the actuators' true response less the model) stays
//! stable only while `F` rolls off below where `ΔG` grows: hence its slow time constant
//! (0.2 s; at 0.05 s 50° roll under Monte-Carlo plant errors fell into a limit cycle of ±50°).
//! With `"measured"` it integrates the moment the actuators produce as measured (the
//! allocator's rotor model of the measured speeds and tilts, `ActuatorCommand::measured_*`):
//! the actuators then leave the loop (`ΔG = 0`), and what is left is what it is for: the
//! inertia, CoG, rotor-coefficient and contact errors. A step without a current measurement
//! is not integrated: the estimate holds (falling back to the command would put the fast
//! observer back into the loop it is not stable in).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Deserialize;

pub mod force_guard;
pub mod setpoint_guard;
pub use force_guard::{ForceGuard, ForceLimits, Guarded};

/// Gains, from `config/attitude-control.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeControlConfig {
    /// Attitude-loop gain per body axis: body rate per radian of error, 1/s.
    pub k_attitude_per_s: [f64; 3],
    /// Rate-loop gain per body axis: angular acceleration per rad/s of rate error, 1/s.
    pub k_rate_per_s: [f64; 3],
    /// Largest body rate the attitude loop may ask for, rad/s.
    pub max_body_rate_rad_s: f64,
    /// A pose setpoint whose feed-forward body rate is beyond this is implausible and refused,
    /// rad/s: no reference the commander flies turns that fast, and the loop could not follow
    /// it anyway (`max_body_rate_rad_s`).
    pub setpoint_max_rate_rad_s: f64,
    /// Deadline on the force setpoint (the trigger), s.
    pub force_deadline_s: f64,
    /// A pose setpoint older than this (against the force's cycle) is not flown: the vehicle
    /// holds the last setpoint's attitude without its feed-forward rate, s.
    pub setpoint_max_age_s: f64,
    /// An estimate older than this (against the force's cycle) is not flown on: no moment is
    /// commanded from a state that is not current, s.
    pub estimate_max_age_s: f64,
    /// A force setpoint refused by physics ([`force_guard`]) is replaced by the last good one
    /// for this long, then by the weight, s.
    pub refused_force_hold_s: f64,
    /// In the air a force flown is at least this fraction of the weight.
    pub min_force_weight_fraction: f64,
    /// A force beyond this multiple of the actuators' reach is refused.
    pub max_force_reach_factor: f64,
    /// Whether the external-moment observer runs and its estimate is subtracted from the
    /// moment (false: today's cascade alone, memoryless).
    #[serde(default)]
    pub external_moment_observer: bool,
    /// Its time constant `1/K`, s.
    #[serde(default = "default_moment_time_constant_s")]
    pub external_moment_time_constant_s: f64,
    /// The largest external moment it may compensate, per axis, N m (beyond: held there and
    /// reported).
    #[serde(default = "default_moment_limit_n_m")]
    pub external_moment_limit_n_m: f64,
    /// Estimates further apart than this are a gap: the observer restarts its integral, s.
    #[serde(default = "default_max_dt_s")]
    pub max_dt_s: f64,
    /// The lag of the rotors' moment behind the command that the observer models, s (0:
    /// the command acts at once).
    #[serde(default)]
    pub external_moment_actuator_lag_s: f64,
    /// The moment the observer integrates: the command through the lag, or the measured one
    /// (a step without a current measurement is not integrated: the estimate holds).
    #[serde(default)]
    pub external_moment_source: MomentSource,
    /// A measured wrench older than this (against the estimate it is used with) is not
    /// current, s.
    #[serde(default = "default_measured_max_age_s")]
    pub external_moment_measured_max_age_s: f64,
}

/// What the external-moment observer takes for the moment that acted (see the crate doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MomentSource {
    #[default]
    Command,
    Measured,
}

/// The moment about the CoG that acted over an observer step, as far as it is known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActedMoment {
    /// The command through the modelled actuator lag (`record_command`).
    Commanded,
    /// Measured at the start of the step, N m.
    Measured(Vector3<f64>),
    /// Nothing current: the step is not integrated and the estimate holds (never the command
    /// instead: the observer's time constant is chosen for a measured moment).
    Unknown,
}

/// The wrench the actuators produced as measured, about the rotor-plane centre, in B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredWrench {
    pub force_body_n: Vector3<f64>,
    pub moment_body_n_m: Vector3<f64>,
}

fn default_moment_time_constant_s() -> f64 {
    0.05
}
fn default_moment_limit_n_m() -> f64 {
    1.0
}
fn default_max_dt_s() -> f64 {
    0.05
}
fn default_measured_max_age_s() -> f64 {
    0.003
}

/// A config value that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: &'static str,
}

impl AttitudeControlConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key, values: &[f64]| {
            if values.iter().all(|v| v.is_finite() && *v > 0.0) {
                Ok(())
            } else {
                Err(ConfigError {
                    key,
                    reason: "every entry must be finite and > 0",
                })
            }
        };
        positive("k_attitude_per_s", &self.k_attitude_per_s)?;
        positive("k_rate_per_s", &self.k_rate_per_s)?;
        positive("max_body_rate_rad_s", &[self.max_body_rate_rad_s])?;
        positive("setpoint_max_rate_rad_s", &[self.setpoint_max_rate_rad_s])?;
        positive("force_deadline_s", &[self.force_deadline_s])?;
        positive("setpoint_max_age_s", &[self.setpoint_max_age_s])?;
        positive("estimate_max_age_s", &[self.estimate_max_age_s])?;
        positive("refused_force_hold_s", &[self.refused_force_hold_s])?;
        if !(self.max_force_reach_factor.is_finite() && self.max_force_reach_factor >= 1.0) {
            return Err(ConfigError {
                key: "max_force_reach_factor",
                reason: "must be finite and >= 1",
            });
        }
        let fraction = self.min_force_weight_fraction;
        if !(fraction.is_finite() && (0.0..1.0).contains(&fraction)) {
            return Err(ConfigError {
                key: "min_force_weight_fraction",
                reason: "must be in [0, 1)",
            });
        }
        positive(
            "external_moment_time_constant_s",
            &[self.external_moment_time_constant_s],
        )?;
        positive(
            "external_moment_limit_n_m",
            &[self.external_moment_limit_n_m],
        )?;
        positive("max_dt_s", &[self.max_dt_s])?;
        positive(
            "external_moment_measured_max_age_s",
            &[self.external_moment_measured_max_age_s],
        )?;
        let lag = self.external_moment_actuator_lag_s;
        if !(lag.is_finite() && lag >= 0.0) {
            return Err(ConfigError {
                key: "external_moment_actuator_lag_s",
                reason: "must be finite and >= 0",
            });
        }
        // One step per estimate (1 ms): the discrete pole 1 − dt/τ must stay well inside.
        if self.external_moment_time_constant_s < 0.01 {
            return Err(ConfigError {
                key: "external_moment_time_constant_s",
                reason: "must be >= 0.01 s (ten estimate periods)",
            });
        }
        Ok(())
    }
}

/// The reference for a setpoint `age_ns` old: past `max_age_ns` the commander has stopped, and
/// the vehicle holds the last setpoint's attitude at rest, without the feed-forward rate of a
/// manoeuvre nobody flies any more. `true` while holding.
pub fn reference_for_age(
    reference: AttitudeReference,
    age_ns: u64,
    max_age_ns: u64,
) -> (AttitudeReference, bool) {
    if age_ns <= max_age_ns {
        return (reference, false);
    }
    let hold = AttitudeReference {
        attitude: reference.attitude,
        body_rate_rad_s: Vector3::zeros(),
    };
    (hold, true)
}

/// The estimated rotational state.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeState {
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_rad_s: Vector3<f64>,
}

/// The attitude reference.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeReference {
    pub attitude: UnitQuaternion<f64>,
    /// Feed-forward body rate of the reference, in its own body frame, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
}

/// A momentum-based observer of the external moment about the CoG, in B (derivation in the
/// crate's doc). Discretely, with the body rate `ω_k` of estimate k and the moment `M_{k−1}`
/// commanded at the estimate before: `I_k = I_{k−1} + (M_{k−1} − ω_{k−1} × J ω_{k−1} + M̂_{k−1})
/// dt`, `M̂_k = K (J ω_k − I_k)`; for a constant `M_ext` (and the gyroscopic term constant over
/// the step) `M̂_k − M_ext = (1 − K dt)(M̂_{k−1} − M_ext)`.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalMomentObserver {
    inertia_kg_m2: Matrix3<f64>,
    gain_per_s: f64,
    max_dt_s: f64,
    /// The rotors' lag the commanded moment goes through before it acts, s (0: none).
    actuator_time_constant_s: f64,
    /// The share of a new command that acts over the next step: `1 − e^{−dt/τ_a}` of the
    /// last step (1 on the first).
    command_share: f64,
    state: Option<MomentObserverState>,
}

/// The observer's state (for the handover): the momentum integral, N m s, the estimate, N m,
/// the moment commanded last, N m, the gyroscopic moment at the last rate, N m, and the stamp
/// of the last estimate, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MomentObserverState {
    pub integral_n_m_s: Vector3<f64>,
    pub estimate_n_m: Vector3<f64>,
    pub last_moment_n_m: Vector3<f64>,
    pub last_body_rate_rad_s: Vector3<f64>,
    pub last_stamp_ns: u64,
}

impl ExternalMomentObserver {
    pub fn new(
        inertia_kg_m2: Matrix3<f64>,
        time_constant_s: f64,
        max_dt_s: f64,
        actuator_time_constant_s: f64,
    ) -> Self {
        Self {
            inertia_kg_m2,
            gain_per_s: 1.0 / time_constant_s,
            max_dt_s,
            actuator_time_constant_s,
            command_share: 1.0,
            state: None,
        }
    }

    pub fn reset(&mut self) {
        self.state = None;
    }

    pub fn state(&self) -> Option<MomentObserverState> {
        self.state
    }

    pub fn restore(&mut self, state: Option<MomentObserverState>) {
        self.state = state;
    }

    /// Advances to the estimate stamped `stamp_ns` with body rate `omega`; returns `M̂`. The
    /// first estimate, an older or repeated stamp, or a gap longer than `max_dt_s` starts the
    /// integral from the present momentum, keeping the estimate; so does a step over which
    /// the moment that acted is [`ActedMoment::Unknown`].
    pub fn update(
        &mut self,
        stamp_ns: u64,
        omega: &Vector3<f64>,
        acted: ActedMoment,
    ) -> Vector3<f64> {
        let j = &self.inertia_kg_m2;
        let k = self.gain_per_s;
        let momentum = j * omega;
        let next = match self.state {
            Some(s)
                if acted != ActedMoment::Unknown
                    && stamp_ns > s.last_stamp_ns
                    && (stamp_ns - s.last_stamp_ns) as f64 * 1e-9 <= self.max_dt_s =>
            {
                let dt = (stamp_ns - s.last_stamp_ns) as f64 * 1e-9;
                self.command_share = if self.actuator_time_constant_s > 0.0 {
                    1.0 - (-dt / self.actuator_time_constant_s).exp()
                } else {
                    1.0
                };
                let w = s.last_body_rate_rad_s;
                let acted = match acted {
                    ActedMoment::Measured(m) => m,
                    _ => s.last_moment_n_m,
                };
                let integral = s.integral_n_m_s + (acted - w.cross(&(j * w)) + s.estimate_n_m) * dt;
                MomentObserverState {
                    integral_n_m_s: integral,
                    estimate_n_m: k * (momentum - integral),
                    last_moment_n_m: s.last_moment_n_m,
                    last_body_rate_rad_s: *omega,
                    last_stamp_ns: stamp_ns,
                }
            }
            previous => {
                self.command_share = 1.0;
                let estimate = previous.map_or(Vector3::zeros(), |s| s.estimate_n_m);
                MomentObserverState {
                    integral_n_m_s: momentum - estimate / k,
                    estimate_n_m: estimate,
                    last_moment_n_m: previous.map_or(Vector3::zeros(), |s| s.last_moment_n_m),
                    last_body_rate_rad_s: *omega,
                    last_stamp_ns: stamp_ns,
                }
            }
        };
        self.state = Some(next);
        next.estimate_n_m
    }

    /// The moment about the CoG commanded this cycle, N m. What acts over the next step is
    /// the rotors' response to it: with `actuator_time_constant_s`, a first-order lag from
    /// the moment acting now (exact for a piecewise-constant command), which is what the
    /// integral then uses; otherwise the command itself.
    pub fn record_command(&mut self, moment_n_m: &Vector3<f64>) {
        let share = self.command_share;
        if let Some(s) = self.state.as_mut() {
            s.last_moment_n_m += share * (moment_n_m - s.last_moment_n_m);
        }
    }
}

/// The cascade. Without the observer it has no memory: each cycle depends only on its inputs.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    config: AttitudeControlConfig,
    inertia_kg_m2: Matrix3<f64>,
    /// From the centre of gravity to the centre of the rotor plane, in B, m.
    com_offset_m: Vector3<f64>,
    observer: ExternalMomentObserver,
}

/// One cycle's result.
#[derive(Debug, Clone, Copy)]
pub struct AttitudeOutput {
    pub body_rate_setpoint_rad_s: Vector3<f64>,
    /// About the centre of the rotor plane, N m.
    pub moment_n_m: Vector3<f64>,
    /// True if the attitude loop asked for more than `max_body_rate_rad_s` and was limited.
    pub rate_limited: bool,
    /// The observer's estimate of the external moment about the CoG, N m (zero without).
    pub external_moment_n_m: Vector3<f64>,
    /// True if that estimate was beyond `external_moment_limit_n_m` and held there.
    pub observer_limited: bool,
}

impl AttitudeController {
    pub fn new(
        config: AttitudeControlConfig,
        inertia_kg_m2: Matrix3<f64>,
        com_offset_m: Vector3<f64>,
    ) -> Self {
        let observer = ExternalMomentObserver::new(
            inertia_kg_m2,
            config.external_moment_time_constant_s,
            config.max_dt_s,
            config.external_moment_actuator_lag_s,
        );
        Self {
            config,
            inertia_kg_m2,
            com_offset_m,
            observer,
        }
    }

    /// Stops the observer (on the ground, disarmed, without an estimate).
    pub fn reset(&mut self) {
        self.observer.reset();
    }

    pub fn observer_state(&self) -> Option<MomentObserverState> {
        self.observer.state()
    }

    pub fn restore_observer(&mut self, state: Option<MomentObserverState>) {
        self.observer.restore(state);
    }

    /// The moment for this cycle, given the body force the position loop asked for; without
    /// the observer.
    pub fn update(
        &mut self,
        state: &AttitudeState,
        reference: &AttitudeReference,
        force_body_n: &Vector3<f64>,
    ) -> AttitudeOutput {
        self.update_observed(state, reference, force_body_n, None, None)
    }

    /// [`Self::update`], with the observer advanced to the estimate stamped `observe` (when
    /// it is configured and `observe` is given: in the air); `None` resets it. `measured` is
    /// the wrench measured at the start of the step to it, used with
    /// `external_moment_source = "measured"` (without it, the command is).
    pub fn update_observed(
        &mut self,
        state: &AttitudeState,
        reference: &AttitudeReference,
        force_body_n: &Vector3<f64>,
        observe: Option<u64>,
        measured: Option<&MeasuredWrench>,
    ) -> AttitudeOutput {
        // About the CoG: the rotors' moment about the rotor-plane centre plus r_off × F.
        let acted = match (self.config.external_moment_source, measured) {
            (MomentSource::Command, _) => ActedMoment::Commanded,
            (MomentSource::Measured, Some(m)) => {
                ActedMoment::Measured(m.moment_body_n_m + self.com_offset_m.cross(&m.force_body_n))
            }
            (MomentSource::Measured, None) => ActedMoment::Unknown,
        };
        let (external_moment_n_m, observer_limited) =
            match observe.filter(|_| self.config.external_moment_observer) {
                Some(stamp_ns) => {
                    let raw = self
                        .observer
                        .update(stamp_ns, &state.body_rate_rad_s, acted);
                    let limit = self.config.external_moment_limit_n_m;
                    (
                        raw.map(|m| m.clamp(-limit, limit)),
                        raw.iter().any(|m| m.abs() > limit),
                    )
                }
                None => {
                    self.observer.reset();
                    (Vector3::zeros(), false)
                }
            };
        let error = state.attitude.inverse() * reference.attitude;
        let q = error.quaternion();
        let shorter_way = if q.w >= 0.0 { 1.0 } else { -1.0 };
        // 2 q_v is the rotation vector for small errors, so k_attitude is a plain 1/s gain.
        let attitude_error_rad = 2.0 * shorter_way * q.vector();
        // The reference's own rate, seen from the current body frame.
        let feed_forward = error.transform_vector(&reference.body_rate_rad_s);
        let mut rate_setpoint = Vector3::from(self.config.k_attitude_per_s)
            .component_mul(&attitude_error_rad)
            + feed_forward;
        let rate_norm = rate_setpoint.norm();
        let rate_limited = rate_norm > self.config.max_body_rate_rad_s;
        if rate_limited {
            // Limit the magnitude but keep the direction: the rotation still heads the
            // shortest way to the reference.
            rate_setpoint *= self.config.max_body_rate_rad_s / rate_norm;
        }
        let omega = state.body_rate_rad_s;
        let angular_acceleration =
            Vector3::from(self.config.k_rate_per_s).component_mul(&(rate_setpoint - omega));
        let moment_about_cog = self.inertia_kg_m2 * angular_acceleration
            + omega.cross(&(self.inertia_kg_m2 * omega))
            - external_moment_n_m;
        self.observer.record_command(&moment_about_cog);
        // The rotors act about the rotor-plane centre; the force there adds r_off × F about
        // the CoG, so ask the rotors for that much less.
        let moment_n_m = moment_about_cog - self.com_offset_m.cross(force_body_n);
        AttitudeOutput {
            body_rate_setpoint_rad_s: rate_setpoint,
            moment_n_m,
            rate_limited,
            external_moment_n_m,
            observer_limited,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn a_stale_setpoint_is_held_without_its_feed_forward_rate() {
        let turning = AttitudeReference {
            attitude: UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.2),
            body_rate_rad_s: Vector3::new(0.0, 0.6, 0.0),
        };
        let ms = 1_000_000u64;
        let (r, holding) = reference_for_age(turning, 500 * ms, 500 * ms);
        assert!(!holding && r.body_rate_rad_s == turning.body_rate_rad_s);
        let (r, holding) = reference_for_age(turning, 501 * ms, 500 * ms);
        assert!(holding && r.attitude == turning.attitude);
        assert_eq!(r.body_rate_rad_s, Vector3::zeros());
    }

    /// The tests' gains and limits: the observer off, on the command source without a lag.
    fn config() -> AttitudeControlConfig {
        AttitudeControlConfig {
            k_attitude_per_s: [6.0, 6.0, 4.0],
            k_rate_per_s: [25.0, 25.0, 15.0],
            max_body_rate_rad_s: 3.0,
            setpoint_max_rate_rad_s: 3.0,
            setpoint_max_age_s: 0.5,
            estimate_max_age_s: 0.02,
            refused_force_hold_s: 0.5,
            min_force_weight_fraction: 0.05,
            max_force_reach_factor: 2.0,
            force_deadline_s: 0.05,
            external_moment_observer: false,
            external_moment_time_constant_s: 0.05,
            external_moment_limit_n_m: 1.0,
            max_dt_s: 0.05,
            external_moment_actuator_lag_s: 0.0,
            external_moment_source: MomentSource::Command,
            external_moment_measured_max_age_s: 0.003,
        }
    }

    fn controller(com_offset_m: Vector3<f64>) -> AttitudeController {
        AttitudeController::new(
            AttitudeControlConfig {
                k_rate_per_s: [20.0, 20.0, 10.0],
                ..config()
            },
            Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09)),
            com_offset_m,
        )
    }

    fn still(attitude: UnitQuaternion<f64>) -> AttitudeState {
        AttitudeState {
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    fn target(attitude: UnitQuaternion<f64>) -> AttitudeReference {
        AttitudeReference {
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    #[test]
    fn small_pitch_error_gives_positive_pitch_moment_with_the_gains() {
        let mut c = controller(Vector3::zeros());
        let angle = 0.01;
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle)),
            &Vector3::zeros(),
        );
        // ω_des ≈ 6·0.01, M = J_yy · 20 · ω_des.
        let expected = 0.04 * 20.0 * 6.0 * 2.0 * (angle / 2.0).sin();
        assert!((out.moment_n_m.y - expected).abs() < 1e-12);
        assert!(out.moment_n_m.x.abs() < 1e-15 && out.moment_n_m.z.abs() < 1e-15);
    }

    #[test]
    fn error_is_in_the_body_frame() {
        // Upside down (180° about y), a roll error about body x must give a body-x moment of
        // the same sign, not a mirrored one.
        let mut c = controller(Vector3::zeros());
        let base = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI);
        let goal = base * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.05);
        let out = c.update(&still(base), &target(goal), &Vector3::zeros());
        assert!(out.moment_n_m.x > 0.0 && out.moment_n_m.y.abs() < 1e-12);
    }

    #[test]
    fn the_shorter_way_round_is_taken() {
        // A 350° rotation about z is a −10° one: the controller must turn negatively.
        let mut c = controller(Vector3::zeros());
        let goal = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 350f64.to_radians());
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(goal),
            &Vector3::zeros(),
        );
        assert!(out.body_rate_setpoint_rad_s.z < 0.0);
        // Same attitude, the other quaternion sign: same answer.
        let negated = UnitQuaternion::new_unchecked(-goal.into_inner());
        let again = c.update(
            &still(UnitQuaternion::identity()),
            &target(negated),
            &Vector3::zeros(),
        );
        assert!((again.moment_n_m - out.moment_n_m).norm() < 1e-12);
    }

    #[test]
    fn spinning_body_gets_the_gyroscopic_term() {
        let mut c = controller(Vector3::zeros());
        let omega = Vector3::new(1.0, 2.0, 0.5);
        let state = AttitudeState {
            attitude: UnitQuaternion::identity(),
            body_rate_rad_s: omega,
        };
        // The reference spins with the body: no rate error, only ω × Jω remains.
        let reference = AttitudeReference {
            attitude: UnitQuaternion::identity(),
            body_rate_rad_s: omega,
        };
        let out = c.update(&state, &reference, &Vector3::zeros());
        let j = Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09));
        assert!((out.moment_n_m - omega.cross(&(j * omega))).norm() < 1e-12);
    }

    #[test]
    fn com_offset_moment_is_removed_from_the_rotor_moment() {
        // CoG 1 cm below the rotor plane centre... r_off points from CoG to centre: −z (up).
        let r_off = Vector3::new(0.0, 0.0, -0.01);
        let mut c = controller(r_off);
        let force = Vector3::new(2.0, 0.0, -30.0);
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(UnitQuaternion::identity()),
            &force,
        );
        // The force acting at the centre adds r_off × F about the CoG; the rotors must
        // produce the opposite so that the CoG sees zero.
        assert!((out.moment_n_m + r_off.cross(&force)).norm() < 1e-12);
        assert!(out.moment_n_m.norm() > 0.0);
    }

    #[test]
    fn large_errors_are_rate_limited_and_reported() {
        let mut c = controller(Vector3::zeros());
        let goal = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 2.0);
        let out = c.update(
            &still(UnitQuaternion::identity()),
            &target(goal),
            &Vector3::zeros(),
        );
        assert!(out.rate_limited);
        assert!((out.body_rate_setpoint_rad_s.norm() - 3.0).abs() < 1e-12);
    }

    /// A rigid body integrated independently (RK4 of Euler's equation with a full inertia
    /// matrix, 10 substeps per 1 ms step) under a varying commanded moment and a constant
    /// external one, spinning so that ω × Jω matters: the observer's estimate follows the
    /// first-order law M_ext (1 − e^{−t/τ}) and ends on M_ext.
    #[test]
    fn the_observer_converges_to_a_constant_external_moment_with_its_time_constant() {
        let j = Matrix3::new(0.03, 0.001, 0.0, 0.001, 0.04, 0.002, 0.0, 0.002, 0.09);
        let j_inv = j.try_inverse().unwrap();
        let tau = 0.05;
        let external = Vector3::new(0.05, -0.12, 0.03);
        let mut observer = ExternalMomentObserver::new(j, tau, 0.05, 0.0);
        let mut omega = Vector3::new(0.3, -0.2, 0.5);
        observer.update(0, &omega, ActedMoment::Commanded);
        let dt = 1e-3;
        let derivative =
            |w: &Vector3<f64>, m: &Vector3<f64>| j_inv * (m + external - w.cross(&(j * w)));
        for k in 1..=400u64 {
            let t = k as f64 * dt;
            let moment = Vector3::new(0.02 * (5.0 * t).sin(), 0.01, -0.01 * (3.0 * t).cos());
            observer.record_command(&moment);
            let h = dt / 10.0;
            for _ in 0..10 {
                let k1 = derivative(&omega, &moment);
                let k2 = derivative(&(omega + 0.5 * h * k1), &moment);
                let k3 = derivative(&(omega + 0.5 * h * k2), &moment);
                let k4 = derivative(&(omega + h * k3), &moment);
                omega += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
            let estimate = observer.update(k * 1_000_000, &omega, ActedMoment::Commanded);
            let expected = external * (1.0 - (-t / tau).exp());
            // The observer holds ω × Jω over each step: an error of the order of its change.
            assert!(
                (estimate - expected).norm() < 0.03 * external.norm(),
                "{k}: {estimate} vs {expected}"
            );
        }
        let last = observer.state().unwrap().estimate_n_m;
        assert!((last - external).norm() < 0.01 * external.norm(), "{last}");
    }

    /// The cascade with the observer on a body whose inertia is 15% more than the model's and
    /// with a constant disturbing moment: its attitude error is far smaller than without.
    #[test]
    fn the_observer_holds_the_attitude_against_a_moment_and_an_inertia_error() {
        let fly = |observer: bool| {
            let mut c = AttitudeController::new(
                AttitudeControlConfig {
                    external_moment_observer: observer,
                    ..config()
                },
                Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09)),
                Vector3::zeros(),
            );
            let j_true = Matrix3::from_diagonal(&Vector3::new(0.0345, 0.046, 0.099));
            let j_inv = j_true.try_inverse().unwrap();
            let disturbance = Vector3::new(0.1, -0.2, 0.05);
            let mut attitude = UnitQuaternion::identity();
            let mut omega = Vector3::zeros();
            let mut applied = Vector3::zeros();
            let mut worst = 0.0f64;
            for k in 0..3000u64 {
                let state = AttitudeState {
                    attitude,
                    body_rate_rad_s: omega,
                };
                let out = c.update_observed(
                    &state,
                    &target(UnitQuaternion::identity()),
                    &Vector3::zeros(),
                    Some(k * 1_000_000),
                    None,
                );
                let dt = 1e-3;
                let alpha = j_inv * (applied + disturbance - omega.cross(&(j_true * omega)));
                attitude *= UnitQuaternion::from_scaled_axis((omega + 0.5 * alpha * dt) * dt);
                omega += alpha * dt;
                applied = out.moment_n_m;
                if k > 1000 {
                    worst = worst.max(attitude.angle());
                }
            }
            worst
        };
        let (with, without) = (fly(true), fly(false));
        assert!(without > 0.01, "{without}");
        assert!(with < 0.02 * without, "{with} vs {without}");
    }

    /// Actuators far from the observer's model: a 25 ms lag (it assumes 13.5 ms), a rate limit
    /// of 3 N m/s and saturation at ±0.25 N m per axis, integrated here independently of the
    /// controller, through a 0.6 rad step of the attitude reference. With the measured moment
    /// the estimate stays on the true external moment all along; with the command it takes the
    /// actuators' shortfall for an external moment.
    #[test]
    fn the_measured_source_sees_only_the_external_moment_through_lags_limits_and_saturation() {
        let inertia = Matrix3::from_diagonal(&Vector3::new(0.03, 0.04, 0.09));
        let external = Vector3::new(0.05, -0.08, 0.02);
        let fly = |source: MomentSource| {
            let mut c = AttitudeController::new(
                AttitudeControlConfig {
                    external_moment_observer: true,
                    external_moment_actuator_lag_s: 0.0135,
                    external_moment_source: source,
                    ..config()
                },
                inertia,
                Vector3::zeros(),
            );
            let j_inv = inertia.try_inverse().unwrap();
            let goal = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.6);
            let (lag_s, rate_limit, saturation) = (0.025, 3.0, 0.25);
            let mut attitude = UnitQuaternion::identity();
            let mut omega = Vector3::zeros();
            let mut acting = Vector3::zeros();
            let mut command;
            let mut worst_error_n_m = 0.0f64;
            let mut saturated_steps = 0;
            let dt = 1e-3;
            let substeps = 10;
            for k in 0..2000u64 {
                let measured = MeasuredWrench {
                    force_body_n: Vector3::zeros(),
                    moment_body_n_m: acting,
                };
                let reference = if k < 300 {
                    UnitQuaternion::identity()
                } else {
                    goal
                };
                let out = c.update_observed(
                    &AttitudeState {
                        attitude,
                        body_rate_rad_s: omega,
                    },
                    &target(reference),
                    &Vector3::zeros(),
                    Some(k * 1_000_000),
                    Some(&measured),
                );
                if k > 250 {
                    worst_error_n_m =
                        worst_error_n_m.max((out.external_moment_n_m - external).norm());
                }
                command = out.moment_n_m;
                let h = dt / substeps as f64;
                for _ in 0..substeps {
                    let goal_moment = command.map(|m| m.clamp(-saturation, saturation));
                    let rate =
                        ((goal_moment - acting) / lag_s).map(|r| r.clamp(-rate_limit, rate_limit));
                    acting += rate * h;
                    let alpha = j_inv * (acting + external - omega.cross(&(inertia * omega)));
                    attitude *= UnitQuaternion::from_scaled_axis((omega + 0.5 * alpha * h) * h);
                    omega += alpha * h;
                }
                if command.iter().any(|m| m.abs() > saturation) {
                    saturated_steps += 1;
                }
            }
            assert!(
                saturated_steps > 20,
                "the step saturates: {saturated_steps}"
            );
            (worst_error_n_m, attitude.angle_to(&goal))
        };
        let (measured, measured_final_rad) = fly(MomentSource::Measured);
        let (commanded, commanded_final_rad) = fly(MomentSource::Command);
        assert!(
            measured_final_rad < 0.01,
            "measured: {measured_final_rad} rad off"
        );
        assert!(measured < 0.05 * external.norm(), "measured: {measured}");
        assert!(
            commanded > 0.5 * external.norm(),
            "commanded: {commanded} (ends {commanded_final_rad} rad off)"
        );
    }
}
