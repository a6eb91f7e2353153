//! Mocap and IMU faults in the whole simulator, each against a twin without the fault: the
//! healthy sensors draw the same noise from the same generator, so the difference between
//! the two is the fault's effect and nothing else.

use nalgebra::Vector3;
use voliro_vehicle::GRAVITY_M_S2;

use super::tests_faults_actuators::hovering;
use super::*;
use crate::VehicleFault as F;
use crate::VehicleFault;

/// What one run delivered: every IMU sample, and every pose with the time it was taken.
#[derive(Default)]
struct Record {
    imu: Vec<ImuReading>,
    bias: Vec<ImuBias>,
    poses: Vec<(u64, MocapReading)>,
}

/// Runs `sim` and a fault-free twin of it for `steps` steps; `events(sim, k)` runs before
/// step k (1-based), at time (k − 1) ms.
fn with_twin(steps: usize, mut events: impl FnMut(&mut Simulator, usize)) -> (Record, Record) {
    let mut sim = hovering();
    let mut twin = sim.clone();
    let (mut a, mut b) = (Record::default(), Record::default());
    for k in 1..=steps {
        events(&mut sim, k);
        for (s, r) in [(&mut sim, &mut a), (&mut twin, &mut b)] {
            s.step();
            r.imu.push(s.imu());
            r.bias.push(s.imu_bias());
            while let Some(p) = s.take_mocap() {
                r.poses.push((s.time_ns(), p));
            }
        }
    }
    (a, b)
}

const MS: u64 = 1_000_000;

#[test]
fn a_mocap_offset_shifts_exactly_the_poses_captured_while_it_lasts() {
    let offset = Vector3::new(0.1, -0.2, 0.05);
    let (a, b) = with_twin(1500, |sim, k| match k {
        500 => sim
            .start_fault(
                1,
                F::MocapOffset {
                    offset_m: offset.into(),
                },
            )
            .unwrap(),
        1000 => assert!(sim.end_fault(1)),
        _ => {}
    });
    assert_eq!(a.poses.len(), b.poses.len());
    let mut shifted = 0;
    for ((_, p), (_, q)) in a.poses.iter().zip(&b.poses) {
        assert_eq!(p.capture_stamp_ns, q.capture_stamp_ns);
        if (499 * MS..999 * MS).contains(&p.capture_stamp_ns) {
            assert!((p.position_m - q.position_m - offset).norm() < 1e-12);
            shifted += 1;
        } else {
            assert_eq!(p, q);
        }
    }
    assert_eq!(shifted, 5, "captures at 0.5 … 0.9 s");
}

#[test]
fn a_mocap_dropout_delivers_nothing_and_the_poses_come_back_with_the_next_capture() {
    let (a, b) = with_twin(1500, |sim, k| match k {
        350 => sim.start_fault(1, F::MocapDropout).unwrap(),
        750 => assert!(sim.end_fault(1)),
        _ => {}
    });
    // Lost: the captures at 0.4 … 0.7 s. The rest is the twin's, bit for bit.
    let kept: Vec<_> = b
        .poses
        .iter()
        .filter(|(_, p)| !(349 * MS..749 * MS).contains(&p.capture_stamp_ns))
        .collect();
    assert_eq!(a.poses.len() + 4, b.poses.len());
    assert_eq!(a.poses.iter().collect::<Vec<_>>(), kept);
    assert!(a
        .poses
        .iter()
        .all(|(taken, _)| !(349 * MS..749 * MS).contains(taken)));
    assert_eq!(
        a.poses.iter().find(|(t, _)| *t > 749 * MS).unwrap().0,
        830 * MS
    );
}

#[test]
fn extra_mocap_latency_delays_the_poses_captured_while_it_lasts_and_keeps_them_in_order() {
    let (a, b) = with_twin(1500, |sim, k| match k {
        250 => sim
            .start_fault(3, F::MocapLatency { extra_s: 0.15 })
            .unwrap(),
        650 => assert!(sim.end_fault(3)),
        _ => {}
    });
    assert_eq!(a.poses.len(), b.poses.len());
    for ((taken, p), (_, q)) in a.poses.iter().zip(&b.poses) {
        assert_eq!(p.position_m, q.position_m);
        assert_eq!(*taken, p.arrival_stamp_ns);
        let latency = p.arrival_stamp_ns - p.capture_stamp_ns;
        match p.capture_stamp_ns / MS {
            300..=600 => assert_eq!(latency, 180 * MS),
            // Captured at 0.73 s arrival, but the link delivers in order: after 0.6 s's.
            700 => assert_eq!(p.arrival_stamp_ns, 780 * MS),
            _ => assert_eq!(latency, 30 * MS),
        }
    }
    let arrivals: Vec<u64> = a.poses.iter().map(|(_, p)| p.arrival_stamp_ns).collect();
    assert!(arrivals.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn an_imu_bias_step_adds_exactly_its_bias_and_the_true_bias_shows_it() {
    let (gyro, accel) = (
        Vector3::new(0.02, -0.01, 0.03),
        Vector3::new(0.3, 0.0, -0.2),
    );
    let fault = F::ImuBias {
        gyro_rad_s: gyro.into(),
        accel_m_s2: accel.into(),
    };
    let (a, b) = with_twin(800, |sim, k| match k {
        101 => sim.start_fault(1, fault.clone()).unwrap(),
        601 => assert!(sim.end_fault(1)),
        _ => {}
    });
    for k in 0..800 {
        let (p, q) = (&a.imu[k], &b.imu[k]);
        if (100..600).contains(&k) {
            assert!((p.gyro_rad_s - q.gyro_rad_s - gyro).norm() < 1e-12);
            assert!((p.accel_m_s2 - q.accel_m_s2 - accel).norm() < 1e-12);
            assert!((a.bias[k].accel_m_s2 - b.bias[k].accel_m_s2 - accel).norm() < 1e-12);
        } else {
            assert_eq!(p, q, "sample {k}");
            assert_eq!(a.bias[k], b.bias[k]);
        }
    }
}

#[test]
fn extra_imu_noise_has_its_standard_deviation_and_leaves_everything_else_alone() {
    let (g_std, a_std) = (0.02, 0.5);
    let fault = F::ImuNoise {
        gyro_std_rad_s: g_std,
        accel_std_m_s2: a_std,
    };
    let steps = 20_000;
    let (a, b) = with_twin(steps + 100, |sim, k| match k {
        1 => sim.start_fault(1, fault.clone()).unwrap(),
        v if v == steps + 1 => assert!(sim.end_fault(1)),
        _ => {}
    });
    let (mut g_sq, mut a_sq) = (0.0, 0.0);
    for k in 0..steps {
        g_sq += (a.imu[k].gyro_rad_s - b.imu[k].gyro_rad_s).norm_squared();
        a_sq += (a.imu[k].accel_m_s2 - b.imu[k].accel_m_s2).norm_squared();
    }
    let n = 3.0 * steps as f64;
    // 60 000 draws: one standard error of a standard deviation is 0.3 %.
    let (g, acc) = ((g_sq / n).sqrt(), (a_sq / n).sqrt());
    assert!((g / g_std - 1.0).abs() < 0.015, "{g}");
    assert!((acc / a_std - 1.0).abs() < 0.015, "{acc}");
    // Its own stream: the mocap noise is the twin's, and after the end every reading is.
    assert_eq!(a.poses, b.poses);
    assert_eq!(a.imu[steps..], b.imu[steps..]);
}

#[test]
fn imu_vibration_reads_as_its_alias_at_the_sample_rate() {
    let amplitude = 0.5;
    let fault = F::ImuVibration {
        accel_amplitude_m_s2: amplitude,
        frequency_hz: 1010.0,
    };
    let (a, b) = with_twin(600, |sim, k| {
        if k == 1 {
            sim.start_fault(1, fault.clone()).unwrap();
        }
    });
    for k in 0..600 {
        // Sampled at 1 kHz, 1010 Hz is 10 Hz: A sin(2π 10 t), t from the fault's start.
        let t = (k + 1) as f64 * 1e-3;
        let alias = amplitude * (std::f64::consts::TAU * 10.0 * t).sin();
        let d = a.imu[k].accel_m_s2 - b.imu[k].accel_m_s2;
        assert!(
            (d - Vector3::repeat(alias)).norm() < 1e-9,
            "sample {k}: {d}"
        );
        assert_eq!(a.imu[k].gyro_rad_s, b.imu[k].gyro_rad_s);
    }
}

#[test]
fn a_stuck_imu_axis_repeats_its_last_reading_and_the_others_stay_true() {
    let mut stuck_value = 0.0;
    let (a, b) = with_twin(700, |sim, k| match k {
        201 => {
            stuck_value = sim.imu().accel_m_s2.y;
            sim.start_fault(1, F::ImuStuck { axis: 4 }).unwrap();
        }
        501 => assert!(sim.end_fault(1)),
        _ => {}
    });
    for k in 0..700 {
        let (p, q) = (&a.imu[k], &b.imu[k]);
        if (200..500).contains(&k) {
            assert_eq!(p.accel_m_s2.y, stuck_value);
            assert_eq!(
                (p.accel_m_s2.x, p.accel_m_s2.z),
                (q.accel_m_s2.x, q.accel_m_s2.z)
            );
            assert_eq!(p.gyro_rad_s, q.gyro_rad_s);
        } else {
            assert_eq!(p, q, "sample {k}");
        }
    }
}

#[test]
fn a_clipped_imu_reads_at_most_its_range_and_the_smaller_readings_stay_true() {
    let fault = F::ImuClip {
        gyro_range_rad_s: 0.005,
        accel_range_m_s2: 5.0,
    };
    let (a, b) = with_twin(500, |sim, k| {
        if k == 1 {
            sim.start_fault(1, fault.clone()).unwrap();
        }
    });
    let mut at_range = 0;
    for (p, q) in a.imu.iter().zip(&b.imu) {
        // Hovering, the accelerometer feels −g along z_B: pinned at −5.
        assert!(q.accel_m_s2.z < -0.9 * GRAVITY_M_S2);
        assert_eq!(p.accel_m_s2.z, -5.0);
        assert_eq!(p.accel_m_s2.xy(), q.accel_m_s2.xy());
        for i in 0..3 {
            let (g, truth) = (p.gyro_rad_s[i], q.gyro_rad_s[i]);
            assert_eq!(g, truth.clamp(-0.005, 0.005));
            at_range += usize::from(g.abs() == 0.005);
        }
    }
    assert!(at_range > 300, "{at_range}");
}

#[test]
fn a_fault_with_the_same_id_replaces_the_first_and_a_refused_one_changes_nothing() {
    let mut sim = hovering();
    sim.start_fault(5, F::MocapDropout).unwrap();
    sim.start_fault(2, F::ImuStuck { axis: 0 }).unwrap();
    let offset = F::MocapOffset {
        offset_m: [1.0, 0.0, 0.0],
    };
    sim.start_fault(5, offset.clone()).unwrap();
    let listed: Vec<(u64, VehicleFault)> =
        sim.active_faults().map(|(id, f)| (id, f.clone())).collect();
    assert_eq!(listed, [(2, F::ImuStuck { axis: 0 }), (5, offset)]);
    let e = sim.start_fault(2, F::RotorOff { rotor: 0 }).unwrap_err();
    assert_eq!(e.parameter, "rotor");
    assert_eq!(sim.active_faults().count(), 2);
    assert!(!sim.end_fault(3));
    assert!(sim.end_fault(5) && sim.end_fault(2));
    assert!(!sim.end_fault(5));
    assert_eq!(sim.active_faults().count(), 0);
}
