//! A mocap that is noisier, slower and later than `config/estimator.toml` says (issue 8: "a
//! measurement model that is wrong does not make it diverge"), through the `voliro` binary with
//! the shipped config: the estimator measures the noise from the innovations and keeps
//! tracking.
//!
//! The target is stated on the real EuRoC V2_02 recording (a real IMU on an aggressive flight):
//! `euroc_hardest_corners_*`. That data lives outside the repository
//! (`/work/shared/data/euroc-v2_02_medium`, or `VOLIRO_EUROC_DIR`), and the suite must not need
//! files outside it, so those tests are opt-in: `cargo test -p voliro-cli --release --test
//! mocap_mismatch -- --ignored`. The generated-data test below runs always.

mod common;

use std::path::PathBuf;

use common::{dir, estimate, estimate_files, f, generate, json, s, score, voliro};

/// Generated flight (the lively trajectory, 200 Hz IMU), mocap at 5 Hz, 100 ms late, with
/// 5 mm / 1° noise against the configured 1 mm / 0.115°: tracked, no fault, no
/// re-initialisation after the first, the noise measured near the truth.
#[test]
fn generated_flight_with_a_slow_late_noisy_mocap_is_tracked() {
    let d = dir("mismatch_generated");
    generate(
        &d,
        &[
            "--duration-s",
            "40",
            "--seed",
            "31",
            "--mocap-rate-hz",
            "5",
            "--latency-s",
            "0.1",
            "--noise-m",
            "0.005",
            "--noise-rad",
            "0.017453",
        ],
    );
    let summary = estimate(&d, &[]);
    let sc = score(&d, "10");
    println!("{summary}\n{sc}");
    assert_eq!(summary["rows_fault"].as_u64(), Some(0), "{summary}");
    assert_eq!(sc["rows_not_tracking"].as_u64(), Some(0), "{sc}");
    let position_std = f(&summary, "final_mocap_position_std_m");
    let attitude_std = f(&summary, "final_mocap_attitude_std_rad");
    assert!(
        (0.0035..0.0075).contains(&position_std),
        "measured {position_std} m for 5 mm"
    );
    assert!(
        (0.012..0.025).contains(&attitude_std),
        "measured {attitude_std} rad for 0.01745"
    );
    assert!(f(&sc, "position_rmse_m") < 0.015);
    assert!(f(&sc, "attitude_rmse_deg") < 1.0);
}

fn euroc_dir() -> PathBuf {
    std::env::var_os("VOLIRO_EUROC_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/work/shared/data/euroc-v2_02_medium"))
}

/// The EuRoC V2_02 flight with mocap made from its truth at `rate_hz`, `latency_s` late, with
/// `noise_m` / `noise_rad`, estimated with the shipped config: (position RMSE m, attitude RMSE
/// °, fault rows, summary).
fn euroc(rate_hz: &str, latency_s: &str, noise_m: &str, noise_rad: &str) -> (f64, f64, u64) {
    let data = euroc_dir();
    assert!(
        data.join("imu0/data.csv").is_file(),
        "EuRoC V2_02 not found at {} (set VOLIRO_EUROC_DIR)",
        data.display()
    );
    let d = dir(&format!("euroc_{rate_hz}_{latency_s}_{noise_m}"));
    let (mocap, truth, est) = (d.join("mocap.csv"), d.join("truth.csv"), d.join("est.csv"));
    let gt = data.join("state_groundtruth_estimate0/data.csv");
    json(&voliro(&[
        "euroc-mocap",
        "--truth",
        s(&gt),
        "--out",
        s(&mocap),
        "--truth-out",
        s(&truth),
        "--rate-hz",
        rate_hz,
        "--latency-s",
        latency_s,
        "--noise-m",
        noise_m,
        "--noise-rad",
        noise_rad,
        "--seed",
        "1",
    ]));
    let (imu, yaml) = (data.join("imu0/data.csv"), data.join("imu0/sensor.yaml"));
    // The IMU files are EuRoC's (absolute paths), the mocap and the output the run's.
    let summary = json(&estimate_files(&d, s(&imu), "mocap.csv", s(&yaml), &[]));
    let sc = json(&voliro(&[
        "estimate-score",
        "--est",
        s(&est),
        "--truth",
        s(&truth),
        "--skip-s",
        "10",
    ]));
    println!("{rate_hz} Hz, {latency_s} s, {noise_m} m / {noise_rad} rad: {sc}\n{summary}");
    (
        f(&sc, "position_rmse_m"),
        f(&sc, "attitude_rmse_deg"),
        summary["rows_fault"].as_u64().unwrap_or(u64::MAX),
    )
}

/// Issue 8's case (10 Hz, 60 ms, 2 mm / 0.5°; before: 754 mm / 10.4°, diverged) and the
/// corners of the grid the target is met at: 10 Hz and 30 Hz, 100 ms, 5 mm / 1°.
#[test]
#[ignore = "needs the EuRoC V2_02 data outside the repository (VOLIRO_EUROC_DIR)"]
fn euroc_hardest_corners_within_the_target() {
    for (rate, latency, noise_m, noise_rad) in [
        ("10", "0.06", "0.002", "0.008727"),
        ("10", "0.1", "0.005", "0.017453"),
        ("30", "0.1", "0.005", "0.017453"),
        ("5", "0.1", "0.002", "0.008727"),
    ] {
        let (p, a, faults) = euroc(rate, latency, noise_m, noise_rad);
        assert_eq!(faults, 0);
        assert!(p < 0.015, "{rate} Hz {latency} s {noise_m} m: {p} m");
        assert!(a < 1.0, "{rate} Hz {latency} s {noise_m} m: {a}°");
    }
}

/// The corner the target is NOT met at (5 Hz, 100 ms, 5 mm / 1°: about 22 mm RMSE, and 17 mm
/// even with the config matched to the noise). Checked to stay tracked and bounded, so that a
/// regression shows; the target itself is left to the lead's decision (see the report).
#[test]
#[ignore = "needs the EuRoC V2_02 data outside the repository (VOLIRO_EUROC_DIR)"]
fn euroc_hardest_corners_five_hertz_stays_bounded() {
    let (p, a, faults) = euroc("5", "0.1", "0.005", "0.017453");
    assert_eq!(faults, 0);
    assert!(p < 0.03, "{p} m");
    assert!(a < 1.0, "{a}°");
}
