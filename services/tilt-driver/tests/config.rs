//! The shipped config files load and validate; a bad value is refused with its key named.

use std::path::PathBuf;

use voliro_runtime::config::{load_config, parse_config};
use voliro_tilt_driver::prelude::*;

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[test]
fn every_shipped_tilt_driver_config_is_valid() {
    for file in [
        "tilt-driver.toml",
        "tilt-driver-shared.toml",
        "tilt-driver-emulator.toml",
    ] {
        let config: TiltDriverConfig = load_config(&config_dir(), file, TiltDriverConfig::validate)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(config.drives.len(), 6, "{file}");
        let lines = config.lines();
        let expected_lines = if file.contains("shared") { 1 } else { 6 };
        assert_eq!(lines.len(), expected_lines, "{file}");
        // 7.85 rad/s through 256:1 is 19 190 rpm at the motor: within SP's 30 000.
        assert!((config.speed_limit_rpm() - 19_190.0).abs() < 1.0);
    }
}

#[test]
fn a_bad_value_names_its_key() {
    let path = config_dir().join("tilt-driver.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let cases = [
        ("baud_rate = 115200", "baud_rate = 100000", "baud_rate"),
        ("gear_ratio = 256.0", "gear_ratio = -1.0", "gear_ratio"),
        (
            "max_tilt_rate_rad_s = 7.85",
            "max_tilt_rate_rad_s = 100.0",
            "max_tilt_rate_rad_s",
        ),
        ("min_rad = -6.18", "min_rad = -7.0", "drive[0].min_rad"),
        ("rotor = 2", "rotor = 1", "drive[1].rotor"),
        ("direction = 1", "direction = 2", "drive[0].direction"),
        (
            "zero_offset_rad = 0.0",
            "zero_offset_rad = 6.5",
            "drive[0].zero_offset_rad",
        ),
        (
            "port = \"/dev/ttyUSB1\"",
            "port = \"/dev/ttyUSB0\"",
            "drive[0].node",
        ),
    ];
    for (from, to, key) in cases {
        assert!(text.contains(from), "{from}");
        let bad = text.replacen(from, to, 1);
        let error = parse_config(&path, &bad, TiltDriverConfig::validate).unwrap_err();
        assert!(error.to_string().contains(key), "{to}: {error}");
    }
    let unknown = text.replacen("xon_xoff = true", "xon_xoff = true\nparity = 1", 1);
    let error = parse_config(&path, &unknown, TiltDriverConfig::validate).unwrap_err();
    assert!(error.to_string().contains("parity"), "{error}");
}
