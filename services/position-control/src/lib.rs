//! Position control: the paper's PID with feed-forward. It turns the position error in the world
//! frame into the total force the body must produce, expressed in the body frame.
//!
//! The paper writes `F_B = R_IBᵀ (k_p e + k_d ė + k_i ∫e + m g + p̈_des)` in a z-up frame. In
//! NED, holding the vehicle against gravity takes a force along −z, and the feed-forward must
//! be scaled by the mass to be a force, so here
//! `F_W = m (k_p e + k_d ė + k_i ∫e + p̈_des − g_W)`, `g_W = (0, 0, +g)`, `F_B = R_wbᵀ F_W`.
//! The gains are per unit mass (1/s², 1/s, 1/s³), so they do not change with the payload.
//!
//! **The external-force observer** ([`ExternalForceObserver`], `external_force_observer` in
//! position-control.toml). Newton for the centre of gravity, in W:
//! `m v̇ = F + m g_W + F_ext`, where `F` is the force the controller commanded and `F_ext`
//! everything it does not know: wind and drag, a contact, and the model's own errors (a
//! heavier plant, weaker rotors) seen as a force. With the momentum `p = m v` the residual
//! `F̂ = K (p(t) − p(0) − ∫₀ᵗ (F + m g_W + F̂) dτ)` obeys `dF̂/dt = K (ṗ − F − m g_W − F̂) =
//! K (F_ext − F̂)`: a first-order lag of time constant `1/K` towards the true external force,
//! computed from the velocity alone (no differentiated or measured acceleration, so no noise
//! amplification). The controller subtracts it from its force; what is left for the PID is the
//! part faster than `1/K`. The force control along a contact normal reads its contact force
//! from it.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Deserialize;
use voliro_vehicle::GRAVITY_M_S2;

/// Gains and limits, from `config/position-control.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PositionControlConfig {
    /// Proportional gain per axis (x, y, z), 1/s².
    pub kp_per_s2: [f64; 3],
    /// Derivative gain per axis, 1/s.
    pub kd_per_s: [f64; 3],
    /// Integral gain per axis, 1/s³.
    pub ki_per_s3: [f64; 3],
    /// The integral's contribution is held within this acceleration per axis, m/s²: it is
    /// there to trim a steady disturbance, not to fight a saturated actuator.
    pub integral_limit_m_s2: f64,
    /// A gap between estimates longer than this skips the integral and derivative update.
    pub max_dt_s: f64,
    /// Deadline on the state estimate, s.
    pub estimate_deadline_s: f64,
    /// A pose setpoint older than this (against the estimate's cycle) is not used: the
    /// vehicle holds the position where it was when the setpoints stopped, s.
    pub setpoint_max_age_s: f64,
    /// Without a usable estimate in the air, the body's force is this fraction of the weight,
    /// straight up in the last attitude that was known: a slow open-loop descent (0.95: the
    /// vehicle sinks at 0.49 m/s²), never zero thrust.
    pub blind_descent_thrust_fraction: f64,
    /// Whether the external-force observer runs and its estimate is subtracted from the force
    /// (false: today's PID alone).
    #[serde(default)]
    pub external_force_observer: bool,
    /// The observer's time constant `1/K`, s.
    #[serde(default = "default_observer_time_constant_s")]
    pub external_force_time_constant_s: f64,
    /// The largest external force the observer's estimate may compensate, per axis, N: beyond
    /// it the estimate is held there and reported (a collision or a failing vehicle is not
    /// something to push against with all the thrust there is).
    #[serde(default = "default_external_force_limit_n")]
    pub external_force_limit_n: f64,
    /// Whether a setpoint's contact normal and force are flown (hybrid position/force
    /// control); false: they are ignored and the position is flown on every axis.
    #[serde(default)]
    pub contact_force_control: bool,
    /// Velocity damping along the contact normal in force control, 1/s (per unit mass): it
    /// sets the speed at which a push with no contact yet approaches the surface.
    #[serde(default = "default_contact_damping_per_s")]
    pub contact_damping_per_s: f64,
    /// The largest contact force a setpoint may ask for, N; a larger one is refused.
    #[serde(default = "default_max_contact_force_n")]
    pub max_contact_force_n: f64,
    /// The envelope a pose setpoint must lie in (`SetpointEnvelope`): its position within this
    /// distance of the estimate, m...
    pub setpoint_max_distance_m: f64,
    /// ...its velocity below this, m/s...
    pub setpoint_max_speed_m_s: f64,
    /// ...and its acceleration below this, m/s². Outside it, the last good setpoint is flown.
    pub setpoint_max_accel_m_s2: f64,
}

/// What a pose setpoint can be: the commander's references are smooth (minimum-jerk
/// keyframes, rate-limited offboard targets, landings from where the vehicle is), so they lie
/// near the vehicle and within what it can fly. A setpoint far outside (a corrupted message
/// whose quaternion survived, a bug upstream) is refused, and position control flies on the
/// last good one: closed loop, held at rest once it is `setpoint_max_age_s` old, as for
/// setpoints that stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointEnvelope {
    pub max_distance_m: f64,
    pub max_speed_m_s: f64,
    pub max_accel_m_s2: f64,
}

impl SetpointEnvelope {
    pub fn of(config: &PositionControlConfig) -> Self {
        Self {
            max_distance_m: config.setpoint_max_distance_m,
            max_speed_m_s: config.setpoint_max_speed_m_s,
            max_accel_m_s2: config.setpoint_max_accel_m_s2,
        }
    }

    /// Why a setpoint at `position_m` with `velocity_m_s` and `acceleration_m_s2` cannot be
    /// meant for a vehicle at `estimate_m`, if it cannot.
    pub fn refusal(
        &self,
        position_m: &Vector3<f64>,
        velocity_m_s: &Vector3<f64>,
        acceleration_m_s2: &Vector3<f64>,
        estimate_m: &Vector3<f64>,
    ) -> Option<&'static str> {
        // A NaN is within no bound: `within` is false for it.
        let within = |value: f64, bound: f64| value.is_finite() && value <= bound;
        if !within((position_m - estimate_m).norm(), self.max_distance_m) {
            return Some("a position far from the vehicle");
        }
        if !within(velocity_m_s.norm(), self.max_speed_m_s) {
            return Some("a velocity beyond the envelope");
        }
        if !within(acceleration_m_s2.norm(), self.max_accel_m_s2) {
            return Some("an acceleration beyond the envelope");
        }
        None
    }
}

fn default_observer_time_constant_s() -> f64 {
    0.1
}
fn default_external_force_limit_n() -> f64 {
    15.0
}
fn default_contact_damping_per_s() -> f64 {
    4.5
}
fn default_max_contact_force_n() -> f64 {
    15.0
}

/// A config value that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: &'static str,
}

impl PositionControlConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let non_negative = |key, values: &[f64]| {
            if values.iter().all(|v| v.is_finite() && *v >= 0.0) {
                Ok(())
            } else {
                Err(ConfigError {
                    key,
                    reason: "every entry must be finite and >= 0",
                })
            }
        };
        non_negative("kp_per_s2", &self.kp_per_s2)?;
        non_negative("kd_per_s", &self.kd_per_s)?;
        non_negative("ki_per_s3", &self.ki_per_s3)?;
        non_negative("integral_limit_m_s2", &[self.integral_limit_m_s2])?;
        for (key, v) in [
            ("max_dt_s", self.max_dt_s),
            ("estimate_deadline_s", self.estimate_deadline_s),
            ("setpoint_max_age_s", self.setpoint_max_age_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    key,
                    reason: "must be finite and > 0",
                });
            }
        }
        for (key, v) in [
            (
                "external_force_time_constant_s",
                self.external_force_time_constant_s,
            ),
            ("external_force_limit_n", self.external_force_limit_n),
            ("contact_damping_per_s", self.contact_damping_per_s),
            ("max_contact_force_n", self.max_contact_force_n),
            ("setpoint_max_distance_m", self.setpoint_max_distance_m),
            ("setpoint_max_speed_m_s", self.setpoint_max_speed_m_s),
            ("setpoint_max_accel_m_s2", self.setpoint_max_accel_m_s2),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    key,
                    reason: "must be finite and > 0",
                });
            }
        }
        // The observer is advanced once per estimate (1 ms): a time constant near that step
        // would overshoot (the discrete pole 1 − dt/τ goes negative below dt).
        if self.external_force_time_constant_s < 0.01 {
            return Err(ConfigError {
                key: "external_force_time_constant_s",
                reason: "must be >= 0.01 s (ten estimate periods)",
            });
        }
        // Below ~0.8 the descent is a fall; at 1 or above it is no descent.
        let f = self.blind_descent_thrust_fraction;
        if !(f.is_finite() && (0.8..1.0).contains(&f)) {
            return Err(ConfigError {
                key: "blind_descent_thrust_fraction",
                reason: "must be in [0.8, 1)",
            });
        }
        Ok(())
    }
}

/// Why a handed-over state cannot be continued from.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RestoreError {
    #[error("the integral is not finite")]
    NonFinite,
    #[error("the integral on axis {axis} is {value_m_s2} m/s², beyond this controller's limit of {limit_m_s2} m/s²")]
    BeyondLimit {
        axis: usize,
        value_m_s2: f64,
        limit_m_s2: f64,
    },
    #[error("the external force estimate on axis {axis} is {value_n} N, beyond this controller's limit of {limit_n} N")]
    ObserverBeyondLimit {
        axis: usize,
        value_n: f64,
        limit_n: f64,
    },
    #[error("the observer's state is not finite")]
    ObserverNonFinite,
}

/// The estimated state the controller needs.
#[derive(Debug, Clone, Copy)]
pub struct PositionState {
    pub stamp_ns: u64,
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// The reference, in W.
#[derive(Debug, Clone, Copy)]
pub struct PositionReference {
    pub position_m: Vector3<f64>,
    pub velocity_m_s: Vector3<f64>,
    pub acceleration_m_s2: Vector3<f64>,
}

/// Force control along a contact normal: push with `force_n` along the unit vector `normal_w`
/// (into the surface), fly the position across it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactReference {
    pub normal_w: Vector3<f64>,
    pub force_n: f64,
}

/// Why a setpoint's contact request is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContactError {
    #[error("the contact normal {0:?} is neither zero nor a unit vector")]
    NotUnit([f64; 3]),
    #[error("the contact force {force_n} N is not in [0, {max_n}] N")]
    BadForce { force_n: f64, max_n: f64 },
}

/// The contact request of a setpoint: `None` for a zero normal (position control), refused if
/// the normal is not a unit vector or the force is outside `[0, max_n]` (or not finite).
pub fn contact_reference(
    normal_w: [f64; 3],
    force_n: f64,
    max_n: f64,
) -> Result<Option<ContactReference>, ContactError> {
    let n = Vector3::from(normal_w);
    if !n.iter().all(|v| v.is_finite()) {
        return Err(ContactError::NotUnit(normal_w));
    }
    if n == Vector3::zeros() {
        return Ok(None);
    }
    if (n.norm() - 1.0).abs() > 1e-6 {
        return Err(ContactError::NotUnit(normal_w));
    }
    if !(force_n.is_finite() && (0.0..=max_n).contains(&force_n)) {
        return Err(ContactError::BadForce { force_n, max_n });
    }
    Ok(Some(ContactReference {
        normal_w: n,
        force_n,
    }))
}

/// A momentum-based observer of the external force on the centre of gravity, in W (the
/// derivation is in the crate's doc). Discretely, with the velocity `v_k` of estimate k and
/// the force `F_{k−1}` commanded at the estimate before (it acted over the step):
/// `I_k = I_{k−1} + (F_{k−1} + m g_W + F̂_{k−1}) dt`, `F̂_k = K (m v_k − I_k)`. If the true
/// external force is constant over the step, `m v_k − m v_{k−1} = (F_{k−1} + m g_W + F_ext) dt`
/// and so `F̂_k − F_ext = (1 − K dt)(F̂_{k−1} − F_ext)`: the estimate closes on the external
/// force by the factor `1 − K dt` per step, the discrete image of `e^{−t/τ}`.
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalForceObserver {
    mass_kg: f64,
    gain_per_s: f64,
    /// `I`: the momentum the known forces and the estimate account for, N s. `None`: not
    /// running (on the ground, or reset).
    integral_n_s: Option<Vector3<f64>>,
    estimate_n: Vector3<f64>,
    last_force_w_n: Vector3<f64>,
}

/// The observer's state, for the handover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverState {
    pub integral: Vector3<f64>,
    pub estimate: Vector3<f64>,
    pub last_command: Vector3<f64>,
}

impl ExternalForceObserver {
    pub fn new(mass_kg: f64, time_constant_s: f64) -> Self {
        Self {
            mass_kg,
            gain_per_s: 1.0 / time_constant_s,
            integral_n_s: None,
            estimate_n: Vector3::zeros(),
            last_force_w_n: Vector3::zeros(),
        }
    }

    /// Stops it and forgets the estimate (on the ground the ground's reaction is external
    /// too, and must not be pushed against at lift-off).
    pub fn reset(&mut self) {
        self.integral_n_s = None;
        self.estimate_n = Vector3::zeros();
    }

    /// Advances by `dt_s` (`None`: a gap, or the first estimate) to the velocity `velocity_m_s`.
    /// After a gap the integral restarts from the present momentum, keeping the estimate.
    pub fn update(&mut self, velocity_m_s: &Vector3<f64>, dt_s: Option<f64>) -> Vector3<f64> {
        let momentum = self.mass_kg * velocity_m_s;
        let k = self.gain_per_s;
        match (self.integral_n_s, dt_s) {
            (Some(integral), Some(dt)) => {
                let gravity = Vector3::new(0.0, 0.0, self.mass_kg * GRAVITY_M_S2);
                let integral = integral + (self.last_force_w_n + gravity + self.estimate_n) * dt;
                self.estimate_n = k * (momentum - integral);
                self.integral_n_s = Some(integral);
            }
            // F̂ = K (p − I) holds with I = p − F̂ / K: the estimate carries on unchanged.
            _ => self.integral_n_s = Some(momentum - self.estimate_n / k),
        }
        self.estimate_n
    }

    /// The force commanded this cycle, in W, N: it acts until the next estimate.
    pub fn record_command(&mut self, force_w_n: &Vector3<f64>) {
        self.last_force_w_n = *force_w_n;
    }

    pub fn estimate_n(&self) -> Vector3<f64> {
        self.estimate_n
    }

    pub fn state(&self) -> Option<ObserverState> {
        self.integral_n_s.map(|integral| ObserverState {
            integral,
            estimate: self.estimate_n,
            last_command: self.last_force_w_n,
        })
    }

    pub fn restore(&mut self, state: Option<ObserverState>) {
        match state {
            None => {
                self.reset();
                self.last_force_w_n = Vector3::zeros();
            }
            Some(s) => {
                self.integral_n_s = Some(s.integral);
                self.estimate_n = s.estimate;
                self.last_force_w_n = s.last_command;
            }
        }
    }
}

/// The reference for a setpoint `age_ns` old. Once it is older than `max_age_ns` the
/// commander has stopped (its process died or hangs): hold its last position, at rest. Its
/// feed-forward is not flown on: it belongs to a trajectory nobody follows any more. The last
/// setpoint is the one the vehicle tracked within millimetres, so the hold needs no state of
/// its own (and a swapped-in controller holds the same point). `true` while holding.
pub fn reference_for_age(
    reference: PositionReference,
    age_ns: u64,
    max_age_ns: u64,
) -> (PositionReference, bool) {
    if age_ns <= max_age_ns {
        return (reference, false);
    }
    let hold = PositionReference {
        position_m: reference.position_m,
        velocity_m_s: Vector3::zeros(),
        acceleration_m_s2: Vector3::zeros(),
    };
    (hold, true)
}

/// The PID with its integral state, the external-force observer and the force control.
#[derive(Debug, Clone)]
pub struct PositionController {
    config: PositionControlConfig,
    mass_kg: f64,
    integral_m_s2: Vector3<f64>,
    last_stamp_ns: Option<u64>,
    observer: ExternalForceObserver,
    /// The observer's estimate along the contact normal when force control began, N: what
    /// pushed along the normal before any contact (the model's error, the wind), so that only
    /// the rest is read as the contact force.
    contact_disturbance_n: Option<f64>,
    /// Whether the last cycle held the observer's estimate at its limit.
    observer_limited: bool,
}

/// The force one cycle asks for, and what went into it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceOutput {
    /// In B, N.
    pub force_body_n: Vector3<f64>,
    /// In W, N.
    pub force_world_n: Vector3<f64>,
    /// The observer's estimate of the external force, in W, N (zero without the observer).
    pub external_force_w_n: Vector3<f64>,
    /// The contact force the observer reads along the normal, N (force control only).
    pub contact_force_estimate_n: Option<f64>,
}

impl PositionController {
    pub fn new(config: PositionControlConfig, mass_kg: f64) -> Self {
        let observer = ExternalForceObserver::new(mass_kg, config.external_force_time_constant_s);
        Self {
            config,
            mass_kg,
            integral_m_s2: Vector3::zeros(),
            last_stamp_ns: None,
            observer,
            contact_disturbance_n: None,
            observer_limited: false,
        }
    }

    /// Forgets the integral and the observer (the vehicle is on the ground, or the estimate
    /// is not usable).
    pub fn reset(&mut self) {
        self.integral_m_s2 = Vector3::zeros();
        self.last_stamp_ns = None;
        self.observer.reset();
        self.contact_disturbance_n = None;
    }

    /// The force that acted over the last step was not the one commanded (attitude-control
    /// refused it by physics and flew another): the observer integrates `force_w_n` instead, so
    /// that it does not take the difference for an external force and wind up to its limit.
    pub fn correct_flown_force(&mut self, force_w_n: &Vector3<f64>) {
        self.observer.record_command(force_w_n);
    }

    /// The observer's state (None: not running), and the contact disturbance, for the
    /// handover.
    pub fn observer_state(&self) -> (Option<ObserverState>, Option<f64>) {
        (self.observer.state(), self.contact_disturbance_n)
    }

    /// Continues the observer and the force control from another instance. An estimate
    /// beyond this controller's `external_force_limit_n` is refused, not clipped, as the
    /// integral is.
    pub fn restore_observer(
        &mut self,
        state: Option<ObserverState>,
        contact_disturbance_n: Option<f64>,
    ) -> Result<(), RestoreError> {
        if let Some(s) = &state {
            let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
            let all_finite = finite(&s.integral)
                && finite(&s.estimate)
                && finite(&s.last_command)
                && contact_disturbance_n.unwrap_or(0.0).is_finite();
            if !all_finite {
                return Err(RestoreError::ObserverNonFinite);
            }
            let limit = self.config.external_force_limit_n;
            if let Some(axis) = (0..3).find(|&a| s.estimate[a].abs() > limit) {
                return Err(RestoreError::ObserverBeyondLimit {
                    axis,
                    value_n: s.estimate[axis],
                    limit_n: limit,
                });
            }
        }
        self.observer.restore(state);
        self.contact_disturbance_n = contact_disturbance_n;
        Ok(())
    }

    /// Whether the last cycle held the observer's estimate at `external_force_limit_n`.
    pub fn observer_limited(&self) -> bool {
        self.observer_limited
    }

    /// The integral term, m/s², for logging and tests.
    pub fn integral_m_s2(&self) -> Vector3<f64> {
        self.integral_m_s2
    }

    /// The stamp of the estimate the integral was last advanced at.
    pub fn last_stamp_ns(&self) -> Option<u64> {
        self.last_stamp_ns
    }

    /// Continues from another instance's integral and stamp (a hot-swap or a restart). An
    /// integral this controller's limit would never have reached is refused, not clipped: the
    /// instance is not the one to continue from it.
    pub fn restore(
        &mut self,
        integral_m_s2: Vector3<f64>,
        last_stamp_ns: Option<u64>,
    ) -> Result<(), RestoreError> {
        if !integral_m_s2.iter().all(|v| v.is_finite()) {
            return Err(RestoreError::NonFinite);
        }
        let limit = self.config.integral_limit_m_s2;
        if let Some(axis) = (0..3).find(|&a| integral_m_s2[a].abs() > limit) {
            return Err(RestoreError::BeyondLimit {
                axis,
                value_m_s2: integral_m_s2[axis],
                limit_m_s2: limit,
            });
        }
        self.integral_m_s2 = integral_m_s2;
        self.last_stamp_ns = last_stamp_ns;
        Ok(())
    }

    /// The blind descent's body-frame force, N: `blind_descent_thrust_fraction` of the weight,
    /// up in the world, expressed in the last attitude known to be right. The integral is
    /// forgotten: it trimmed a state no longer seen.
    pub fn blind_descent(&mut self, last_known_attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
        self.reset();
        let force_world = Vector3::new(
            0.0,
            0.0,
            -self.config.blind_descent_thrust_fraction * self.mass_kg * GRAVITY_M_S2,
        );
        last_known_attitude.inverse_transform_vector(&force_world)
    }

    /// The body-frame force for this estimate, N. `dt` comes from the estimate stamps. The
    /// integral advances only when `integrate` (in the air: on the ground it would wind up
    /// against the ground's reaction).
    pub fn update(
        &mut self,
        state: &PositionState,
        reference: &PositionReference,
        integrate: bool,
    ) -> Vector3<f64> {
        self.update_with_contact(state, reference, None, integrate)
            .force_body_n
    }

    /// [`Self::update`] with a contact request. In force control (the request given and
    /// `contact_force_control` on) the force splits along the unit normal n with the
    /// projector `P = n nᵀ` (hybrid position/force control):
    /// - across it, `(I − P)` of the PID's force, less the observer's estimate: the position
    ///   on the surface is flown, the friction the observer sees is compensated;
    /// - along it, Newton at rest against the surface: `F·n + m g·n − f_c + d_n = 0` with `f_c`
    ///   the surface's push back and `d_n` what else pushes along n. So the command is
    ///   `F·n = f_des − m g·n − d̂_n − m k_v v·n`, `d̂_n` the observer's estimate along n when
    ///   force control began (before contact: all of it was `d_n`), and `k_v` a damping that
    ///   keeps the approach to the surface slow. The contact force is then `f_des` up to the
    ///   change of `d_n` since; the observer reads it as `f̂_c = d̂_n − F̂·n`.
    pub fn update_with_contact(
        &mut self,
        state: &PositionState,
        reference: &PositionReference,
        contact: Option<&ContactReference>,
        integrate: bool,
    ) -> ForceOutput {
        let contact = contact.filter(|_| self.config.contact_force_control);
        let position_error = reference.position_m - state.position_m;
        let velocity_error = reference.velocity_m_s - state.velocity_m_s;
        let dt_s = self
            .last_stamp_ns
            .filter(|&last| state.stamp_ns > last)
            .map(|last| (state.stamp_ns - last) as f64 * 1e-9)
            .filter(|&dt| dt <= self.config.max_dt_s);
        self.last_stamp_ns = Some(state.stamp_ns);
        // Along a contact normal the position is not flown: its error does not integrate.
        let across = |v: Vector3<f64>| match contact {
            None => v,
            Some(c) => v - c.normal_w * c.normal_w.dot(&v),
        };
        // With the observer the integral is left out: the observer already is integral action
        // (F̂ is K times the integral of the force the model does not explain), faster and
        // without the position error's lag, and two integrators on one disturbance trade it
        // back and forth (measured: the mismatched hover 4.5 mm RMS with both, 2.6 mm with the
        // observer alone).
        let integrate_error = integrate && !self.config.external_force_observer;
        if let Some(dt_s) = dt_s.filter(|_| integrate_error) {
            let limit = self.config.integral_limit_m_s2;
            let integrated_error = across(position_error);
            for axis in 0..3 {
                let grown = self.integral_m_s2[axis]
                    + self.config.ki_per_s3[axis] * integrated_error[axis] * dt_s;
                // Conditional integration: past the limit the integral stops growing rather
                // than being clipped after the fact.
                if grown.abs() <= limit || grown.abs() < self.integral_m_s2[axis].abs() {
                    self.integral_m_s2[axis] = grown;
                }
            }
        }
        // The observer runs only in the air (on the ground the ground's reaction would be
        // read as an external force and pushed against at lift-off).
        let external_force_w_n = if self.config.external_force_observer && integrate {
            let raw = self.observer.update(&state.velocity_m_s, dt_s);
            let limit = self.config.external_force_limit_n;
            self.observer_limited = raw.iter().any(|f| f.abs() > limit);
            raw.map(|f| f.clamp(-limit, limit))
        } else {
            self.observer.reset();
            self.observer_limited = false;
            Vector3::zeros()
        };
        let kp = Vector3::from(self.config.kp_per_s2);
        let kd = Vector3::from(self.config.kd_per_s);
        let gravity = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let acceleration = kp.component_mul(&position_error)
            + kd.component_mul(&velocity_error)
            + self.integral_m_s2
            + reference.acceleration_m_s2
            - gravity;
        let position_force = self.mass_kg * acceleration - external_force_w_n;
        let (force_world, contact_force_estimate_n) = match contact {
            None => {
                self.contact_disturbance_n = None;
                (position_force, None)
            }
            Some(c) => {
                let n = c.normal_w;
                let observed_along = external_force_w_n.dot(&n);
                let disturbance = *self.contact_disturbance_n.get_or_insert(observed_along);
                let along = c.force_n
                    - self.mass_kg * GRAVITY_M_S2 * n.z
                    - disturbance
                    - self.mass_kg * self.config.contact_damping_per_s * state.velocity_m_s.dot(&n);
                (
                    across(position_force) + along * n,
                    Some(disturbance - observed_along),
                )
            }
        };
        self.observer.record_command(&force_world);
        ForceOutput {
            force_body_n: state.attitude.inverse_transform_vector(&force_world),
            force_world_n: force_world,
            external_force_w_n,
            contact_force_estimate_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn config() -> PositionControlConfig {
        PositionControlConfig {
            kp_per_s2: [4.0, 5.0, 6.0],
            kd_per_s: [3.0, 3.0, 3.0],
            ki_per_s3: [1.0, 1.0, 1.0],
            integral_limit_m_s2: 2.0,
            max_dt_s: 0.05,
            estimate_deadline_s: 0.05,
            setpoint_max_age_s: 0.5,
            blind_descent_thrust_fraction: 0.95,
            external_force_observer: false,
            external_force_time_constant_s: 0.1,
            external_force_limit_n: 15.0,
            contact_force_control: false,
            contact_damping_per_s: 4.5,
            max_contact_force_n: 15.0,
            setpoint_max_distance_m: 3.0,
            setpoint_max_speed_m_s: 5.0,
            setpoint_max_accel_m_s2: 20.0,
        }
    }

    #[test]
    fn a_setpoint_near_the_vehicle_is_flown_and_one_far_outside_is_refused_with_its_reason() {
        let envelope = SetpointEnvelope::of(&config());
        let at = Vector3::new(0.0, 0.0, -1.5);
        let zero = Vector3::zeros();
        let near = Vector3::new(0.3, 0.0, -1.2);
        assert_eq!(
            envelope.refusal(&near, &Vector3::new(1.0, 0.0, 0.0), &zero, &at),
            None
        );
        let far = Vector3::new(1e6, 0.0, -1.5);
        assert_eq!(
            envelope.refusal(&far, &zero, &zero, &at),
            Some("a position far from the vehicle")
        );
        let fast = Vector3::new(0.0, 40.0, 0.0);
        assert_eq!(
            envelope.refusal(&near, &fast, &zero, &at),
            Some("a velocity beyond the envelope")
        );
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(envelope.refusal(&near, &zero, &nan, &at).is_some());
    }

    fn at_rest(attitude: UnitQuaternion<f64>) -> PositionState {
        PositionState {
            stamp_ns: 0,
            position_m: Vector3::zeros(),
            velocity_m_s: Vector3::zeros(),
            attitude,
        }
    }

    fn hold(position_m: Vector3<f64>) -> PositionReference {
        PositionReference {
            position_m,
            velocity_m_s: Vector3::zeros(),
            acceleration_m_s2: Vector3::zeros(),
        }
    }

    #[test]
    fn level_hover_asks_for_weight_upwards() {
        let mut c = PositionController::new(config(), 3.2);
        let f = c.update(
            &at_rest(UnitQuaternion::identity()),
            &hold(Vector3::zeros()),
            true,
        );
        assert!((f - Vector3::new(0.0, 0.0, -3.2 * GRAVITY_M_S2)).norm() < 1e-12);
    }

    #[test]
    fn upside_down_the_lift_points_along_body_plus_z() {
        let mut c = PositionController::new(config(), 3.2);
        let flipped = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI);
        let f = c.update(&at_rest(flipped), &hold(Vector3::zeros()), true);
        assert!((f - Vector3::new(0.0, 0.0, 3.2 * GRAVITY_M_S2)).norm() < 1e-9);
    }

    #[test]
    fn error_north_pushes_north_with_kp_times_mass() {
        let mut c = PositionController::new(config(), 2.0);
        let f = c.update(
            &at_rest(UnitQuaternion::identity()),
            &hold(Vector3::new(0.5, 0.0, 0.0)),
            true,
        );
        assert!((f.x - 2.0 * 4.0 * 0.5).abs() < 1e-12);
        // 90° yaw: north is the body's −y.
        let mut c = PositionController::new(config(), 2.0);
        let yawed = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI / 2.0);
        let f = c.update(&at_rest(yawed), &hold(Vector3::new(0.5, 0.0, 0.0)), true);
        assert!((f.y + 4.0).abs() < 1e-12 && f.x.abs() < 1e-12);
    }

    #[test]
    fn moving_too_fast_down_brakes_upwards_with_kd() {
        let mut c = PositionController::new(config(), 1.0);
        let mut state = at_rest(UnitQuaternion::identity());
        state.velocity_m_s = Vector3::new(0.0, 0.0, 1.0);
        let f = c.update(&state, &hold(Vector3::zeros()), true);
        assert!((f.z - (-3.0 - GRAVITY_M_S2)).abs() < 1e-12);
    }

    #[test]
    fn integral_grows_with_time_from_stamps_and_stops_at_its_limit() {
        let mut c = PositionController::new(config(), 1.0);
        let reference = hold(Vector3::new(1.0, 0.0, 0.0));
        let mut state = at_rest(UnitQuaternion::identity());
        for k in 0..=1000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        // 1 s at 1 m error with ki = 1/s³: 1 m/s².
        assert!((c.integral_m_s2().x - 1.0).abs() < 1e-9);
        for k in 1001..=10_000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        assert!(c.integral_m_s2().x <= 2.0 + 1e-12 && c.integral_m_s2().x > 1.99);
    }

    #[test]
    fn a_restored_controller_continues_exactly_and_refuses_what_its_limit_forbids() {
        let reference = hold(Vector3::new(0.3, -0.2, 0.1));
        let mut state = at_rest(UnitQuaternion::identity());
        let mut original = PositionController::new(config(), 1.0);
        for k in 0..500 {
            state.stamp_ns = k * 1_000_000;
            original.update(&state, &reference, true);
        }
        let mut successor = PositionController::new(config(), 1.0);
        successor
            .restore(original.integral_m_s2(), original.last_stamp_ns())
            .unwrap();
        for k in 500..1000 {
            state.stamp_ns = k * 1_000_000;
            assert_eq!(
                original.update(&state, &reference, true),
                successor.update(&state, &reference, true)
            );
        }
        let err = successor
            .restore(Vector3::new(0.0, 2.5, 0.0), None)
            .unwrap_err();
        assert!(
            matches!(err, RestoreError::BeyondLimit { axis: 1, .. }),
            "{err}"
        );
        assert_eq!(
            successor.restore(Vector3::new(f64::NAN, 0.0, 0.0), None),
            Err(RestoreError::NonFinite)
        );
    }

    #[test]
    fn a_stale_setpoint_becomes_a_hold_at_its_position_at_rest() {
        let moving = PositionReference {
            position_m: Vector3::new(1.0, 0.0, -1.5),
            velocity_m_s: Vector3::new(0.5, 0.0, 0.0),
            acceleration_m_s2: Vector3::new(0.1, 0.0, 0.0),
        };
        let ms = 1_000_000u64;
        let (r, holding) = reference_for_age(moving, 500 * ms, 500 * ms);
        assert!(!holding && r.velocity_m_s == moving.velocity_m_s);
        let (r, holding) = reference_for_age(moving, 501 * ms, 500 * ms);
        assert!(holding && r.position_m == moving.position_m);
        assert_eq!(r.velocity_m_s + r.acceleration_m_s2, Vector3::zeros());
    }

    #[test]
    fn a_gap_in_estimates_does_not_integrate() {
        let mut c = PositionController::new(config(), 1.0);
        let reference = hold(Vector3::new(1.0, 0.0, 0.0));
        let mut state = at_rest(UnitQuaternion::identity());
        c.update(&state, &reference, true);
        state.stamp_ns = 1_000_000_000;
        c.update(&state, &reference, true);
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
    }

    #[test]
    fn on_the_ground_the_integral_does_not_wind_up() {
        let mut c = PositionController::new(config(), 3.2);
        let mut state = at_rest(UnitQuaternion::identity());
        // Resting 15 cm below a setpoint for a second, 1 ms steps.
        let reference = hold(Vector3::new(0.0, 0.0, -0.15));
        for k in 0..1000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, false);
        }
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
        for k in 1000..2000 {
            state.stamp_ns = k * 1_000_000;
            c.update(&state, &reference, true);
        }
        // In the air it integrates: ki_z e_z t = 1/s³ · (−0.15 m) · 1 s (1000 steps of 1 ms,
        // the first from the last step on the ground).
        assert!(
            (c.integral_m_s2().z - (-0.15)).abs() < 1e-9,
            "{}",
            c.integral_m_s2()
        );
    }

    #[test]
    fn the_blind_descent_lifts_a_fraction_of_the_weight_straight_up_in_the_world() {
        let mut c = PositionController::new(config(), 3.2);
        let tilted = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let f_body = c.blind_descent(&tilted);
        let f_world = tilted * f_body;
        let weight_n = 3.2 * GRAVITY_M_S2;
        assert!((f_world - Vector3::new(0.0, 0.0, -0.95 * weight_n)).norm() < 1e-12);
        assert_eq!(c.integral_m_s2(), Vector3::zeros());
    }

    /// A point mass integrated exactly (piecewise-constant forces: v_k = v_{k−1} + a dt) under
    /// a commanded force that varies and a constant external force the observer does not know:
    /// its estimate must follow F_ext (1 − (1 − dt/τ)^k), reach 1 − 1/e of it after one time
    /// constant, and end on it.
    #[test]
    fn the_observer_converges_to_a_constant_external_force_with_its_time_constant() {
        let (m, tau, dt) = (3.2, 0.1, 1e-3);
        let external = Vector3::new(1.5, -0.7, 4.0);
        let mut observer = ExternalForceObserver::new(m, tau);
        let mut v = Vector3::new(0.2, 0.0, -0.1);
        observer.update(&v, None);
        let gravity = Vector3::new(0.0, 0.0, m * GRAVITY_M_S2);
        for k in 1..=1000u32 {
            let t = f64::from(k) * dt;
            let commanded = Vector3::new((3.0 * t).sin(), 0.5, -m * GRAVITY_M_S2 + (7.0 * t).cos());
            observer.record_command(&commanded);
            v += (commanded + gravity + external) / m * dt;
            let estimate = observer.update(&v, Some(dt));
            let expected = external * (1.0 - (1.0 - dt / tau).powi(k as i32));
            assert!(
                (estimate - expected).norm() < 1e-9,
                "{k}: {estimate} vs {expected}"
            );
            if k == 100 {
                let fraction = estimate.norm() / external.norm();
                assert!(
                    (fraction - (1.0 - (-1.0f64).exp())).abs() < 0.005,
                    "{fraction}"
                );
            }
        }
        assert!((observer.estimate_n() - external).norm() < 1e-3 * external.norm());
    }

    /// The same against an independent integration: the plant 10% heavier than the observer
    /// believes, integrated with RK4 under a smooth command, and a wind force. What the
    /// observer must find is the force it is missing, m_nominal v̇ − F − m_nominal g: the wind
    /// scaled by m_nominal / m_true, and the weight difference.
    #[test]
    fn a_heavier_plant_reads_as_the_force_its_extra_weight_needs() {
        let (m_model, m_true, tau, dt) = (3.2, 3.52, 0.05, 1e-3);
        let wind = Vector3::new(2.0, 1.0, 0.0);
        let mut observer = ExternalForceObserver::new(m_model, tau);
        let mut v = Vector3::zeros();
        observer.update(&v, None);
        let command = Vector3::new(0.0, 0.0, -m_model * GRAVITY_M_S2);
        let mut last = Vector3::zeros();
        for _ in 0..2000 {
            observer.record_command(&command);
            let a = (command + wind) / m_true + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            // RK4 of v̇ = a (constant here: exact either way, but written as the plant would be).
            let (k1, k2, k3, k4) = (a, a, a, a);
            v += (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0 * dt;
            last = observer.update(&v, Some(dt));
        }
        let a = (command + wind) / m_true + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let expected = m_model * a - command - Vector3::new(0.0, 0.0, m_model * GRAVITY_M_S2);
        assert!((last - expected).norm() < 1e-9, "{last} vs {expected}");
        // Down: the extra 10% of weight, about 3.1 N, less what the nominal mass explains.
        assert!(expected.z > 2.8 && expected.z < 2.9, "{expected}");
    }

    fn observed_config() -> PositionControlConfig {
        PositionControlConfig {
            kp_per_s2: [6.0, 6.0, 8.0],
            kd_per_s: [4.5, 4.5, 5.0],
            ki_per_s3: [2.0, 2.0, 3.0],
            external_force_observer: true,
            contact_force_control: true,
            ..config()
        }
    }

    /// A point-mass plant under the controller at 1 kHz, with the force applied one step
    /// late (as through the chain), a heavier mass and a wind. Returns the largest position
    /// error after 1 s and the final one.
    fn fly_point_mass(config: PositionControlConfig) -> (f64, f64) {
        let (m_model, m_true, dt) = (3.2, 3.52, 1e-3);
        let wind = Vector3::new(3.0, -2.0, 0.0);
        let mut c = PositionController::new(config, m_model);
        let mut state = at_rest(UnitQuaternion::identity());
        let reference = hold(Vector3::zeros());
        let mut applied = Vector3::new(0.0, 0.0, -m_true * GRAVITY_M_S2);
        let (mut worst, mut last) = (0.0f64, 0.0);
        for k in 0..10_000u64 {
            state.stamp_ns = k * 1_000_000;
            let next = c.update(&state, &reference, true);
            let a = (applied + wind) / m_true + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            state.position_m += state.velocity_m_s * dt + 0.5 * a * dt * dt;
            state.velocity_m_s += a * dt;
            applied = next;
            last = state.position_m.norm();
            if k >= 1000 {
                worst = worst.max(last);
            }
        }
        (worst, last)
    }

    #[test]
    fn the_observer_holds_a_point_mass_against_wind_and_a_mass_error_far_closer() {
        let (with_worst, with_last) = fly_point_mass(observed_config());
        let (without_worst, without_last) = fly_point_mass(PositionControlConfig {
            external_force_observer: false,
            ..observed_config()
        });
        assert!(
            with_last < 1e-3 && without_last < 1e-2,
            "{with_last} {without_last}"
        );
        assert!(
            with_worst < 0.2 * without_worst,
            "{with_worst} vs {without_worst}"
        );
    }

    /// Against a stiff wall (a spring along n), with a wind along the wall and a constant
    /// disturbance along n the observer saw before contact, force control holds the wall's
    /// push back at the setpoint and the observer reads it.
    #[test]
    fn force_control_pushes_a_spring_wall_with_the_set_force() {
        let (m, dt, stiffness, damping) = (3.2, 1e-3, 5000.0, 150.0);
        let normal = Vector3::new(1.0, 0.0, 0.0);
        let wall_x = 0.01;
        let disturbance = Vector3::new(0.8, 0.5, 0.0);
        let mut c = PositionController::new(observed_config(), m);
        let mut state = at_rest(UnitQuaternion::identity());
        let reference = hold(Vector3::zeros());
        let mut applied = Vector3::new(0.0, 0.0, -m * GRAVITY_M_S2);
        let mut wall_force = 0.0;
        let mut estimate = None;
        for k in 0..6000u64 {
            state.stamp_ns = k * 1_000_000;
            // Free flight for 1 s (the observer learns the disturbance), then push 5 N.
            let contact = (k >= 1000).then_some(ContactReference {
                normal_w: normal,
                force_n: 5.0,
            });
            let out = c.update_with_contact(&state, &reference, contact.as_ref(), true);
            estimate = out.contact_force_estimate_n;
            let penetration = state.position_m.x - wall_x;
            wall_force = if penetration > 0.0 {
                (stiffness * penetration + damping * state.velocity_m_s.x).max(0.0)
            } else {
                0.0
            };
            let a = (applied + disturbance - wall_force * normal) / m
                + Vector3::new(0.0, 0.0, GRAVITY_M_S2);
            state.position_m += state.velocity_m_s * dt + 0.5 * a * dt * dt;
            state.velocity_m_s += a * dt;
            applied = out.force_world_n;
        }
        assert!((wall_force - 5.0).abs() < 0.01, "{wall_force}");
        assert!((estimate.unwrap() - 5.0).abs() < 0.01, "{estimate:?}");
        // Across the normal the position is still held.
        assert!(state.position_m.yz().norm() < 1e-3, "{}", state.position_m);
    }

    #[test]
    fn a_contact_request_must_be_a_unit_normal_and_a_force_in_range() {
        assert_eq!(contact_reference([0.0; 3], 0.0, 15.0), Ok(None));
        assert!(contact_reference([1.0, 0.0, 0.0], 5.0, 15.0)
            .unwrap()
            .is_some());
        assert!(matches!(
            contact_reference([0.5, 0.0, 0.0], 5.0, 15.0),
            Err(ContactError::NotUnit(_))
        ));
        assert!(matches!(
            contact_reference([1.0, 0.0, 0.0], 20.0, 15.0),
            Err(ContactError::BadForce { .. })
        ));
        assert!(contact_reference([f64::NAN, 0.0, 0.0], 5.0, 15.0).is_err());
        assert!(contact_reference([1.0, 0.0, 0.0], -1.0, 15.0).is_err());
    }
}
