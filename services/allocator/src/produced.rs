//! The wrench the actuators produce as they were measured: the measured rotor speeds and tilt
//! angles through the rotor model. Not the command's wrench: between the two lie the rotors'
//! and tilts' lags, the tilt rate limit and any saturation, which a disturbance observer that
//! integrates the command would take for an external moment (and push against).

use nalgebra::Vector3;
use voliro_vehicle::{RotorGeometry, ROTOR_COUNT_USIZE as N};

use crate::{RotorSpeeds, TiltReadings};

/// The measured wrench, about the rotor-plane centre, in B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProducedWrench {
    pub force_body_n: Vector3<f64>,
    pub moment_body_n_m: Vector3<f64>,
    /// When the oldest reading used was taken, ns.
    pub stamp_ns: u64,
}

/// The wrench of the measured speeds and tilts; `None` without speed readings or with a
/// reading that is not finite (nothing is made up for an actuator nobody has read).
pub fn produced_wrench(
    geometry: &RotorGeometry,
    speeds: Option<&RotorSpeeds>,
    tilts: &TiltReadings,
) -> Option<ProducedWrench> {
    let speeds = speeds?;
    let finite = |v: &[f64; N]| v.iter().all(|x| x.is_finite());
    if !finite(&speeds.speed_rad_s) || !finite(&tilts.tilt_rad) {
        return None;
    }
    let wrench = geometry.total_wrench(&speeds.speed_rad_s, &tilts.tilt_rad);
    let oldest_tilt_ns = tilts.read_stamp_ns.iter().copied().min().unwrap_or(0);
    Some(ProducedWrench {
        force_body_n: wrench.force_n,
        moment_body_n_m: wrench.moment_n_m,
        stamp_ns: speeds.stamp_ns.min(oldest_tilt_ns),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DriveReport;
    use voliro_vehicle::VehicleParams;

    fn tilts(tilt_rad: [f64; N], read_stamp_ns: [u64; N]) -> TiltReadings {
        TiltReadings {
            tilt_rad,
            read_stamp_ns,
            report: [DriveReport::Ok; N],
        }
    }

    /// Hovering readings (equal speeds, zero tilts) make the weight straight up and, with the
    /// drag signs alternating, no moment: checked by hand, independently of the model's sums.
    #[test]
    fn level_equal_rotors_make_a_pure_upward_force() {
        let params = VehicleParams::voliro_2018();
        let geometry = RotorGeometry::new(&params);
        let n = 700.0;
        let w = produced_wrench(
            &geometry,
            Some(&RotorSpeeds {
                speed_rad_s: [n; N],
                stamp_ns: 5_000,
            }),
            &tilts([0.0; N], [4_000, 6_000, 6_000, 6_000, 6_000, 6_000]),
        )
        .expect("readings");
        let expected_up = 6.0 * params.thrust_coefficient_n_s2_per_rad2 * n * n;
        assert!((w.force_body_n - Vector3::new(0.0, 0.0, -expected_up)).norm() < 1e-9);
        assert!(w.moment_body_n_m.norm() < 1e-9, "{}", w.moment_body_n_m);
        assert_eq!(w.stamp_ns, 4_000, "the oldest reading dates it");
    }

    #[test]
    fn no_speeds_or_a_garbage_reading_gives_no_wrench() {
        let geometry = RotorGeometry::new(&VehicleParams::voliro_2018());
        let level = tilts([0.0; N], [1; N]);
        assert_eq!(produced_wrench(&geometry, None, &level), None);
        let mut bad = level;
        bad.tilt_rad[3] = f64::NAN;
        let speeds = RotorSpeeds {
            speed_rad_s: [500.0; N],
            stamp_ns: 1,
        };
        assert_eq!(produced_wrench(&geometry, Some(&speeds), &bad), None);
    }
}
