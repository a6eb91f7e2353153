//! The flight controller's clock on the stack clock: MAVLink TIMESYNC (111), PX4's protocol,
//! with an offset **and** a drift (skew) estimate.
//!
//! # The protocol (PX4 `src/modules/mavlink/mavlink_timesync.cpp`)
//! - A request is `TIMESYNC { tc1: 0, ts1: <requester's clock, ns> }`.
//! - The answer is `TIMESYNC { tc1: <responder's clock, ns>, ts1: <the request's ts1> }`. PX4
//!   answers every request with `tc1 = hrt_absolute_time() · 1000` (its boot clock, the clock of
//!   HIGHRES_IMU's `time_usec`, in ns with µs resolution) and sends requests of its own, which
//!   this bridge answers with the stack clock (CLOCK_MONOTONIC, ns).
//! - A round trip gives one sample: sent at `ts1`, back at `now`, `rtt = now − ts1`; the FC's
//!   clock read `tc1` at about the midpoint `ts1 + rtt/2`, so `offset = tc1 − midpoint`. The
//!   error of one sample is half the asymmetry of the two legs, at most `rtt/2`.
//!
//! # Why not PX4's own filter
//! PX4's `Timesync.cpp` smooths the offset with a double exponential filter (α, β from 0.05 down
//! to 0.003 over 500 samples) whose "skew" is a per-sample increment of the offset, not a rate.
//! Here the drift of a crystal (20–50 ppm: 10–24 ms over an 8-minute flight) is modelled for
//! what it is, a linear clock: `offset(t) = a + b·t` fitted by weighted least squares over the
//! samples of the last `window`. Each sample is weighted by `1/(rtt + 20 µs)²`: a short round
//! trip bounds the asymmetry tightly, so those samples dominate; samples with `rtt` above
//! `max_rtt` (PX4's `MAX_RTT_SAMPLE`, 10 ms) are not used at all. The slope is fitted only once
//! the samples span [`MIN_SKEW_SPAN_NS`]; before that the offset is a weighted mean.
//!
//! # Jumps
//! A sample more than [`MAX_DEVIATION_NS`] (PX4's `MAX_DEVIATION_SAMPLE`, 100 ms) off the fit
//! is not used; more than [`MAX_CONSECUTIVE_DEVIATIONS`] of them in a row (PX4's
//! `MAX_CONSECUTIVE_HIGH_DEVIATION`) are a clock jump, an FC reboot: the fit restarts from the
//! newest sample. An FC reboot seen in the IMU stream resets it at once ([`FcClock::reset`]).

use std::collections::VecDeque;

/// Samples this far off the fit are not used (PX4's `MAX_DEVIATION_SAMPLE`).
pub const MAX_DEVIATION_NS: i64 = 100_000_000;
/// This many deviating samples in a row restart the fit (PX4's `MAX_CONSECUTIVE_HIGH_DEVIATION`).
pub const MAX_CONSECUTIVE_DEVIATIONS: u32 = 10;
/// The slope is fitted only over samples spanning at least this long: over a shorter span the
/// round trips' jitter would swamp a 50 ppm drift (50 µs per second).
pub const MIN_SKEW_SPAN_NS: u64 = 2_000_000_000;
/// Added to each round trip in its weight, so that a sample of (almost) zero rtt does not take
/// all the weight: the FC stamps its clock in whole µs.
const RTT_FLOOR_NS: f64 = 20_000.0;
/// At most this many samples are kept, whatever the window (10 minutes at 10 Hz).
const MAX_SAMPLES: usize = 6000;

/// The estimator's settings (from esc-bridge.toml).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimesyncParams {
    /// Round trips longer than this give no sample, ns.
    pub max_rtt_ns: u64,
    /// Samples older than this (before the newest) leave the fit, ns.
    pub window_ns: u64,
}

/// Why a TIMESYNC answer gave no sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TimesyncError {
    /// `ts1` is not a time this bridge could have sent: not ours (another component's request
    /// answered on a shared link) or garbage.
    #[error("ts1 {ts1} ns is not a request of this bridge (now {now_ns} ns)")]
    NotOurs { ts1: i64, now_ns: u64 },
    #[error("round trip {rtt_ns} ns is longer than the {max_ns} ns allowed")]
    HighRtt { rtt_ns: u64, max_ns: u64 },
    #[error("tc1 {tc1} ns is not a clock reading")]
    BadClock { tc1: i64 },
    #[error("offset {offset_ns} ns is {deviation_ns} ns off the estimate")]
    Deviating { offset_ns: i64, deviation_ns: i64 },
}

/// What the estimator counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimesyncCounters {
    /// Samples used.
    pub accepted: u64,
    pub not_ours: u64,
    pub high_rtt: u64,
    pub bad_clock: u64,
    pub deviating: u64,
    /// Fits restarted (clock jumps, FC reboots).
    pub resets: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    /// Midpoint of the round trip on the stack clock, ns.
    stack_ns: u64,
    /// FC clock minus stack clock there, ns.
    offset_ns: i64,
    rtt_ns: u64,
}

/// `offset(stack) = base_offset_ns + a + b · (stack − base_stack_ns)`, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    base_stack_ns: u64,
    base_offset_ns: i64,
    a: f64,
    b: f64,
}

impl Fit {
    fn offset_at(&self, stack_ns: u64) -> f64 {
        let dx = (i128::from(stack_ns) - i128::from(self.base_stack_ns)) as f64;
        self.base_offset_ns as f64 + self.a + self.b * dx
    }
}

/// The FC clock ↔ stack clock mapping.
#[derive(Debug, Clone)]
pub struct FcClock {
    params: TimesyncParams,
    samples: VecDeque<Sample>,
    fit: Option<Fit>,
    deviations_in_a_row: u32,
    counters: TimesyncCounters,
}

impl FcClock {
    pub fn new(params: TimesyncParams) -> Self {
        Self {
            params,
            samples: VecDeque::new(),
            fit: None,
            deviations_in_a_row: 0,
            counters: TimesyncCounters::default(),
        }
    }

    /// A clock whose offset is known exactly and never drifts (unit tests of the users).
    pub fn fixed(fc_minus_stack_ns: i64) -> Self {
        let mut clock = Self::new(TimesyncParams {
            max_rtt_ns: 10_000_000,
            window_ns: 60_000_000_000,
        });
        clock.fit = Some(Fit {
            base_stack_ns: 0,
            base_offset_ns: fc_minus_stack_ns,
            a: 0.0,
            b: 0.0,
        });
        clock
    }

    pub fn counters(&self) -> TimesyncCounters {
        self.counters
    }

    /// Whether the mapping is known (at least one sample since the start or the last reset).
    pub fn synced(&self) -> bool {
        self.fit.is_some()
    }

    /// The estimated drift of the FC's clock against the stack's, ppm (FC faster: positive).
    pub fn skew_ppm(&self) -> Option<f64> {
        self.fit.map(|f| f.b * 1e6)
    }

    /// The estimated FC clock minus stack clock at `stack_ns`, ns.
    pub fn offset_ns_at(&self, stack_ns: u64) -> Option<f64> {
        self.fit.map(|f| f.offset_at(stack_ns))
    }

    /// Samples in the fit now.
    pub fn samples(&self) -> usize {
        self.samples.len()
    }

    /// Forgets everything: the FC rebooted, its clock restarted.
    pub fn reset(&mut self) {
        if self.fit.is_some() || !self.samples.is_empty() {
            self.counters.resets += 1;
        }
        self.samples.clear();
        self.fit = None;
        self.deviations_in_a_row = 0;
    }

    /// An answer `{tc1, ts1}` to one of our requests arrived at `now_ns` (stack clock).
    pub fn on_answer(&mut self, now_ns: u64, tc1: i64, ts1: i64) -> Result<(), TimesyncError> {
        let result = self.sample(now_ns, tc1, ts1);
        match &result {
            Ok(()) => self.counters.accepted += 1,
            Err(TimesyncError::NotOurs { .. }) => self.counters.not_ours += 1,
            Err(TimesyncError::HighRtt { .. }) => self.counters.high_rtt += 1,
            Err(TimesyncError::BadClock { .. }) => self.counters.bad_clock += 1,
            Err(TimesyncError::Deviating { .. }) => self.counters.deviating += 1,
        }
        result
    }

    fn sample(&mut self, now_ns: u64, tc1: i64, ts1: i64) -> Result<(), TimesyncError> {
        let sent_ns = u64::try_from(ts1)
            .ok()
            .filter(|&t| t > 0 && t <= now_ns)
            .ok_or(TimesyncError::NotOurs { ts1, now_ns })?;
        if tc1 <= 0 {
            return Err(TimesyncError::BadClock { tc1 });
        }
        let rtt_ns = now_ns - sent_ns;
        if rtt_ns > self.params.max_rtt_ns {
            return Err(TimesyncError::HighRtt {
                rtt_ns,
                max_ns: self.params.max_rtt_ns,
            });
        }
        let stack_ns = sent_ns + rtt_ns / 2;
        let offset = i128::from(tc1) - i128::from(stack_ns);
        let offset_ns = i64::try_from(offset).map_err(|_| TimesyncError::BadClock { tc1 })?;
        if let Some(fit) = self.fit {
            let deviation_ns = (offset_ns as f64 - fit.offset_at(stack_ns)).abs() as i64;
            if deviation_ns > MAX_DEVIATION_NS {
                self.deviations_in_a_row += 1;
                if self.deviations_in_a_row <= MAX_CONSECUTIVE_DEVIATIONS {
                    return Err(TimesyncError::Deviating {
                        offset_ns,
                        deviation_ns,
                    });
                }
                tracing::warn!(
                    offset_ns,
                    deviation_ns,
                    "the FC's clock jumped (a reboot?): restarting the TIMESYNC fit"
                );
                self.reset();
            }
        }
        self.deviations_in_a_row = 0;
        self.samples.push_back(Sample {
            stack_ns,
            offset_ns,
            rtt_ns,
        });
        let oldest_ns = stack_ns.saturating_sub(self.params.window_ns);
        while self.samples.len() > MAX_SAMPLES
            || self.samples.front().is_some_and(|s| s.stack_ns < oldest_ns)
        {
            self.samples.pop_front();
        }
        self.fit = Some(fit(&self.samples));
        Ok(())
    }

    /// The FC time `fc_ns` (its boot clock, ns) on the stack clock, ns; `None` before the first
    /// sample or for a time before the stack clock's zero.
    pub fn to_stack_ns(&self, fc_ns: u64) -> Option<u64> {
        let fit = self.fit?;
        // fc = s + offset(s)  ⇔  (s − base)(1 + b) = fc − base − base_offset − a.
        let rhs = (i128::from(fc_ns)
            - i128::from(fit.base_stack_ns)
            - i128::from(fit.base_offset_ns)) as f64
            - fit.a;
        let stack = i128::from(fit.base_stack_ns) + (rhs / (1.0 + fit.b)).round() as i128;
        u64::try_from(stack).ok()
    }

    /// The stack time `stack_ns` on the FC's clock, ns (the inverse of [`Self::to_stack_ns`]).
    pub fn to_fc_ns(&self, stack_ns: u64) -> Option<u64> {
        let fit = self.fit?;
        let fc = i128::from(stack_ns) + fit.offset_at(stack_ns).round() as i128;
        u64::try_from(fc).ok()
    }
}

/// Weighted least squares of offset over time; relative to the newest sample, so that f64 keeps
/// sub-ns precision whatever the clocks' magnitudes.
fn fit(samples: &VecDeque<Sample>) -> Fit {
    let newest = *samples.back().expect("fit() is called with a sample");
    let mut sw = 0.0;
    let (mut sx, mut sy) = (0.0, 0.0);
    let (mut min_x, mut max_x) = (f64::MAX, f64::MIN);
    let points: Vec<(f64, f64, f64)> = samples
        .iter()
        .map(|s| {
            let x = (i128::from(s.stack_ns) - i128::from(newest.stack_ns)) as f64;
            let y = (i128::from(s.offset_ns) - i128::from(newest.offset_ns)) as f64;
            let w = 1.0 / (s.rtt_ns as f64 + RTT_FLOOR_NS).powi(2);
            (x, y, w)
        })
        .collect();
    for &(x, y, w) in &points {
        sw += w;
        sx += w * x;
        sy += w * y;
        min_x = min_x.min(x);
        max_x = max_x.max(x);
    }
    let (mx, my) = (sx / sw, sy / sw);
    let b = if max_x - min_x >= MIN_SKEW_SPAN_NS as f64 {
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for &(x, y, w) in &points {
            sxy += w * (x - mx) * (y - my);
            sxx += w * (x - mx) * (x - mx);
        }
        sxy / sxx
    } else {
        0.0
    };
    Fit {
        base_stack_ns: newest.stack_ns,
        base_offset_ns: newest.offset_ns,
        a: my - b * mx,
        b,
    }
}

#[cfg(test)]
mod tests;
