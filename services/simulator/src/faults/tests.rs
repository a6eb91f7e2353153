//! Fault parameters: what is refused, and how the refusal reads.

use super::*;
use VehicleFault as F;

fn refused(fault: VehicleFault) -> (&'static str, &'static str) {
    let e = fault.validate().expect_err("must be refused");
    (e.fault, e.parameter)
}

#[test]
fn rotors_outside_1_to_6_are_refused_for_every_rotor_and_tilt_fault() {
    for rotor in [0, 7, usize::MAX] {
        assert_eq!(refused(F::RotorOff { rotor }), ("rotor_off", "rotor"));
        assert_eq!(refused(F::TiltStuck { rotor }), ("tilt_stuck", "rotor"));
        let weak = F::RotorWeak {
            rotor,
            thrust_scale: 0.5,
        };
        assert_eq!(refused(weak), ("rotor_weak", "rotor"));
        let slow = F::TiltSlow {
            rotor,
            rate_scale: 0.5,
        };
        assert_eq!(refused(slow), ("tilt_slow", "rotor"));
        let offset = F::TiltOffset {
            rotor,
            offset_rad: 0.1,
        };
        assert_eq!(refused(offset), ("tilt_offset", "rotor"));
    }
    for rotor in 1..=6 {
        F::RotorOff { rotor }.validate().unwrap();
    }
}

#[test]
fn scales_outside_their_range_and_non_finite_values_are_refused_by_name() {
    let weak = |thrust_scale| F::RotorWeak {
        rotor: 2,
        thrust_scale,
    };
    for bad in [-0.1, 1.01, f64::NAN, f64::INFINITY] {
        assert_eq!(refused(weak(bad)).1, "thrust_scale", "{bad}");
    }
    for good in [0.0, 0.5, 1.0] {
        weak(good).validate().unwrap();
    }
    let slow = |rate_scale| F::TiltSlow {
        rotor: 6,
        rate_scale,
    };
    for bad in [0.0, 1.0, -0.5, f64::NAN] {
        assert_eq!(refused(slow(bad)).1, "rate_scale", "{bad}");
    }
    slow(0.3).validate().unwrap();
    let offset = |offset_rad| F::TiltOffset {
        rotor: 1,
        offset_rad,
    };
    assert_eq!(refused(offset(3.5)).1, "offset_rad");
    assert_eq!(refused(offset(f64::NEG_INFINITY)).1, "offset_rad");
    offset(-0.3).validate().unwrap();
    let latency = |extra_s| F::MocapLatency { extra_s };
    for bad in [-0.001, 10.5, f64::NAN] {
        assert_eq!(refused(latency(bad)).1, "extra_s");
    }
    let offset_m = [0.0, f64::NAN, 0.0];
    assert_eq!(refused(F::MocapOffset { offset_m }).1, "offset_m");
}

#[test]
fn imu_and_wind_and_payload_values_that_make_no_sense_are_refused_by_name() {
    let cases = [
        (
            F::ImuBias {
                gyro_rad_s: [0.0, f64::INFINITY, 0.0],
                accel_m_s2: [0.0; 3],
            },
            "gyro_rad_s",
        ),
        (
            F::ImuNoise {
                gyro_std_rad_s: 0.01,
                accel_std_m_s2: -1.0,
            },
            "accel_std_m_s2",
        ),
        (
            F::ImuVibration {
                accel_amplitude_m_s2: 1.0,
                frequency_hz: 0.0,
            },
            "frequency_hz",
        ),
        (F::ImuStuck { axis: 6 }, "axis"),
        (
            F::ImuClip {
                gyro_range_rad_s: 0.0,
                accel_range_m_s2: 20.0,
            },
            "gyro_range_rad_s",
        ),
        (
            F::Wind {
                mean_m_s: [1.0, 0.0, 0.0],
                turbulence_std_m_s: f64::NAN,
            },
            "turbulence_std_m_s",
        ),
        (
            F::Payload {
                extra_mass_kg: 0.0,
                cog_offset_m: [0.0; 3],
            },
            "extra_mass_kg",
        ),
        (
            F::Payload {
                extra_mass_kg: 0.5,
                cog_offset_m: [f64::NAN, 0.0, 0.0],
            },
            "cog_offset_m",
        ),
        // Finite but beyond physics that stays finite: the drag or the inertia would overflow.
        (
            F::Wind {
                mean_m_s: [1e200, 0.0, 0.0],
                turbulence_std_m_s: 1.0,
            },
            "mean_m_s",
        ),
        (
            F::Wind {
                mean_m_s: [0.0; 3],
                turbulence_std_m_s: 25.0,
            },
            "turbulence_std_m_s",
        ),
        (
            F::Payload {
                extra_mass_kg: 1e300,
                cog_offset_m: [0.0; 3],
            },
            "extra_mass_kg",
        ),
        (
            F::Payload {
                extra_mass_kg: 0.5,
                cog_offset_m: [0.0, 1e10, 0.0],
            },
            "cog_offset_m",
        ),
    ];
    for (fault, parameter) in cases {
        assert_eq!(refused(fault.clone()).1, parameter, "{fault:?}");
    }
    F::ImuStuck { axis: 5 }.validate().unwrap();
    F::MocapDropout.validate().unwrap();
}

#[test]
fn a_refusal_reads_with_the_fault_the_parameter_the_value_and_the_reason() {
    let e = F::RotorWeak {
        rotor: 3,
        thrust_scale: 1.5,
    }
    .validate()
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "fault rotor_weak: `thrust_scale` = 1.5: must be within 0..=1"
    );
    let e = F::RotorOff { rotor: 9 }.validate().unwrap_err();
    assert_eq!(
        e.to_string(),
        "fault rotor_off: `rotor` = 9: must be within 1..=6"
    );
}
