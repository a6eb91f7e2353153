//! What the tilt-driver reported during a flight, from its `TiltState` messages: how often a
//! drive was faulted and by what, how old the tilt readings were, and the command rate the
//! lines achieved. Emulated-hardware runs report it with the flight metrics, so a run that
//! flew badly shows whether the drives were the reason.

use std::collections::BTreeMap;

use serde::Serialize;
use voliro_interfaces::{DriveFault, TiltState};

/// The summary in `voliro sim --json` (`tilt_drives`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DriveSummary {
    pub messages: u64,
    /// Messages in which at least one drive was faulted.
    pub messages_with_fault: u64,
    /// Times a drive went from no fault into each fault, over all drives.
    pub fault_episodes: BTreeMap<String, u64>,
    /// Longest a drive stayed faulted, ms (message stamps).
    pub longest_fault_ms: f64,
    /// Age of the oldest of the six readings in each message (message stamp minus read
    /// stamp), ms.
    pub read_age_ms_p50: f64,
    pub read_age_ms_p99: f64,
    pub read_age_ms_max: f64,
    /// Slowest and median per-drive command rate the driver reported, Hz.
    pub achieved_command_rate_hz_min: f64,
    pub achieved_command_rate_hz_p50: f64,
    pub budget_command_rate_hz: f64,
    pub refused_commands: u64,
}

/// Collects [`TiltState`] messages into a [`DriveSummary`].
#[derive(Debug, Default)]
pub struct DriveMonitor {
    messages: u64,
    messages_with_fault: u64,
    episodes: BTreeMap<String, u64>,
    /// Per drive: the fault in the previous message and the stamp it began at.
    current: [(DriveFault, u64); 6],
    longest_fault_ns: u64,
    read_ages_ns: Vec<u64>,
    rates_hz: Vec<f64>,
    budget_hz: f64,
    refused: u64,
}

impl DriveMonitor {
    pub fn observe(&mut self, m: &TiltState) {
        let stamp = m.header.stamp_ns;
        self.messages += 1;
        if m.fault.iter().any(|f| *f != DriveFault::None) {
            self.messages_with_fault += 1;
        }
        for (i, &fault) in m.fault.iter().enumerate() {
            let (previous, since) = self.current[i];
            if fault != previous {
                if !matches!(previous, DriveFault::None | DriveFault::NotReady) {
                    self.longest_fault_ns = self.longest_fault_ns.max(stamp.saturating_sub(since));
                }
                // Start-up (NotReady in the first messages) is not an episode.
                if fault != DriveFault::None && self.messages > 1 {
                    *self.episodes.entry(format!("{fault:?}")).or_default() += 1;
                }
                self.current[i] = (fault, stamp);
            }
        }
        // Readings never taken (stamp 0) have no age.
        if let Some(oldest) = m.read_stamp_ns.iter().filter(|&&s| s > 0).min() {
            self.read_ages_ns.push(stamp.saturating_sub(*oldest));
        }
        if m.achieved_command_rate_hz.is_finite() {
            self.rates_hz.push(m.achieved_command_rate_hz);
        }
        self.budget_hz = m.budget_command_rate_hz;
        self.refused = m.refused_commands;
    }

    /// `None` if no message came (no tilt-driver in the stack).
    pub fn summary(&self) -> Option<DriveSummary> {
        if self.messages == 0 {
            return None;
        }
        let mut ages: Vec<f64> = self.read_ages_ns.iter().map(|&a| a as f64 * 1e-6).collect();
        ages.sort_by(f64::total_cmp);
        // The first second is start-up: the rate meter has not filled its window yet.
        let mut rates: Vec<f64> = self
            .rates_hz
            .iter()
            .skip(self.rates_hz.len().min(1000))
            .copied()
            .collect();
        rates.sort_by(f64::total_cmp);
        Some(DriveSummary {
            messages: self.messages,
            messages_with_fault: self.messages_with_fault,
            fault_episodes: self.episodes.clone(),
            longest_fault_ms: self.longest_fault_ns as f64 * 1e-6,
            read_age_ms_p50: quantile(&ages, 0.5),
            read_age_ms_p99: quantile(&ages, 0.99),
            read_age_ms_max: ages.last().copied().unwrap_or(0.0),
            achieved_command_rate_hz_min: rates.first().copied().unwrap_or(0.0),
            achieved_command_rate_hz_p50: quantile(&rates, 0.5),
            budget_command_rate_hz: self.budget_hz,
            refused_commands: self.refused,
        })
    }
}

/// The `q` quantile of sorted values (nearest rank); 0 for none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[rank.min(sorted.len() - 1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(stamp_ms: u64, faults: [DriveFault; 6], read_ms: [u64; 6]) -> TiltState {
        let mut m = TiltState {
            fault: faults,
            read_stamp_ns: read_ms.map(|t| t * 1_000_000),
            achieved_command_rate_hz: 300.0,
            budget_command_rate_hz: 337.0,
            ..Default::default()
        };
        m.header.stamp_ns = stamp_ms * 1_000_000;
        m
    }

    #[test]
    fn counts_episodes_their_length_and_the_oldest_reading() {
        use DriveFault::{None as Ok_, NotReady, Timeout};
        let mut monitor = DriveMonitor::default();
        monitor.observe(&message(10, [NotReady; 6], [0; 6]));
        monitor.observe(&message(11, [Ok_; 6], [11; 6]));
        let mut faults = [Ok_; 6];
        faults[2] = Timeout;
        monitor.observe(&message(12, faults, [12, 12, 11, 12, 12, 12]));
        monitor.observe(&message(40, faults, [40, 40, 11, 40, 40, 40]));
        monitor.observe(&message(41, [Ok_; 6], [41; 6]));
        let s = monitor.summary().unwrap();
        assert_eq!(s.messages, 5);
        assert_eq!(s.messages_with_fault, 3);
        assert_eq!(s.fault_episodes.get("Timeout"), Some(&1));
        assert_eq!(s.fault_episodes.get("NotReady"), None);
        assert!((s.longest_fault_ms - 29.0).abs() < 1e-9, "{s:?}");
        assert!((s.read_age_ms_max - 29.0).abs() < 1e-9, "{s:?}");
        assert_eq!(DriveMonitor::default().summary(), None);
    }
}
