//! Ground contact seen on the IMU and the rotors alone, for when the estimate cannot see it:
//! a blind landing, or a fall on dead reckoning. The land detector of the estimate (the setpoint
//! past an estimate that no longer falls) needs a position; this needs none.
//!
//! Newton in the body frame: `m·f = F_rotors + F_other`, where `f` is the accelerometer's
//! specific force and `F_rotors` the force the rotors produce as measured (their speeds and tilts
//! through the rotor model, `ActuatorCommand.measured_force_body_n`). In free flight `F_other` is
//! drag, a fraction of a percent of the weight at these speeds; resting on the ground it is the
//! ground, carrying whatever of the weight the rotors do not. So at rest (the specific force is
//! `g` in magnitude and the body does not turn) the share of the weight the rotors do not carry,
//! along the specific force (up), is the ground's:
//!
//! `support = (m·|f| − F_rotors·f̂) / (m·g)`.
//!
//! Hovering still in the air gives 0. The blind descent (position-control lifts 0.95 of the
//! weight) gives 0 in the air, where it is not at rest either (`|f|` = 0.95 g), and 0.05 once
//! on the ground. A vehicle lying on its side with its rotors fighting gives far more.
//!
//! `m` is not the configured mass: the mass drawn in a Monte-Carlo run, the rotors' thrust
//! coefficient and the accelerometer's scale all differ from the nominal by percents, which is
//! the size of the blind descent's signal. So `m` is learned in free flight, with a usable
//! estimate that says the vehicle is clear of the ground and not in a contact task, as the ratio
//! `F_rotors·f / |f|²` (PX4's hover-thrust estimator does the same for its land detector). An
//! accelerometer bias along up cancels to first order: it scales the learned mass and the
//! measured support alike.

use nalgebra::Vector3;
use serde::Deserialize;
use voliro_vehicle::GRAVITY_M_S2;

/// `[ground_contact]` of `config/commander.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundContactConfig {
    /// Time constant of the low-pass on the specific force, the rotors' force and the rate, s.
    pub filter_s: f64,
    /// Time constant of the effective mass's learning in free flight, s.
    pub mass_learn_s: f64,
    /// At rest: the filtered specific force within this of g, m/s²...
    pub rest_accel_tolerance_m_s2: f64,
    /// ...and the filtered body rate below this, rad/s.
    pub rest_rate_rad_s: f64,
    /// A landing the estimate cannot judge has touched down when, at rest, something other than
    /// the rotors carries at least this share of the weight for `touchdown_s`.
    pub touchdown_support_fraction: f64,
    /// Outside a landing, with no estimate to judge it, lying at rest with at least this share
    /// of the weight carried by something other than the rotors for `crash_detect_s` is a crash.
    pub crash_support_fraction: f64,
}

impl GroundContactConfig {
    pub fn validate(&self) -> Result<(), super::FlightConfigError> {
        let positive = [
            ("ground_contact.filter_s", self.filter_s),
            ("ground_contact.mass_learn_s", self.mass_learn_s),
            (
                "ground_contact.rest_accel_tolerance_m_s2",
                self.rest_accel_tolerance_m_s2,
            ),
            ("ground_contact.rest_rate_rad_s", self.rest_rate_rad_s),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(super::FlightConfigError {
                    key,
                    value,
                    expected: "must be finite and > 0",
                });
            }
        }
        let fractions = [
            (
                "ground_contact.touchdown_support_fraction",
                self.touchdown_support_fraction,
            ),
            (
                "ground_contact.crash_support_fraction",
                self.crash_support_fraction,
            ),
        ];
        for (key, value) in fractions {
            if !(value.is_finite() && value > 0.0 && value < 1.0) {
                return Err(super::FlightConfigError {
                    key,
                    value,
                    expected: "must be a share of the weight, in (0, 1)",
                });
            }
        }
        Ok(())
    }
}

/// One cycle's inertial view: the IMU's sample and the rotors' measured force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InertialView {
    /// When the IMU sampled, ns.
    pub stamp_ns: u64,
    pub specific_force_body_m_s2: Vector3<f64>,
    pub rate_body_rad_s: Vector3<f64>,
    pub rotor_force_body_n: Vector3<f64>,
}

/// What the filtered view says this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// The specific force is g in magnitude and the body does not turn.
    pub at_rest: bool,
    /// The share of the weight carried by something other than the rotors, along up.
    pub support_fraction: f64,
}

#[derive(Debug, Clone, Copy)]
struct Filtered {
    specific_force_m_s2: Vector3<f64>,
    rotor_force_n: Vector3<f64>,
    rate_rad_s: Vector3<f64>,
    last_ns: u64,
    /// How long the filter has run without a gap, s.
    run_s: f64,
}

/// A gap longer than this (a stall, no measured force for a while) restarts the filter, ns.
const MAX_GAP_NS: u64 = 100_000_000;

/// The learned mass is an effective one; a ratio this far from the nominal is not free
/// flight (an impact, a contact the estimate has not seen) and is not learned from.
const PLAUSIBLE_MASS_RATIO: (f64, f64) = (0.5, 2.0);

/// The detector: low-passed specific force, rotor force and rate, and the learned mass.
#[derive(Debug, Clone)]
pub struct GroundContact {
    config: GroundContactConfig,
    nominal_mass_kg: f64,
    effective_mass_kg: f64,
    filtered: Option<Filtered>,
}

impl GroundContact {
    /// `config` must have been validated; `nominal_mass_kg` is `vehicle.toml`'s.
    pub fn new(config: GroundContactConfig, nominal_mass_kg: f64) -> Self {
        Self {
            config,
            nominal_mass_kg,
            effective_mass_kg: nominal_mass_kg,
            filtered: None,
        }
    }

    pub fn config(&self) -> &GroundContactConfig {
        &self.config
    }

    /// The mass the rotors' measured force and the accelerometer agree on in free flight, kg.
    pub fn effective_mass_kg(&self) -> f64 {
        self.effective_mass_kg
    }

    /// Takes this cycle's view (None: no IMU sample or no fresh measured force; a non-finite
    /// one is refused the same way) and says what the filtered view shows, once the filter
    /// has settled. `learn`: the vehicle is in free flight, so the mass may be learned.
    pub fn observe(&mut self, view: Option<&InertialView>, learn: bool) -> Option<Contact> {
        let Some(v) = view.filter(|v| finite(v)) else {
            self.filtered = None;
            return None;
        };
        let tau_s = self.config.filter_s;
        let dt_s = match self.filtered.as_mut() {
            Some(f) if v.stamp_ns > f.last_ns && v.stamp_ns - f.last_ns <= MAX_GAP_NS => {
                let dt_s = (v.stamp_ns - f.last_ns) as f64 * 1e-9;
                let a = dt_s / (tau_s + dt_s);
                f.specific_force_m_s2 += (v.specific_force_body_m_s2 - f.specific_force_m_s2) * a;
                f.rotor_force_n += (v.rotor_force_body_n - f.rotor_force_n) * a;
                f.rate_rad_s += (v.rate_body_rad_s - f.rate_rad_s) * a;
                f.last_ns = v.stamp_ns;
                f.run_s += dt_s;
                dt_s
            }
            // The first sample, or after a gap (or a stamp that went back): start again.
            _ => {
                self.filtered = Some(Filtered {
                    specific_force_m_s2: v.specific_force_body_m_s2,
                    rotor_force_n: v.rotor_force_body_n,
                    rate_rad_s: v.rate_body_rad_s,
                    last_ns: v.stamp_ns,
                    run_s: 0.0,
                });
                return None;
            }
        };
        if learn {
            self.learn(dt_s);
        }
        let f = self.filtered?;
        // Settled: five time constants, the first sample's weight below 1 %.
        if f.run_s < 5.0 * tau_s {
            return None;
        }
        let specific_m_s2 = f.specific_force_m_s2.norm();
        let at_rest = (specific_m_s2 - GRAVITY_M_S2).abs() < self.config.rest_accel_tolerance_m_s2
            && f.rate_rad_s.norm() < self.config.rest_rate_rad_s;
        let up = f.specific_force_m_s2 / specific_m_s2.max(f64::MIN_POSITIVE);
        let m = self.effective_mass_kg;
        let support_fraction = (m * specific_m_s2 - f.rotor_force_n.dot(&up)) / (m * GRAVITY_M_S2);
        Some(Contact {
            at_rest,
            support_fraction,
        })
    }

    fn learn(&mut self, dt_s: f64) {
        let Some(f) = self
            .filtered
            .as_ref()
            .filter(|f| f.run_s >= 5.0 * self.config.filter_s)
        else {
            return;
        };
        let f2 = f.specific_force_m_s2.norm_squared();
        if f2 < (0.3 * GRAVITY_M_S2).powi(2) {
            return;
        }
        let ratio_kg = f.rotor_force_n.dot(&f.specific_force_m_s2) / f2;
        let (low, high) = PLAUSIBLE_MASS_RATIO;
        if !(ratio_kg > low * self.nominal_mass_kg && ratio_kg < high * self.nominal_mass_kg) {
            return;
        }
        let a = dt_s / (self.config.mass_learn_s + dt_s);
        self.effective_mass_kg += (ratio_kg - self.effective_mass_kg) * a;
    }
}

fn finite(v: &InertialView) -> bool {
    v.specific_force_body_m_s2.iter().all(|x| x.is_finite())
        && v.rate_body_rad_s.iter().all(|x| x.is_finite())
        && v.rotor_force_body_n.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn config() -> GroundContactConfig {
        GroundContactConfig {
            filter_s: 0.1,
            mass_learn_s: 2.0,
            rest_accel_tolerance_m_s2: 0.2,
            rest_rate_rad_s: 0.05,
            touchdown_support_fraction: 0.025,
            crash_support_fraction: 0.25,
        }
    }

    /// A vertical point mass of `true_mass_kg` with thrust `thrust_n` straight up in the body
    /// (level), integrated on its own (semi-implicit Euler at 1 ms) above a ground at height 0
    /// that stops it: the independent plant the detector is checked against. Returns the
    /// views the IMU and the rotors give, and the height at each.
    struct Plant {
        true_mass_kg: f64,
        height_m: f64,
        up_speed_m_s: f64,
        t_ns: u64,
    }

    impl Plant {
        fn step(&mut self, thrust_n: f64) -> InertialView {
            self.t_ns += MS;
            let dt = 1e-3;
            let mut accel_up = thrust_n / self.true_mass_kg - GRAVITY_M_S2;
            if self.height_m <= 0.0 && accel_up <= 0.0 && self.up_speed_m_s <= 0.0 {
                // On the ground: it carries the rest, and the vehicle does not move.
                accel_up = 0.0;
                self.up_speed_m_s = 0.0;
                self.height_m = 0.0;
            }
            self.up_speed_m_s += accel_up * dt;
            self.height_m = (self.height_m + self.up_speed_m_s * dt).max(0.0);
            // Body NED, level: up is −z. The specific force is the acceleration minus gravity.
            InertialView {
                stamp_ns: self.t_ns,
                specific_force_body_m_s2: Vector3::new(0.0, 0.0, -(accel_up + GRAVITY_M_S2)),
                rate_body_rad_s: Vector3::zeros(),
                rotor_force_body_n: Vector3::new(0.0, 0.0, -thrust_n),
            }
        }
    }

    #[test]
    fn the_mass_is_learned_in_free_flight_and_a_blind_descent_is_seen_to_touch_down() {
        // The nominal mass is 3.2 kg; the vehicle weighs 4 % more, which alone is most of the
        // blind descent's 5 % signal: without the learning the touchdown would not be seen.
        let nominal_kg = 3.2;
        let mut plant = Plant {
            true_mass_kg: nominal_kg * 1.04,
            height_m: 1.5,
            up_speed_m_s: 0.0,
            t_ns: 0,
        };
        let mut g = GroundContact::new(config(), nominal_kg);
        let hover_n = plant.true_mass_kg * GRAVITY_M_S2;
        for k in 0..10_000 {
            let v = plant.step(hover_n);
            let c = g.observe(Some(&v), true);
            // Before the learning, the nominal mass says 4 % of the weight is carried.
            if k == 1_000 {
                assert!((c.unwrap().support_fraction + 0.04).abs() < 0.01, "{c:?}");
            }
            if k > 8_000 {
                assert!(c.unwrap().support_fraction.abs() < 0.002, "{c:?}");
            }
        }
        assert!((g.effective_mass_kg() / plant.true_mass_kg - 1.0).abs() < 0.005);
        // The blind descent: 0.95 of the nominal weight, about 0.91 of the true one.
        let blind_n = 0.95 * nominal_kg * GRAVITY_M_S2;
        let mut touched_at_ms = None;
        let mut judged_down_at_ms = None;
        for k in 0..5_000 {
            let v = plant.step(blind_n);
            if plant.height_m == 0.0 {
                touched_at_ms.get_or_insert(k);
            }
            let c = g.observe(Some(&v), false).unwrap();
            let down = c.at_rest && c.support_fraction > config().touchdown_support_fraction;
            if plant.height_m > 0.0 {
                assert!(!down, "judged down in the air at {k} ms: {c:?}");
            } else if down {
                judged_down_at_ms.get_or_insert(k);
            }
        }
        let (touched, judged) = (touched_at_ms.unwrap(), judged_down_at_ms.unwrap());
        // Seen within a few filter constants of touching (the filter must forget the fall).
        assert!(
            judged > touched && judged - touched < 500,
            "{touched} {judged}"
        );
    }

    #[test]
    fn hovering_still_is_not_resting_on_the_ground() {
        let mut plant = Plant {
            true_mass_kg: 3.2,
            height_m: 1.5,
            up_speed_m_s: 0.0,
            t_ns: 0,
        };
        let mut g = GroundContact::new(config(), 3.2);
        for _ in 0..3_000 {
            let v = plant.step(3.2 * GRAVITY_M_S2);
            if let Some(c) = g.observe(Some(&v), false) {
                // At rest it is, but nothing carries it.
                assert!(c.at_rest);
                assert!(c.support_fraction.abs() < 1e-6, "{c:?}");
            }
        }
    }

    #[test]
    fn a_vehicle_lying_on_its_side_with_its_rotors_fighting_is_supported() {
        let mut g = GroundContact::new(config(), 3.2);
        // Lying on its side: gravity along body y; the rotors push 20 N along body x, into
        // the ground's plane. The ground carries all the weight.
        let mut last = None;
        for k in 1..1_000 {
            let v = InertialView {
                stamp_ns: k * MS,
                specific_force_body_m_s2: Vector3::new(0.0, -GRAVITY_M_S2, 0.0),
                rate_body_rad_s: Vector3::zeros(),
                rotor_force_body_n: Vector3::new(20.0, 0.0, 0.0),
            };
            last = g.observe(Some(&v), false);
        }
        let c = last.unwrap();
        assert!(
            c.at_rest && (c.support_fraction - 1.0).abs() < 1e-9,
            "{c:?}"
        );
    }

    #[test]
    fn garbage_a_gap_or_no_measured_force_restarts_the_filter() {
        let mut g = GroundContact::new(config(), 3.2);
        let rest = |k: u64| InertialView {
            stamp_ns: k * MS,
            specific_force_body_m_s2: Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
            rate_body_rad_s: Vector3::zeros(),
            rotor_force_body_n: Vector3::zeros(),
        };
        for k in 1..=600 {
            g.observe(Some(&rest(k)), false);
        }
        assert!(g.observe(Some(&rest(601)), false).is_some());
        let mut nan = rest(602);
        nan.rate_body_rad_s.x = f64::NAN;
        assert_eq!(g.observe(Some(&nan), false), None);
        // Settling again takes five time constants.
        for k in 603..1_103 {
            assert_eq!(g.observe(Some(&rest(k)), false), None, "{k}");
        }
        assert!(g.observe(Some(&rest(1_103)), false).is_some());
        // A gap of more than 100 ms restarts it too.
        assert_eq!(g.observe(Some(&rest(1_300)), false), None);
        assert_eq!(g.observe(None, false), None);
    }

    #[test]
    fn implausible_ratios_are_not_learned() {
        let mut g = GroundContact::new(config(), 3.2);
        // Resting on the ground with the rotors stopped: m·f = 0 + ground, a ratio of 0.
        for k in 1..5_000 {
            let v = InertialView {
                stamp_ns: k * MS,
                specific_force_body_m_s2: Vector3::new(0.0, 0.0, -GRAVITY_M_S2),
                rate_body_rad_s: Vector3::zeros(),
                rotor_force_body_n: Vector3::zeros(),
            };
            g.observe(Some(&v), true);
        }
        assert_eq!(g.effective_mass_kg(), 3.2);
    }

    #[test]
    fn a_bad_config_is_refused_by_key() {
        let mut c = config();
        c.touchdown_support_fraction = 1.5;
        assert_eq!(
            c.validate().unwrap_err().key,
            "ground_contact.touchdown_support_fraction"
        );
        let mut c = config();
        c.filter_s = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "ground_contact.filter_s");
        assert!(config().validate().is_ok());
    }
}
