//! `config/emulated-hardware.toml`: what the emulated devices need beyond the drivers' own
//! files (the FC endpoint's address and watchdog, the drives' reply latency).

use std::net::SocketAddr;
use std::time::Duration;

use serde::Deserialize;

/// Settings of the emulated flight controller and drives.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatedHardwareConfig {
    /// Where the emulated flight controller listens for the ESC bridge, `IP:PORT` on the
    /// loopback interface; port 0 takes a free one (reported in the endpoint file).
    pub fc_bind_address: String,
    /// Rate of the flight controller's HEARTBEAT, Hz.
    pub fc_heartbeat_rate_hz: f64,
    /// Rate of the flight controller's ESC_STATUS (the ESCs' measured rotor speeds), Hz.
    pub fc_esc_status_rate_hz: f64,
    /// Silence of SET_ACTUATOR_CONTROL_TARGET after which the flight controller stops the
    /// motors, s.
    pub offboard_loss_timeout_s: f64,
    /// From the end of a host frame to the start of an emulated drive's answer, s.
    pub drive_reply_latency_s: f64,
    /// How much faster the flight controller's crystal runs than the stack clock, ppm.
    pub fc_clock_drift_ppm: f64,
    /// The PX4 mixer file the flight controller loads, relative to the config directory.
    pub fc_mixer_file: String,
    /// PWM_MIN, PWM_MAX and PWM_DISARMED of the main outputs, µs.
    pub fc_pwm_min_us: u16,
    pub fc_pwm_max_us: u16,
    pub fc_pwm_disarmed_us: u16,
}

/// A value of `emulated-hardware.toml` that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("emulated-hardware setting `{key}` = {value}: {reason}")]
pub struct HardwareConfigError {
    /// The key, as spelled in the file.
    pub key: &'static str,
    /// The value given.
    pub value: String,
    /// Why it is refused.
    pub reason: &'static str,
}

fn refuse(
    key: &'static str,
    value: impl std::fmt::Debug,
    reason: &'static str,
) -> HardwareConfigError {
    HardwareConfigError {
        key,
        value: format!("{value:?}"),
        reason,
    }
}

impl EmulatedHardwareConfig {
    /// Checks every value, naming the first key that fails.
    pub fn validate(&self) -> Result<(), HardwareConfigError> {
        let address = self.fc_address()?;
        if !address.ip().is_loopback() {
            return Err(refuse(
                "fc_bind_address",
                &self.fc_bind_address,
                "must be a loopback address: the emulated link never leaves this machine",
            ));
        }
        let rate = self.fc_heartbeat_rate_hz;
        if !(rate.is_finite() && rate > 0.0 && rate <= 100.0) {
            return Err(refuse(
                "fc_heartbeat_rate_hz",
                rate,
                "must be within (0, 100] Hz",
            ));
        }
        let rate = self.fc_esc_status_rate_hz;
        if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
            return Err(refuse(
                "fc_esc_status_rate_hz",
                rate,
                "must be within (0, 1000] Hz: at most one batch pair per 1 ms step",
            ));
        }
        let timeout = self.offboard_loss_timeout_s;
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 60.0) {
            return Err(refuse(
                "offboard_loss_timeout_s",
                timeout,
                "must be within (0, 60] s",
            ));
        }
        let drift = self.fc_clock_drift_ppm;
        if !(drift.is_finite() && drift.abs() <= 200.0) {
            return Err(refuse(
                "fc_clock_drift_ppm",
                drift,
                "must be within ±200 ppm: a crystal beyond that is broken, not drifting",
            ));
        }
        if self.fc_mixer_file.is_empty() {
            return Err(refuse("fc_mixer_file", &self.fc_mixer_file, "is empty"));
        }
        if !(800..=2200).contains(&self.fc_pwm_min_us)
            || !(800..=2200).contains(&self.fc_pwm_max_us)
            || self.fc_pwm_min_us >= self.fc_pwm_max_us
        {
            return Err(refuse(
                "fc_pwm_max_us",
                (self.fc_pwm_min_us, self.fc_pwm_max_us),
                "PWM_MIN < PWM_MAX, both within PX4's [800, 2200] µs",
            ));
        }
        if self.fc_pwm_disarmed_us > self.fc_pwm_min_us {
            return Err(refuse(
                "fc_pwm_disarmed_us",
                self.fc_pwm_disarmed_us,
                "must not exceed PWM_MIN: a disarmed ESC must not turn",
            ));
        }
        let latency = self.drive_reply_latency_s;
        if !(latency.is_finite() && (0.0..=0.1).contains(&latency)) {
            return Err(refuse(
                "drive_reply_latency_s",
                latency,
                "must be within [0, 0.1] s",
            ));
        }
        Ok(())
    }

    /// The parsed bind address.
    pub fn fc_address(&self) -> Result<SocketAddr, HardwareConfigError> {
        self.fc_bind_address
            .parse()
            .map_err(|_| refuse("fc_bind_address", &self.fc_bind_address, "not an IP:PORT"))
    }

    pub fn heartbeat_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.fc_heartbeat_rate_hz)
    }

    pub fn esc_status_period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.fc_esc_status_rate_hz)
    }

    pub fn offboard_loss_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.offboard_loss_timeout_s)
    }

    pub fn pwm_limits(&self) -> super::px4::PwmLimits {
        super::px4::PwmLimits {
            min_us: self.fc_pwm_min_us,
            max_us: self.fc_pwm_max_us,
            disarmed_us: self.fc_pwm_disarmed_us,
        }
    }

    pub fn drive_reply_latency(&self) -> Duration {
        Duration::from_secs_f64(self.drive_reply_latency_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> EmulatedHardwareConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/emulated-hardware.toml"
        );
        toml::from_str(&std::fs::read_to_string(path).expect("readable")).expect("parses")
    }

    #[test]
    fn the_shipped_file_is_valid_and_binds_loopback() {
        let c = shipped();
        c.validate().unwrap();
        assert!(c.fc_address().unwrap().ip().is_loopback());
    }

    #[test]
    fn each_bad_value_names_its_key() {
        let key = |edit: fn(&mut EmulatedHardwareConfig)| {
            let mut c = shipped();
            edit(&mut c);
            c.validate().unwrap_err().key
        };
        assert_eq!(
            key(|c| c.fc_bind_address = "0.0.0.0:0".into()),
            "fc_bind_address"
        );
        assert_eq!(
            key(|c| c.fc_bind_address = "localhost".into()),
            "fc_bind_address"
        );
        assert_eq!(
            key(|c| c.fc_heartbeat_rate_hz = 0.0),
            "fc_heartbeat_rate_hz"
        );
        assert_eq!(
            key(|c| c.fc_esc_status_rate_hz = 2000.0),
            "fc_esc_status_rate_hz"
        );
        assert_eq!(
            key(|c| c.offboard_loss_timeout_s = f64::NAN),
            "offboard_loss_timeout_s"
        );
        assert_eq!(
            key(|c| c.drive_reply_latency_s = -1e-3),
            "drive_reply_latency_s"
        );
        assert_eq!(key(|c| c.fc_clock_drift_ppm = 1e4), "fc_clock_drift_ppm");
        assert_eq!(key(|c| c.fc_pwm_max_us = 900), "fc_pwm_max_us");
        assert_eq!(key(|c| c.fc_pwm_disarmed_us = 1100), "fc_pwm_disarmed_us");
    }
}
