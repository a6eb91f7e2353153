//! Every shipped scenario's reference stays inside what the controllers accept from it: a
//! setpoint beyond attitude-control's `setpoint_max_rate_rad_s` is refused as implausible, so a
//! scenario that asked for more would be flown as a fault. Checked on the configs as shipped,
//! sampled at the stack's 1 kHz.

use voliro_commander::{Scenario, Trajectory};

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

#[test]
fn every_shipped_reference_rate_is_inside_attitude_controls_setpoint_envelope() {
    let attitude: toml::Value = toml::from_str(
        &std::fs::read_to_string(config_dir().join("attitude-control.toml")).unwrap(),
    )
    .unwrap();
    let limit_rad_s = attitude["setpoint_max_rate_rad_s"]
        .as_float()
        .expect("attitude-control.toml: setpoint_max_rate_rad_s");
    let mut checked = 0;
    for entry in std::fs::read_dir(config_dir().join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        let scenario: Scenario = toml::from_str(&std::fs::read_to_string(&path).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        scenario.validate().unwrap();
        let duration_s = scenario.duration_s();
        let trajectory = Trajectory::new(scenario);
        let steps = (duration_s * 1000.0).ceil() as u64;
        let max_rad_s = (0..=steps)
            .map(|k| trajectory.sample(k as f64 * 1e-3).body_rate_rad_s.norm())
            .fold(0.0, f64::max);
        eprintln!(
            "{}: peak reference rate {max_rad_s:.3} rad/s",
            path.display()
        );
        assert!(
            max_rad_s < limit_rad_s,
            "{}: the reference turns at {max_rad_s:.3} rad/s, beyond {limit_rad_s} rad/s",
            path.display()
        );
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} scenarios found");
    // The commander's own references: a landing levels on a quintic at a mean rate (its peak
    // is 15/8 of the mean), and offboard's limiter caps the ground station's rate.
    let commander: voliro_commander::CommanderConfig =
        toml::from_str(&std::fs::read_to_string(config_dir().join("commander.toml")).unwrap())
            .unwrap();
    let level_peak_rad_s = 15.0 / 8.0 * commander.flight.level_rate_rad_s;
    assert!(level_peak_rad_s < limit_rad_s, "{level_peak_rad_s}");
    assert!(commander.offboard.max_rate_rad_s < limit_rad_s);
}
