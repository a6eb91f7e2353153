//! `config/gcs-bridge.toml`, and the signing key file it names.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The bridge's settings. Every error names its key.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GcsBridgeConfig {
    /// The UDP address the bridge listens on, `IP:PORT`.
    pub listen: String,
    /// Where telemetry goes, `IP:PORT` (the ground station's `udpin`).
    pub ground_station: String,
    /// The vehicle's MAVLink system and component id.
    pub system_id: u8,
    pub component_id: u8,
    /// Ground stations whose setpoints and commands are obeyed; every other system is refused.
    pub ground_station_system_ids: Vec<u8>,
    /// Motion-capture relays whose ATT_POS_MOCAP / ODOMETRY are taken (only with
    /// `mocap_relay`).
    pub mocap_system_ids: Vec<u8>,
    /// Publish the relay's poses on `sensors/mocap`. The simulator must then not publish its
    /// own (`simulator.toml`: `external_mocap = true`).
    pub mocap_relay: bool,
    /// The relay's latency from capture to arrival, s: a pose's capture stamp is its arrival
    /// minus this (the relay's clock is not the stack's).
    pub mocap_latency_s: f64,
    /// MAVLink 2 signing: a file holding the 32-byte secret key (raw, or 64 hex digits). It
    /// must be readable by its owner only (mode 0600 or 0400), or the bridge refuses to start.
    /// Empty: no signing, every frame of an allowed system is taken.
    pub signing_key_file: String,
    /// The link id the bridge signs its own frames with.
    pub signing_link_id: u8,
    /// SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET are one setpoint when their
    /// `time_boot_ms` differ by at most this, ms. A half waits for its partner no longer.
    pub pairing_window_ms: u32,
    /// The bridge's cycle, Hz: each one takes at most `max_datagrams_per_cycle` datagrams;
    /// the rest wait in a queue of `queue_datagrams`, and what does not fit is dropped and
    /// counted.
    pub cycle_rate_hz: f64,
    pub max_datagrams_per_cycle: usize,
    pub queue_datagrams: usize,
    /// A command the commander has not answered within this is answered FAILED, s.
    pub command_timeout_s: f64,
    /// The height above where the vehicle armed that a take-off without one climbs to, m:
    /// MAV_CMD_NAV_TAKEOFF with a NaN altitude (MAVSDK's, PX4's MIS_TAKEOFF_ALT) and
    /// DO_SET_MODE to AUTO.TAKEOFF. The commander checks it as any take-off height.
    pub takeoff_altitude_m: f64,
    /// Carry out MAV_CMD_INJECT_FAILURE with the fault tool (after PX4's SYS_FAILURE_EN).
    /// False: every injection the bridge could map is answered DENIED.
    pub inject_failure: bool,
    pub rates: Rates,
}

/// Telemetry rates, Hz; 0 turns a message off.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rates {
    pub heartbeat_hz: f64,
    pub sys_status_hz: f64,
    pub attitude_quaternion_hz: f64,
    pub local_position_ned_hz: f64,
    pub odometry_hz: f64,
    pub actuator_output_status_hz: f64,
    /// The bridge's refusal counters, as NAMED_VALUE_INT.
    pub counters_hz: f64,
}

/// A key whose value cannot be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}` = {value}: {expected}")]
pub struct GcsConfigError {
    pub key: &'static str,
    pub value: String,
    pub expected: &'static str,
}

fn error(key: &'static str, value: impl ToString, expected: &'static str) -> GcsConfigError {
    GcsConfigError {
        key,
        value: value.to_string(),
        expected,
    }
}

/// The highest rate accepted, Hz: beyond it a typo, and more than a radio link carries.
const MAX_RATE_HZ: f64 = 500.0;

impl GcsBridgeConfig {
    pub fn validate(&self) -> Result<(), GcsConfigError> {
        self.listen_address()?;
        self.ground_station_address()?;
        if self.system_id == 0 {
            return Err(error("system_id", 0, "must be 1..=255 (0 is broadcast)"));
        }
        if self.ground_station_system_ids.is_empty() {
            return Err(error(
                "ground_station_system_ids",
                "[]",
                "must name at least one ground station",
            ));
        }
        if self.ground_station_system_ids.contains(&0) {
            return Err(error("ground_station_system_ids", 0, "0 is broadcast"));
        }
        if self.mocap_relay && self.mocap_system_ids.is_empty() {
            return Err(error(
                "mocap_system_ids",
                "[]",
                "must name the relay when mocap_relay = true",
            ));
        }
        if !(self.mocap_latency_s.is_finite() && (0.0..=1.0).contains(&self.mocap_latency_s)) {
            return Err(error(
                "mocap_latency_s",
                self.mocap_latency_s,
                "must be within 0..=1 s",
            ));
        }
        if !(1..=1000).contains(&self.pairing_window_ms) {
            return Err(error(
                "pairing_window_ms",
                self.pairing_window_ms,
                "must be within 1..=1000 ms",
            ));
        }
        if !(self.cycle_rate_hz.is_finite() && (10.0..=2000.0).contains(&self.cycle_rate_hz)) {
            return Err(error(
                "cycle_rate_hz",
                self.cycle_rate_hz,
                "must be within 10..=2000 Hz",
            ));
        }
        if !(1..=10_000).contains(&self.max_datagrams_per_cycle) {
            return Err(error(
                "max_datagrams_per_cycle",
                self.max_datagrams_per_cycle,
                "must be within 1..=10000",
            ));
        }
        if !(1..=100_000).contains(&self.queue_datagrams) {
            return Err(error(
                "queue_datagrams",
                self.queue_datagrams,
                "must be within 1..=100000",
            ));
        }
        if !(self.command_timeout_s.is_finite() && self.command_timeout_s > 0.0) {
            return Err(error(
                "command_timeout_s",
                self.command_timeout_s,
                "must be finite and > 0",
            ));
        }
        if !(self.takeoff_altitude_m.is_finite() && self.takeoff_altitude_m > 0.0) {
            return Err(error(
                "takeoff_altitude_m",
                self.takeoff_altitude_m,
                "must be finite and > 0",
            ));
        }
        let r = &self.rates;
        for (key, value) in [
            ("rates.heartbeat_hz", r.heartbeat_hz),
            ("rates.sys_status_hz", r.sys_status_hz),
            ("rates.attitude_quaternion_hz", r.attitude_quaternion_hz),
            ("rates.local_position_ned_hz", r.local_position_ned_hz),
            ("rates.odometry_hz", r.odometry_hz),
            (
                "rates.actuator_output_status_hz",
                r.actuator_output_status_hz,
            ),
            ("rates.counters_hz", r.counters_hz),
        ] {
            if !(value.is_finite() && (0.0..=MAX_RATE_HZ).contains(&value)) {
                return Err(error(key, value, "must be within 0..=500 Hz (0: off)"));
            }
        }
        if r.heartbeat_hz < 0.2 {
            return Err(error(
                "rates.heartbeat_hz",
                r.heartbeat_hz,
                "must be at least 0.2 Hz: ground stations call a vehicle lost after 5 s",
            ));
        }
        Ok(())
    }

    pub fn listen_address(&self) -> Result<SocketAddr, GcsConfigError> {
        self.listen
            .parse()
            .map_err(|_| error("listen", &self.listen, "must be IP:PORT"))
    }

    pub fn ground_station_address(&self) -> Result<SocketAddr, GcsConfigError> {
        self.ground_station
            .parse()
            .map_err(|_| error("ground_station", &self.ground_station, "must be IP:PORT"))
    }

    /// The key file, relative to the config directory unless absolute; None: no signing.
    pub fn signing_key_path(&self, config_dir: &Path) -> Option<PathBuf> {
        (!self.signing_key_file.is_empty()).then(|| config_dir.join(&self.signing_key_file))
    }
}

/// Why the key file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("`signing_key_file` {path}: cannot read it: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "`signing_key_file` {path}: mode {mode:o} lets others read it; it must be readable by \
         its owner only (chmod 600)"
    )]
    Exposed { path: PathBuf, mode: u32 },
    #[error("`signing_key_file` {path}: {reason}")]
    Malformed { path: PathBuf, reason: String },
}

/// Reads the 32-byte signing key: refuses a file that its group or anyone else may read or
/// write, then takes 32 raw bytes or 64 hex digits (surrounding whitespace ignored).
pub fn read_signing_key(path: &Path) -> Result<[u8; 32], KeyError> {
    use std::os::unix::fs::PermissionsExt;
    let read = |source| KeyError::Read {
        path: path.to_path_buf(),
        source,
    };
    let mode = std::fs::metadata(path).map_err(read)?.permissions().mode() & 0o7777;
    if mode & 0o077 != 0 {
        return Err(KeyError::Exposed {
            path: path.to_path_buf(),
            mode,
        });
    }
    let bytes = std::fs::read(path).map_err(read)?;
    parse_key(&bytes).map_err(|reason| KeyError::Malformed {
        path: path.to_path_buf(),
        reason,
    })
}

fn parse_key(bytes: &[u8]) -> Result<[u8; 32], String> {
    if let Ok(raw) = <[u8; 32]>::try_from(bytes) {
        return Ok(raw);
    }
    let text = std::str::from_utf8(bytes)
        .map_err(|_| {
            format!(
                "{} bytes: neither 32 raw bytes nor 64 hex digits",
                bytes.len()
            )
        })?
        .trim();
    if text.len() != 64 || !text.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "{} characters: neither 32 raw bytes nor 64 hex digits",
            text.len()
        ));
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)
            .map_err(|e| format!("hex digit pair {i}: {e}"))?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> GcsBridgeConfig {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/gcs-bridge.toml"),
        )
        .unwrap();
        toml::from_str(&text).unwrap()
    }

    #[test]
    fn the_shipped_config_is_valid() {
        shipped().validate().unwrap();
    }

    #[test]
    fn the_ground_stations_people_use_are_obeyed_by_default() {
        // QGroundControl, MAVProxy and pymavlink (255), MAVSDK (245).
        for system in [255, 245] {
            assert!(
                shipped().ground_station_system_ids.contains(&system),
                "{system}"
            );
        }
    }

    #[test]
    fn errors_name_the_key() {
        let mut c = shipped();
        c.listen = "localhost".into();
        assert_eq!(c.validate().unwrap_err().key, "listen");
        let mut c = shipped();
        c.rates.odometry_hz = f64::NAN;
        assert_eq!(c.validate().unwrap_err().key, "rates.odometry_hz");
        let mut c = shipped();
        c.ground_station_system_ids.clear();
        assert_eq!(c.validate().unwrap_err().key, "ground_station_system_ids");
        let mut c = shipped();
        c.mocap_relay = true;
        c.mocap_system_ids.clear();
        assert_eq!(c.validate().unwrap_err().key, "mocap_system_ids");
    }

    #[test]
    fn a_key_file_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("gcs-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("key");
        std::fs::write(
            &path,
            "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n",
        )
        .unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = read_signing_key(&path).unwrap_err();
        assert!(matches!(e, KeyError::Exposed { mode: 0o640, .. }), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let key = read_signing_key(&path).unwrap();
        assert_eq!(key[0], 0x00);
        assert_eq!(key[1], 0x11);
        assert_eq!(key[31], 0xff);
        std::fs::write(&path, "not a key").unwrap();
        assert!(matches!(
            read_signing_key(&path),
            Err(KeyError::Malformed { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
