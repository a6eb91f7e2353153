//! The scenario file.

use serde::Deserialize;

/// One pose the vehicle must be at, at rest, at a time.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    pub t_s: f64,
    /// Position of the centre of gravity in W (NED), m. Altitude is −z.
    pub position_m: [f64; 3],
    /// zxy Euler angles (yaw ψ about z, roll φ about x, pitch θ about y), degrees:
    /// `R = Rz(ψ) Rx(φ) Ry(θ)`.
    pub yaw_roll_pitch_deg: [f64; 3],
    /// Push on the surroundings here: the direction in W (NED) along which the vehicle pushes
    /// (into a wall; normalised on load), or none for position control. Between two
    /// keyframes that push along the same direction the force blends from one's
    /// `push_force_n` to the other's (minimum-jerk, as the pose) and only the position across
    /// that direction is flown; any other segment is position control on every axis. So a
    /// push starts and ends with keyframes pushing 0 N.
    #[serde(default)]
    pub push_direction_w: Option<[f64; 3]>,
    /// The force of the push, N (>= 0; only with `push_direction_w`).
    #[serde(default)]
    pub push_force_n: f64,
}

/// A scenario, as written in `config/scenarios/<name>.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub description: String,
    /// The metrics are computed over `[scored_from_s, scored_until_s]`.
    pub scored_from_s: f64,
    pub scored_until_s: f64,
    /// At least two keyframes, in strictly increasing time. The scenario ends at the last,
    /// unless it is `endless`.
    #[serde(rename = "keyframe")]
    pub keyframes: Vec<Keyframe>,
    /// Hold the last keyframe for ever and never report `finished`: the mission of a stack
    /// that runs until it is stopped (`voliro launch`). `voliro sim` flies it to the last
    /// keyframe.
    #[serde(default)]
    pub endless: bool,
    /// When the vehicle arms, s after the stack's first cycle: until then it waits disarmed
    /// on the ground (the estimator converges, no integrator runs). The mission clock, which
    /// the keyframes and the scored window are on, starts at arming.
    #[serde(default)]
    pub arm_at_s: f64,
    /// Faults at simulated instants on the stack clock, like `arm_at_s` (`voliro sim`
    /// applies them; the commander ignores them).
    #[serde(default, rename = "fault")]
    pub faults: Vec<ScenarioFault>,
    /// A wall for the simulator (`[contact]`, services/simulator/src/contact.rs); the
    /// commander does not read it.
    #[serde(default)]
    pub contact: Option<serde::de::IgnoredAny>,
}

/// A fault of a scenario: `target` and `kind` as `voliro fault` takes them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFault {
    /// When it starts, simulated s.
    pub at_s: f64,
    /// How long it lasts, s; none: to the end of the flight.
    #[serde(default)]
    pub for_s: Option<f64>,
    pub target: String,
    pub kind: String,
    /// The kind's parameters, by key (their units are in the keys).
    #[serde(default)]
    pub params: std::collections::BTreeMap<String, f64>,
}

/// Why a scenario cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// Fewer than two keyframes.
    #[error("`keyframe`: a scenario needs at least two keyframes, it has {0}")]
    TooFewKeyframes(usize),
    /// A value is NaN or infinite.
    #[error("`keyframe[{index}].{key}`: must be finite")]
    NotFinite { index: usize, key: &'static str },
    /// A push makes no sense: a zero or non-finite direction, or a force that is negative,
    /// not finite, or given without a direction.
    #[error("`keyframe[{index}].{key}`: a push needs a non-zero finite direction and a finite force >= 0 (a force only with a direction)")]
    BadPush { index: usize, key: &'static str },
    /// Keyframe times do not increase.
    #[error("`keyframe[{index}].t_s` = {t_s}: must be later than the previous keyframe")]
    TimeNotIncreasing { index: usize, t_s: f64 },
    /// The first keyframe is not at t = 0.
    #[error("`keyframe[0].t_s` = {0}: the first keyframe must be at 0 s")]
    FirstNotAtZero(f64),
    /// `arm_at_s` is not a time.
    #[error("`arm_at_s` = {0}: must be finite and >= 0")]
    BadArmTime(f64),
    /// A fault's time makes no sense.
    #[error("`fault[{index}].{key}` = {value}: must be finite, >= 0 and inside the flight ({end_s} s); `for_s` > 0")]
    BadFaultTime {
        index: usize,
        key: &'static str,
        value: f64,
        end_s: f64,
    },
    /// The scored window is empty or outside the scenario.
    #[error("`scored_from_s`/`scored_until_s` = {from_s}/{until_s}: must satisfy 0 <= from < until <= the last keyframe's time ({end_s})")]
    BadScoredWindow {
        from_s: f64,
        until_s: f64,
        end_s: f64,
    },
}

impl Scenario {
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.keyframes.len() < 2 {
            return Err(ScenarioError::TooFewKeyframes(self.keyframes.len()));
        }
        for (index, k) in self.keyframes.iter().enumerate() {
            if !k.t_s.is_finite() {
                return Err(ScenarioError::NotFinite { index, key: "t_s" });
            }
            if k.position_m.iter().any(|v| !v.is_finite()) {
                return Err(ScenarioError::NotFinite {
                    index,
                    key: "position_m",
                });
            }
            if k.yaw_roll_pitch_deg.iter().any(|v| !v.is_finite()) {
                return Err(ScenarioError::NotFinite {
                    index,
                    key: "yaw_roll_pitch_deg",
                });
            }
            if let Some(d) = k.push_direction_w {
                let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
                if !(norm.is_finite() && norm > 1e-6) {
                    return Err(ScenarioError::BadPush {
                        index,
                        key: "push_direction_w",
                    });
                }
            }
            if !(k.push_force_n.is_finite() && k.push_force_n >= 0.0)
                || (k.push_direction_w.is_none() && k.push_force_n != 0.0)
            {
                return Err(ScenarioError::BadPush {
                    index,
                    key: "push_force_n",
                });
            }
            if index > 0 && k.t_s <= self.keyframes[index - 1].t_s {
                return Err(ScenarioError::TimeNotIncreasing { index, t_s: k.t_s });
            }
        }
        if self.keyframes[0].t_s != 0.0 {
            return Err(ScenarioError::FirstNotAtZero(self.keyframes[0].t_s));
        }
        if !(self.arm_at_s.is_finite() && self.arm_at_s >= 0.0) {
            return Err(ScenarioError::BadArmTime(self.arm_at_s));
        }
        let end_s = self.duration_s();
        let flight_end_s = self.flight_end_s();
        for (index, f) in self.faults.iter().enumerate() {
            if !(f.at_s.is_finite() && f.at_s >= 0.0 && f.at_s < flight_end_s) {
                return Err(ScenarioError::BadFaultTime {
                    index,
                    key: "at_s",
                    value: f.at_s,
                    end_s: flight_end_s,
                });
            }
            if let Some(for_s) = f.for_s.filter(|d| !(d.is_finite() && *d > 0.0)) {
                return Err(ScenarioError::BadFaultTime {
                    index,
                    key: "for_s",
                    value: for_s,
                    end_s: flight_end_s,
                });
            }
        }
        if !(self.scored_from_s >= 0.0
            && self.scored_from_s < self.scored_until_s
            && self.scored_until_s <= end_s)
        {
            return Err(ScenarioError::BadScoredWindow {
                from_s: self.scored_from_s,
                until_s: self.scored_until_s,
                end_s,
            });
        }
        Ok(())
    }

    /// Time of the last keyframe, s, on the mission clock.
    pub fn duration_s(&self) -> f64 {
        self.keyframes.last().map_or(0.0, |k| k.t_s)
    }

    /// When the mission's last keyframe is reached on the stack clock if nothing holds it up,
    /// s: arming plus the mission.
    pub fn flight_end_s(&self) -> f64 {
        self.arm_at_s + self.duration_s()
    }

    /// The highest keyframe above the first (the ground), m.
    pub fn max_height_m(&self) -> f64 {
        let ground_z_m = self.keyframes.first().map_or(0.0, |k| k.position_m[2]);
        self.keyframes
            .iter()
            .map(|k| ground_z_m - k.position_m[2])
            .fold(0.0, f64::max)
    }
}
