//! PX4 v1.13's output path behind SET_ACTUATOR_CONTROL_TARGET, as the emulated flight
//! controller runs it: actuator controls → the mixer file's simple mixers → the PWM output
//! limits → the ESC's calibrated throttle. Written from PX4's formulas, independently of the
//! bridge's mapping, so that an end-to-end test can check that mapping:
//!
//! - `mavlink_receiver.cpp`, `handle_message_set_actuator_control_target`: the eight controls
//!   are copied unchanged into `actuator_controls_<group_mlx>` (in OFFBOARD).
//! - `src/lib/mixer/SimpleMixer/SimpleMixer.cpp`: a mixer `M: n` sums n inputs; each input
//!   `S: group index −scale +scale offset min max` and the output `O: ...` (default
//!   `10000 10000 0 -10000 10000`) apply `scale()`: `c·(c < 0 ? −scale : +scale) + offset`,
//!   constrained to [min, max], all values /10000. The mixers drive the outputs in file order.
//! - `src/lib/output_limit/output_limit.cpp`, state ON: output o ∈ [−1, 1] becomes
//!   `o·(max − min)/2 + (max + min)/2` µs (the last term in integer arithmetic, the result
//!   truncated to the uint16 of the PWM driver), constrained to [PWM_MIN, PWM_MAX]; disarmed
//!   (state OFF) every output is PWM_DISARMED; a non-finite output is PWM_DISARMED too.
//!   (The 0.5 s ramp after arming, state RAMP, is not played: the emulated FC is armed before
//!   the flight starts.)
//! - The ESC is calibrated to [PWM_MIN, PWM_MAX] (PX4's ESC calibration): its normalised
//!   throttle is `(pwm − PWM_MIN)/(PWM_MAX − PWM_MIN)`; below PWM_MIN it does not turn.

/// Controls per actuator group.
pub const GROUP_CONTROLS: usize = 8;
/// Actuator groups a simple mixer may read (PX4 v1.13 forwards 0..=3 from MAVLink).
pub const GROUPS: usize = 4;

/// One scaler, values already /10000.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scaler {
    pub negative_scale: f32,
    pub positive_scale: f32,
    pub offset: f32,
    pub min_output: f32,
    pub max_output: f32,
}

impl Scaler {
    /// PX4's `SimpleMixer::scale`.
    pub fn scale(&self, input: f32) -> f32 {
        let output = if input < 0.0 {
            input * self.negative_scale + self.offset
        } else {
            input * self.positive_scale + self.offset
        };
        output.clamp(self.min_output, self.max_output)
    }

    fn identity() -> Self {
        Self {
            negative_scale: 1.0,
            positive_scale: 1.0,
            offset: 0.0,
            min_output: -1.0,
            max_output: 1.0,
        }
    }
}

/// One simple mixer: a sum of scaled controls through an output scaler.
#[derive(Debug, Clone, PartialEq)]
pub struct SimpleMixer {
    pub output: Scaler,
    /// (group, index, scaler) of each input.
    pub inputs: Vec<(usize, usize, Scaler)>,
}

impl SimpleMixer {
    pub fn mix(&self, controls: &[[f32; GROUP_CONTROLS]; GROUPS]) -> f32 {
        let sum: f32 = self
            .inputs
            .iter()
            .map(|&(group, index, scaler)| scaler.scale(controls[group][index]))
            .sum();
        self.output.scale(sum)
    }
}

/// A mixer file that PX4 would not load.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("mixer file line {line}: {reason}")]
pub struct MixerError {
    pub line: usize,
    pub reason: String,
}

fn numbers(line: usize, text: &str, count: usize) -> Result<Vec<i64>, MixerError> {
    let values: Result<Vec<i64>, _> = text.split_whitespace().map(str::parse).collect();
    let values = values.map_err(|e| MixerError {
        line,
        reason: format!("`{text}`: {e}"),
    })?;
    if values.len() < count {
        return Err(MixerError {
            line,
            reason: format!("`{text}` has {} numbers, {count} needed", values.len()),
        });
    }
    Ok(values)
}

fn scaler(line: usize, v: &[i64]) -> Result<Scaler, MixerError> {
    let s = Scaler {
        negative_scale: v[0] as f32 / 10000.0,
        positive_scale: v[1] as f32 / 10000.0,
        offset: v[2] as f32 / 10000.0,
        min_output: v[3] as f32 / 10000.0,
        max_output: v[4] as f32 / 10000.0,
    };
    // PX4's `scale_check`.
    if s.offset.abs() > 1.001
        || s.min_output > s.max_output
        || s.min_output < -1.001
        || s.max_output > 1.001
    {
        return Err(MixerError {
            line,
            reason: format!("scaler {v:?} fails PX4's scale_check"),
        });
    }
    Ok(s)
}

/// Parses the simple mixers of a PX4 mixer file (`M:`, `O:`, `S:` lines; every other line is a
/// comment, as in PX4's `MixerGroup::load_from_buf`). Other mixer types are refused.
pub fn parse_mixer_file(text: &str) -> Result<Vec<SimpleMixer>, MixerError> {
    let mut mixers: Vec<SimpleMixer> = Vec::new();
    let mut expected_inputs = 0usize;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim_end();
        let Some((tag, rest)) = l.split_once(':') else {
            continue;
        };
        if tag.len() != 1 || !l.starts_with(|c: char| c.is_ascii_uppercase()) {
            continue;
        }
        match tag {
            "M" => {
                if let Some(m) = mixers.last() {
                    if m.inputs.len() != expected_inputs {
                        return Err(MixerError {
                            line,
                            reason: "the previous mixer lacks S: lines".into(),
                        });
                    }
                }
                let n = numbers(line, rest, 1)?[0];
                if !(1..=32).contains(&n) {
                    return Err(MixerError {
                        line,
                        reason: format!("M: {n} inputs (1..=32)"),
                    });
                }
                expected_inputs = n as usize;
                mixers.push(SimpleMixer {
                    output: Scaler::identity(),
                    inputs: Vec::new(),
                });
            }
            "O" => {
                let v = numbers(line, rest, 5)?;
                let mixer = mixers.last_mut().filter(|m| m.inputs.is_empty());
                let Some(mixer) = mixer else {
                    return Err(MixerError {
                        line,
                        reason: "O: outside a mixer, or after its S: lines".into(),
                    });
                };
                mixer.output = scaler(line, &v)?;
            }
            "S" => {
                let v = numbers(line, rest, 7)?;
                let (group, index) = (v[0], v[1]);
                if !(0..GROUPS as i64).contains(&group)
                    || !(0..GROUP_CONTROLS as i64).contains(&index)
                {
                    return Err(MixerError {
                        line,
                        reason: format!("control {group}.{index} does not exist"),
                    });
                }
                let s = scaler(line, &v[2..])?;
                let Some(mixer) = mixers
                    .last_mut()
                    .filter(|m| m.inputs.len() < expected_inputs)
                else {
                    return Err(MixerError {
                        line,
                        reason: "more S: lines than the mixer's M: count".into(),
                    });
                };
                mixer.inputs.push((group as usize, index as usize, s));
            }
            other => {
                return Err(MixerError {
                    line,
                    reason: format!("mixer type `{other}:` is not a simple mixer"),
                })
            }
        }
    }
    if mixers
        .last()
        .is_some_and(|m| m.inputs.len() != expected_inputs)
    {
        return Err(MixerError {
            line: text.lines().count(),
            reason: "the last mixer lacks S: lines".into(),
        });
    }
    if mixers.is_empty() {
        return Err(MixerError {
            line: 0,
            reason: "no mixer".into(),
        });
    }
    Ok(mixers)
}

/// PWM_MIN, PWM_MAX and PWM_DISARMED of the main outputs, µs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PwmLimits {
    pub min_us: u16,
    pub max_us: u16,
    pub disarmed_us: u16,
}

impl PwmLimits {
    /// `output_limit_calc` for one output, state ON (armed) or OFF (disarmed).
    pub fn pwm_us(&self, armed: bool, output: f32) -> u16 {
        if !armed || !output.is_finite() {
            return self.disarmed_us;
        }
        let (min, max) = (self.min_us, self.max_us);
        let effective = output * f32::from(max - min) / 2.0
            + f32::from((u32::from(max) + u32::from(min)) as u16 / 2);
        // The uint16 assignment truncates; then the last line of defence.
        (effective as u16).clamp(min, max)
    }

    /// The ESC's normalised throttle at `pwm_us` (calibrated to [PWM_MIN, PWM_MAX]); below
    /// PWM_MIN the motor does not turn.
    pub fn esc_throttle(&self, pwm_us: u16) -> f64 {
        if pwm_us <= self.min_us {
            return 0.0;
        }
        let span = f64::from(self.max_us - self.min_us);
        (f64::from(pwm_us.min(self.max_us) - self.min_us) / span).min(1.0)
    }
}

/// The mixers and limits together: the FC's outputs for the controls it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Outputs {
    pub mixers: Vec<SimpleMixer>,
    pub pwm: PwmLimits,
}

impl Px4Outputs {
    /// The PWM of every output (MAIN 1.. in mixer order).
    pub fn pwm_us(&self, armed: bool, controls: &[[f32; GROUP_CONTROLS]; GROUPS]) -> Vec<u16> {
        self.mixers
            .iter()
            .map(|m| self.pwm.pwm_us(armed, m.mix(controls)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Vec<SimpleMixer> {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/px4/voliro.main.mix"
        );
        parse_mixer_file(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    const LIMITS: PwmLimits = PwmLimits {
        min_us: 1000,
        max_us: 2000,
        disarmed_us: 900,
    };

    #[test]
    fn the_shipped_mixer_passes_group_0_controls_0_to_5_to_main_1_to_6() {
        let mixers = shipped();
        assert_eq!(mixers.len(), 6);
        for (i, m) in mixers.iter().enumerate() {
            assert_eq!(m.inputs.len(), 1);
            assert_eq!((m.inputs[0].0, m.inputs[0].1), (0, i));
            for c in [-1.0f32, -0.3, 0.0, 0.25, 1.0] {
                let mut controls = [[0.0; 8]; 4];
                controls[0][i] = c;
                assert_eq!(m.mix(&controls), c, "pass-through");
            }
        }
    }

    /// The arithmetic the bridge's mapping has to meet, by hand: a pass-through output of 0 is
    /// half throttle (the suspicion, confirmed), −1 is PWM_MIN, +1 is PWM_MAX.
    #[test]
    fn a_pass_through_puts_zero_at_half_throttle_and_minus_one_at_pwm_min() {
        assert_eq!(LIMITS.pwm_us(true, 0.0), 1500);
        assert_eq!(LIMITS.pwm_us(true, -1.0), 1000);
        assert_eq!(LIMITS.pwm_us(true, 1.0), 2000);
        assert_eq!(LIMITS.pwm_us(true, 0.5), 1750);
        assert_eq!(LIMITS.pwm_us(false, 1.0), 900, "disarmed");
        assert_eq!(LIMITS.pwm_us(true, f32::NAN), 900);
        assert_eq!(LIMITS.esc_throttle(1500), 0.5);
        assert_eq!(LIMITS.esc_throttle(1000), 0.0);
        assert_eq!(LIMITS.esc_throttle(900), 0.0);
        assert_eq!(LIMITS.esc_throttle(2000), 1.0);
        // Odd limits: (max + min)/2 in integers, the result truncated.
        let odd = PwmLimits {
            min_us: 1001,
            max_us: 2000,
            disarmed_us: 0,
        };
        assert_eq!(odd.pwm_us(true, 0.0), 1500);
        assert_eq!(odd.pwm_us(true, 0.001), 1500);
    }

    #[test]
    fn scalers_follow_px4_and_bad_files_are_refused() {
        // Throttle-style: 0..1 onto −1..1 (scale 2, offset −1).
        let m = parse_mixer_file("M: 1\nS: 0 3 20000 20000 -10000 -10000 10000\n").unwrap();
        let mut controls = [[0.0; 8]; 4];
        assert_eq!(m[0].mix(&controls), -1.0);
        controls[0][3] = 0.75;
        assert_eq!(m[0].mix(&controls), 0.5);
        controls[0][3] = 3.0;
        assert_eq!(m[0].mix(&controls), 1.0, "constrained");
        for bad in [
            "M: 1\n",
            "M: 1\nS: 0 8 10000 10000 0 -10000 10000\n",
            "M: 1\nS: 0 1 10000 10000 0 -10000\n",
            "M: 1\nS: 0 1 10000 10000 0 -20000 10000\n",
            "R: 4x 10000 10000 10000 0\n",
            "no mixer here\n",
        ] {
            assert!(parse_mixer_file(bad).is_err(), "{bad}");
        }
    }
}
