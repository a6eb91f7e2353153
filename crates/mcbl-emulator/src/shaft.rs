//! How an emulated shaft moves. The built-in model is the drive's profile generator reduced to
//! its two features that matter to a host: the speed limit `SP` and a first-order lag of the
//! position loop. A simulator can replace it and set the position from its own physics.

/// What a shaft model is told each step. Positions are in Hall counts at the motor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShaftInput {
    /// Where the position loop is sent (the target of the last `M`, or the `V` reference).
    pub target_counts: f64,
    /// `SP` converted to counts per second at the motor.
    pub max_rate_counts_s: f64,
    /// The present actual position.
    pub position_counts: f64,
    /// False while the drive is disabled or the shaft is blocked: the shaft stays where it is.
    pub driven: bool,
}

/// A shaft's dynamics, advanced by an explicit `dt` so that it can be tested deterministically.
pub trait ShaftModel: Send {
    /// The actual position after `dt_s` seconds.
    fn advance(&mut self, input: &ShaftInput, dt_s: f64) -> f64;

    /// The position counter was redefined (`HO`) by `delta_counts`: shift any internal state.
    fn shift(&mut self, _delta_counts: f64) {}
}

/// The default model: a reference that moves to the target no faster than `SP`, followed by the
/// shaft with a first-order lag of time constant `lag_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct RateLimitedLag {
    lag_s: f64,
    reference_counts: Option<f64>,
}

impl RateLimitedLag {
    /// `lag_s` ≥ 0; zero makes the shaft follow the rate-limited reference exactly.
    pub fn new(lag_s: f64) -> Self {
        Self {
            lag_s: if lag_s.is_finite() {
                lag_s.max(0.0)
            } else {
                0.0
            },
            reference_counts: None,
        }
    }

    /// The rate-limited reference, once the model has stepped.
    pub fn reference_counts(&self) -> Option<f64> {
        self.reference_counts
    }
}

impl ShaftModel for RateLimitedLag {
    fn advance(&mut self, input: &ShaftInput, dt_s: f64) -> f64 {
        let position = input.position_counts;
        if !input.driven || dt_s.is_nan() || dt_s <= 0.0 {
            // A shaft at rest holds no hidden motion: a later enable starts from where it is.
            self.reference_counts = Some(position);
            return position;
        }
        let reference = self.reference_counts.unwrap_or(position);
        let max_step = input.max_rate_counts_s.max(0.0) * dt_s;
        let reference = reference + (input.target_counts - reference).clamp(-max_step, max_step);
        self.reference_counts = Some(reference);
        if self.lag_s == 0.0 {
            return reference;
        }
        // Exact discretisation of x' = (r - x) / tau with r held over the step.
        position + (reference - position) * (1.0 - (-dt_s / self.lag_s).exp())
    }

    fn shift(&mut self, delta_counts: f64) {
        if let Some(reference) = &mut self.reference_counts {
            *reference += delta_counts;
        }
    }
}

/// A shaft moved by someone else: the position is whatever was last set from outside (the
/// simulator reads the commanded target and sets the actual position from its own physics).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExternalShaft;

impl ShaftModel for ExternalShaft {
    fn advance(&mut self, input: &ShaftInput, _dt_s: f64) -> f64 {
        input.position_counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(target: f64, rate: f64, position: f64) -> ShaftInput {
        ShaftInput {
            target_counts: target,
            max_rate_counts_s: rate,
            position_counts: position,
            driven: true,
        }
    }

    #[test]
    fn without_rate_limit_a_step_decays_exponentially() {
        let tau = 0.02;
        let mut model = RateLimitedLag::new(tau);
        let mut position = 0.0;
        let dt = 1e-4;
        for _ in 0..200 {
            position = model.advance(&input(1000.0, 1e12, position), dt);
        }
        // After 20 ms = one time constant: 1 - 1/e of the step, independent of dt.
        let expected = 1000.0 * (1.0 - (-1.0f64).exp());
        assert!(
            (position - expected).abs() < 1e-6,
            "{position} vs {expected}"
        );
    }

    #[test]
    fn reference_moves_at_the_speed_limit_and_the_shaft_lags_it() {
        let rate = 50_000.0; // counts/s
        let tau = 0.01;
        let mut model = RateLimitedLag::new(tau);
        let mut position = 0.0;
        let dt = 1e-3;
        let steps = 100;
        for _ in 0..steps {
            position = model.advance(&input(1e9, rate, position), dt);
        }
        let t = dt * steps as f64;
        let reference = model.reference_counts().unwrap();
        assert!((reference - rate * t).abs() < 1e-6);
        // A ramp r = v t through a first-order lag settles to r - v tau (plus a decaying term).
        let expected = rate * (t - tau) + rate * tau * (-t / tau).exp();
        // The discretisation holds r constant over each step: an error of about v dt / 2.
        assert!(
            (position - expected).abs() < rate * dt,
            "{position} vs {expected}"
        );
    }

    #[test]
    fn an_undriven_shaft_stays_and_restarts_without_a_jump() {
        let mut model = RateLimitedLag::new(0.0);
        let mut stopped = input(500.0, 1e6, 42.0);
        stopped.driven = false;
        assert_eq!(model.advance(&stopped, 0.01), 42.0);
        let moved = model.advance(&input(500.0, 1000.0, 42.0), 0.01);
        assert!((moved - 52.0).abs() < 1e-9);
        assert_eq!(ExternalShaft.advance(&input(500.0, 1e6, 7.0), 1.0), 7.0);
    }
}
