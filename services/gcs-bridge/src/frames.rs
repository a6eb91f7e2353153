//! Frames: the bus is NED world, FRD body. A relay that gives its world as ENU
//! (`MAV_FRAME_LOCAL_ENU` in ODOMETRY, the body still FRD: MAVLink's common dialect has no
//! FLU body frame) is converted here.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A pose in NED world, FRD body: `q_wb` rotates body vectors into the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NedPose {
    pub position_m: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// ENU → NED: swap east and north, flip up. As a rotation, π about (1, 1, 0)/√2.
fn ned_from_enu() -> UnitQuaternion<f64> {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    UnitQuaternion::new_unchecked(Quaternion::new(0.0, h, h, 0.0))
}

/// A pose of an FRD body given in an ENU world, in NED: p_ned = R_ne p_enu,
/// q_ned_frd = q_ne ⊗ q_enu_frd.
pub fn enu_to_ned(pose: &NedPose) -> NedPose {
    let q_ne = ned_from_enu();
    NedPose {
        position_m: q_ne * pose.position_m,
        attitude: q_ne * pose.attitude,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// Checked against the axes written out by hand: north = ENU y, east = ENU x, down =
    /// −ENU z.
    #[test]
    fn enu_matches_the_axes_written_out() {
        let ned_from_enu = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let p_enu = Vector3::new(1.0, 2.0, 3.0);
        let q_enu_frd = UnitQuaternion::from_euler_angles(0.3, -0.17, 0.52);
        let ned = enu_to_ned(&NedPose {
            position_m: p_enu,
            attitude: q_enu_frd,
        });
        assert!((ned.position_m - Vector3::new(2.0, 1.0, -3.0)).norm() < 1e-12);
        let r_expected = ned_from_enu * q_enu_frd.to_rotation_matrix().matrix();
        let r = ned.attitude.to_rotation_matrix();
        assert!((r.matrix() - r_expected).norm() < 1e-12);
        // An FRD body's forward along ENU's x (east) is forward along NED's y (east).
        let forward = ned.attitude * Vector3::x();
        let forward_enu = q_enu_frd * Vector3::x();
        assert!(
            (forward - Vector3::new(forward_enu.y, forward_enu.x, -forward_enu.z)).norm() < 1e-12
        );
    }
}
