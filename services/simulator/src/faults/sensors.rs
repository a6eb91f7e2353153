//! Sensor faults: what they do to the IMU's readings and to the mocap's poses. None of them
//! touches the simulator's own generator: the noise the healthy sensors draw is the same with
//! and without them, so a fault shows exactly its own effect.

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;

use super::set::{Active, Memory};
use super::VehicleFault;
use crate::sensors::ImuReading;

/// What the active faults do to the mocap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapFaults {
    /// Nothing is captured and nothing is delivered.
    pub dropout: bool,
    /// Added to every captured position, in W, m.
    pub offset_w_m: Vector3<f64>,
    /// Added to every capture's latency, ns.
    pub extra_latency_ns: u64,
}

/// The mocap faults among `faults`, or `None` if there are none.
pub(super) fn mocap_faults<'a>(faults: impl Iterator<Item = &'a Active>) -> Option<MocapFaults> {
    let mut out: Option<MocapFaults> = None;
    for a in faults {
        let m = match a.fault {
            VehicleFault::MocapDropout
            | VehicleFault::MocapOffset { .. }
            | VehicleFault::MocapLatency { .. } => out.get_or_insert(MocapFaults {
                dropout: false,
                offset_w_m: Vector3::zeros(),
                extra_latency_ns: 0,
            }),
            _ => continue,
        };
        match a.fault {
            VehicleFault::MocapDropout => m.dropout = true,
            VehicleFault::MocapOffset { offset_m } => m.offset_w_m += Vector3::from(offset_m),
            VehicleFault::MocapLatency { extra_s } => {
                // Validated to 0..=10 s: the nanoseconds fit easily.
                m.extra_latency_ns += (extra_s * 1e9).round() as u64;
            }
            _ => {}
        }
    }
    out
}

/// The sum of the bias steps among `faults`, (gyro, accel), or `None` if there are none.
pub(super) fn bias_step<'a>(
    faults: impl Iterator<Item = &'a Active>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    faults.fold(None, |sum, a| match a.fault {
        VehicleFault::ImuBias {
            gyro_rad_s,
            accel_m_s2,
        } => {
            let (g, acc) = sum.unwrap_or((Vector3::zeros(), Vector3::zeros()));
            Some((
                g + Vector3::from(gyro_rad_s),
                acc + Vector3::from(accel_m_s2),
            ))
        }
        _ => sum,
    })
}

fn normal3<R: Rng>(rng: &mut R) -> Vector3<f64> {
    let x: f64 = rng.sample(StandardNormal);
    let y: f64 = rng.sample(StandardNormal);
    let z: f64 = rng.sample(StandardNormal);
    Vector3::new(x, y, z)
}

/// The six readings as one array: gyro x, y, z, accel x, y, z (the `ImuStuck` axes).
pub(super) fn axis_value(r: &ImuReading, axis: usize) -> f64 {
    if axis < 3 {
        r.gyro_rad_s[axis]
    } else {
        r.accel_m_s2[axis - 3]
    }
}

fn set_axis(r: &mut ImuReading, axis: usize, value: f64) {
    if axis < 3 {
        r.gyro_rad_s[axis] = value;
    } else {
        r.accel_m_s2[axis - 3] = value;
    }
}

/// Applies the IMU faults among `faults` (in id order) to a healthy reading taken at
/// `now_ns`, in the order the errors arise: bias steps and extra noise in the sensing
/// element, vibration on the accelerometer, then the converter's clipping, then a stuck
/// output that repeats the last value whatever came before.
pub(super) fn corrupt_imu<'a, R: Rng>(
    faults: impl Iterator<Item = &'a Active> + Clone,
    healthy: ImuReading,
    now_ns: u64,
    rng: &mut R,
) -> ImuReading {
    let mut r = healthy;
    if let Some((g, a)) = bias_step(faults.clone()) {
        r.gyro_rad_s += g;
        r.accel_m_s2 += a;
    }
    for a in faults.clone() {
        match a.fault {
            VehicleFault::ImuNoise {
                gyro_std_rad_s,
                accel_std_m_s2,
            } => {
                r.gyro_rad_s += normal3(rng) * gyro_std_rad_s;
                r.accel_m_s2 += normal3(rng) * accel_std_m_s2;
            }
            VehicleFault::ImuVibration {
                accel_amplitude_m_s2,
                frequency_hz,
            } => {
                let t = now_ns.saturating_sub(a.started_ns) as f64 * 1e-9;
                let s = accel_amplitude_m_s2 * (std::f64::consts::TAU * frequency_hz * t).sin();
                r.accel_m_s2 += Vector3::repeat(s);
            }
            _ => {}
        }
    }
    for a in faults.clone() {
        if let VehicleFault::ImuClip {
            gyro_range_rad_s: g,
            accel_range_m_s2: acc,
        } = a.fault
        {
            r.gyro_rad_s = r.gyro_rad_s.map(|x| x.clamp(-g, g));
            r.accel_m_s2 = r.accel_m_s2.map(|x| x.clamp(-acc, acc));
        }
    }
    for a in faults {
        if let (VehicleFault::ImuStuck { axis }, Memory::StuckValue(value)) = (&a.fault, &a.memory)
        {
            set_axis(&mut r, *axis, *value);
        }
    }
    r
}
