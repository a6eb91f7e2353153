//! Ground truth in the control chain's cycle.
//!
//! A control cycle is named by the stamp of the IMU sample that starts it (`cycle_stamp_ns`),
//! and the scorer joins ground truth with that cycle's setpoint, estimate and command by this
//! name. On emulated hardware the name is the ESC bridge's stamp: the FC's `time_usec` mapped
//! onto the stack clock through the bridge's TIMESYNC estimate, a few µs off the true instant
//! of the sample (the residual `clock` measures) and never equal to it. Truth stamped with the
//! true instant as its cycle would therefore join no cycle at all, and no setpoint would be
//! scored.
//!
//! So each step's truth waits here until the simulator has recognised that step's IMU sample
//! on the bus ([`super::clock::Observation::Matched`]); it then goes out with the bridge's
//! stamp as its cycle, and the true instant as its own stamp. The truth of step k is thereby
//! scored against the setpoint the chain computed from step k's sample: the same pairing as in
//! lockstep, whatever the load or the clock residual. A step whose sample never reaches the
//! bus (dropped, unrecognised) has no cycle, and its truth is dropped with it.

use std::collections::VecDeque;

/// How many steps of truth wait for their sample, at most: as many as the clock matcher
/// remembers, since a sample it has forgotten can never be matched.
pub const WAITING_STEPS: usize = super::clock::REMEMBERED_SAMPLES;

/// One step's truth, released into the chain's cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthInCycle<T> {
    pub truth: T,
    /// The true instant of the step on the stack clock (the header's stamp).
    pub stamp_ns: u64,
    /// The bridge's stamp of the step's IMU sample: the cycle it belongs to.
    pub cycle_stamp_ns: u64,
}

/// Each step's truth until its IMU sample is seen on the bus.
#[derive(Debug, Clone)]
pub struct TruthAwaitingCycle<T> {
    /// (simulated time, true stack instant, truth), oldest first.
    waiting: VecDeque<(u64, u64, T)>,
    /// Steps whose sample was never matched: dropped, or pushed out by newer ones.
    dropped: u64,
}

impl<T: Copy> Default for TruthAwaitingCycle<T> {
    fn default() -> Self {
        Self {
            waiting: VecDeque::new(),
            dropped: 0,
        }
    }
}

impl<T: Copy> TruthAwaitingCycle<T> {
    pub fn new() -> Self {
        Self::default()
    }

    /// The truth of the step at simulated time `sim_ns`, whose true instant is `stamp_ns`.
    pub fn push(&mut self, sim_ns: u64, stamp_ns: u64, truth: T) {
        if self.waiting.len() >= WAITING_STEPS {
            self.waiting.pop_front();
            self.dropped += 1;
        }
        self.waiting.push_back((sim_ns, stamp_ns, truth));
    }

    /// The bridge published the sample of simulated time `sim_ns` as cycle `cycle_stamp_ns`:
    /// that step's truth, if it still waits. Samples reach the bus in order, so the steps
    /// before it will never get a cycle and are dropped.
    pub fn matched(&mut self, sim_ns: u64, cycle_stamp_ns: u64) -> Option<TruthInCycle<T>> {
        while self.waiting.front().is_some_and(|(t, _, _)| *t < sim_ns) {
            self.waiting.pop_front();
            self.dropped += 1;
        }
        let &(t, stamp_ns, truth) = self.waiting.front()?;
        if t != sim_ns {
            return None;
        }
        self.waiting.pop_front();
        Some(TruthInCycle {
            truth,
            stamp_ns,
            cycle_stamp_ns,
        })
    }

    /// Steps whose truth went out in no cycle.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::super::clock::{ClockMatcher, Observation};
    use super::*;

    /// The bridge's stamp of the sample of `sim_ns`: the true instant plus its residual.
    fn bridge_stamp(matcher: &ClockMatcher, sim_ns: u64, residual_ns: i64) -> u64 {
        matcher
            .to_stack(sim_ns)
            .unwrap()
            .checked_add_signed(residual_ns)
            .unwrap()
    }

    fn values(k: u64) -> ([f32; 3], [f32; 3]) {
        let x = k as f32 * 1e-3 + 0.1;
        ([x, -x, 0.5 * x], [0.01 * x, 0.02, -9.8 + x])
    }

    #[test]
    fn truth_goes_out_in_the_bridge_s_cycle_at_its_true_instant() {
        let period = 1_000_000;
        let mut matcher = ClockMatcher::new();
        matcher.start(5_000_000_000, 0);
        let mut truths = TruthAwaitingCycle::new();
        for k in 0..4u64 {
            let (g, a) = values(k);
            matcher.record_sent(k * period, g, a);
            truths.push(k * period, matcher.to_stack(k * period).unwrap(), k);
        }
        // The bridge's stamps are off the true instants by its clock residual, as on the
        // vehicle; sample 1 never reaches the bus.
        let mut out = Vec::new();
        for (k, residual_ns) in [(0u64, 12_000i64), (2, -7_000), (3, 25_000)] {
            let stamp = bridge_stamp(&matcher, k * period, residual_ns);
            let (g, a) = values(k);
            let Observation::Matched { sim_ns, .. } =
                matcher.observe(stamp, g.map(f64::from), a.map(f64::from))
            else {
                panic!("sample {k} not recognised");
            };
            out.extend(truths.matched(sim_ns, stamp));
        }
        let cycles: Vec<_> = out.iter().map(|t| (t.truth, t.cycle_stamp_ns)).collect();
        assert_eq!(
            cycles,
            vec![
                (0, 5_000_012_000),
                (2, 5_002_000_000 - 7_000),
                (3, 5_003_025_000)
            ],
            "each step's truth in its own sample's cycle, the bridge's stamp exactly"
        );
        let stamps: Vec<_> = out.iter().map(|t| t.stamp_ns).collect();
        assert_eq!(stamps, vec![5_000_000_000, 5_002_000_000, 5_003_000_000]);
        // Step 1's sample never came: its truth is in no cycle.
        assert_eq!(truths.dropped(), 1);
    }

    #[test]
    fn a_sample_matched_twice_or_out_of_order_releases_nothing_more() {
        let mut truths = TruthAwaitingCycle::new();
        for k in 0..3u64 {
            truths.push(k, 100 + k, k);
        }
        assert_eq!(truths.matched(1, 7).map(|t| t.truth), Some(1));
        assert_eq!(truths.matched(1, 7), None, "released once");
        assert_eq!(truths.matched(0, 6), None, "older than what was released");
        assert_eq!(truths.matched(9, 9), None, "no such step yet");
        assert_eq!(truths.dropped(), 2, "steps 0 and 2 were passed over");
    }

    #[test]
    fn truth_waits_no_longer_than_its_sample_can_be_recognised() {
        let mut truths = TruthAwaitingCycle::new();
        for k in 0..(WAITING_STEPS as u64 + 1) {
            truths.push(k, k, k);
        }
        assert_eq!(truths.dropped(), 1);
        assert_eq!(truths.matched(0, 0), None, "step 0 was pushed out");
        assert_eq!(truths.matched(1, 1).map(|t| t.truth), Some(1));
    }
}
