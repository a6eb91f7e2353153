//! The rows a flight records, and their CSV files.
//!
//! All times are seconds of simulated time. Rows of one control cycle carry the same `t_s`
//! exactly (the stamp of the IMU sample that started the cycle), so streams are joined by equal
//! `t_s`; each stream is in time order. Frames follow the project: world W is NED, body B is FRD,
//! quaternions are Hamilton (w, x, y, z) q_wb.

mod columns;
mod read;
mod write;

#[cfg(test)]
pub(crate) mod sample;
#[cfg(test)]
mod tests;

pub use columns::{
    ACTUATORS_FILE, ACTUATORS_HEADER, ESTIMATE_FILE, ESTIMATE_HEADER, GROUND_TRUTH_FILE,
    GROUND_TRUTH_HEADER, SETPOINT_FILE, SETPOINT_HEADER,
};
pub use read::{read_csv_dir, ReadError};
pub use write::{write_csv_dir, WriteError};

use voliro_vehicle::ROTOR_COUNT_USIZE;

/// The simulator's true state at one cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GroundTruthRow {
    /// Simulated time.
    pub t_s: f64,
    /// Body origin in W (NED).
    pub position_m: [f64; 3],
    /// q_wb, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// Velocity of the body origin in W.
    pub velocity_m_s: [f64; 3],
    /// Angular velocity of B relative to W, in B (p, q, r).
    pub body_rate_rad_s: [f64; 3],
    /// The vehicle rests on the ground plane.
    pub on_ground: bool,
    /// The simulator declared a crash.
    pub crashed: bool,
    /// The push of a contact surface (the simulator's wall) on the vehicle, in W, N.
    pub contact_force_w_n: [f64; 3],
    /// The vehicle touches the contact surface.
    pub in_contact: bool,
}

/// The reference the controllers track at one cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SetpointRow {
    /// Simulated time.
    pub t_s: f64,
    /// Desired position in W.
    pub position_m: [f64; 3],
    /// Desired q_wb, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// The cycle counts towards the tracking metrics (the scenario's scored window).
    pub scored: bool,
    /// The commander's flight phase, as its number (see `SETPOINT_HEADER`).
    pub phase: u32,
    /// The commander's failsafe cause, as its number.
    pub failsafe: u32,
    /// The direction the vehicle is to push along, in W (zero: no push), and the force, N.
    pub push_direction_w: [f64; 3],
    pub push_force_n: f64,
}

/// The estimator's output at one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// Simulated time.
    pub t_s: f64,
    /// Estimated position in W.
    pub position_m: [f64; 3],
    /// Estimated q_wb, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// Estimated velocity in W.
    pub velocity_m_s: [f64; 3],
    /// Estimated gyro bias, in B.
    pub gyro_bias_rad_s: [f64; 3],
    /// Estimated accelerometer bias, in B.
    pub accel_bias_m_s2: [f64; 3],
    /// The estimator has a valid external (mocap) fix.
    pub tracking: bool,
    /// The estimator's status, as `voliro_interfaces::EstimatorStatus`'s discriminant
    /// (0 initializing, 1 tracking, 2 mocap timeout, 3 fault, 4 IMU degraded, 5 IMU lost).
    pub status: u32,
    /// The reported variances of the position error in W, m², per axis.
    pub position_var_m2: [f64; 3],
    /// The reported variances of the attitude error (body-frame rotation vector), rad².
    pub attitude_var_rad2: [f64; 3],
}

/// Commanded and measured actuator states at one cycle, rotors in the paper's order 1..6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorRow {
    /// Simulated time.
    pub t_s: f64,
    /// Rotor speeds the allocator asked for.
    pub commanded_rotor_speed_rad_s: [f64; ROTOR_COUNT_USIZE],
    /// Tilt angles the allocator asked for.
    pub commanded_tilt_rad: [f64; ROTOR_COUNT_USIZE],
    /// Rotor speeds the simulator reports.
    pub measured_rotor_speed_rad_s: [f64; ROTOR_COUNT_USIZE],
    /// Tilt angles the simulator reports.
    pub measured_tilt_rad: [f64; ROTOR_COUNT_USIZE],
    /// Bit i set: rotor i+1's command hit a limit in the allocator.
    pub saturated_rotor_mask: u32,
    /// Bit i set: the allocator allocated without rotor i+1 (found failed).
    pub failed_rotor_mask: u32,
    /// Bit i set: the allocator treated tilt i+1 as fixed (stuck or faulted).
    pub fixed_tilt_mask: u32,
}

/// Every recorded row of one flight, each stream in time order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlightLog {
    /// Simulator truth.
    pub ground_truth: Vec<GroundTruthRow>,
    /// Commander references.
    pub setpoint: Vec<SetpointRow>,
    /// Estimator outputs.
    pub estimate: Vec<EstimateRow>,
    /// Actuator commands and measurements.
    pub actuators: Vec<ActuatorRow>,
}
