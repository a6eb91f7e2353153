//! Faults of the simulated vehicle, which a test tool starts and ends at simulated instants
//! ([`crate::Simulator::start_fault`]): broken rotors and tilts, mocap and IMU failures, wind and
//! a payload. Each acts where its physics is (the actuators, the rotors' wrench, the mass
//! properties, the air, the sensors), and everything random in them draws from generators of
//! their own, seeded from the simulator's seed: a run without faults computes bit for bit what
//! it computed before faults existed and draws no random number more, and a run with them is
//! repeatable bit for bit.

mod actuators;
mod payload;
mod sensors;
mod set;
mod validate;
mod wind;

pub use actuators::ActuatorFaults;
pub use sensors::MocapFaults;
pub use wind::DrydenTurbulence;

pub(crate) use set::FaultSet;
pub use validate::{
    MAX_EXTRA_MOCAP_LATENCY_S, MAX_PAYLOAD_KG, MAX_PAYLOAD_OFFSET_M, MAX_TURBULENCE_STD_M_S,
    MAX_WIND_M_S,
};

/// One fault of the simulated vehicle. Rotors and tilts are numbered 1..=6 as in the paper.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleFault {
    /// The motor stops: its speed decays with the rotor's time constant, and its thrust and
    /// drag torque with it.
    RotorOff { rotor: usize },
    /// Thrust and drag torque scaled by `thrust_scale`, 0..=1 (a chipped prop, a weak ESC).
    RotorWeak { rotor: usize, thrust_scale: f64 },
    /// The tilt stays where it is, whatever is commanded.
    TiltStuck { rotor: usize },
    /// The tilt drive runs at `rate_scale` (0 < scale < 1) times its normal speed: rate limit
    /// and position gain scaled, velocity-loop time constant stretched.
    TiltSlow { rotor: usize, rate_scale: f64 },
    /// The true tilt is the drive's plus `offset_rad` (|offset| ≤ π); the reading
    /// (`ActuatorReading::tilt_rad`) does not show it: a slipped coupling.
    TiltOffset { rotor: usize, offset_rad: f64 },
    /// No mocap poses at all: none captured, none delivered.
    MocapDropout,
    /// Every pose captured from now on shifted by `offset_m` in W (a jump, mid-flight).
    MocapOffset { offset_m: [f64; 3] },
    /// Poses captured from now on arrive `extra_s` later (0..=10 s), still in order.
    MocapLatency { extra_s: f64 },
    /// A bias step on top of the configured (walking) bias, in B.
    ImuBias {
        gyro_rad_s: [f64; 3],
        accel_m_s2: [f64; 3],
    },
    /// Extra white noise per sample, standard deviations.
    ImuNoise {
        gyro_std_rad_s: f64,
        accel_std_m_s2: f64,
    },
    /// `A sin(2π f (t − t_start))` on all three accelerometer axes (rotor vibration), aliased
    /// as the IMU samples it.
    ImuVibration {
        accel_amplitude_m_s2: f64,
        frequency_hz: f64,
    },
    /// One reading repeats its value at the start: axis 0..=2 gyro x, y, z; 3..=5 accel x, y, z.
    ImuStuck { axis: usize },
    /// Readings saturate at ±range per axis (a full scale too small).
    ImuClip {
        gyro_range_rad_s: f64,
        accel_range_m_s2: f64,
    },
    /// Mean wind in W (±100 m/s per component) plus Dryden turbulence of horizontal intensity
    /// `turbulence_std_m_s` (0..=20 m/s, [`DrydenTurbulence`]); the body feels it through its
    /// drag.
    Wind {
        mean_m_s: [f64; 3],
        turbulence_std_m_s: f64,
    },
    /// A point mass `extra_mass_kg` (at most 100 kg) at `cog_offset_m` (±1 m per component)
    /// from the vehicle's CoG, in B: mass, CoG and inertia (parallel axes) change; the body
    /// frame, where the IMU sits and what the mocap tracks, stays the vehicle's.
    Payload {
        extra_mass_kg: f64,
        cog_offset_m: [f64; 3],
    },
}

/// A fault with a value that makes no sense, named by fault and parameter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("fault {fault}: `{parameter}` = {value}: {reason}")]
pub struct FaultError {
    /// The fault's name ([`VehicleFault::name`]).
    pub fault: &'static str,
    pub parameter: &'static str,
    pub value: String,
    pub reason: &'static str,
}

impl VehicleFault {
    /// The fault's name, snake case (`rotor_off`, `imu_clip`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Self::RotorOff { .. } => "rotor_off",
            Self::RotorWeak { .. } => "rotor_weak",
            Self::TiltStuck { .. } => "tilt_stuck",
            Self::TiltSlow { .. } => "tilt_slow",
            Self::TiltOffset { .. } => "tilt_offset",
            Self::MocapDropout => "mocap_dropout",
            Self::MocapOffset { .. } => "mocap_offset",
            Self::MocapLatency { .. } => "mocap_latency",
            Self::ImuBias { .. } => "imu_bias",
            Self::ImuNoise { .. } => "imu_noise",
            Self::ImuVibration { .. } => "imu_vibration",
            Self::ImuStuck { .. } => "imu_stuck",
            Self::ImuClip { .. } => "imu_clip",
            Self::Wind { .. } => "wind",
            Self::Payload { .. } => "payload",
        }
    }

    /// The rotor index (0-based) of a rotor or tilt fault.
    fn rotor_index(&self) -> Option<usize> {
        match *self {
            Self::RotorOff { rotor }
            | Self::RotorWeak { rotor, .. }
            | Self::TiltStuck { rotor }
            | Self::TiltSlow { rotor, .. }
            | Self::TiltOffset { rotor, .. } => rotor.checked_sub(1),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests;
