//! Simulated time ↔ the stack clock, and the residual of the ESC bridge's FC clock mapping.
//!
//! The true clock: the emulated flight runs paced on the wall clock, and its first step goes
//! out at stack time `T0` (CLOCK_MONOTONIC, the stack clock) with simulated time `t0`; the
//! instant of simulated time t is `T0 + (t − t0)` on the stack clock. Ground truth and the mocap
//! poses (a separate system, stamped on the companion's clock) are stamped with it, and the
//! emulated FC stamps each IMU sample with its own crystal's reading at that instant
//! ([`super::fc::FcCrystal`]).
//!
//! The bridge maps the FC's `time_usec` back onto the stack clock through its TIMESYNC
//! estimate. The simulator recognises its own samples on the bus — the float32 gyro and
//! accelerometer values it sent come back bit for bit (float32 → float64 is exact), and with
//! sensor noise six float32 values identify a sample; a value set that matches more than one
//! recent sample is ambiguous and not used — and compares the bridge's stamp with the true
//! instant: that difference is the **residual** of the clock mapping, measured live.

use std::collections::VecDeque;

/// Samples remembered for matching: far more than can be in flight between the simulator and
/// the bus (a few ms at 1 kHz).
pub const REMEMBERED_SAMPLES: usize = 512;

/// A residual within this is "confirmed": the bridge's stamp is the true instant to well
/// within a control period (a TIMESYNC sample's error is at most half its round trip).
pub const CONFIRM_TOLERANCE_NS: i64 = 1_000_000;

/// What one bus sample told the matcher.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observation {
    /// Matched the sample of simulated time `sim_ns`: the bridge's stamp minus the true
    /// instant, ns.
    Matched { sim_ns: u64, residual_ns: i64 },
    /// No remembered sample has these values.
    Unmatched,
    /// Several remembered samples have these values.
    Ambiguous,
}

/// Counts of each kind of observation, and the residuals' statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClockCounters {
    /// Matched within [`CONFIRM_TOLERANCE_NS`].
    pub confirmed: u64,
    /// Matched, but further off the true instant.
    pub contradicted: u64,
    pub unmatched: u64,
    pub ambiguous: u64,
    /// Largest |residual|, ns.
    pub residual_max_abs_ns: i64,
    /// Sum and sum of squares of the residuals, ns, ns².
    pub residual_sum_ns: f64,
    pub residual_sum_sq_ns2: f64,
}

impl ClockCounters {
    pub fn matched(&self) -> u64 {
        self.confirmed + self.contradicted
    }

    pub fn residual_mean_ns(&self) -> Option<f64> {
        (self.matched() > 0).then(|| self.residual_sum_ns / self.matched() as f64)
    }

    pub fn residual_rms_ns(&self) -> Option<f64> {
        (self.matched() > 0).then(|| (self.residual_sum_sq_ns2 / self.matched() as f64).sqrt())
    }
}

/// The true clock and the residual meter.
#[derive(Debug, Clone, Default)]
pub struct ClockMatcher {
    /// (simulated time, the bits of the six values) of each recent sample sent.
    sent: VecDeque<(u64, [u32; 6])>,
    /// Stack clock minus simulated time, ns, from the first step on.
    offset_ns: Option<i64>,
    counters: ClockCounters,
}

fn key(gyro: [f32; 3], accel: [f32; 3]) -> [u32; 6] {
    // Bits, not values: -0.0 and 0.0 differ on the wire and so here.
    [gyro[0], gyro[1], gyro[2], accel[0], accel[1], accel[2]].map(f32::to_bits)
}

impl ClockMatcher {
    pub fn new() -> Self {
        Self::default()
    }

    /// The flight's first step: simulated time `sim_ns` is stack time `stack_ns`. Only the
    /// first call counts.
    pub fn start(&mut self, stack_ns: u64, sim_ns: u64) {
        if self.offset_ns.is_none() {
            self.offset_ns = i64::try_from(i128::from(stack_ns) - i128::from(sim_ns)).ok();
        }
    }

    /// The simulator sent the sample of simulated time `sim_ns` with these float32 values.
    pub fn record_sent(&mut self, sim_ns: u64, gyro: [f32; 3], accel: [f32; 3]) {
        if self.sent.len() >= REMEMBERED_SAMPLES {
            self.sent.pop_front();
        }
        self.sent.push_back((sim_ns, key(gyro, accel)));
    }

    /// A sample seen on the bus: its stamp (stack clock) and values (float32 widened by the
    /// bridge).
    pub fn observe(&mut self, stamp_ns: u64, gyro: [f64; 3], accel: [f64; 3]) -> Observation {
        let narrow = |v: [f64; 3]| v.map(|x| x as f32);
        let wanted = key(narrow(gyro), narrow(accel));
        let mut matches = self.sent.iter().filter(|(_, bits)| *bits == wanted);
        let observation = match (matches.next(), matches.next(), self.offset_ns) {
            (None, _, _) | (_, _, None) => Observation::Unmatched,
            (Some(_), Some(_), _) => Observation::Ambiguous,
            (Some(&(sim_ns, _)), None, Some(offset)) => {
                let truth = i128::from(sim_ns) + i128::from(offset);
                let residual = i128::from(stamp_ns) - truth;
                Observation::Matched {
                    sim_ns,
                    residual_ns: i64::try_from(residual).unwrap_or(i64::MAX),
                }
            }
        };
        let c = &mut self.counters;
        match observation {
            Observation::Matched { residual_ns, .. } => {
                if residual_ns.abs() <= CONFIRM_TOLERANCE_NS {
                    c.confirmed += 1;
                } else {
                    c.contradicted += 1;
                }
                c.residual_max_abs_ns = c.residual_max_abs_ns.max(residual_ns.saturating_abs());
                c.residual_sum_ns += residual_ns as f64;
                c.residual_sum_sq_ns2 += (residual_ns as f64).powi(2);
            }
            Observation::Unmatched => c.unmatched += 1,
            Observation::Ambiguous => c.ambiguous += 1,
        }
        observation
    }

    /// Stack clock minus simulated time, ns, once the flight has started.
    pub fn offset_ns(&self) -> Option<i64> {
        self.offset_ns
    }

    pub fn counters(&self) -> ClockCounters {
        self.counters
    }

    /// Simulated time `sim_ns` on the stack clock (`None` before the first step, or if the
    /// result would not be a valid stamp).
    pub fn to_stack(&self, sim_ns: u64) -> Option<u64> {
        let stamp = i128::from(sim_ns) + i128::from(self.offset_ns?);
        u64::try_from(stamp).ok()
    }

    /// A stack stamp as simulated time.
    pub fn to_sim(&self, stack_ns: u64) -> Option<u64> {
        let t = i128::from(stack_ns) - i128::from(self.offset_ns?);
        u64::try_from(t).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echoed(gyro: [f32; 3], accel: [f32; 3]) -> ([f64; 3], [f64; 3]) {
        (gyro.map(f64::from), accel.map(f64::from))
    }

    #[test]
    fn residuals_are_the_bridge_s_stamp_minus_the_true_instant() {
        let mut m = ClockMatcher::new();
        assert_eq!(m.to_stack(5), None);
        let values = |k: u64| {
            let x = k as f32 * 1e-3 + 0.1;
            ([x, -x, 0.5 * x], [0.01 * x, 0.02, -9.8 + x])
        };
        for k in 0..10 {
            let (g, a) = values(k);
            m.record_sent(k * 1_000_000, g, a);
        }
        let (g, a) = echoed(values(3).0, values(3).1);
        assert_eq!(
            m.observe(1, g, a),
            Observation::Unmatched,
            "before the start"
        );
        let offset = 7_000_123_456_789u64;
        m.start(offset, 0);
        m.start(1, 1);
        assert_eq!(
            m.offset_ns(),
            Some(offset as i64),
            "only the first start counts"
        );
        assert_eq!(m.to_stack(8_000_000), Some(8_000_000 + offset));
        assert_eq!(m.to_sim(8_000_000 + offset), Some(8_000_000));
        assert_eq!(
            m.observe(3_000_000 + offset + 40_000, g, a),
            Observation::Matched {
                sim_ns: 3_000_000,
                residual_ns: 40_000
            }
        );
        let (g, a) = echoed(values(5).0, values(5).1);
        assert_eq!(
            m.observe(5_000_000 + offset - 2_000_000, g, a),
            Observation::Matched {
                sim_ns: 5_000_000,
                residual_ns: -2_000_000
            }
        );
        let c = m.counters();
        assert_eq!((c.confirmed, c.contradicted, c.unmatched), (1, 1, 1));
        assert_eq!(c.residual_max_abs_ns, 2_000_000);
        assert_eq!(c.residual_mean_ns(), Some(-980_000.0));
        let rms = ((40_000f64.powi(2) + 2e6f64.powi(2)) / 2.0).sqrt();
        assert!((c.residual_rms_ns().unwrap() - rms).abs() < 1e-6);
    }

    #[test]
    fn unknown_and_ambiguous_samples_teach_nothing() {
        let mut m = ClockMatcher::new();
        m.start(0, 0);
        // At rest without noise two samples can be identical.
        m.record_sent(0, [0.0; 3], [0.0, 0.0, -9.8]);
        m.record_sent(1_000_000, [0.0; 3], [0.0, 0.0, -9.8]);
        m.record_sent(2_000_000, [0.1; 3], [0.0, 0.0, -9.8]);
        let (g, a) = echoed([0.0; 3], [0.0, 0.0, -9.8]);
        assert_eq!(m.observe(42, g, a), Observation::Ambiguous);
        let (g, a) = echoed([0.2; 3], [0.0, 0.0, -9.8]);
        assert_eq!(m.observe(42, g, a), Observation::Unmatched);
        // A different sign of zero is another value on the wire.
        let (g, a) = echoed([0.1; 3], [-0.0, 0.0, -9.8]);
        assert_eq!(m.observe(42, g, a), Observation::Unmatched);
        let c = m.counters();
        assert_eq!((c.matched(), c.unmatched, c.ambiguous), (0, 2, 1));
        assert_eq!(c.residual_rms_ns(), None);
    }

    #[test]
    fn old_samples_are_forgotten() {
        let mut m = ClockMatcher::new();
        m.start(0, 0);
        for k in 0..(REMEMBERED_SAMPLES as u64 + 1) {
            m.record_sent(k, [k as f32; 3], [1.0; 3]);
        }
        let (g, a) = echoed([0.0; 3], [1.0; 3]);
        assert_eq!(m.observe(100, g, a), Observation::Unmatched);
        let (g, a) = echoed([1.0; 3], [1.0; 3]);
        assert_eq!(
            m.observe(101, g, a),
            Observation::Matched {
                sim_ns: 1,
                residual_ns: 100
            }
        );
    }
}
