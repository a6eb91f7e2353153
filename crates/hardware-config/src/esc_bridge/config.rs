//! `config/esc-bridge.toml`: the link, the ids, the rates, the watchdogs and the throttle curve.

use serde::Deserialize;

use voliro_vehicle::ROTOR_COUNT_USIZE as ROTOR_COUNT;

use super::address::Address;

/// The ESC bridge's settings. The shipped file explains each value.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscBridgeConfig {
    /// `serial:/dev/ttyX:BAUD`, `udpin:IP:PORT` or `udpout:IP:PORT`.
    pub address: String,
    /// The flight controller's MAVLink system and component id: only its frames are trusted.
    pub fc_system_id: u8,
    pub fc_component_id: u8,
    /// This bridge's own ids, as a companion computer of the same system.
    pub own_system_id: u8,
    pub own_component_id: u8,
    /// Which HIGHRES_IMU instance (its `id` field) is the IMU stream.
    pub imu_id: u8,
    /// Rate of SET_ACTUATOR_CONTROL_TARGET frames, Hz.
    pub output_rate_hz: f64,
    /// Rate of the bridge's own HEARTBEAT, Hz.
    pub heartbeat_rate_hz: f64,
    /// Rate of `EscStatus` on the bus when nothing changes, Hz.
    pub status_rate_hz: f64,
    /// Rate of the bridge's TIMESYNC requests (the FC's clock against the stack's), Hz.
    pub timesync_rate_hz: f64,
    /// TIMESYNC round trips longer than this give no clock sample, s.
    pub timesync_max_rtt_s: f64,
    /// The clock's offset and drift are fitted over the TIMESYNC samples of this long, s.
    pub timesync_window_s: f64,
    /// Silence of the flight controller's HEARTBEAT after which the link counts as lost, s.
    pub heartbeat_timeout_s: f64,
    /// Silence of every valid frame of the flight controller after which the link counts as
    /// lost, s.
    pub fc_silence_timeout_s: f64,
    /// Age of the newest ActuatorCommand after which it is held rather than followed, s.
    pub command_timeout_s: f64,
    /// Age after which the hold ends: no more actuator setpoints go to the flight controller,
    /// whose own offboard-loss failsafe then flies, s.
    pub command_hold_s: f64,
    /// The PX4 actuator control group the outputs are sent in.
    pub control_group: u8,
    /// Index in the group's eight controls of each rotor, in the paper's rotor order 1..6.
    pub output_channel: [u8; ROTOR_COUNT],
    /// The ESC's thrust curve: thrust of one rotor, N, at each normalised throttle below.
    pub curve_thrust_n: Vec<f64>,
    pub curve_throttle: Vec<f64>,
}

/// A value of `esc-bridge.toml` that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("esc-bridge setting `{key}` = {value}: {reason}")]
pub struct EscConfigError {
    pub key: &'static str,
    pub value: String,
    pub reason: String,
}

fn invalid(
    key: &'static str,
    value: impl core::fmt::Debug,
    reason: impl Into<String>,
) -> EscConfigError {
    EscConfigError {
        key,
        value: format!("{value:?}"),
        reason: reason.into(),
    }
}

/// PX4 (v1.13 and earlier) forwards SET_ACTUATOR_CONTROL_TARGET for these groups only.
pub const MAX_CONTROL_GROUP: u8 = 3;
/// Controls in one SET_ACTUATOR_CONTROL_TARGET.
pub const CONTROLS_PER_GROUP: usize = 8;

impl EscBridgeConfig {
    /// Checks every value, naming the key that fails.
    pub fn validate(&self) -> Result<(), EscConfigError> {
        self.address
            .parse::<Address>()
            .map_err(|e| invalid("address", &self.address, e.to_string()))?;
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(key, v, "must be finite and > 0"))
            }
        };
        positive("output_rate_hz", self.output_rate_hz)?;
        positive("heartbeat_rate_hz", self.heartbeat_rate_hz)?;
        positive("status_rate_hz", self.status_rate_hz)?;
        positive("heartbeat_timeout_s", self.heartbeat_timeout_s)?;
        positive("fc_silence_timeout_s", self.fc_silence_timeout_s)?;
        positive("command_timeout_s", self.command_timeout_s)?;
        positive("command_hold_s", self.command_hold_s)?;
        positive("timesync_rate_hz", self.timesync_rate_hz)?;
        positive("timesync_max_rtt_s", self.timesync_max_rtt_s)?;
        if self.timesync_rate_hz > 50.0 {
            return Err(invalid(
                "timesync_rate_hz",
                self.timesync_rate_hz,
                "above 50 Hz the requests and answers only load the link",
            ));
        }
        if self.timesync_max_rtt_s > 0.1 {
            return Err(invalid(
                "timesync_max_rtt_s",
                self.timesync_max_rtt_s,
                "a round trip above 0.1 s bounds the clock's error by no more than 50 ms",
            ));
        }
        if !(self.timesync_window_s.is_finite() && (5.0..=600.0).contains(&self.timesync_window_s))
        {
            return Err(invalid(
                "timesync_window_s",
                self.timesync_window_s,
                "must be within [5, 600] s: shorter cannot see a drift through the jitter",
            ));
        }
        if self.output_rate_hz > 1000.0 {
            return Err(invalid(
                "output_rate_hz",
                self.output_rate_hz,
                "above 1000 Hz the 55-byte frames alone would take 60 % of a 921600 baud link",
            ));
        }
        if self.command_timeout_s * self.output_rate_hz < 1.0 {
            return Err(invalid(
                "command_timeout_s",
                self.command_timeout_s,
                "shorter than one output period: every command would be stale",
            ));
        }
        if self.command_hold_s <= self.command_timeout_s {
            return Err(invalid(
                "command_hold_s",
                self.command_hold_s,
                "must be longer than command_timeout_s: the hold follows the timeout",
            ));
        }
        if self.fc_silence_timeout_s > self.heartbeat_timeout_s {
            return Err(invalid(
                "fc_silence_timeout_s",
                self.fc_silence_timeout_s,
                "must not exceed heartbeat_timeout_s: every heartbeat is a frame too",
            ));
        }
        if self.control_group > MAX_CONTROL_GROUP {
            return Err(invalid(
                "control_group",
                self.control_group,
                "PX4 forwards actuator control groups 0..=3 only",
            ));
        }
        for (i, &channel) in self.output_channel.iter().enumerate() {
            if usize::from(channel) >= CONTROLS_PER_GROUP {
                return Err(invalid(
                    "output_channel",
                    self.output_channel,
                    "each entry must be 0..=7",
                ));
            }
            if self.output_channel[..i].contains(&channel) {
                return Err(invalid(
                    "output_channel",
                    self.output_channel,
                    format!("channel {channel} is given to two rotors"),
                ));
            }
        }
        if self.fc_system_id == 0 {
            return Err(invalid(
                "fc_system_id",
                self.fc_system_id,
                "0 is the broadcast id",
            ));
        }
        if self.own_system_id == 0 {
            return Err(invalid(
                "own_system_id",
                self.own_system_id,
                "0 is the broadcast id",
            ));
        }
        if (self.own_system_id, self.own_component_id) == (self.fc_system_id, self.fc_component_id)
        {
            return Err(invalid(
                "own_component_id",
                self.own_component_id,
                "the bridge cannot share the flight controller's system and component id",
            ));
        }
        check_curve(&self.curve_thrust_n, &self.curve_throttle)
    }
}

/// The curve's points: at least two, the first at zero thrust, both columns strictly
/// increasing (so the curve can be inverted), throttles within [0, 1].
pub(crate) fn check_curve(thrust_n: &[f64], throttle: &[f64]) -> Result<(), EscConfigError> {
    if thrust_n.len() != throttle.len() {
        return Err(invalid(
            "curve_throttle",
            throttle.len(),
            format!(
                "needs one entry per `curve_thrust_n` entry ({})",
                thrust_n.len()
            ),
        ));
    }
    if thrust_n.len() < 2 {
        return Err(invalid(
            "curve_thrust_n",
            thrust_n,
            "needs at least two points",
        ));
    }
    if thrust_n.iter().chain(throttle).any(|v| !v.is_finite()) {
        return Err(invalid(
            "curve_thrust_n",
            thrust_n,
            "every point must be finite",
        ));
    }
    if thrust_n[0] != 0.0 {
        return Err(invalid(
            "curve_thrust_n",
            thrust_n[0],
            "must start at 0 N, so that a stopped rotor has a throttle",
        ));
    }
    if thrust_n.windows(2).any(|w| w[1] <= w[0]) {
        return Err(invalid(
            "curve_thrust_n",
            thrust_n,
            "must be strictly increasing",
        ));
    }
    if throttle.windows(2).any(|w| w[1] <= w[0]) {
        return Err(invalid(
            "curve_throttle",
            throttle,
            "must be strictly increasing",
        ));
    }
    if throttle.iter().any(|u| !(0.0..=1.0).contains(u)) {
        return Err(invalid(
            "curve_throttle",
            throttle,
            "every throttle must be within [0, 1]",
        ));
    }
    Ok(())
}

/// A valid config for unit tests, which change one value at a time (the bridge's tests too,
/// with the `test-config` feature).
#[cfg(any(test, feature = "test-config"))]
pub fn test_config() -> EscBridgeConfig {
    EscBridgeConfig {
        address: "udpin:127.0.0.1:14540".into(),
        fc_system_id: 1,
        fc_component_id: 1,
        own_system_id: 1,
        own_component_id: 191,
        imu_id: 0,
        output_rate_hz: 400.0,
        heartbeat_rate_hz: 1.0,
        status_rate_hz: 20.0,
        timesync_rate_hz: 10.0,
        timesync_max_rtt_s: 0.01,
        timesync_window_s: 60.0,
        heartbeat_timeout_s: 2.5,
        fc_silence_timeout_s: 0.02,
        command_timeout_s: 0.05,
        command_hold_s: 0.25,
        control_group: 0,
        output_channel: [0, 1, 2, 3, 4, 5],
        curve_thrust_n: vec![0.0, 5.0, 13.7],
        curve_throttle: vec![0.0, 0.5, 1.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_of(config: &EscBridgeConfig) -> &'static str {
        config.validate().unwrap_err().key
    }

    #[test]
    fn the_test_config_is_valid() {
        test_config().validate().unwrap();
    }

    #[test]
    fn each_bad_value_names_its_key() {
        let mut c = test_config();
        c.address = "tcp:1.2.3.4:5".into();
        assert_eq!(key_of(&c), "address");

        let mut c = test_config();
        c.output_rate_hz = f64::NAN;
        assert_eq!(key_of(&c), "output_rate_hz");

        let mut c = test_config();
        c.heartbeat_timeout_s = 0.0;
        assert_eq!(key_of(&c), "heartbeat_timeout_s");

        let mut c = test_config();
        c.command_timeout_s = 0.001;
        assert_eq!(key_of(&c), "command_timeout_s");

        let mut c = test_config();
        c.command_hold_s = c.command_timeout_s;
        assert_eq!(key_of(&c), "command_hold_s");

        let mut c = test_config();
        c.fc_silence_timeout_s = 3.0;
        assert_eq!(key_of(&c), "fc_silence_timeout_s");

        let mut c = test_config();
        c.timesync_rate_hz = 0.0;
        assert_eq!(key_of(&c), "timesync_rate_hz");

        let mut c = test_config();
        c.timesync_max_rtt_s = 0.5;
        assert_eq!(key_of(&c), "timesync_max_rtt_s");

        let mut c = test_config();
        c.timesync_window_s = 1.0;
        assert_eq!(key_of(&c), "timesync_window_s");

        let mut c = test_config();
        c.control_group = 4;
        assert_eq!(key_of(&c), "control_group");

        let mut c = test_config();
        c.output_channel = [0, 1, 2, 3, 4, 4];
        let e = c.validate().unwrap_err();
        assert_eq!(e.key, "output_channel");
        assert!(e.reason.contains("channel 4"), "{e}");

        let mut c = test_config();
        c.output_channel[2] = 8;
        assert_eq!(key_of(&c), "output_channel");

        let mut c = test_config();
        c.own_system_id = 1;
        c.own_component_id = 1;
        assert_eq!(key_of(&c), "own_component_id");
    }

    #[test]
    fn a_curve_that_cannot_be_inverted_is_refused() {
        let cases: [(&[f64], &[f64], &str); 6] = [
            (&[0.0, 5.0], &[0.0, 0.5, 1.0], "curve_throttle"),
            (&[0.0], &[0.0], "curve_thrust_n"),
            (&[0.5, 5.0], &[0.0, 1.0], "curve_thrust_n"),
            (&[0.0, 5.0, 5.0], &[0.0, 0.5, 1.0], "curve_thrust_n"),
            (&[0.0, 5.0, 9.0], &[0.0, 0.6, 0.6], "curve_throttle"),
            (&[0.0, 5.0, 9.0], &[0.0, 0.6, 1.2], "curve_throttle"),
        ];
        for (thrust, throttle, key) in cases {
            let e = check_curve(thrust, throttle).unwrap_err();
            assert_eq!(e.key, key, "{thrust:?} {throttle:?}: {e}");
        }
        assert!(check_curve(&[0.0, f64::INFINITY], &[0.0, 1.0]).is_err());
    }

    #[test]
    fn the_shipped_file_parses_and_validates() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/esc-bridge.toml");
        let text = std::fs::read_to_string(path).unwrap();
        let config: EscBridgeConfig = toml::from_str(&text).unwrap();
        config.validate().unwrap();
        assert!(
            config.address.starts_with("serial:"),
            "the vehicle talks to its FC over serial"
        );
    }
}
