use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const MS: u64 = 1_000_000;
const S: u64 = 1_000_000_000;

fn params() -> TimesyncParams {
    TimesyncParams {
        max_rtt_ns: 10 * MS,
        window_ns: 60 * S,
    }
}

/// A flight controller's crystal, written here independently of the estimator: its boot clock
/// reads `boot_ns` at stack time `start_ns` and runs `1 + drift_ppm·1e-6` times as fast; it
/// stamps in whole µs, as PX4's `hrt_absolute_time()` does.
struct Crystal {
    start_ns: u64,
    boot_ns: u64,
    drift_ppm: f64,
}

impl Crystal {
    fn fc_ns(&self, stack_ns: u64) -> u64 {
        let elapsed = (stack_ns - self.start_ns) as f64;
        let exact = self.boot_ns as f64 + elapsed * (1.0 + self.drift_ppm * 1e-6);
        (exact / 1000.0).floor() as u64 * 1000
    }
}

/// One leg of the link: a fixed delay (a TIMESYNC frame at 921600 baud: 0.33 ms), exponential
/// jitter (the FC's and the bridge's scheduling, mean 0.4 ms), and now and then a long stall
/// (2 %, up to 30 ms, which the rtt filter must refuse).
fn leg_ns(rng: &mut ChaCha8Rng) -> u64 {
    let jitter: f64 = -0.4e6 * (1.0 - rng.random::<f64>()).ln();
    let stall = if rng.random_bool(0.02) {
        rng.random_range(5.0e6..30.0e6)
    } else {
        0.0
    };
    (0.33e6 + jitter + stall) as u64
}

struct Flight {
    /// Largest |mapped − true| of the IMU stamps after the first second, ns.
    max_error_ns: f64,
    /// The same from the tenth second on (the slope fitted).
    settled_max_error_ns: f64,
    rms_error_ns: f64,
    /// The same for today's mapping: an offset fixed at the first sample's arrival.
    first_sample_max_error_ns: f64,
    skew_ppm: f64,
    counters: TimesyncCounters,
}

/// An 8-minute flight: TIMESYNC at 10 Hz, IMU samples at 1 kHz (each arriving one leg after it
/// was taken), every IMU stamp mapped onto the stack clock and compared with the true instant.
fn fly(drift_ppm: f64, seed: u64) -> Flight {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let crystal = Crystal {
        start_ns: 7 * S,
        boot_ns: 123_456_789_000,
        drift_ppm,
    };
    let mut clock = FcClock::new(params());
    let start = 10 * S;
    let end = start + 480 * S;
    // Answers in flight: (arrival at the bridge, tc1, ts1).
    let mut answers: Vec<(u64, i64, i64)> = Vec::new();
    let mut next_request = start;
    let (mut max_e, mut sum_e2, mut n) = (0.0f64, 0.0f64, 0u64);
    let mut settled_max = 0.0f64;
    let mut first_sample: Option<(u64, u64)> = None;
    let mut first_max = 0.0f64;
    let mut t = start;
    while t < end {
        if t >= next_request {
            let there = t + leg_ns(&mut rng);
            let back = there + leg_ns(&mut rng);
            answers.push((back, crystal.fc_ns(there) as i64, t as i64));
            next_request += 100 * MS;
        }
        answers.sort_by_key(|a| a.0);
        while answers.first().is_some_and(|a| a.0 <= t) {
            let (at, tc1, ts1) = answers.remove(0);
            let _ = clock.on_answer(at, tc1, ts1);
        }
        // The IMU sample taken at t: stamped on the FC's clock in µs, as HIGHRES_IMU is.
        let time_usec = crystal.fc_ns(t) / 1000;
        let arrival = t + leg_ns(&mut rng);
        let anchor = *first_sample.get_or_insert((arrival, time_usec));
        if t >= start + S {
            if let Some(mapped) = clock.to_stack_ns(time_usec * 1000) {
                let e = mapped as f64 - t as f64;
                max_e = max_e.max(e.abs());
                if t >= start + 10 * S {
                    settled_max = settled_max.max(e.abs());
                }
                sum_e2 += e * e;
                n += 1;
            }
            let old = anchor.0 as f64 + (time_usec - anchor.1) as f64 * 1000.0;
            first_max = first_max.max((old - t as f64).abs());
        }
        t += MS;
    }
    Flight {
        max_error_ns: max_e,
        settled_max_error_ns: settled_max,
        rms_error_ns: (sum_e2 / n as f64).sqrt(),
        first_sample_max_error_ns: first_max,
        skew_ppm: clock.skew_ppm().unwrap(),
        counters: clock.counters(),
    }
}

/// The residual of the mapping over an 8-minute flight, for 20 and 50 ppm of crystal drift (and
/// both signs): within 0.3 ms of the true instant throughout, where the offset fixed at the
/// first sample is off by the drift times the flight (9.6 ms and 24 ms at the end).
#[test]
fn an_eight_minute_flight_keeps_the_fc_clock_within_a_fraction_of_a_millisecond() {
    for (drift_ppm, seed) in [(20.0, 1), (50.0, 2), (-50.0, 3)] {
        let f = fly(drift_ppm, seed);
        eprintln!(
            "drift {drift_ppm:+} ppm, 480 s: TIMESYNC residual max {:.1} µs (from 10 s on {:.1} \
             µs), rms {:.1} µs, skew estimate {:+.2} ppm; first-sample offset max error {:.2} ms; \
             {:?}",
            f.max_error_ns / 1e3,
            f.settled_max_error_ns / 1e3,
            f.rms_error_ns / 1e3,
            f.skew_ppm,
            f.first_sample_max_error_ns / 1e6,
            f.counters
        );
        assert!(
            f.max_error_ns < 300e3,
            "{drift_ppm} ppm: {} ns",
            f.max_error_ns
        );
        assert!((f.skew_ppm - drift_ppm).abs() < 1.0, "{}", f.skew_ppm);
        // The old mapping is off by the drift times the flight, less its first arrival delay.
        let expected = drift_ppm.abs() * 1e-6 * 479.0 * 1e9;
        assert!(
            f.first_sample_max_error_ns > 0.9 * expected,
            "{} vs {expected}",
            f.first_sample_max_error_ns
        );
        assert!(f.counters.high_rtt > 0, "the stalls were refused");
        assert!(f.counters.accepted > 4000);
    }
}

#[test]
fn one_answer_gives_the_offset_at_the_midpoint_of_its_round_trip() {
    let mut c = FcClock::new(params());
    assert!(!c.synced());
    assert_eq!(c.to_stack_ns(5), None);
    // Sent at 1 s, back at 1.002 s; the FC read 51 s at the midpoint 1.001 s.
    c.on_answer(S + 2 * MS, 51 * S as i64, S as i64).unwrap();
    assert_eq!(c.offset_ns_at(S + MS), Some(50_000_000_000.0 - 1_000_000.0));
    assert_eq!(c.to_stack_ns(51 * S), Some(S + MS));
    assert_eq!(c.to_fc_ns(S + MS), Some(51 * S));
    assert_eq!(c.skew_ppm(), Some(0.0), "no slope from one sample");
}

#[test]
fn a_known_drift_is_found_exactly_without_jitter() {
    let mut c = FcClock::new(params());
    // 40 ppm: over 10 s the FC gains 400 µs.
    for k in 0..=100u64 {
        let sent = S + k * 100 * MS;
        let mid = sent + MS / 2;
        let fc = 5 * S + mid - S + (mid - S) * 40 / 1_000_000;
        c.on_answer(sent + MS, fc as i64, sent as i64).unwrap();
    }
    assert!(
        (c.skew_ppm().unwrap() - 40.0).abs() < 1e-3,
        "{:?}",
        c.skew_ppm()
    );
    let t = 11 * S;
    let fc = 5 * S + (t - S) + (t - S) * 40 / 1_000_000;
    let back = c.to_stack_ns(fc).unwrap();
    assert!(back.abs_diff(t) <= 2, "{back} vs {t}");
}

#[test]
fn bad_answers_are_refused_and_counted() {
    let mut c = FcClock::new(params());
    let now = 10 * S;
    assert!(matches!(
        c.on_answer(now, 5, (now + 1) as i64),
        Err(TimesyncError::NotOurs { .. })
    ));
    assert!(matches!(
        c.on_answer(now, 5, 0),
        Err(TimesyncError::NotOurs { .. })
    ));
    assert!(matches!(
        c.on_answer(now, 5, -3),
        Err(TimesyncError::NotOurs { .. })
    ));
    assert!(matches!(
        c.on_answer(now, 5, (now - 11 * MS) as i64),
        Err(TimesyncError::HighRtt { .. })
    ));
    assert!(matches!(
        c.on_answer(now, 0, (now - MS) as i64),
        Err(TimesyncError::BadClock { .. })
    ));
    let k = c.counters();
    assert_eq!(
        (k.not_ours, k.high_rtt, k.bad_clock, k.accepted),
        (3, 1, 1, 0)
    );
    assert!(!c.synced());
}

#[test]
fn a_clock_jump_is_ignored_at_first_and_restarts_the_fit_when_it_persists() {
    let mut c = FcClock::new(params());
    let answer = |c: &mut FcClock, k: u64, offset: i64| {
        let sent = S + k * 100 * MS;
        let mid = sent + MS / 2;
        c.on_answer(sent + MS, mid as i64 + offset, sent as i64)
    };
    for k in 0..10 {
        answer(&mut c, k, 20 * S as i64).unwrap();
    }
    // The FC rebooted: its clock reads near zero.
    for k in 10..20 {
        assert!(matches!(
            answer(&mut c, k, -(S as i64) / 2),
            Err(TimesyncError::Deviating { .. })
        ));
    }
    assert_eq!(c.offset_ns_at(3 * S).unwrap().round() as i64, 20 * S as i64);
    answer(&mut c, 20, -(S as i64) / 2).unwrap();
    assert_eq!(c.counters().resets, 1);
    assert_eq!(c.samples(), 1);
    assert_eq!(
        c.offset_ns_at(3 * S).unwrap().round() as i64,
        -(S as i64) / 2
    );
    c.reset();
    assert!(!c.synced());
}
