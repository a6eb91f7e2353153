//! Each fault's parameters checked on their own, every refusal naming the fault and the
//! parameter.

use voliro_vehicle::ROTOR_COUNT_USIZE as N;

use super::{FaultError, VehicleFault};

/// The largest extra mocap latency, s: the config's own limit on the latency.
pub const MAX_EXTRA_MOCAP_LATENCY_S: f64 = 10.0;
/// Beyond a hurricane (70 m/s), per component, m/s.
pub const MAX_WIND_M_S: f64 = 100.0;
/// MIL-F-8785C's severe turbulence near the ground is σ ≈ 5 m/s; four times that, m/s.
pub const MAX_TURBULENCE_STD_M_S: f64 = 20.0;
/// More than ten times what the rotors lift (82 N in all), kg.
pub const MAX_PAYLOAD_KG: f64 = 100.0;
/// A payload sits on the frame (0.3 m arms), per component, m.
pub const MAX_PAYLOAD_OFFSET_M: f64 = 1.0;

impl VehicleFault {
    /// Checks every value on its own (a payload's effect together with the others' is checked
    /// when it starts), naming the first parameter that fails.
    pub fn validate(&self) -> Result<(), FaultError> {
        let check = Check(self.name());
        match *self {
            Self::RotorOff { rotor } | Self::TiltStuck { rotor } => check.rotor(rotor),
            Self::RotorWeak {
                rotor,
                thrust_scale,
            } => {
                check.rotor(rotor)?;
                check.within(
                    "thrust_scale",
                    thrust_scale,
                    0.0,
                    1.0,
                    "must be within 0..=1",
                )
            }
            Self::TiltSlow { rotor, rate_scale } => {
                check.rotor(rotor)?;
                check.finite("rate_scale", rate_scale)?;
                check.holds(
                    "rate_scale",
                    rate_scale,
                    rate_scale > 0.0 && rate_scale < 1.0,
                    "must be > 0 and < 1 (0 is a stuck tilt, 1 a healthy one)",
                )
            }
            Self::TiltOffset { rotor, offset_rad } => {
                check.rotor(rotor)?;
                let pi = std::f64::consts::PI;
                check.within("offset_rad", offset_rad, -pi, pi, "must be within ±π")
            }
            Self::MocapDropout => Ok(()),
            Self::MocapOffset { offset_m } => check.finite3("offset_m", offset_m),
            Self::MocapLatency { extra_s } => check.within(
                "extra_s",
                extra_s,
                0.0,
                MAX_EXTRA_MOCAP_LATENCY_S,
                "must be within 0..=10 s",
            ),
            Self::ImuBias {
                gyro_rad_s,
                accel_m_s2,
            } => {
                check.finite3("gyro_rad_s", gyro_rad_s)?;
                check.finite3("accel_m_s2", accel_m_s2)
            }
            Self::ImuNoise {
                gyro_std_rad_s,
                accel_std_m_s2,
            } => {
                check.non_negative("gyro_std_rad_s", gyro_std_rad_s)?;
                check.non_negative("accel_std_m_s2", accel_std_m_s2)
            }
            Self::ImuVibration {
                accel_amplitude_m_s2,
                frequency_hz,
            } => {
                check.non_negative("accel_amplitude_m_s2", accel_amplitude_m_s2)?;
                check.positive("frequency_hz", frequency_hz)
            }
            Self::ImuStuck { axis } => check.holds(
                "axis",
                axis,
                axis <= 5,
                "must be within 0..=5 (gyro x, y, z, accel x, y, z)",
            ),
            Self::ImuClip {
                gyro_range_rad_s,
                accel_range_m_s2,
            } => {
                check.positive("gyro_range_rad_s", gyro_range_rad_s)?;
                check.positive("accel_range_m_s2", accel_range_m_s2)
            }
            Self::Wind {
                mean_m_s,
                turbulence_std_m_s,
            } => {
                check.bounded3(
                    "mean_m_s",
                    mean_m_s,
                    MAX_WIND_M_S,
                    "each component must be within ±100 m/s",
                )?;
                check.within(
                    "turbulence_std_m_s",
                    turbulence_std_m_s,
                    0.0,
                    MAX_TURBULENCE_STD_M_S,
                    "must be within 0..=20 m/s",
                )
            }
            Self::Payload {
                extra_mass_kg,
                cog_offset_m,
            } => {
                check.positive("extra_mass_kg", extra_mass_kg)?;
                check.holds(
                    "extra_mass_kg",
                    extra_mass_kg,
                    extra_mass_kg <= MAX_PAYLOAD_KG,
                    "must be <= 100 kg",
                )?;
                check.bounded3(
                    "cog_offset_m",
                    cog_offset_m,
                    MAX_PAYLOAD_OFFSET_M,
                    "each component must be within ±1 m (on the frame)",
                )
            }
        }
    }
}

/// The checks of one fault's parameters, each error naming the fault.
struct Check(&'static str);

impl Check {
    fn fail(
        &self,
        parameter: &'static str,
        value: impl std::fmt::Debug,
        reason: &'static str,
    ) -> FaultError {
        FaultError {
            fault: self.0,
            parameter,
            value: format!("{value:?}"),
            reason,
        }
    }

    fn holds(
        &self,
        parameter: &'static str,
        value: impl std::fmt::Debug,
        ok: bool,
        reason: &'static str,
    ) -> Result<(), FaultError> {
        if ok {
            Ok(())
        } else {
            Err(self.fail(parameter, value, reason))
        }
    }

    fn rotor(&self, rotor: usize) -> Result<(), FaultError> {
        self.holds(
            "rotor",
            rotor,
            (1..=N).contains(&rotor),
            "must be within 1..=6",
        )
    }

    fn finite(&self, parameter: &'static str, v: f64) -> Result<(), FaultError> {
        self.holds(parameter, v, v.is_finite(), "must be finite")
    }

    fn finite3(&self, parameter: &'static str, v: [f64; 3]) -> Result<(), FaultError> {
        let ok = v.iter().all(|x| x.is_finite());
        self.holds(parameter, v, ok, "every component must be finite")
    }

    fn bounded3(
        &self,
        parameter: &'static str,
        v: [f64; 3],
        bound: f64,
        reason: &'static str,
    ) -> Result<(), FaultError> {
        self.finite3(parameter, v)?;
        let ok = v.iter().all(|x| x.abs() <= bound);
        self.holds(parameter, v, ok, reason)
    }

    fn within(
        &self,
        parameter: &'static str,
        v: f64,
        lo: f64,
        hi: f64,
        reason: &'static str,
    ) -> Result<(), FaultError> {
        self.finite(parameter, v)?;
        self.holds(parameter, v, (lo..=hi).contains(&v), reason)
    }

    fn non_negative(&self, parameter: &'static str, v: f64) -> Result<(), FaultError> {
        self.holds(
            parameter,
            v,
            v.is_finite() && v >= 0.0,
            "must be finite and >= 0",
        )
    }

    fn positive(&self, parameter: &'static str, v: f64) -> Result<(), FaultError> {
        self.holds(
            parameter,
            v,
            v.is_finite() && v > 0.0,
            "must be finite and > 0",
        )
    }
}
