//! What `voliro launch` reports of the chain, kept in constant memory however long the stack
//! runs: every cycle is judged (answered or not) once it is 50 ms old and then forgotten; only
//! the counts, the first spans of unanswered cycles, the largest errors and the supervisor's
//! events (bounded) stay.

use std::collections::BTreeMap;

use super::{EventRecord, Span};

/// The chain needs a few ms to answer a sample: a cycle is judged once it is this old.
const JUDGED_AFTER_NS: u64 = 50_000_000;
/// A setpoint whose truth has not come within this long is dropped (a skipped cycle).
const SETPOINT_KEPT_NS: u64 = 1_000_000_000;
/// How many spans of unanswered cycles, and events, are listed; more are only counted.
const MAX_SPANS: usize = 100;
const MAX_EVENTS: usize = 1000;
/// An event's window for its largest error.
const EVENT_WINDOW_NS: u64 = 1_000_000_000;

#[derive(Debug, Default, Clone, Copy)]
struct Open {
    started: bool,
    answered: bool,
}

#[derive(Debug, Default)]
pub(crate) struct ChainLedger {
    open: BTreeMap<u64, Open>,
    newest_ns: u64,
    pub cycles: usize,
    pub answered: usize,
    pub spans: Vec<Span>,
    pub spans_not_listed: usize,
    /// The last judged cycle was unanswered; its span is the last one listed.
    in_span: bool,
    listing: bool,
    setpoint_at: BTreeMap<u64, [f64; 3]>,
    scored_from_ns: u64,
    pub max_error_m: Option<f64>,
    pub events: Vec<EventRecord>,
    event_at_ns: Vec<u64>,
    pub events_not_listed: usize,
}

fn max(a: Option<f64>, b: f64) -> Option<f64> {
    Some(a.map_or(b, |a| a.max(b)))
}

impl ChainLedger {
    pub fn new(scored_from_ns: u64) -> Self {
        Self {
            scored_from_ns,
            ..Default::default()
        }
    }

    /// The IMU started cycle `cycle_ns`.
    pub fn started(&mut self, cycle_ns: u64) {
        if cycle_ns + JUDGED_AFTER_NS <= self.newest_ns {
            return; // Judged already: a late copy.
        }
        self.open.entry(cycle_ns).or_default().started = true;
        self.newest_ns = self.newest_ns.max(cycle_ns);
    }

    /// An actuator command answered cycle `cycle_ns`.
    pub fn answered(&mut self, cycle_ns: u64) {
        if cycle_ns + JUDGED_AFTER_NS > self.newest_ns {
            self.open.entry(cycle_ns).or_default().answered = true;
        }
    }

    pub fn setpoint(&mut self, cycle_ns: u64, position_m: [f64; 3]) {
        self.setpoint_at.insert(cycle_ns, position_m);
    }

    /// The true position of cycle `cycle_ns`: its error against that cycle's setpoint.
    pub fn truth(&mut self, cycle_ns: u64, position_m: [f64; 3]) {
        if let Some(sp) = self.setpoint_at.remove(&cycle_ns) {
            let error_m = (0..3)
                .map(|i| (position_m[i] - sp[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            if cycle_ns >= self.scored_from_ns {
                self.max_error_m = max(self.max_error_m, error_m);
            }
            // Events come in time order: only the newest, within their second, are updated.
            let events = self.events.iter_mut().zip(&self.event_at_ns).rev();
            for (event, &at) in events.take_while(|(_, &at)| at + EVENT_WINDOW_NS > cycle_ns) {
                if at <= cycle_ns {
                    event.max_position_error_m_next_1s =
                        max(event.max_position_error_m_next_1s, error_m);
                }
            }
        }
        self.setpoint_at
            .retain(|&c, _| c + SETPOINT_KEPT_NS > cycle_ns);
    }

    /// A supervisor event, placed at the newest cycle.
    pub fn event(&mut self, kind: String, process: String, detail: String) {
        if self.events.len() >= MAX_EVENTS {
            self.events_not_listed += 1;
            return;
        }
        self.events.push(EventRecord {
            kind,
            process,
            at_s: self.newest_ns as f64 * 1e-9,
            detail,
            max_position_error_m_next_1s: None,
        });
        self.event_at_ns.push(self.newest_ns);
    }

    /// Judges every cycle that is old enough, and forgets it.
    pub fn judge(&mut self) {
        while let Some(entry) = self.open.first_entry() {
            if *entry.key() + JUDGED_AFTER_NS > self.newest_ns {
                break;
            }
            let (cycle_ns, open) = entry.remove_entry();
            if !open.started {
                continue;
            }
            self.cycles += 1;
            if open.answered {
                self.answered += 1;
                self.in_span = false;
                continue;
            }
            let t_s = cycle_ns as f64 * 1e-9;
            if !self.in_span {
                self.in_span = true;
                self.listing = self.spans.len() < MAX_SPANS;
                if self.listing {
                    self.spans.push(Span {
                        from_s: t_s,
                        to_s: t_s,
                        cycles: 0,
                    });
                } else {
                    self.spans_not_listed += 1;
                }
            }
            if let Some(span) = self.spans.last_mut().filter(|_| self.listing) {
                span.to_s = t_s;
                span.cycles += 1;
            }
        }
    }

    /// The bookkeeping's size: what stays bounded however long the stack runs.
    #[cfg(test)]
    fn held(&self) -> usize {
        self.open.len() + self.setpoint_at.len() + self.spans.len() + self.events.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn cycles_are_judged_once_old_and_the_runs_of_missing_ones_are_spans() {
        let mut ledger = ChainLedger::new(0);
        for k in 1..=100u64 {
            ledger.started(k * MS);
            if ![2, 3, 4, 8].contains(&k) {
                ledger.answered(k * MS);
            }
            ledger.judge();
        }
        // Cycles 1..=50 are 50 ms old at cycle 100: judged.
        assert_eq!((ledger.cycles, ledger.answered), (50, 46));
        assert_eq!(ledger.spans.len(), 2);
        assert_eq!((ledger.spans[0].cycles, ledger.spans[1].cycles), (3, 1));
        assert!((ledger.spans[0].from_s - 0.002).abs() < 1e-12);
        assert!((ledger.spans[0].to_s - 0.004).abs() < 1e-12);
    }

    #[test]
    fn an_hour_at_1_khz_with_gaps_holds_a_bounded_ledger() {
        let mut ledger = ChainLedger::new(0);
        let mut most = 0;
        for k in 1..=3_600_000u64 {
            let c = k * MS;
            ledger.started(c);
            ledger.setpoint(c, [0.0; 3]);
            if k % 1000 != 0 {
                ledger.answered(c);
                ledger.truth(c, [0.01, 0.0, 0.0]);
            }
            if k % 600_000 == 0 {
                ledger.event("Exited".into(), "allocator".into(), String::new());
            }
            ledger.judge();
            most = most.max(ledger.held());
        }
        assert_eq!(ledger.cycles, 3_600_000 - 50);
        assert_eq!(ledger.cycles - ledger.answered, 3_599);
        assert_eq!(ledger.spans.len(), MAX_SPANS);
        assert_eq!(ledger.spans_not_listed, 3_599 - MAX_SPANS);
        assert!(most < 1_300, "the ledger held {most} entries");
        assert_eq!(ledger.events.len(), 6);
        assert!((ledger.max_error_m.unwrap() - 0.01).abs() < 1e-12);
        assert!(ledger.events[0].max_position_error_m_next_1s.is_some());
    }
}
