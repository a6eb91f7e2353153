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
    /// Overwrites every floating-point value with the bits of `random(i)` for its index i
    /// (fault injection: garbage on the wire).
    fn garble(&mut self, random: &mut dyn FnMut(usize) -> u64);
    /// Shifts the stamps a consumer takes time from: the publication stamp, and the sampling
    /// stamp of a sensor message (fault injection: a skewed clock). The cycle stamp stays.
    fn skew_stamps(&mut self, by_ns: i64) {
        let h = self.header_mut();
        h.stamp_ns = h.stamp_ns.saturating_add_signed(by_ns);
    }
}

fn garble_array<const N: usize>(
    values: &mut [f64; N],
    next: &mut dyn FnMut(usize) -> u64,
    index: &mut usize,
) {
    for v in values.iter_mut() {
        *v = f64::from_bits(next(*index));
        *index += 1;
    }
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
            fn garble(&mut self, _random: &mut dyn FnMut(usize) -> u64) {}
        }
    };
    ($ty:ty, $first:ident $(, $field:ident)*; sampled at $stamp:ident) => {
        message!(@impl $ty, $first $(, $field)*;
            fn skew_stamps(&mut self, by_ns: i64) {
                self.header.stamp_ns = self.header.stamp_ns.saturating_add_signed(by_ns);
                self.$stamp = self.$stamp.saturating_add_signed(by_ns);
            }
        );
    };
    ($ty:ty, $first:ident $(, $field:ident)*) => {
        message!(@impl $ty, $first $(, $field)*;);
    };
    (@impl $ty:ty, $first:ident $(, $field:ident)*; $($extra:item)*) => {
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
            fn garble(&mut self, random: &mut dyn FnMut(usize) -> u64) {
                let mut index = 0;
                garble_array(&mut self.$first, random, &mut index);
                $(garble_array(&mut self.$field, random, &mut index);)*
            }
            $($extra)*
        }
    };
}

message!(ImuSample, gyro_rad_s, accel_m_s2; sampled at sample_stamp_ns);
message!(MocapPose, position_m, attitude_q_wxyz; sampled at capture_stamp_ns);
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
    body_rate_rad_s,
    contact_normal_w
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
message!(
    ActuatorState,
    rotor_speed_rad_s,
    tilt_rad,
    tilt_rate_rad_s;
    sampled at measured_stamp_ns
);
message!(
    GroundTruth,
    position_m,
    velocity_m_s,
    attitude_q_wxyz,
    body_rate_rad_s,
    rotor_speed_rad_s,
    tilt_rad,
    contact_force_w_n
);
message!(Health);
message!(TiltState, tilt_rad);
message!(EscStatus, output);
message!(HandoverMessage);
message!(
    PositionControlState,
    integral_m_s2,
    observer_integral_n_s,
    external_force_w_n,
    last_force_w_n
);
message!(
    AttitudeControlState,
    observer_integral_n_m_s,
    external_moment_n_m,
    last_moment_n_m,
    last_body_rate_rad_s
);
message!(CommanderState);
message!(CycleOnlyState);
message!(AllocatorState, rotor_speed_rad_s, tilt_rad);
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
message!(FaultRequest);
message!(FaultStatus);
message!(OffboardSetpoint, position_m, attitude_q_wxyz);
message!(GcsCommand);
message!(CommanderStatus);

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
