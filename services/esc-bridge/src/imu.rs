//! HIGHRES_IMU → an IMU sample on the stack clock.
//!
//! PX4 fills HIGHRES_IMU from `vehicle_imu` (`streams/HIGHRES_IMU.hpp`): the accelerometer
//! is specific force and both vectors are in the body FRD frame, which is the bus's own
//! convention, so no axis is changed. (PX4 has already subtracted its EKF's bias estimates.)
//!
//! `time_usec` is the FC's boot clock. The sample stamp is `time_usec` on the stack clock
//! through the TIMESYNC estimate of the FC's clock ([`crate::timesync`]: offset and drift), so
//! that the stamps can be compared with the stack's other stamps (mocap capture times) for a
//! whole flight, whatever the FC's crystal does. Until the first TIMESYNC round trip there is no
//! mapping and no sample is published. A jump back in `time_usec` by more than a second is an FC
//! reboot and restarts the clock estimate; a smaller step back is a duplicate or reordered
//! sample and is refused, and so is a sample whose stack stamp would not be after the previous
//! one (a re-estimate that moved the mapping back by more than a sample period), so that stamps
//! never go backwards.

use mavlink::dialects::common::{HighresImuUpdatedFlags, HIGHRES_IMU_DATA};
use nalgebra::Vector3;

use crate::timesync::FcClock;

/// One IMU sample, body FRD.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// When the FC sampled, on the stack clock, ns.
    pub sample_stamp_ns: u64,
    /// The FC's own `time_usec`, for logs.
    pub fc_time_usec: u64,
    /// Angular rate, rad/s.
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force, m/s² (level and at rest: (0, 0, −g)).
    pub accel_m_s2: Vector3<f64>,
}

/// Why a HIGHRES_IMU message gives no sample.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ImuError {
    /// Another IMU instance than the configured one.
    #[error("HIGHRES_IMU instance {got}, not the configured {expected}")]
    OtherInstance { got: u8, expected: u8 },
    /// The accelerometer and gyro are not all flagged as updated.
    #[error("fields_updated {0:#06x} lacks accel or gyro bits")]
    NotUpdated(u16),
    /// A NaN or infinite reading.
    #[error("non-finite {field}")]
    NonFinite { field: &'static str },
    /// `time_usec` did not advance (a duplicate or reordered sample).
    #[error("time_usec {got} µs is not after the previous {previous} µs")]
    NotNewer { got: u64, previous: u64 },
    /// No TIMESYNC round trip has given the FC's clock yet (or since its reboot).
    #[error("the FC's clock is not known yet (no TIMESYNC answer)")]
    Unsynced,
    /// The stamp on the stack clock would not be after the previous sample's.
    #[error("stamp {stamp_ns} ns is not after the previous {previous_ns} ns")]
    StampNotAfter { stamp_ns: u64, previous_ns: u64 },
}

/// A step back in `time_usec` larger than this is an FC reboot, not a reordered sample.
const REBOOT_STEP_BACK_US: u64 = 1_000_000;

/// Maps HIGHRES_IMU messages to [`ImuReading`]s, through the FC's clock.
#[derive(Debug, Clone)]
pub struct ImuMapper {
    imu_id: u8,
    clock: FcClock,
    previous_usec: Option<u64>,
    previous_stamp_ns: Option<u64>,
    reboots: u64,
}

impl ImuMapper {
    pub fn new(imu_id: u8, clock: FcClock) -> Self {
        Self {
            imu_id,
            clock,
            previous_usec: None,
            previous_stamp_ns: None,
            reboots: 0,
        }
    }

    /// FC reboots seen in the IMU stream (each restarted the clock estimate).
    pub fn reboots(&self) -> u64 {
        self.reboots
    }

    pub fn clock(&self) -> &FcClock {
        &self.clock
    }

    /// For the TIMESYNC answers.
    pub fn clock_mut(&mut self) -> &mut FcClock {
        &mut self.clock
    }

    /// The FC's `time_usec` (its boot clock, as every stamp the FC sends) on the stack clock;
    /// `None` before the clock is known, or for a time before the stack clock's zero. Other
    /// messages' stamps (ESC_STATUS) use it, so every stamp from the FC is on one clock.
    pub fn to_stack_ns(&self, time_usec: u64) -> Option<u64> {
        self.clock.to_stack_ns(time_usec.checked_mul(1000)?)
    }

    /// The sample in `imu`.
    pub fn map(&mut self, imu: &HIGHRES_IMU_DATA) -> Result<ImuReading, ImuError> {
        if imu.id != self.imu_id {
            return Err(ImuError::OtherInstance {
                got: imu.id,
                expected: self.imu_id,
            });
        }
        let needed = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO
            | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO;
        if !imu.fields_updated.contains(needed) {
            return Err(ImuError::NotUpdated(imu.fields_updated.bits()));
        }
        let gyro = finite("gyro", [imu.xgyro, imu.ygyro, imu.zgyro])?;
        let accel = finite("accel", [imu.xacc, imu.yacc, imu.zacc])?;
        if let Some(previous) = self.previous_usec {
            if imu.time_usec <= previous {
                if previous - imu.time_usec > REBOOT_STEP_BACK_US {
                    tracing::warn!(
                        previous_us = previous,
                        now_us = imu.time_usec,
                        "FC clock stepped back: a reboot; restarting the clock estimate"
                    );
                    self.clock.reset();
                    self.previous_stamp_ns = None;
                    self.reboots += 1;
                } else {
                    return Err(ImuError::NotNewer {
                        got: imu.time_usec,
                        previous,
                    });
                }
            }
        }
        self.previous_usec = Some(imu.time_usec);
        let stamp_ns = self.to_stack_ns(imu.time_usec).ok_or(ImuError::Unsynced)?;
        if let Some(previous_ns) = self.previous_stamp_ns.filter(|&p| stamp_ns <= p) {
            return Err(ImuError::StampNotAfter {
                stamp_ns,
                previous_ns,
            });
        }
        self.previous_stamp_ns = Some(stamp_ns);
        Ok(ImuReading {
            sample_stamp_ns: stamp_ns,
            fc_time_usec: imu.time_usec,
            gyro_rad_s: gyro,
            accel_m_s2: accel,
        })
    }
}

fn finite(field: &'static str, v: [f32; 3]) -> Result<Vector3<f64>, ImuError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0].into(), v[1].into(), v[2].into()))
    } else {
        Err(ImuError::NonFinite { field })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(time_usec: u64) -> HIGHRES_IMU_DATA {
        HIGHRES_IMU_DATA {
            time_usec,
            xacc: 0.5,
            yacc: -0.25,
            zacc: -9.80665,
            xgyro: 0.01,
            ygyro: -0.02,
            zgyro: 0.03,
            fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x3F),
            ..HIGHRES_IMU_DATA::DEFAULT
        }
    }

    /// The FC's clock 1 s ahead of the stack's.
    fn mapper() -> ImuMapper {
        ImuMapper::new(0, FcClock::fixed(1_000_000_000))
    }

    #[test]
    fn values_pass_unchanged_in_body_frd() {
        let mut m = mapper();
        let r = m.map(&sample(6_000_000)).unwrap();
        assert_eq!(
            r.accel_m_s2,
            Vector3::new(0.5, -0.25, f64::from(-9.80665f32))
        );
        assert_eq!(
            r.gyro_rad_s,
            Vector3::new(f64::from(0.01f32), f64::from(-0.02f32), f64::from(0.03f32))
        );
        assert_eq!(
            r.sample_stamp_ns, 5_000_000_000,
            "time_usec through the clock"
        );
    }

    #[test]
    fn without_a_clock_no_sample_is_stamped() {
        let clock = FcClock::new(crate::timesync::TimesyncParams {
            max_rtt_ns: 10_000_000,
            window_ns: 60_000_000_000,
        });
        let mut m = ImuMapper::new(0, clock);
        assert_eq!(m.map(&sample(1_000)), Err(ImuError::Unsynced));
        assert_eq!(m.to_stack_ns(1_000), None);
        // One TIMESYNC answer later: sent at 2 s, back at 2.000002 s, FC at 10 s.
        m.clock_mut()
            .on_answer(2_000_002_000, 10_000_000_000, 2_000_000_000)
            .unwrap();
        let r = m.map(&sample(10_000_000)).unwrap();
        assert_eq!(r.sample_stamp_ns, 2_000_001_000);
    }

    #[test]
    fn duplicates_are_refused_and_a_reboot_restarts_the_clock() {
        let mut m = mapper();
        m.map(&sample(50_000_000)).unwrap();
        assert!(matches!(
            m.map(&sample(50_000_000)),
            Err(ImuError::NotNewer { .. })
        ));
        assert!(matches!(
            m.map(&sample(49_999_000)),
            Err(ImuError::NotNewer { .. })
        ));
        assert_eq!(m.map(&sample(10_000)), Err(ImuError::Unsynced));
        assert_eq!(m.reboots(), 1);
        assert!(!m.clock().synced());
        // The next samples after the reboot are newer than the reboot's.
        assert_eq!(m.map(&sample(11_000)), Err(ImuError::Unsynced));
    }

    #[test]
    fn other_fc_stamps_map_through_the_clock() {
        let m = mapper();
        assert_eq!(m.to_stack_ns(1_000_002), Some(2_000));
        assert_eq!(m.to_stack_ns(5), None, "before the stack clock's zero");
    }

    #[test]
    fn a_stamp_that_would_go_back_is_refused() {
        let mut m = mapper();
        m.map(&sample(2_000_000)).unwrap();
        // The estimate moved by +3 ms: the next sample, 1 ms later on the FC, maps earlier.
        *m.clock_mut() = FcClock::fixed(1_003_000_000);
        assert!(matches!(
            m.map(&sample(2_001_000)),
            Err(ImuError::StampNotAfter { .. })
        ));
        assert!(m.map(&sample(2_005_000)).is_ok());
    }

    #[test]
    fn bad_samples_are_refused() {
        let mut m = mapper();
        let mut s = sample(1_000_001);
        s.zgyro = f32::NAN;
        assert_eq!(m.map(&s), Err(ImuError::NonFinite { field: "gyro" }));
        let mut s = sample(1_000_001);
        s.yacc = f32::INFINITY;
        assert_eq!(m.map(&s), Err(ImuError::NonFinite { field: "accel" }));
        let mut s = sample(1_000_001);
        s.fields_updated = HighresImuUpdatedFlags::from_bits_retain(0x07);
        assert_eq!(m.map(&s), Err(ImuError::NotUpdated(0x07)));
        let mut s = sample(1_000_001);
        s.id = 1;
        assert_eq!(
            m.map(&s),
            Err(ImuError::OtherInstance {
                got: 1,
                expected: 0
            })
        );
        // None of the refusals advanced the sequence.
        assert_eq!(m.map(&sample(1_000_001)).unwrap().sample_stamp_ns, 1_000);
    }
}
