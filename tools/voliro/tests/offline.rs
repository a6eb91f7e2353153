//! The offline estimator through the `voliro` binary: generator → `voliro estimate` → score,
//! on files only (no external data), and every bad input.

mod common;

use common::{config_file, dir, estimate, f, generate, json, norm, s, score, voliro};

/// 30 s of the lively trajectory at 200 Hz (the EuRoC rate), 10 Hz mocap with 30 ms latency:
/// mm-level accuracy after 10 s, and the turn-on biases (0.018 rad/s, 0.088 m/s² in norm)
/// learnt to a small fraction.
#[test]
fn generated_files_estimate_accurately_and_biases_converge() {
    let d = dir("accuracy");
    generate(&d, &["--duration-s", "30", "--seed", "21"]);
    let summary = estimate(&d, &[]);
    assert_eq!(summary["imu_samples"], 6001);
    assert_eq!(summary["mocap_fused"].as_u64(), Some(299));
    assert_eq!(summary["mocap_rejected"]["gate"].as_u64(), Some(0));
    let sc = score(&d, "10");
    println!("{sc}");
    assert!(f(&sc, "position_rmse_m") < 3e-3);
    assert!(f(&sc, "attitude_rmse_deg") < 0.1);
    assert!(norm(&sc, "final_gyro_bias_error_rad_s") < 1e-3);
    assert!(norm(&sc, "final_accel_bias_error_m_s2") < 2e-2);
    assert_eq!(sc["rows_not_tracking"].as_u64(), Some(0));
    // The output has one row per IMU sample, stamped with the IMU stamps.
    let est = std::fs::read_to_string(d.join("est.csv")).expect("est");
    let imu = std::fs::read_to_string(d.join("imu.csv")).expect("imu");
    assert_eq!(est.lines().count(), imu.lines().count());
    let stamp = |l: &str| l.split(',').next().map(str::to_string);
    assert!(est
        .lines()
        .skip(1)
        .map(stamp)
        .eq(imu.lines().skip(1).map(stamp)));
}

/// With 30 ms latency, the compensated error is far below the uncompensated one. The gate is
/// opened in both runs (`--gate-chi2 1e12`) so that the comparison is of the estimates, not of
/// the gate; with the shipped gate the uncompensated filter measures a mocap noise far above
/// the data's.
#[test]
fn latency_compensation_makes_the_error_far_smaller() {
    let d = dir("latency");
    generate(
        &d,
        &["--duration-s", "20", "--seed", "5", "--latency-s", "0.03"],
    );
    estimate(&d, &["--gate-chi2", "1e12"]);
    let with = score(&d, "5");
    estimate(&d, &["--gate-chi2", "1e12", "--no-latency-compensation"]);
    let without = score(&d, "5");
    println!("compensated {with}\nuncompensated {without}");
    assert!(f(&without, "position_rmse_m") > 10.0 * f(&with, "position_rmse_m"));
    assert!(f(&without, "attitude_rmse_deg") > 5.0 * f(&with, "attitude_rmse_deg"));
    // With the shipped gate, the uncompensated filter's poses are 30 ms stale: its innovations
    // are far larger than the configured 1 mm noise. The measured mocap noise absorbs that
    // (instead of the gate rejecting most poses, as before it was measured), and says so.
    let gated = estimate(&d, &["--no-latency-compensation"]);
    let measured = f(&gated, "final_mocap_position_std_m");
    assert!(measured > 0.005, "uncompensated, shipped gate: {gated}");
    let compensated = estimate(&d, &[]);
    assert!(
        f(&compensated, "final_mocap_position_std_m") < 0.0015,
        "compensated: {compensated}"
    );
    // Without latency in the data the uncompensated filter still fuses each pose up to one
    // IMU period (5 ms) late, as the capture falls between samples; the gain at 30 ms must be
    // far beyond that, i.e. it is the latency's.
    let d0 = dir("latency_zero");
    generate(
        &d0,
        &["--duration-s", "20", "--seed", "5", "--latency-s", "0"],
    );
    estimate(&d0, &["--gate-chi2", "1e12"]);
    let with0 = score(&d0, "5");
    estimate(&d0, &["--gate-chi2", "1e12", "--no-latency-compensation"]);
    let without0 = score(&d0, "5");
    let ratio = |a: &serde_json::Value, b: &serde_json::Value| {
        f(a, "position_rmse_m") / f(b, "position_rmse_m")
    };
    println!(
        "uncompensated/compensated position RMSE: {:.1} at 30 ms, {:.1} at 0 ms",
        ratio(&without, &with),
        ratio(&without0, &with0)
    );
    assert!(ratio(&without, &with) > 3.0 * ratio(&without0, &with0));
}

/// A marker frame rotated and offset from the body: the `[marker]` of the config file is
/// honoured offline; the same data with the identity marker is far off.
#[test]
fn marker_transform_from_the_config_file_is_honoured() {
    let d = dir("marker");
    let (q, lever) = (["0.9", "0.1", "-0.3", "0.3"], ["0.15", "-0.08", "-0.12"]);
    let qn = {
        let v: Vec<f64> = q
            .iter()
            .map(|x| x.parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        let n = v.iter().map(|c| c * c).sum::<f64>().sqrt();
        v.iter().map(|c| c / n).collect::<Vec<_>>()
    };
    let qs: Vec<String> = qn.iter().map(|c| c.to_string()).collect();
    let mut args = vec![
        "--duration-s",
        "20",
        "--seed",
        "9",
        "--marker-rotation-wxyz",
    ];
    args.extend(qs.iter().map(String::as_str));
    args.push("--marker-lever-arm-m");
    args.extend(lever);
    generate(&d, &args);
    let shipped = std::fs::read_to_string(config_file()).expect("config");
    let marker = format!(
        "[marker]\nrotation_wxyz = [{}]\nlever_arm_m = [{}]\n",
        qs.join(", "),
        lever.join(", ")
    );
    let start = shipped.find("[marker]").expect("[marker] section");
    let end = start
        + shipped[start..]
            .find("\n[initial_std]")
            .expect("next section");
    let config = format!("{}{}{}", &shipped[..start], marker, &shipped[end..]);
    let config_path = d.join("estimator.toml");
    std::fs::write(&config_path, config).expect("write config");
    estimate(&d, &["--config", s(&config_path)]);
    let right = score(&d, "10");
    estimate(&d, &["--gate-chi2", "1e12"]);
    let ignored = score(&d, "10");
    println!("marker configured {right}\nmarker ignored {ignored}");
    assert!(f(&right, "position_rmse_m") < 3e-3);
    assert!(f(&right, "attitude_rmse_deg") < 0.1);
    assert!(f(&ignored, "position_rmse_m") > 10.0 * f(&right, "position_rmse_m"));
    assert!(f(&ignored, "attitude_rmse_deg") > 10.0 * f(&right, "attitude_rmse_deg"));
}

/// Without `--config`, estimator.toml of the checkout is found next to the binary.
#[test]
fn default_config_is_found() {
    let d = dir("default_config");
    generate(&d, &["--duration-s", "3"]);
    let (imu, mocap, yaml, out) = (
        d.join("imu.csv"),
        d.join("mocap.csv"),
        d.join("sensor.yaml"),
        d.join("est.csv"),
    );
    let out = voliro(&[
        "estimate",
        "--imu",
        s(&imu),
        "--mocap",
        s(&mocap),
        "--imu-yaml",
        s(&yaml),
        "--out",
        s(&out),
    ]);
    assert_eq!(json(&out)["imu_samples"], 601);
}
