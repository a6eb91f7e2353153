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
    /// Keyframe times do not increase.
    #[error("`keyframe[{index}].t_s` = {t_s}: must be later than the previous keyframe")]
    TimeNotIncreasing { index: usize, t_s: f64 },
    /// The first keyframe is not at t = 0.
    #[error("`keyframe[0].t_s` = {0}: the first keyframe must be at 0 s")]
    FirstNotAtZero(f64),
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
            if index > 0 && k.t_s <= self.keyframes[index - 1].t_s {
                return Err(ScenarioError::TimeNotIncreasing { index, t_s: k.t_s });
            }
        }
        if self.keyframes[0].t_s != 0.0 {
            return Err(ScenarioError::FirstNotAtZero(self.keyframes[0].t_s));
        }
        let end_s = self.duration_s();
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

    /// Time of the last keyframe, s.
    pub fn duration_s(&self) -> f64 {
        self.keyframes.last().map_or(0.0, |k| k.t_s)
    }
}
