//! File names and header rows of the flight-log CSVs: the one place that defines the layout.

/// Truth file name.
pub const GROUND_TRUTH_FILE: &str = "ground_truth.csv";
/// Setpoint file name.
pub const SETPOINT_FILE: &str = "setpoint.csv";
/// Estimate file name.
pub const ESTIMATE_FILE: &str = "estimate.csv";
/// Actuator file name.
pub const ACTUATORS_FILE: &str = "actuators.csv";

/// Columns of `ground_truth.csv`; booleans are 0/1; `contact_f*_n` is a wall's push on the
/// vehicle in W, N.
pub const GROUND_TRUTH_HEADER: [&str; 20] = [
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "qw",
    "qx",
    "qy",
    "qz",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
    "on_ground",
    "crashed",
    "contact_fx_n",
    "contact_fy_n",
    "contact_fz_n",
    "in_contact",
];

/// Columns of `setpoint.csv`; `scored` is 0/1; `phase` and `failsafe` are the commander's
/// `FlightPhase` and `FailsafeCause` as numbers (0 Disarmed, 1 Mission, 2 Hold, 3 Land; 0 none,
/// 1 mission finished, 2 mocap lost, 3 estimate unusable, 4 actuator failed, 5 process
/// unhealthy, 6 commanded). `push_*` is the push of force control (direction in W, force in
/// N; all zero without).
pub const SETPOINT_HEADER: [&str; 15] = [
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "qw",
    "qx",
    "qy",
    "qz",
    "scored",
    "phase",
    "failsafe",
    "push_nx",
    "push_ny",
    "push_nz",
    "push_force_n",
];

/// Columns of `estimate.csv`; `tracking` is 0/1.
pub const ESTIMATE_HEADER: [&str; 25] = [
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "qw",
    "qx",
    "qy",
    "qz",
    "vx_m_s",
    "vy_m_s",
    "vz_m_s",
    "gyro_bias_x_rad_s",
    "gyro_bias_y_rad_s",
    "gyro_bias_z_rad_s",
    "accel_bias_x_m_s2",
    "accel_bias_y_m_s2",
    "accel_bias_z_m_s2",
    "tracking",
    "status",
    "var_x_m2",
    "var_y_m2",
    "var_z_m2",
    "var_att_x_rad2",
    "var_att_y_rad2",
    "var_att_z_rad2",
];

/// Columns of `actuators.csv`; `saturated_mask`, `failed_rotor_mask` and `fixed_tilt_mask`
/// are decimal bit masks (bit i: rotor i+1).
pub const ACTUATORS_HEADER: [&str; 28] = [
    "t_s",
    "n_cmd_1_rad_s",
    "n_cmd_2_rad_s",
    "n_cmd_3_rad_s",
    "n_cmd_4_rad_s",
    "n_cmd_5_rad_s",
    "n_cmd_6_rad_s",
    "n_meas_1_rad_s",
    "n_meas_2_rad_s",
    "n_meas_3_rad_s",
    "n_meas_4_rad_s",
    "n_meas_5_rad_s",
    "n_meas_6_rad_s",
    "tilt_cmd_1_rad",
    "tilt_cmd_2_rad",
    "tilt_cmd_3_rad",
    "tilt_cmd_4_rad",
    "tilt_cmd_5_rad",
    "tilt_cmd_6_rad",
    "tilt_meas_1_rad",
    "tilt_meas_2_rad",
    "tilt_meas_3_rad",
    "tilt_meas_4_rad",
    "tilt_meas_5_rad",
    "tilt_meas_6_rad",
    "saturated_mask",
    "failed_rotor_mask",
    "fixed_tilt_mask",
];
