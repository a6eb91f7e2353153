//! HIGHRES_IMU → an IMU sample on the stack clock.
//!
//! PX4 fills HIGHRES_IMU from `vehicle_imu` (`streams/HIGHRES_IMU.hpp`): the accelerometer
//! is specific force and both vectors are in the body FRD frame, which is the bus's own
//! convention, so no axis is changed. (PX4 has already subtracted its EKF's bias estimates.)
//!
//! `time_usec` is the FC's boot clock. The sample stamp is `time_usec` moved onto the stack
//! clock by an offset fixed at the first sample (its arrival time): sample-to-sample
//! differences stay exactly the FC's, and the stamps can be compared with the stack's other
//! stamps (mocap capture times). A jump back in `time_usec` by more than a second is an FC
//! reboot and re-anchors the offset; a smaller step back is a duplicate or reordered sample
//! and is refused, so that stamps never go backwards.

use mavlink::dialects::common::{HighresImuUpdatedFlags, HIGHRES_IMU_DATA};
use nalgebra::Vector3;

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
}

/// A step back in `time_usec` larger than this is an FC reboot, not a reordered sample.
const REBOOT_STEP_BACK_US: u64 = 1_000_000;

/// Maps HIGHRES_IMU messages to [`ImuReading`]s.
#[derive(Debug, Clone)]
pub struct ImuMapper {
    imu_id: u8,
    /// (arrival on the stack clock ns, FC `time_usec`) of the first sample after start or
    /// reboot.
    anchor: Option<(u64, u64)>,
    previous_usec: Option<u64>,
    reanchors: u64,
}

impl ImuMapper {
    pub fn new(imu_id: u8) -> Self {
        Self {
            imu_id,
            anchor: None,
            previous_usec: None,
            reanchors: 0,
        }
    }

    /// Times the clock offset was re-anchored after an FC reboot.
    pub fn reanchors(&self) -> u64 {
        self.reanchors
    }

    /// The FC's `time_usec` (its boot clock, as every stamp the FC sends) on the stack clock,
    /// through the offset the IMU stream fixed; `None` before the first sample, or for a time
    /// that would fall before the stack clock's zero. Other messages' stamps (ESC_STATUS) use
    /// it, so every stamp from the FC is on one clock.
    pub fn to_stack_ns(&self, time_usec: u64) -> Option<u64> {
        let (anchor_ns, anchor_usec) = self.anchor?;
        if time_usec >= anchor_usec {
            anchor_ns.checked_add((time_usec - anchor_usec).checked_mul(1000)?)
        } else {
            anchor_ns.checked_sub((anchor_usec - time_usec).checked_mul(1000)?)
        }
    }

    /// The sample in `imu`, which arrived at `received_ns` on the stack clock.
    pub fn map(
        &mut self,
        received_ns: u64,
        imu: &HIGHRES_IMU_DATA,
    ) -> Result<ImuReading, ImuError> {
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
                        "FC clock stepped back: a reboot; re-anchoring IMU stamps"
                    );
                    self.anchor = None;
                    self.reanchors += 1;
                } else {
                    return Err(ImuError::NotNewer {
                        got: imu.time_usec,
                        previous,
                    });
                }
            }
        }
        let (anchor_ns, anchor_usec) = *self.anchor.get_or_insert((received_ns, imu.time_usec));
        self.previous_usec = Some(imu.time_usec);
        // time_usec >= anchor_usec: it only ever advanced since the anchor.
        let since_anchor_ns = (imu.time_usec - anchor_usec).saturating_mul(1000);
        Ok(ImuReading {
            sample_stamp_ns: anchor_ns.saturating_add(since_anchor_ns),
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

    #[test]
    fn values_pass_unchanged_in_body_frd() {
        let mut m = ImuMapper::new(0);
        let r = m.map(5_000_000, &sample(1_000)).unwrap();
        assert_eq!(
            r.accel_m_s2,
            Vector3::new(0.5, -0.25, f64::from(-9.80665f32))
        );
        assert_eq!(
            r.gyro_rad_s,
            Vector3::new(f64::from(0.01f32), f64::from(-0.02f32), f64::from(0.03f32))
        );
        assert_eq!(
            r.sample_stamp_ns, 5_000_000,
            "the first sample is anchored at its arrival"
        );
    }

    #[test]
    fn stamps_keep_the_fc_spacing_whatever_the_arrival_jitter() {
        let mut m = ImuMapper::new(0);
        let first = m.map(10_000_000, &sample(2_000_000)).unwrap();
        // Arrivals jitter; the stamps follow the FC's clock alone.
        for (k, jitter_ns) in [(1u64, 900_000u64), (2, 0), (3, 3_000_000)] {
            let r = m
                .map(
                    10_000_000 + k * 4_000_000 + jitter_ns,
                    &sample(2_000_000 + k * 4_000),
                )
                .unwrap();
            assert_eq!(r.sample_stamp_ns - first.sample_stamp_ns, k * 4_000_000);
        }
    }

    #[test]
    fn duplicates_are_refused_and_a_reboot_re_anchors() {
        let mut m = ImuMapper::new(0);
        m.map(100_000_000, &sample(50_000_000)).unwrap();
        assert!(matches!(
            m.map(101_000_000, &sample(50_000_000)),
            Err(ImuError::NotNewer { .. })
        ));
        assert!(matches!(
            m.map(101_000_000, &sample(49_999_000)),
            Err(ImuError::NotNewer { .. })
        ));
        let after_reboot = m.map(200_000_000, &sample(10_000)).unwrap();
        assert_eq!(after_reboot.sample_stamp_ns, 200_000_000);
        assert_eq!(m.reanchors(), 1);
    }

    #[test]
    fn other_fc_stamps_map_through_the_imu_offset() {
        let mut m = ImuMapper::new(0);
        assert_eq!(m.to_stack_ns(5), None, "no offset before the first sample");
        m.map(10_000_000, &sample(2_000)).unwrap();
        assert_eq!(m.to_stack_ns(2_000), Some(10_000_000));
        assert_eq!(m.to_stack_ns(2_500), Some(10_500_000));
        assert_eq!(
            m.to_stack_ns(1_000),
            Some(9_000_000),
            "before the anchor too"
        );
        assert_eq!(m.to_stack_ns(0), Some(8_000_000));
        let mut early = ImuMapper::new(0);
        early.map(1_000, &sample(2_000)).unwrap();
        assert_eq!(early.to_stack_ns(0), None, "before the stack clock's zero");
    }

    #[test]
    fn bad_samples_are_refused() {
        let mut m = ImuMapper::new(0);
        let mut s = sample(1);
        s.zgyro = f32::NAN;
        assert_eq!(m.map(0, &s), Err(ImuError::NonFinite { field: "gyro" }));
        let mut s = sample(1);
        s.yacc = f32::INFINITY;
        assert_eq!(m.map(0, &s), Err(ImuError::NonFinite { field: "accel" }));
        let mut s = sample(1);
        s.fields_updated = HighresImuUpdatedFlags::from_bits_retain(0x07);
        assert_eq!(m.map(0, &s), Err(ImuError::NotUpdated(0x07)));
        let mut s = sample(1);
        s.id = 1;
        assert_eq!(
            m.map(0, &s),
            Err(ImuError::OtherInstance {
                got: 1,
                expected: 0
            })
        );
        // None of the refusals anchored the clock.
        assert_eq!(m.map(7, &sample(1)).unwrap().sample_stamp_ns, 7);
    }
}
