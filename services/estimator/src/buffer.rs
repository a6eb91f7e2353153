//! The state buffer behind the latency compensation: the filter state after each IMU sample
//! (which carries that sample), for the last `buffer_length_s`.

use std::collections::VecDeque;

use crate::propagation::{propagate_with, ProcessNoise};
use crate::state::FilterState;

/// States in stamp order; the newest is the current filter state.
#[derive(Debug, Clone)]
pub(crate) struct StateBuffer {
    states: VecDeque<FilterState>,
    length_ns: u64,
    max_samples: usize,
}

impl StateBuffer {
    pub fn new(length_ns: u64, max_samples: usize) -> Self {
        Self {
            states: VecDeque::with_capacity(max_samples + 1),
            length_ns,
            max_samples,
        }
    }

    /// Drops everything and starts again from `state`.
    pub fn restart(&mut self, state: FilterState) {
        self.states.clear();
        self.states.push_back(state);
    }

    pub fn clear(&mut self) {
        self.states.clear();
    }

    pub fn newest(&self) -> Option<&FilterState> {
        self.states.back()
    }

    pub fn oldest(&self) -> Option<&FilterState> {
        self.states.front()
    }

    /// Appends the state after a new sample and forgets what the window no longer needs.
    /// One state at or before the window's start is kept, so that a capture exactly
    /// `length` old can still be served.
    pub fn push(&mut self, state: FilterState) {
        let horizon_ns = state.stamp_ns.saturating_sub(self.length_ns);
        self.states.push_back(state);
        while self.states.len() > 1 && self.states.get(1).is_some_and(|s| s.stamp_ns <= horizon_ns)
        {
            self.states.pop_front();
        }
        while self.states.len() > self.max_samples {
            self.states.pop_front();
        }
    }

    /// The index of the newest state with `stamp_ns <= stamp_ns`, if any.
    pub fn index_at_or_before(&self, stamp_ns: u64) -> Option<usize> {
        self.states
            .partition_point(|s| s.stamp_ns <= stamp_ns)
            .checked_sub(1)
    }

    pub fn get(&self, index: usize) -> Option<&FilterState> {
        self.states.get(index)
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Makes `corrected` (an instant at or after state `index`, before state `index + 1`) the
    /// new truth and re-propagates every later buffered sample from it. If `corrected` has
    /// the stamp of state `index`, it replaces it. Returns the number of re-propagated samples.
    pub fn rewrite_from(
        &mut self,
        index: usize,
        corrected: FilterState,
        noise: &ProcessNoise,
    ) -> usize {
        if let Some(at) = self.states.get_mut(index) {
            if at.stamp_ns == corrected.stamp_ns {
                *at = corrected.clone();
            }
        }
        let mut state = corrected;
        let mut replayed = 0;
        for entry in self.states.iter_mut().skip(index + 1) {
            // Every state after the first was made by a propagation, so it carries its sample.
            if let Some(reading) = entry.last_imu {
                state = propagate_with(&state, &reading, noise, entry.stand_in_var);
                *entry = state.clone();
                replayed += 1;
            }
        }
        replayed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::{Covariance, NominalState};

    fn at(stamp_ns: u64) -> FilterState {
        FilterState {
            stamp_ns,
            nominal: NominalState::identity(),
            covariance: Covariance::identity(),
            last_imu: None,
            stand_in_var: [0.0; 3],
        }
    }

    #[test]
    fn window_keeps_one_state_at_its_start() {
        let mut buffer = StateBuffer::new(10, 100);
        buffer.restart(at(0));
        for t in 1..=25 {
            buffer.push(at(t));
        }
        assert_eq!(buffer.oldest().map(|s| s.stamp_ns), Some(15));
        assert_eq!(buffer.newest().map(|s| s.stamp_ns), Some(25));
        assert_eq!(buffer.index_at_or_before(14), None);
        assert_eq!(buffer.index_at_or_before(15), Some(0));
        assert_eq!(buffer.index_at_or_before(17), Some(2));
        assert_eq!(buffer.index_at_or_before(99), Some(10));
    }

    #[test]
    fn sample_cap_bounds_memory() {
        let mut buffer = StateBuffer::new(u64::MAX, 5);
        buffer.restart(at(0));
        for t in 1..=25 {
            buffer.push(at(t));
        }
        assert_eq!(buffer.len(), 5);
        assert_eq!(buffer.oldest().map(|s| s.stamp_ns), Some(21));
    }
}
