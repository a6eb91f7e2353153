//! ESC telemetry: the rotor speeds the ESCs measure, from the flight controller's ESC_STATUS
//! (291), onto the stack clock for `EscStatus.rotor_speed_rad_s`.
//!
//! # What PX4 sends
//! PX4's `esc_status` uORB topic (DShot or UAVCAN telemetry) is streamed as **ESC_STATUS**:
//! `streams/ESC_STATUS.hpp` sends ⌈esc_count / 4⌉ messages per update, batch `index` 0, 4, …,
//! each with four ESCs' `rpm` (int32, mechanical rpm, negative for reverse rotation), voltage
//! and current, all with one `time_usec` (the `esc_status` timestamp, the FC's boot clock in µs,
//! the same clock as HIGHRES_IMU's). The MAVLink definition indexes ESCs in motor order. In the
//! ONBOARD MAVLink mode PX4 streams it at 10 Hz by default; a companion link that needs more
//! raises it with `mavlink stream -s ESC_STATUS -r <Hz>` in the FC's `extras.txt`. **ESC_INFO**
//! (290) carries the slow part (online flags, failure flags, error counts, temperatures) and no
//! speed: the bridge counts it as ignored traffic. Caveat: older `ESC_STATUS.hpp` filled every
//! batch from ESC 0 (`esc[esc_index]` instead of `esc[index + esc_index]`), so on such firmware
//! the second batch repeats ESCs 0–3; this mapping needs a firmware with the batch offset.
//!
//! # Mapping
//! Rotor r is driven by control `output_channel[r]`, which the mixer passes to output
//! `output_channel[r] + 1`, whose ESC is ESC `output_channel[r]` in motor order (the identity
//! wiring the config assumes). A rotor's speed is `rpm · 2π / 60` rad/s.
//!
//! # Refusals (counted, logged, never clamped)
//! A batch is one measurement: it is refused whole, keeping the rotors' previous values, if
//! - its `index` is not a multiple of 4 within the 64 ESCs MAVLink allows;
//! - one of our rotors' ESCs in it reports a negative speed (these rotors turn one way only) or
//!   one above [`IMPOSSIBLE_SPEED_FACTOR`] × n_max (no motor of this vehicle turns that fast);
//! - its `time_usec` is not after the previous accepted batch of that index (a duplicate or a
//!   reordered message) and not a reboot (a step back of more than a second);
//! - no TIMESYNC answer has given the FC's clock yet ([`crate::timesync`]), so it has no
//!   stack-clock stamp.
//!
//! Voltage and current are not used, so a NaN in them refuses nothing: a broken current
//! sensor must not blind the rotor-speed check.
//!
//! The six speeds are published once every rotor has a value; their stamp is the oldest of the
//! six rotors' measurements, so it never claims a speed is newer than it is.

use mavlink::dialects::common::ESC_STATUS_DATA;

use crate::imu::ImuMapper;
use crate::ROTOR_COUNT;

/// A reported speed above n_max times this is impossible for these motors: the thrust curve
/// ends at n_max, and a free-spinning prop at full throttle is within a few percent of it. The
/// margin keeps an ESC's measurement noise at full throttle from being refused.
pub const IMPOSSIBLE_SPEED_FACTOR: f64 = 1.5;

/// ESCs per ESC_STATUS message.
const BATCH: usize = 4;
/// MAVLink's ESC index range: `index` is 0..=60 in steps of 4.
const MAX_ESCS: usize = 64;
/// A step back in `time_usec` larger than this is an FC reboot, as for the IMU.
const REBOOT_STEP_BACK_US: u64 = 1_000_000;

/// Why an ESC_STATUS batch was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TelemetryError {
    #[error("batch index {0} is not one of 0, 4, .., 60")]
    BadIndex(u8),
    #[error("rotor {} (ESC {esc}): {rpm} rpm, but these rotors turn one way only", rotor + 1)]
    Reverse { rotor: usize, esc: usize, rpm: i32 },
    #[error("rotor {} (ESC {esc}): {rpm} rpm is above {limit_rpm:.0} rpm, {IMPOSSIBLE_SPEED_FACTOR} × n_max", rotor + 1)]
    TooFast {
        rotor: usize,
        esc: usize,
        rpm: i32,
        limit_rpm: f64,
    },
    #[error("time_usec {got} µs is not after the previous {previous} µs of batch {index}")]
    NotNewer { index: u8, got: u64, previous: u64 },
    #[error("the FC's clock is not known yet (no TIMESYNC answer)")]
    Unanchored,
}

/// What the telemetry counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TelemetryCounters {
    /// ESC_STATUS batches accepted.
    pub batches: u64,
    /// Batches refused, by reason.
    pub bad_index: u64,
    pub impossible_speed: u64,
    pub not_newer: u64,
    pub unanchored: u64,
}

impl TelemetryCounters {
    pub fn refused(&self) -> u64 {
        self.bad_index + self.impossible_speed + self.not_newer + self.unanchored
    }
}

/// The six measured rotor speeds and when they were measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorSpeeds {
    /// rad/s, rotor order 1..6.
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    /// The oldest of the six measurements, on the stack clock, ns (never 0).
    pub stamp_ns: u64,
}

/// Assembles ESC_STATUS batches into [`RotorSpeeds`].
#[derive(Debug, Clone)]
pub struct EscTelemetry {
    esc_of_rotor: [usize; ROTOR_COUNT],
    limit_rpm: f64,
    /// Per rotor: (speed rad/s, measured on the stack clock ns).
    latest: [Option<(f64, u64)>; ROTOR_COUNT],
    /// Per batch: the newest accepted `time_usec`.
    previous_usec: [Option<u64>; MAX_ESCS / BATCH],
    counters: TelemetryCounters,
}

/// rpm → rad/s.
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    rpm * std::f64::consts::TAU / 60.0
}

impl EscTelemetry {
    /// `output_channel` from a validated config (each below 8); `max_speed_rad_s` is n_max.
    pub fn new(output_channel: [u8; ROTOR_COUNT], max_speed_rad_s: f64) -> Self {
        Self {
            esc_of_rotor: output_channel.map(usize::from),
            limit_rpm: IMPOSSIBLE_SPEED_FACTOR * max_speed_rad_s * 60.0 / std::f64::consts::TAU,
            latest: [None; ROTOR_COUNT],
            previous_usec: [None; MAX_ESCS / BATCH],
            counters: TelemetryCounters::default(),
        }
    }

    pub fn counters(&self) -> TelemetryCounters {
        self.counters
    }

    /// One ESC_STATUS batch; `clock` maps its `time_usec` onto the stack clock. `Ok(Some)`: the
    /// six speeds, when every rotor has a value; `Ok(None)`: accepted, some rotor still unknown
    /// (or the batch holds none of our ESCs).
    pub fn on_status(
        &mut self,
        status: &ESC_STATUS_DATA,
        clock: &ImuMapper,
    ) -> Result<Option<RotorSpeeds>, TelemetryError> {
        let result = self.check(status, clock);
        match &result {
            Ok(_) => self.counters.batches += 1,
            Err(TelemetryError::BadIndex(_)) => self.counters.bad_index += 1,
            Err(TelemetryError::Reverse { .. } | TelemetryError::TooFast { .. }) => {
                self.counters.impossible_speed += 1
            }
            Err(TelemetryError::NotNewer { .. }) => self.counters.not_newer += 1,
            Err(TelemetryError::Unanchored) => self.counters.unanchored += 1,
        }
        let stamp_ns = result?;
        let first = usize::from(status.index);
        for (rotor, &esc) in self.esc_of_rotor.iter().enumerate() {
            if (first..first + BATCH).contains(&esc) {
                let rpm = status.rpm[esc - first];
                self.latest[rotor] = Some((rpm_to_rad_s(f64::from(rpm)), stamp_ns));
            }
        }
        let mut speeds = [0.0; ROTOR_COUNT];
        let mut oldest = u64::MAX;
        for (speed, latest) in speeds.iter_mut().zip(&self.latest) {
            let Some((n, at)) = latest else {
                return Ok(None);
            };
            *speed = *n;
            oldest = oldest.min(*at);
        }
        Ok(Some(RotorSpeeds {
            rotor_speed_rad_s: speeds,
            stamp_ns: oldest,
        }))
    }

    /// The batch's stack-clock stamp, or why it is refused; changes nothing but the batch's
    /// `time_usec` record, and only when it is accepted.
    fn check(
        &mut self,
        status: &ESC_STATUS_DATA,
        clock: &ImuMapper,
    ) -> Result<u64, TelemetryError> {
        let first = usize::from(status.index);
        if first % BATCH != 0 || first >= MAX_ESCS {
            return Err(TelemetryError::BadIndex(status.index));
        }
        for (rotor, &esc) in self.esc_of_rotor.iter().enumerate() {
            if !(first..first + BATCH).contains(&esc) {
                continue;
            }
            let rpm = status.rpm[esc - first];
            if rpm < 0 {
                return Err(TelemetryError::Reverse { rotor, esc, rpm });
            }
            if f64::from(rpm) > self.limit_rpm {
                return Err(TelemetryError::TooFast {
                    rotor,
                    esc,
                    rpm,
                    limit_rpm: self.limit_rpm,
                });
            }
        }
        let batch = first / BATCH;
        if let Some(previous) = self.previous_usec[batch] {
            let reboot = previous.saturating_sub(status.time_usec) > REBOOT_STEP_BACK_US;
            if status.time_usec <= previous && !reboot {
                return Err(TelemetryError::NotNewer {
                    index: status.index,
                    got: status.time_usec,
                    previous,
                });
            }
        }
        // 0 means "no telemetry" on the bus: a measurement at the stack clock's very zero is
        // moved by 1 ns rather than lost.
        let stamp_ns = clock
            .to_stack_ns(status.time_usec)
            .ok_or(TelemetryError::Unanchored)?
            .max(1);
        self.previous_usec[batch] = Some(status.time_usec);
        Ok(stamp_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N_MAX: f64 = 1000.0;

    /// The FC's `time_usec` reads `time_usec` at stack time `at_ns`.
    fn anchored(at_ns: u64, time_usec: u64) -> ImuMapper {
        let offset = time_usec as i64 * 1000 - at_ns as i64;
        ImuMapper::new(0, crate::timesync::FcClock::fixed(offset))
    }

    fn batch(index: u8, time_usec: u64, rpm: [i32; 4]) -> ESC_STATUS_DATA {
        ESC_STATUS_DATA {
            time_usec,
            rpm,
            voltage: [24.0; 4],
            current: [3.0; 4],
            index,
        }
    }

    fn rad_s(rpm: i32) -> f64 {
        f64::from(rpm) * std::f64::consts::TAU / 60.0
    }

    #[test]
    fn two_batches_give_six_speeds_mapped_by_channel_on_the_stack_clock() {
        let clock = anchored(50_000_000, 1_000);
        // Rotor r on ESC output_channel[r]: a permutation across both batches.
        let mut t = EscTelemetry::new([5, 4, 2, 0, 1, 3], N_MAX);
        let first = t.on_status(&batch(0, 3_000, [1000, 1100, 1200, 1300]), &clock);
        assert_eq!(first, Ok(None), "rotors 1 and 2 are on ESCs 5 and 4");
        let both = t
            .on_status(&batch(4, 3_000, [1400, 1500, 0, 0]), &clock)
            .unwrap()
            .expect("six speeds");
        let expected = [1500, 1400, 1200, 1000, 1100, 1300].map(rad_s);
        assert_eq!(both.rotor_speed_rad_s, expected);
        // time_usec 3000 µs is 2 ms after the anchor sample.
        assert_eq!(both.stamp_ns, 52_000_000);
        assert_eq!(t.counters().batches, 2);
        assert_eq!(t.counters().refused(), 0);
        // One more first batch: the stamp is the oldest rotor's, still batch 4's.
        let next = t
            .on_status(&batch(0, 4_000, [10, 11, 12, 13]), &clock)
            .unwrap()
            .unwrap();
        assert_eq!(next.stamp_ns, 52_000_000);
        assert_eq!(next.rotor_speed_rad_s[3], rad_s(10));
        assert_eq!(next.rotor_speed_rad_s[0], rad_s(1500));
    }

    #[test]
    fn impossible_values_refuse_the_whole_batch_and_keep_the_previous() {
        let clock = anchored(1_000_000, 0);
        let mut t = EscTelemetry::new([0, 1, 2, 3, 4, 5], N_MAX);
        t.on_status(&batch(0, 10, [100; 4]), &clock).unwrap();
        let good = t
            .on_status(&batch(4, 10, [100, 100, 0, 0]), &clock)
            .unwrap()
            .unwrap();
        let limit_rpm = 1.5 * N_MAX * 60.0 / std::f64::consts::TAU;
        for (rpm, why) in [
            ([100, -5, 100, 100], "reverse"),
            ([100, 100, limit_rpm as i32 + 1, 100], "too fast"),
            ([i32::MAX, 100, 100, 100], "too fast"),
            ([i32::MIN, 100, 100, 100], "reverse"),
        ] {
            let e = t.on_status(&batch(0, 20, rpm), &clock).unwrap_err();
            assert!(
                matches!(
                    (why, e),
                    ("reverse", TelemetryError::Reverse { .. })
                        | ("too fast", TelemetryError::TooFast { .. })
                ),
                "{rpm:?}: {e}"
            );
        }
        assert_eq!(t.counters().impossible_speed, 4);
        // Exactly at the limit is possible.
        let at_limit = t
            .on_status(&batch(0, 20, [limit_rpm.floor() as i32, 1, 2, 3]), &clock)
            .unwrap()
            .unwrap();
        assert_eq!(at_limit.rotor_speed_rad_s[4..], good.rotor_speed_rad_s[4..]);
        // Batch 4's ESCs 6 and 7 drive no rotor: whatever they say is not ours to refuse.
        t.on_status(&batch(4, 30, [100, 100, -1, i32::MAX]), &clock)
            .unwrap();
    }

    #[test]
    fn bad_index_duplicates_and_an_unknown_clock_are_refused() {
        let mut t = EscTelemetry::new([0, 1, 2, 3, 4, 5], N_MAX);
        let none = ImuMapper::new(
            0,
            crate::timesync::FcClock::new(crate::timesync::TimesyncParams {
                max_rtt_ns: 1,
                window_ns: 1,
            }),
        );
        assert_eq!(
            t.on_status(&batch(0, 10, [1; 4]), &none),
            Err(TelemetryError::Unanchored)
        );
        let clock = anchored(1_000_000, 0);
        for index in [2, 64, 255] {
            assert_eq!(
                t.on_status(&batch(index, 10, [1; 4]), &clock),
                Err(TelemetryError::BadIndex(index))
            );
        }
        // The unanchored batch recorded no time: the same time_usec is accepted now.
        t.on_status(&batch(0, 10, [1; 4]), &clock).unwrap();
        assert!(matches!(
            t.on_status(&batch(0, 10, [1; 4]), &clock),
            Err(TelemetryError::NotNewer { .. })
        ));
        assert!(matches!(
            t.on_status(&batch(0, 9, [1; 4]), &clock),
            Err(TelemetryError::NotNewer { .. })
        ));
        // Each batch has its own sequence: batch 4 at the same time is fine.
        t.on_status(&batch(4, 10, [1; 4]), &clock).unwrap();
        let c = t.counters();
        assert_eq!(
            (c.unanchored, c.bad_index, c.not_newer, c.batches),
            (1, 3, 2, 2)
        );
    }

    #[test]
    fn a_stamp_at_the_clock_zero_is_not_the_no_telemetry_zero() {
        let clock = anchored(0, 500);
        let mut t = EscTelemetry::new([0, 1, 2, 3, 4, 5], N_MAX);
        t.on_status(&batch(0, 500, [1; 4]), &clock).unwrap();
        let s = t
            .on_status(&batch(4, 500, [1; 4]), &clock)
            .unwrap()
            .unwrap();
        assert_eq!(s.stamp_ns, 1);
    }

    /// Seeded random batches, valid and not, against the rules: nothing panics, every batch is
    /// accepted or counted refused, and nothing impossible or unstamped ever comes out.
    #[test]
    fn random_batches_are_accepted_or_counted_and_never_give_an_impossible_speed() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(291);
        let clock = anchored(1_000_000, 1_000);
        let mut t = EscTelemetry::new([6, 4, 2, 0, 1, 3], N_MAX);
        let limit_rad_s = IMPOSSIBLE_SPEED_FACTOR * N_MAX;
        let inputs = 200_000u64;
        for _ in 0..inputs {
            let index = if rng.random_bool(0.9) {
                [0u8, 4][rng.random_range(0..2)]
            } else {
                rng.random()
            };
            let rpm = std::array::from_fn(|_| {
                if rng.random_bool(0.95) {
                    rng.random_range(0..15_000)
                } else {
                    rng.random()
                }
            });
            let time_usec = if rng.random_bool(0.9) {
                rng.random_range(0..10_000_000)
            } else {
                rng.random()
            };
            if let Ok(Some(s)) = t.on_status(&batch(index, time_usec, rpm), &clock) {
                assert!(s.stamp_ns != 0);
                for n in s.rotor_speed_rad_s {
                    assert!(n.is_finite() && (0.0..=limit_rad_s).contains(&n), "{n}");
                }
            }
        }
        let c = t.counters();
        assert_eq!(c.batches + c.refused(), inputs, "{c:?}");
        assert!(c.batches > 0 && c.impossible_speed > 0 && c.not_newer > 0 && c.bad_index > 0);
    }
}
