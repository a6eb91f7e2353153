//! Input checks, rejections, status transitions.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use voliro_estimator::prelude::*;
use voliro_estimator::synthetic::{generate, SyntheticConfig, SyntheticData, Trajectory};

const MS: u64 = 1_000_000;

fn level_imu(stamp_ns: u64) -> ImuInput {
    ImuInput {
        stamp_ns,
        cycle_stamp_ns: stamp_ns,
        gyro_rad_s: Vector3::zeros(),
        accel_m_s2: Vector3::new(0.0, 0.0, -9.80665),
    }
}

fn pose(capture_stamp_ns: u64, position_m: Vector3<f64>) -> MocapInput {
    MocapInput {
        capture_stamp_ns,
        position_m,
        attitude: UnitQuaternion::identity(),
    }
}

/// A filter at rest at the origin, initialised from poses at t = 40, 70, 100 ms (the
/// configured three consistent ones), IMU up to `until_ms`.
fn resting_filter(until_ms: u64) -> Estimator {
    let mut e = Estimator::new(&EstimatorConfig::default()).expect("valid");
    for t in 1..=100 {
        e.on_imu(level_imu(t * MS)).expect("ok");
    }
    assert_eq!(
        e.on_mocap(pose(40 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Initialized)
    );
    for capture_ms in [70, 100] {
        assert!(matches!(
            e.on_mocap(pose(capture_ms * MS, Vector3::zeros())),
            Ok(MocapOutcome::Fused(_))
        ));
    }
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
    for t in 101..=until_ms {
        e.on_imu(level_imu(t * MS)).expect("ok");
    }
    e
}

#[test]
fn initializing_until_the_first_pose_and_awaiting_imu_before_any_sample() {
    let mut e = Estimator::new(&EstimatorConfig::default()).expect("valid");
    assert_eq!(e.estimate().status, EstimatorStatus::Initializing);
    assert_eq!(
        e.on_mocap(pose(0, Vector3::zeros())),
        Ok(MocapOutcome::Rejected(MocapRejection::AwaitingImu))
    );
    assert_eq!(e.estimate().mocap_rejected_count, 1);
    e.on_imu(level_imu(MS)).expect("ok");
    assert_eq!(e.estimate().status, EstimatorStatus::Initializing);
    assert_eq!(
        e.on_mocap(pose(MS, Vector3::new(1.0, 2.0, 3.0))),
        Ok(MocapOutcome::Initialized)
    );
    // One pose is a candidate, not yet an estimate to fly on.
    let est = e.estimate();
    assert_eq!(est.status, EstimatorStatus::Initializing);
    assert_eq!(est.position_m, Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(est.mocap_fused_count, 1);
    for k in 2..=3u64 {
        for t in 1..=100u64 {
            e.on_imu(level_imu(((k - 2) * 100 + t + 1) * MS))
                .expect("ok");
        }
        assert!(matches!(
            e.on_mocap(pose((k - 1) * 100 * MS + MS, Vector3::new(1.0, 2.0, 3.0))),
            Ok(MocapOutcome::Fused(_))
        ));
    }
    let est = e.estimate();
    assert_eq!(est.status, EstimatorStatus::Tracking);
    assert!((est.position_m - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-3);
    assert_eq!(est.mocap_fused_count, 3);
}

/// A refused sample (non-finite, beyond full scale) is answered with its error and counted;
/// the state is carried to its stamp on the stand-in (at rest here, so it stays put) and the
/// status is ImuDegraded until a pose captured after the outage is fused.
#[test]
fn a_refused_imu_sample_is_carried_over_and_degrades_the_status() {
    let mut e = resting_filter(200);
    let before = e.estimate();
    // The same filter fed good samples: the difference is the stand-in's share.
    let mut twin = e.clone();
    for t in 201..=203 {
        twin.on_imu(level_imu(t * MS)).expect("ok");
    }
    let mut bad = level_imu(201 * MS);
    bad.gyro_rad_s.y = f64::NAN;
    assert_eq!(
        e.on_imu(bad),
        Err(ImuError::NonFinite { stamp_ns: 201 * MS })
    );
    bad = level_imu(202 * MS);
    bad.accel_m_s2.x = f64::INFINITY;
    assert!(matches!(e.on_imu(bad), Err(ImuError::NonFinite { .. })));
    bad = level_imu(203 * MS);
    bad.gyro_rad_s.x = 40.0;
    assert!(matches!(e.on_imu(bad), Err(ImuError::OutOfRange { .. })));
    let carried = e.estimate();
    assert_eq!(carried.status, EstimatorStatus::ImuDegraded);
    assert_eq!(carried.stamp_ns, 203 * MS);
    assert_eq!(carried.imu_refused_count, 3);
    assert!((carried.position_m - before.position_m).norm() < 1e-12);
    // The stand-in's error is in the covariance: σ_α τ²/2 on the attitude after 3 ms.
    let alpha = EstimatorConfig::default()
        .imu
        .stand_in_angular_acceleration_rad_s2;
    let added = carried.covariance_diagonal[6] - twin.estimate().covariance_diagonal[6];
    let expected = (alpha * 0.003f64.powi(2) / 2.0).powi(2);
    assert!(
        (added - expected).abs() < 0.01 * expected,
        "{added} vs {expected}"
    );
    // Good samples end the outage once five have come in a row (imu_trust): the first four
    // are refused too, and carried over.
    for t in 204..208u64 {
        let refused = e.on_imu(level_imu(t * MS));
        assert!(
            matches!(refused, Err(ImuError::NotYetTrusted { in_a_row, required: 5, .. }) if u64::from(in_a_row) == t - 203),
            "{refused:?}"
        );
    }
    assert_eq!(e.estimate().stamp_ns, 207 * MS);
    assert_eq!(e.on_imu(level_imu(208 * MS)), Ok(()));
    // The carried state is not yet corrected.
    assert_eq!(e.estimate().status, EstimatorStatus::ImuDegraded);
    // A pose captured before the outage's end does not clear it; one after does.
    assert!(matches!(
        e.on_mocap(pose(150 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Fused(_))
    ));
    assert_eq!(e.estimate().status, EstimatorStatus::ImuDegraded);
    assert!(matches!(
        e.on_mocap(pose(208 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Fused(_))
    ));
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
    // A duplicate stamp is refused without carrying anything.
    assert!(matches!(
        e.on_imu(level_imu(208 * MS)),
        Err(ImuError::NonMonotonicStamp { .. })
    ));
    assert_eq!(e.estimate().imu_refused_count, 7);
}

/// A successor (a restart or a swap) in the middle of a refused stream takes over the trust
/// where its predecessor left it: the predecessor saw two in-range samples after the refusal,
/// so its successor refuses two more and trusts the fifth, as the predecessor would have.
/// A successor that started out trusting would integrate the first in-range sample of garbage.
#[test]
fn the_imu_trust_is_handed_over_to_a_successor() {
    let mut e = resting_filter(200);
    let mut bad = level_imu(201 * MS);
    bad.gyro_rad_s.x = 40.0;
    assert!(e.on_imu(bad).is_err());
    for t in 202..=203 {
        assert!(matches!(
            e.on_imu(level_imu(t * MS)),
            Err(ImuError::NotYetTrusted { .. })
        ));
    }
    let mut successor = Estimator::new(&EstimatorConfig::default()).expect("valid");
    successor.restore(&e.snapshot()).expect("a usable state");
    for (t, in_a_row) in [(204, 3), (205, 4)] {
        let refused = successor.on_imu(level_imu(t * MS));
        assert!(
            matches!(refused, Err(ImuError::NotYetTrusted { in_a_row: n, .. }) if n == in_a_row),
            "{refused:?}"
        );
    }
    assert_eq!(successor.on_imu(level_imu(206 * MS)), Ok(()));
    // A trusting predecessor hands over trust.
    let mut trusting = Estimator::new(&EstimatorConfig::default()).expect("valid");
    trusting
        .restore(&resting_filter(200).snapshot())
        .expect("a usable state");
    assert_eq!(trusting.on_imu(level_imu(201 * MS)), Ok(()));
}

/// Garbage's pattern: a sample within range now and then amid refused ones is never
/// integrated, and never restarts the outage's clock.
#[test]
fn single_in_range_samples_amid_refusals_are_not_trusted() {
    let config = EstimatorConfig::default();
    let timeout_ms = (config.imu_refused_timeout_s * 1e3) as u64;
    let mut e = resting_filter(200);
    for t in 201..=(201 + timeout_ms + 50) {
        let mut sample = level_imu(t * MS);
        // One in ten in range, and reading free fall: what garbage lets through.
        if t % 10 == 0 {
            sample.accel_m_s2 = Vector3::zeros();
        } else {
            sample.gyro_rad_s.z = 50.0;
        }
        assert!(e.on_imu(sample).is_err(), "at {t} ms");
    }
    let est = e.estimate();
    assert_eq!(est.status, EstimatorStatus::ImuLost);
    // Given up after the refused timeout from the last trusted sample (200 ms), at rest.
    assert!(est.stamp_ns <= (201 + timeout_ms) * MS, "{}", est.stamp_ns);
    assert!(est.velocity_m_s.norm() < 1e-3, "{}", est.velocity_m_s);
}

/// Refused beyond `imu_refused_timeout_s`: ImuLost, no longer propagated; when samples are
/// back (five in a row), the next poses re-initialise (gated) and the biases are kept.
#[test]
fn imu_refused_beyond_the_timeout_is_lost_then_reinitialised() {
    let config = EstimatorConfig::default();
    let timeout_ms = (config.imu_refused_timeout_s * 1e3) as u64;
    let mut e = resting_filter(200);
    let mut last_propagated = 0;
    for t in 201..=(201 + timeout_ms + 100) {
        let mut bad = level_imu(t * MS);
        bad.gyro_rad_s.z = 50.0;
        assert!(e.on_imu(bad).is_err());
        let est = e.estimate();
        if t - 200 <= timeout_ms {
            assert_eq!(est.status, EstimatorStatus::ImuDegraded, "at {t} ms");
            last_propagated = est.stamp_ns;
        } else {
            assert_eq!(est.status, EstimatorStatus::ImuLost, "at {t} ms");
            // Not propagated: the state keeps its stamp.
            assert_eq!(est.stamp_ns, last_propagated);
        }
    }
    // Poses while no good sample has come: not used.
    let t0 = 201 + timeout_ms + 100;
    assert!(matches!(
        e.on_mocap(pose(t0 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Rejected(MocapRejection::AwaitingImu))
    ));
    let bias_before = e.estimate().gyro_bias_rad_s;
    let mut t = t0;
    for k in 0..3 {
        for i in 0..100 {
            t += 1;
            match e.on_imu(level_imu(t * MS)) {
                Ok(()) => {}
                // The first four good samples are not yet trusted; the fifth reports the gap
                // since the last trusted one.
                Err(ImuError::NotYetTrusted { .. }) if k == 0 && i < 4 => {}
                Err(ImuError::Gap { gap_s, .. }) if k == 0 && i == 4 => {
                    assert!(gap_s > config.imu_refused_timeout_s)
                }
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(
            e.estimate().status,
            if k == 0 {
                EstimatorStatus::ImuLost
            } else {
                EstimatorStatus::Initializing
            }
        );
        e.on_mocap(pose(t * MS, Vector3::zeros())).expect("valid");
    }
    let est = e.estimate();
    assert_eq!(est.status, EstimatorStatus::Tracking);
    assert_eq!(est.gyro_bias_rad_s, bias_before);
}

#[test]
fn nan_or_non_unit_mocap_is_refused_and_the_state_is_unchanged() {
    let mut e = resting_filter(200);
    let before = e.estimate();
    let mut bad = pose(190 * MS, Vector3::new(f64::NAN, 0.0, 0.0));
    assert!(matches!(e.on_mocap(bad), Err(MocapError::NonFinite { .. })));
    bad = pose(190 * MS, Vector3::zeros());
    bad.attitude = UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert!(matches!(e.on_mocap(bad), Err(MocapError::NonFinite { .. })));
    bad.attitude = UnitQuaternion::new_unchecked(Quaternion::new(2.0, 0.0, 0.0, 0.0));
    assert!(matches!(
        e.on_mocap(bad),
        Err(MocapError::NotUnitQuaternion { .. })
    ));
    assert_eq!(e.estimate(), before);
    // A NaN before initialisation does not initialise.
    let mut fresh = Estimator::new(&EstimatorConfig::default()).expect("valid");
    fresh.on_imu(level_imu(MS)).expect("ok");
    assert!(fresh
        .on_mocap(pose(MS, Vector3::new(0.0, f64::NAN, 0.0)))
        .is_err());
    assert_eq!(fresh.estimate().status, EstimatorStatus::Initializing);
}

#[test]
fn non_monotonic_and_duplicate_imu_stamps_are_refused() {
    let mut e = resting_filter(200);
    let before = e.estimate();
    assert_eq!(
        e.on_imu(level_imu(200 * MS)),
        Err(ImuError::NonMonotonicStamp {
            stamp_ns: 200 * MS,
            previous_ns: 200 * MS
        })
    );
    assert!(matches!(
        e.on_imu(level_imu(150 * MS)),
        Err(ImuError::NonMonotonicStamp { .. })
    ));
    assert_eq!(e.estimate(), before);
    // Also while initialising.
    let mut fresh = Estimator::new(&EstimatorConfig::default()).expect("valid");
    fresh.on_imu(level_imu(5 * MS)).expect("ok");
    assert!(fresh.on_imu(level_imu(4 * MS)).is_err());
}

#[test]
fn an_imu_gap_is_reported_and_still_propagated() {
    let mut e = resting_filter(200);
    let mut sample = level_imu(300 * MS);
    // 1 m/s² forward for the 100 ms gap (held: no previous reading of it).
    sample.accel_m_s2.x = 1.0;
    let result = e.on_imu(sample);
    match result {
        Err(ImuError::Gap { gap_s, max_s }) => {
            assert!((gap_s - 0.1).abs() < 1e-12);
            assert_eq!(max_s, 0.05);
        }
        other => panic!("expected Gap, got {other:?}"),
    }
    let est = e.estimate();
    assert_eq!(est.stamp_ns, 300 * MS);
    // Trapezoid from 0 to 1 m/s² over 0.1 s: Δv = 0.05 m/s.
    assert!(
        (est.velocity_m_s.x - 0.05).abs() < 1e-9,
        "{}",
        est.velocity_m_s.x
    );
}

#[test]
fn a_capture_older_than_the_buffer_is_rejected_and_counted() {
    let mut e = resting_filter(800);
    let outcome = e.on_mocap(pose(250 * MS, Vector3::zeros()));
    match outcome {
        Ok(MocapOutcome::Rejected(MocapRejection::TooOld { age_s, buffer_s })) => {
            assert!((age_s - 0.55).abs() < 1e-9);
            assert!((buffer_s - 0.5).abs() < 1e-9);
        }
        other => panic!("expected TooOld, got {other:?}"),
    }
    assert_eq!(e.estimate().mocap_rejected_count, 1);
    // Inside the buffer it is fused.
    assert!(matches!(
        e.on_mocap(pose(350 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Fused(f)) if f.replayed_samples == 450
    ));
    assert_eq!(e.estimate().mocap_rejected_count, 1);
    // Reordered behind the fused one: rejected.
    assert!(matches!(
        e.on_mocap(pose(340 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Rejected(MocapRejection::OutOfOrder { .. }))
    ));
    // From the future (past the IMU by more than the gap limit): rejected.
    assert!(matches!(
        e.on_mocap(pose(900 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Rejected(MocapRejection::AheadOfImu { .. }))
    ));
    assert_eq!(e.estimate().mocap_rejected_count, 3);
}

#[test]
fn mocap_timeout_after_silence_and_back_to_tracking() {
    let mut e = resting_filter(100);
    for t in 101..=600 {
        e.on_imu(level_imu(t * MS)).expect("ok");
    }
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
    e.on_imu(level_imu(601 * MS)).expect("ok");
    assert_eq!(e.estimate().status, EstimatorStatus::MocapTimeout);
    assert!(matches!(
        e.on_mocap(pose(590 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Fused(_))
    ));
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
}

/// Sparse outliers (every fourth pose 5 cm off, from 2 s) are gated and counted, and barely
/// move the measured mocap noise; a persistent jump far beyond what the noise measurement
/// can absorb in `max_consecutive_rejections` poses is a Fault, and the filter then
/// re-initialises on the new poses only once they agree with each other.
#[test]
fn the_gate_rejects_outliers_and_persistent_rejection_is_a_fault() {
    let config = EstimatorConfig::default();
    let data: SyntheticData = generate(
        &Trajectory::lively(),
        &SyntheticConfig::matching(&config, 4, 8.0),
    )
    .expect("valid");
    let mut e = Estimator::new(&config).expect("valid");
    let mut poses = data.mocap.iter().peekable();
    let mut outliers = 0;
    for record in &data.imu {
        let _ = e.on_imu(record.input);
        while let Some(m) = poses.next_if(|m| m.arrival_stamp_ns <= record.input.stamp_ns) {
            let mut input = m.input;
            let t_s = (m.input.capture_stamp_ns - data.imu[0].input.stamp_ns) as f64 * 1e-9;
            let index = (t_s * 10.0).round() as u64;
            if t_s > 2.0 && index.is_multiple_of(4) {
                input.position_m.x += 0.05;
                outliers += 1;
                let outcome = e.on_mocap(input).expect("valid input");
                assert!(
                    matches!(outcome, MocapOutcome::Rejected(MocapRejection::Gate { .. })),
                    "{outcome:?}"
                );
            } else {
                e.on_mocap(input).expect("valid input");
            }
        }
    }
    let est = e.estimate();
    assert!(outliers >= 14, "{outliers}");
    assert_eq!(est.mocap_rejected_count, outliers);
    assert_eq!(est.status, EstimatorStatus::Tracking);
    let ratio = est.mocap_position_std_m / config.mocap.position_std_m;
    println!("after {outliers} outliers the measured position noise is {ratio:.2}x config");
    assert!(ratio < 2.0, "{ratio}");

    let mut strict = config.clone();
    strict.max_consecutive_rejections = 5;
    let mut e = Estimator::new(&strict).expect("valid");
    let mut t = 0;
    let feed = |e: &mut Estimator, ms: u64, t: &mut u64| {
        for _ in 0..ms {
            *t += 1;
            e.on_imu(level_imu(*t * MS)).expect("ok");
        }
    };
    // 3 s of poses: the noise measurement's window (20) is full of clean ones, as in flight.
    for _ in 0..30 {
        feed(&mut e, 100, &mut t);
        e.on_mocap(pose(t * MS, Vector3::zeros())).expect("ok");
    }
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
    for k in 0..5 {
        feed(&mut e, 100, &mut t);
        let outcome = e.on_mocap(pose(t * MS, Vector3::new(10.0, 0.0, 0.0)));
        // The first is refused; from the second in a row they are fused down-weighted onto
        // the gate, which for a 10 m jump is next to nothing.
        match outcome {
            Ok(MocapOutcome::Rejected(MocapRejection::Gate { .. })) if k == 0 => {}
            Ok(MocapOutcome::Fused(f)) if k > 0 => assert!(f.noise_scale > 1e4, "{f:?}"),
            other => panic!("pose {k}: {other:?}"),
        }
        assert!(e.estimate().position_m.norm() < 1e-3);
    }
    assert_eq!(e.estimate().status, EstimatorStatus::Fault);
    // In Fault a pose starts a candidate; a pose that disagrees with it restarts it; only
    // three in a row that agree make it Tracking.
    feed(&mut e, 100, &mut t);
    assert_eq!(
        e.on_mocap(pose(t * MS, Vector3::new(3.0, 0.0, 0.0))),
        Ok(MocapOutcome::Initialized)
    );
    assert_eq!(e.estimate().status, EstimatorStatus::Initializing);
    feed(&mut e, 100, &mut t);
    e.on_mocap(pose(t * MS, Vector3::new(3.0, 0.0, 0.0)))
        .expect("ok");
    feed(&mut e, 100, &mut t);
    // 20 cm off the candidate's prediction after it has a velocity: a new candidate.
    assert_eq!(
        e.on_mocap(pose(t * MS, Vector3::new(3.2, 0.0, 0.0))),
        Ok(MocapOutcome::Initialized)
    );
    for _ in 0..2 {
        assert_eq!(e.estimate().status, EstimatorStatus::Initializing);
        feed(&mut e, 100, &mut t);
        e.on_mocap(pose(t * MS, Vector3::new(3.2, 0.0, 0.0)))
            .expect("ok");
    }
    let est = e.estimate();
    assert_eq!(est.status, EstimatorStatus::Tracking);
    assert!(
        (est.position_m.x - 3.2).abs() < 0.01,
        "{}",
        est.position_m.x
    );
    assert!(est.velocity_m_s.norm() < 0.1, "{}", est.velocity_m_s);
}

#[test]
fn reset_to_refuses_a_non_finite_state() {
    let mut e = Estimator::new(&EstimatorConfig::default()).expect("valid");
    let mut state = NominalState::identity();
    state.velocity_m_s.z = f64::NAN;
    assert!(e.reset_to(0, &state).is_err());
    assert_eq!(e.estimate().status, EstimatorStatus::Initializing);
    assert!(e.reset_to(0, &NominalState::identity()).is_ok());
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
}

/// Issue 8's case: IMU samples refused (gyro beyond full scale) mid-flight for 0.08 s and for
/// 1.0 s, on the lively trajectory (up to ~2 rad/s), with 10 Hz mocap 30 ms late. Returns the
/// statuses seen during the outage, after it, and the largest position error from 1 s after
/// the outage's end on.
fn refused_imu_run(outage_s: f64) -> (Vec<EstimatorStatus>, Vec<EstimatorStatus>, f64) {
    let config = EstimatorConfig::default();
    let data = generate(
        &Trajectory::lively(),
        &SyntheticConfig::matching(&config, 7, 14.0),
    )
    .expect("valid");
    let start_ns = data.imu[0].input.stamp_ns;
    let (from_ns, until_ns) = (
        start_ns + 8_000_000_000,
        start_ns + 8_000_000_000 + (outage_s * 1e9) as u64,
    );
    let mut e = Estimator::new(&config).expect("valid");
    let mut poses = data.mocap.iter().peekable();
    let (mut during, mut after, mut worst_m) = (Vec::new(), Vec::new(), 0.0f64);
    for record in &data.imu {
        let mut input = record.input;
        let t = input.stamp_ns;
        let refused = (from_ns..until_ns).contains(&t);
        if refused {
            input.gyro_rad_s.x = 2.0 * config.imu.gyro_range_rad_s;
            assert!(matches!(e.on_imu(input), Err(ImuError::OutOfRange { .. })));
        } else {
            let _ = e.on_imu(input);
        }
        while let Some(m) = poses.next_if(|m| m.arrival_stamp_ns <= t) {
            e.on_mocap(m.input).expect("valid pose");
        }
        let est = e.estimate();
        if refused {
            during.push(est.status);
            // Never called Tracking on a state carried by a stand-in, let alone a frozen one.
            assert_ne!(
                est.status,
                EstimatorStatus::Tracking,
                "at {} ns",
                t - start_ns
            );
            if est.status == EstimatorStatus::ImuLost {
                assert!(est.stamp_ns < t, "ImuLost but propagated to {t}");
            }
        } else if t >= until_ns {
            after.push(est.status);
            if t >= until_ns + 1_000_000_000 {
                worst_m = worst_m.max((est.position_m - record.truth.position_m).norm());
            }
        }
    }
    (during, after, worst_m)
}

#[test]
fn imu_refused_for_0_08_s_is_carried_over_then_tracked() {
    let (during, after, worst_m) = refused_imu_run(0.08);
    println!(
        "0.08 s refused: worst position error from 1 s after: {:.2} mm",
        worst_m * 1e3
    );
    assert!(during.iter().all(|s| *s == EstimatorStatus::ImuDegraded));
    // Tracking again once a pose captured after the outage is fused (10 Hz, 30 ms late).
    let back = after
        .iter()
        .position(|s| *s == EstimatorStatus::Tracking)
        .expect("tracking again");
    // The first pose captured after the outage arrives within 0.1 s + 30 ms (1 kHz IMU).
    assert!(back <= 150, "tracking again after {back} samples");
    assert!(after[back..]
        .iter()
        .all(|s| *s == EstimatorStatus::Tracking));
    assert!(worst_m < 0.01, "{worst_m} m");
}

#[test]
fn imu_refused_for_1_s_is_lost_then_reinitialised() {
    let config = EstimatorConfig::default();
    let (during, after, worst_m) = refused_imu_run(1.0);
    println!(
        "1.0 s refused: worst position error from 1 s after: {:.2} mm",
        worst_m * 1e3
    );
    let degraded = during
        .iter()
        .take_while(|s| **s == EstimatorStatus::ImuDegraded)
        .count();
    // ImuDegraded for imu_refused_timeout_s of the 1 s, then ImuLost to the outage's end.
    let rate_hz = during.len() as f64;
    let expected = (config.imu_refused_timeout_s * rate_hz).round() as usize;
    assert!(degraded.abs_diff(expected) <= 1, "{degraded} vs {expected}");
    assert!(during[degraded..]
        .iter()
        .all(|s| *s == EstimatorStatus::ImuLost));
    // Not usable until three consistent poses re-initialised it, then tracking.
    let back = after
        .iter()
        .position(|s| *s == EstimatorStatus::Tracking)
        .expect("tracking again");
    assert!(after[..back]
        .iter()
        .all(|s| matches!(s, EstimatorStatus::ImuLost | EstimatorStatus::Initializing)));
    // Three poses at 10 Hz after the first one captured after the outage: under 0.4 s.
    assert!(
        (back as f64) < 0.4 * rate_hz,
        "tracking again after {back} samples"
    );
    assert!(worst_m < 0.01, "{worst_m} m");
}

#[test]
fn an_imu_stamp_off_its_cycle_is_refused_and_time_comes_from_the_cycle() {
    let mut e = resting_filter(200);
    // Skewed 1 s ahead: before, this sample was integrated over the 1 s "gap".
    let mut skewed = level_imu(1_201 * MS);
    skewed.cycle_stamp_ns = 201 * MS;
    assert!(matches!(
        e.on_imu(skewed),
        Err(ImuError::StampOffCycle { stamp_ns, cycle_stamp_ns, .. })
            if stamp_ns == 1_201 * MS && cycle_stamp_ns == 201 * MS
    ));
    let carried = e.estimate();
    assert_eq!(carried.status, EstimatorStatus::ImuDegraded);
    assert_eq!(carried.stamp_ns, 201 * MS, "carried to the cycle's instant");
    // Within the tolerance (1 ms) the sample's own stamp is used; the next samples on the
    // chain's clock are not "before" the skewed one.
    let mut late = level_imu(202 * MS + 500_000);
    late.cycle_stamp_ns = 202 * MS;
    let refused = e.on_imu(late);
    assert!(
        matches!(refused, Err(ImuError::NotYetTrusted { .. })),
        "{refused:?}"
    );
    for t in 203..=210 {
        let _ = e.on_imu(level_imu(t * MS));
    }
    // Carried samples clear once a pose has corrected them.
    assert!(matches!(
        e.on_mocap(pose(210 * MS, Vector3::zeros())),
        Ok(MocapOutcome::Fused(_))
    ));
    let _ = e.on_imu(level_imu(211 * MS));
    assert_eq!(e.estimate().status, EstimatorStatus::Tracking);
    assert_eq!(e.estimate().stamp_ns, 211 * MS);
}
