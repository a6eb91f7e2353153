//! What the runtime needs to know of every payload: its header, and whether its numbers are
//! usable. This is the validation half of the contract; `interfaces` stays free of logic.

use voliro_interfaces::*;

/// A bus payload.
pub trait Message: Copy + core::fmt::Debug + ZeroCopySend + 'static {
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    /// False if any floating-point field is NaN or infinite. Such a message is refused at the
    /// receiving port and counted, never passed to the task.
    fn is_finite(&self) -> bool;
    /// Puts a NaN into the first value (fault injection); a message without one is unchanged.
    fn poison(&mut self);
}

fn all_finite<const N: usize>(values: &[f64; N]) -> bool {
    values.iter().all(|v| v.is_finite())
}

macro_rules! message {
    ($ty:ty) => {
        impl Message for $ty {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn is_finite(&self) -> bool {
                true
            }
            fn poison(&mut self) {}
        }
    };
    ($ty:ty, $first:ident $(, $field:ident)*) => {
        impl Message for $ty {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn is_finite(&self) -> bool {
                all_finite(&self.$first) $(&& all_finite(&self.$field))*
            }
            fn poison(&mut self) {
                self.$first[0] = f64::NAN;
            }
        }
    };
}

message!(ImuSample, gyro_rad_s, accel_m_s2);
message!(MocapPose, position_m, attitude_q_wxyz);
message!(
    StateEstimate,
    position_m,
    velocity_m_s,
    attitude_q_wxyz,
    body_rate_rad_s,
    gyro_bias_rad_s,
    accel_bias_m_s2,
    covariance_diagonal
);
message!(
    PoseSetpoint,
    position_m,
    velocity_m_s,
    acceleration_m_s2,
    attitude_q_wxyz,
    body_rate_rad_s
);
message!(ForceSetpoint, force_body_n);
message!(WrenchSetpoint, force_body_n, moment_body_n_m);
message!(
    ActuatorCommand,
    rotor_speed_rad_s,
    tilt_rad,
    achieved_force_body_n,
    achieved_moment_body_n_m
);
message!(ActuatorState, rotor_speed_rad_s, tilt_rad, tilt_rate_rad_s);
message!(
    GroundTruth,
    position_m,
    velocity_m_s,
    attitude_q_wxyz,
    body_rate_rad_s,
    rotor_speed_rad_s,
    tilt_rad
);
message!(Health);
message!(TiltState, tilt_rad);
message!(EscStatus, output);
message!(HandoverMessage);
message!(PositionControlState, integral_m_s2);
message!(CommanderState);
message!(CycleOnlyState);
message!(
    EstimatorState,
    nominal,
    covariance,
    noise_gyro_psd,
    noise_accel_psd
);
message!(SupervisorRequest);
message!(SupervisorEvent);
message!(StackStatus);
message!(LockstepControl);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_anywhere_makes_the_message_non_finite() {
        let mut wrench = WrenchSetpoint::default();
        assert!(wrench.is_finite());
        wrench.moment_body_n_m[2] = f64::NAN;
        assert!(!wrench.is_finite());
        let mut estimate = StateEstimate::default();
        estimate.covariance_diagonal[14] = f64::INFINITY;
        assert!(!estimate.is_finite());
        let mut force = ForceSetpoint::default();
        force.poison();
        assert!(!force.is_finite());
    }
}
