//! The chain's latency (from an IMU sample's publication to the actuator command answering it),
//! kept in constant memory: a real-time simulator under `voliro launch` runs for hours, and a
//! list of every answer grew by 8 kB a second (29 MB an hour), reallocating in the 1 kHz loop.
//!
//! A log-linear histogram: 1 µs bins below 1024 µs, then 128 bins per doubling (a bin is at most
//! 1/128 of its value wide). The count, the maximum and the answers later than the period are
//! exact; a percentile is the midpoint of the bin that holds its rank, so it is within 0.5 µs of
//! the exact sample below 1 ms and within 0.4 % above.

/// Values below this many µs get a bin of 1 µs each.
const LINEAR_US: usize = 1024;
/// Bins per doubling above [`LINEAR_US`].
const PER_DOUBLING: usize = 128;
/// Doublings above [`LINEAR_US`] kept: up to 2^41 µs (25 days); larger values share the last bin.
const DOUBLINGS: usize = 31;

/// See the module docs.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    counts: Vec<u64>,
    answered: u64,
    max_us: f64,
    later_than_period: u64,
    period_us: f64,
}

impl LatencyHistogram {
    /// An empty record; answers later than `period_us` are counted apart.
    pub fn new(period_us: f64) -> Self {
        Self {
            counts: vec![0; LINEAR_US + DOUBLINGS * PER_DOUBLING],
            answered: 0,
            max_us: 0.0,
            later_than_period: 0,
            period_us,
        }
    }

    /// One answer, `us` after its sample. A value that is not a finite, non-negative time is
    /// not a latency: it is left out.
    pub fn record(&mut self, us: f64) {
        if !(us.is_finite() && us >= 0.0) {
            return;
        }
        let bin = Self::bin_of(us);
        self.counts[bin] += 1;
        self.answered += 1;
        self.max_us = self.max_us.max(us);
        self.later_than_period += u64::from(us > self.period_us);
    }

    fn bin_of(us: f64) -> usize {
        if us < LINEAR_US as f64 {
            return us as usize;
        }
        // us = m · 2^(e − 7) with m in [128, 256): e ≥ 10 here.
        let e = us.log2().floor() as usize;
        let m = (us / 2f64.powi(e as i32 - 7)) as usize;
        let bin = LINEAR_US + (e - 10) * PER_DOUBLING + m.clamp(PER_DOUBLING, 2 * PER_DOUBLING - 1)
            - PER_DOUBLING;
        bin.min(LINEAR_US + DOUBLINGS * PER_DOUBLING - 1)
    }

    /// The middle of bin `bin`, µs.
    fn midpoint_us(bin: usize) -> f64 {
        if bin < LINEAR_US {
            return bin as f64 + 0.5;
        }
        let above = bin - LINEAR_US;
        let e = 10 + above / PER_DOUBLING;
        let m = PER_DOUBLING + above % PER_DOUBLING;
        (m as f64 + 0.5) * 2f64.powi(e as i32 - 7)
    }

    /// Answers recorded.
    pub fn answered(&self) -> u64 {
        self.answered
    }

    /// The largest answer, µs (0 with none).
    pub fn max_us(&self) -> f64 {
        self.max_us
    }

    /// Answers later than the period.
    pub fn later_than_period(&self) -> u64 {
        self.later_than_period
    }

    /// The percentile `p` (0..=100) by nearest rank, round((n − 1) p / 100), as the midpoint of
    /// its bin, never above the maximum; 0 with no answers.
    pub fn percentile_us(&self, p: f64) -> f64 {
        if self.answered == 0 {
            return 0.0;
        }
        let rank = (p / 100.0 * (self.answered - 1) as f64).round() as u64;
        let mut below = 0u64;
        let last = self.counts.len() - 1;
        for (bin, &count) in self.counts.iter().enumerate() {
            below += count;
            if below > rank {
                // The last bin holds everything beyond the range: its middle means nothing.
                if bin == last {
                    return self.max_us;
                }
                return Self::midpoint_us(bin).min(self.max_us);
            }
        }
        self.max_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exact nearest-rank percentile of the samples, as the simulator computed it before.
    fn exact(samples: &[f64], p: f64) -> f64 {
        let mut sorted = samples.to_vec();
        sorted.sort_by(f64::total_cmp);
        sorted[(p / 100.0 * (sorted.len() - 1) as f64).round() as usize]
    }

    #[test]
    fn percentiles_are_the_exact_ones_to_within_a_bin() {
        // A deterministic spread over five decades: 3 µs to 300 ms, log-uniform.
        let mut x = 0.123_456_f64;
        let samples: Vec<f64> = (0..20_000)
            .map(|_| {
                x = (x * 997.0 + 0.271).fract();
                3.0 * 10f64.powf(5.0 * x)
            })
            .collect();
        let mut h = LatencyHistogram::new(1000.0);
        for &s in &samples {
            h.record(s);
        }
        assert_eq!(h.answered(), 20_000);
        let max = samples.iter().copied().fold(0.0, f64::max);
        assert_eq!(h.max_us(), max);
        assert_eq!(
            h.later_than_period(),
            samples.iter().filter(|&&s| s > 1000.0).count() as u64
        );
        for p in [0.0, 1.0, 50.0, 90.0, 99.0, 99.9, 100.0] {
            let (got, want) = (h.percentile_us(p), exact(&samples, p));
            let tolerance = if want < LINEAR_US as f64 {
                0.5
            } else {
                want / 256.0
            };
            assert!(
                (got - want).abs() <= tolerance + 1e-9,
                "p{p}: {got} µs against the exact {want} µs"
            );
        }
    }

    #[test]
    fn memory_does_not_grow_with_the_answers() {
        let mut h = LatencyHistogram::new(1000.0);
        let bins = h.counts.len();
        for k in 0..1_000_000u32 {
            h.record(f64::from(k % 5000) * 0.7);
        }
        assert_eq!(h.counts.len(), bins);
        assert_eq!(h.answered(), 1_000_000);
    }

    #[test]
    fn what_is_not_a_latency_is_left_out_and_nothing_is_a_panic() {
        let mut h = LatencyHistogram::new(1000.0);
        assert_eq!(h.percentile_us(50.0), 0.0);
        for bad in [f64::NAN, f64::INFINITY, -1.0] {
            h.record(bad);
        }
        assert_eq!(h.answered(), 0);
        h.record(1e300);
        assert_eq!(h.answered(), 1);
        assert_eq!(h.percentile_us(50.0), 1e300);
        h.record(0.0);
        assert_eq!(h.percentile_us(0.0), 0.5);
    }
}
