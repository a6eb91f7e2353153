//! Refusing an input by physics, the part every guard shares: how long refusals have gone on,
//! and when a plausible input is trusted again. Garbage is plausible by chance now and then, and
//! one such sample must be neither acted on nor kept as the last good one, so after refusals an
//! input is taken only once `TRUSTED_AFTER` plausible ones came in a row. What is plausible is
//! the guard's own physics (attitude-control's force, the allocator's wrench); what stands in
//! for a refused input is the guard's own decision too.

/// After refusals, this many plausible inputs in a row (20 ms at 1 kHz) are needed before they
/// are taken again.
pub const TRUSTED_AFTER: u32 = 20;

/// What to do with one input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Judged {
    /// Take it.
    Take,
    /// Refuse it; refusals have gone on for this long, s (0 for the first).
    Refuse { refused_for_s: f64 },
}

/// One guard's memory between cycles.
#[derive(Debug, Clone, Default)]
pub struct RefusalStreak {
    refused_since_ns: Option<u64>,
    plausible_in_a_row: u32,
    /// Why the newest input was refused.
    pub last_refusal: Option<&'static str>,
    /// Inputs refused so far.
    pub refused: u64,
}

impl RefusalStreak {
    /// Judges the input of cycle `cycle_ns`, given why physics refuses it (None: plausible).
    pub fn judge(&mut self, cycle_ns: u64, refusal: Option<&'static str>) -> Judged {
        let recovering = self.refused_since_ns.is_some();
        self.plausible_in_a_row = match refusal {
            None => self.plausible_in_a_row.saturating_add(1),
            Some(_) => 0,
        };
        let trusted = !recovering || self.plausible_in_a_row >= TRUSTED_AFTER;
        if refusal.is_none() && trusted {
            self.refused_since_ns = None;
            return Judged::Take;
        }
        self.last_refusal = Some(refusal.unwrap_or("plausible again, not yet for long enough"));
        self.refused += 1;
        let since_ns = *self.refused_since_ns.get_or_insert(cycle_ns);
        Judged::Refuse {
            refused_for_s: cycle_ns.saturating_sub(since_ns) as f64 * 1e-9,
        }
    }

    /// Inputs are refused now (taken again only after enough plausible ones in a row).
    pub fn refusing(&self) -> bool {
        self.refused_since_ns.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_plausible_input_is_trusted_again_only_after_enough_in_a_row() {
        let mut s = RefusalStreak::default();
        assert_eq!(s.judge(MS, None), Judged::Take);
        assert_eq!(
            s.judge(2 * MS, Some("absurd")),
            Judged::Refuse { refused_for_s: 0.0 }
        );
        // One plausible sample among garbage is not taken, and the streak goes on.
        assert!(matches!(s.judge(3 * MS, None), Judged::Refuse { .. }));
        let Judged::Refuse { refused_for_s } = s.judge(12 * MS, Some("absurd")) else {
            panic!("taken")
        };
        assert!((refused_for_s - 0.010).abs() < 1e-12);
        for k in 1..TRUSTED_AFTER as u64 {
            assert!(matches!(
                s.judge((12 + k) * MS, None),
                Judged::Refuse { .. }
            ));
        }
        assert_eq!(s.judge(40 * MS, None), Judged::Take);
        assert!(!s.refusing());
        assert_eq!(s.refused, 2 + TRUSTED_AFTER as u64);
    }
}
