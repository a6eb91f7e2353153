//! Message payloads. Each one is a uORB-style fixed-size, timestamped topic.

use iceoryx2::prelude::ZeroCopySend;

use crate::ROTOR_COUNT;

/// Common header of every message.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::Header::v8")]
pub struct Header {
    /// When this message was published, on the stack clock.
    pub stamp_ns: u64,
    /// Stamp of the IMU sample that started the control cycle this message belongs to. It is
    /// carried unchanged through estimator → position → attitude → allocator, so latency can be
    /// measured through the chain and lockstep can match answers to requests.
    pub cycle_stamp_ns: u64,
    /// Per-publisher sequence number, starting at 0. A gap means a lost message.
    pub seq: u64,
    /// Identifies the publishing process instance (hot-swap runs two at once).
    pub instance_id: u32,
    /// The publisher's control epoch: raised each time an instance of a swappable process takes
    /// control (a start, a restart, a takeover, a reclaim). A consumer takes the newest epoch
    /// only, so that of two instances exactly one is obeyed. 0: a process that is not swapped.
    pub epoch: u32,
}

/// One IMU sample, in the body frame.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ImuSample::v8")]
pub struct ImuSample {
    pub header: Header,
    /// When the sensor sampled.
    pub sample_stamp_ns: u64,
    /// Angular rate of the body w.r.t. the world, in B, rad/s.
    pub gyro_rad_s: [f64; 3],
    /// Specific force (acceleration minus gravity), in B, m/s². Level and at rest it reads
    /// (0, 0, −9.81).
    pub accel_m_s2: [f64; 3],
}

/// A motion-capture pose of the body frame. It arrives late: `capture_stamp_ns` is when the
/// cameras saw it, `header.stamp_ns` when it was published.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::MocapPose::v8")]
pub struct MocapPose {
    pub header: Header,
    pub capture_stamp_ns: u64,
    /// Position of the tracked marker frame in W (NED), m.
    pub position_m: [f64; 3],
    /// Attitude of the tracked marker frame, `q_wm`, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
}

/// Health of an estimate.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::EstimatorStatus::v8")]
pub enum EstimatorStatus {
    /// No mocap fix yet: the state is not usable for control.
    #[default]
    Initializing,
    /// Fused and consistent.
    Tracking,
    /// Mocap has been missing longer than the configured timeout: dead reckoning on the IMU.
    MocapTimeout,
    /// A measurement or the state was rejected as non-finite or inconsistent. Not usable.
    Fault,
    /// IMU samples have been refused or missing for less than the estimator's IMU timeout:
    /// the state is carried over the gap on a stand-in (the last good sample) with inflated
    /// process noise, and mocap still corrects it. Usable, but not `Tracking`.
    ImuDegraded,
    /// IMU samples have been refused or missing for longer than the IMU timeout: the state is
    /// not being propagated. Not usable.
    ImuLost,
}

/// The estimator's state, published once per IMU sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::StateEstimate::v8")]
pub struct StateEstimate {
    pub header: Header,
    pub status: EstimatorStatus,
    pub reserved: u32,
    /// Position of the centre of gravity in W (NED), m.
    pub position_m: [f64; 3],
    /// Velocity in W (NED), m/s.
    pub velocity_m_s: [f64; 3],
    /// `q_wb`, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// Bias-corrected angular rate, in B, rad/s.
    pub body_rate_rad_s: [f64; 3],
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_bias_m_s2: [f64; 3],
    /// Diagonal of the error-state covariance, in the order δp (m²), δv (m²/s²),
    /// δθ (rad², in B), δb_g ((rad/s)²), δb_a ((m/s²)²).
    pub covariance_diagonal: [f64; 15],
    /// Number of mocap poses fused so far.
    pub mocap_fused_count: u64,
    /// Number of mocap poses rejected (non-finite, out of buffer, or failing the gate).
    pub mocap_rejected_count: u64,
    /// Number of IMU samples the estimator refused (non-finite, beyond full scale).
    pub imu_refused_count: u64,
    /// The mocap measurement noise the filter uses, 1σ per axis: the configured values or,
    /// where larger, the ones measured from the innovations. Position m, attitude rad.
    pub mocap_position_std_m: f64,
    pub mocap_attitude_std_rad: f64,
    /// Capture stamp of the last pose fused, ns (0: none yet).
    pub last_fused_capture_ns: u64,
    /// The instant the state is propagated to (the newest IMU sample it integrated, or a
    /// refused one it was carried to on a stand-in), ns. Behind the cycle when not propagated
    /// (ImuLost, Fault).
    pub propagated_stamp_ns: u64,
}

/// The pose the commander wants, with its derivatives as feed-forward.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::PoseSetpoint::v8")]
pub struct PoseSetpoint {
    pub header: Header,
    /// In W (NED), m, m/s, m/s².
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    pub acceleration_m_s2: [f64; 3],
    /// `q_wb`, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// Feed-forward body rate, in B, rad/s.
    pub body_rate_rad_s: [f64; 3],
    /// 1 while this sample is inside the scenario's scored window, else 0.
    pub scored: u32,
    /// 1 once the scenario has finished: the stack may stop.
    pub finished: u32,
    /// What the commander is doing (see [`FlightPhase`]).
    pub phase: FlightPhase,
    /// Why it is in a failsafe phase, if it is.
    pub failsafe: FailsafeCause,
    /// 1 while armed: the rotors may turn.
    pub armed: u32,
    /// 1 while the commander's land detector says the vehicle is off the ground. The
    /// controllers' integrators run only while this is 1.
    pub in_air: u32,
    /// Force control along a contact normal (hybrid position/force control): the unit vector
    /// in W along which the vehicle pushes on its surroundings (into a wall), or all zero for
    /// position control on every axis. Along it, position control gives way to holding
    /// `contact_force_n`; across it, the position is flown.
    pub contact_normal_w: [f64; 3],
    /// The force the vehicle should exert along `contact_normal_w`, N (>= 0; 0 without a
    /// contact normal).
    pub contact_force_n: f64,
}

/// The commander's flight state machine (after PX4's commander and navigator).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::FlightPhase::v8")]
pub enum FlightPhase {
    /// The rotors are stopped. Zero force is commanded, and only here: before lift-off or
    /// after a touchdown.
    #[default]
    Disarmed,
    /// Armed, the mission clock runs: the scenario's trajectory (take-off included) is flown.
    Mission,
    /// Holding a pose at rest, for a failsafe or on request.
    Hold,
    /// Descending level and slowly to the ground, until touchdown; then disarmed.
    Land,
    /// Flying the ground station's pose setpoints (`gcs/offboard_setpoint`), checked and
    /// rate-limited by the commander; a stream that stops is a hold.
    Offboard,
    /// The operator's take-off: a smooth climb, level, to the commanded height above where the
    /// vehicle armed; then a hold there.
    Takeoff,
    /// The operator's return to launch: at the height it flies, straight to above where the
    /// vehicle armed (home), on a smooth profile; then a landing there.
    Return,
}

/// Why the commander left the mission.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::FailsafeCause::v8")]
pub enum FailsafeCause {
    #[default]
    None,
    /// The mission's last keyframe was flown: the normal landing.
    MissionFinished,
    /// The estimator has been on dead reckoning (no mocap) for longer than allowed.
    MocapLost,
    /// The estimate is not usable (fault, IMU lost) or has stopped arriving.
    EstimateUnusable,
    /// The allocator flies without a rotor or a tilt it has found failed.
    ActuatorFailed,
    /// A process the commander depends on reports `Degraded`, or its health stopped.
    ProcessUnhealthy,
    /// An operator's command.
    Commanded,
    /// Offboard: the ground station's setpoint stream stopped.
    OffboardLost,
    /// The newest estimate is older than `estimate_max_age_s` (the estimator or the machine
    /// stalled): hold until it is fresh again, land blind only once it is `estimate_lost_s` old.
    EstimateStale,
    /// The commander started in the air without a state it could resume from (none kept, or
    /// one too old): it holds where the vehicle is, then lands.
    StateLost,
    /// The operator's emergency stop (`voliro kill`, MAV_CMD_COMPONENT_ARM_DISARM with the
    /// force code): the rotors stop, in the air too. The only zero thrust in the air.
    Killed,
    /// After a flight the vehicle lies on the ground, stopped, tilted over or far below its
    /// setpoint (it fell): disarmed, so that its rotors do not run against the ground.
    Crashed,
}

/// The position controller's output: the force the body must produce.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ForceSetpoint::v8")]
pub struct ForceSetpoint {
    pub header: Header,
    /// Total force on the body, in B, N (gravity compensation included).
    pub force_body_n: [f64; 3],
}

/// The attitude controller's output: the full body wrench. The moment is taken about the centre
/// of the rotor plane, the point the allocation's geometry is written about: the attitude
/// controller has already moved it there from the centre of gravity (the paper's
/// `r_off × F` term).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::WrenchSetpoint::v8")]
pub struct WrenchSetpoint {
    pub header: Header,
    /// In B, N.
    pub force_body_n: [f64; 3],
    /// In B, N m, about the centre of the rotor plane.
    pub moment_body_n_m: [f64; 3],
}

/// The allocator's output: what the twelve actuators must do.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ActuatorCommand::v8")]
pub struct ActuatorCommand {
    pub header: Header,
    /// Rotor speeds, rad/s, in the paper's rotor order 1..6, within [0, n_max].
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    /// Tilt angles about each arm, rad, from the cable-neutral position, within ±2π.
    pub tilt_rad: [f64; ROTOR_COUNT],
    /// The wrench the command actually produces at steady state (after any saturation).
    pub achieved_force_body_n: [f64; 3],
    pub achieved_moment_body_n_m: [f64; 3],
    /// Bit i set: rotor i+1 was limited to n_max.
    pub saturated_rotor_mask: u32,
    /// 1 if the requested wrench could not be produced exactly.
    pub wrench_saturated: u32,
    /// Bit i set: the allocator has found rotor i+1 failed (its measured speed fell below
    /// what a healthy motor can do) or its tilt's angle unknown, and allocates without it; its
    /// speed is commanded 0.
    pub failed_rotor_mask: u32,
    /// Bit i set: tilt i+1 is stuck, faulted or its reading stale, and the allocation treats
    /// it as fixed at its measured angle (the rotor's speed is still used).
    pub fixed_tilt_mask: u32,
    /// The wrench the actuators produce as they were measured this cycle (the measured rotor
    /// speeds and tilts through the rotor model, not the command), about the rotor-plane
    /// centre, in B. What the external-moment observer integrates.
    pub measured_force_body_n: [f64; 3],
    pub measured_moment_body_n_m: [f64; 3],
    /// When the oldest reading it was computed from was taken, ns; 0: no readings.
    pub measured_wrench_stamp_ns: u64,
}

/// The actuators' measured state (from the simulator or the drivers).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ActuatorState::v8")]
pub struct ActuatorState {
    pub header: Header,
    /// When the actuators were read.
    pub measured_stamp_ns: u64,
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    pub tilt_rad: [f64; ROTOR_COUNT],
    pub tilt_rate_rad_s: [f64; ROTOR_COUNT],
}

/// The simulator's true state, for scoring and logging only. No controller may read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::GroundTruth::v8")]
pub struct GroundTruth {
    pub header: Header,
    /// Position of the centre of gravity in W (NED), m.
    pub position_m: [f64; 3],
    pub velocity_m_s: [f64; 3],
    /// `q_wb`, (w, x, y, z).
    pub attitude_q_wxyz: [f64; 4],
    /// In B, rad/s.
    pub body_rate_rad_s: [f64; 3],
    /// The actuators' true state: what the drivers would measure if they were perfect.
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    pub tilt_rad: [f64; ROTOR_COUNT],
    /// 1 while the vehicle rests on the ground.
    pub on_ground: u32,
    /// 1 once the vehicle has hit the ground faster than the configured crash speed.
    pub crashed: u32,
    /// The force of a contact surface (the simulator's wall) on the vehicle, in W, N; zero
    /// without contact or without a contact model.
    pub contact_force_w_n: [f64; 3],
    /// 1 while the vehicle touches the contact surface.
    pub in_contact: u32,
    pub reserved: u32,
}

/// What a process reports about itself, at 10 Hz, on every change and after its first cycle.
/// `header.instance_id` tells two instances of one process apart (a hot-swap runs two).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::Health::v8")]
pub struct Health {
    pub header: Header,
    /// Process name, NUL-padded ASCII.
    pub name: [u8; 32],
    pub pid: u32,
    pub state: HealthState,
    /// Cycles run since start.
    pub cycles: u64,
    /// Times the trigger input missed its deadline.
    pub deadline_misses: u64,
    /// Inputs refused as non-finite or malformed.
    pub rejected_inputs: u64,
    /// Lost messages, counted from sequence gaps.
    pub lost_messages: u64,
    /// Longest time one cycle's compute took, µs.
    pub max_cycle_compute_us: u32,
    /// Whether this instance is the one whose outputs count (see [`InstanceRole`]).
    pub role: InstanceRole,
    /// Trigger samples that arrived but ran no cycle: older than a newer sample when the task
    /// runs only the newest, or answered already by the instance it took over from.
    pub skipped_triggers: u64,
    /// Samples refused because another instance had already answered their cycle, or because
    /// they came from an instance that was superseded.
    pub duplicate_inputs: u64,
    /// The cycle this instance resumed after (the handover state it restored), 0 if it
    /// started from its initial state.
    pub resumed_after_cycle_ns: u64,
    /// Why the state is `Degraded` or `InputRefused`, NUL-padded ASCII; empty otherwise.
    pub detail: [u8; 32],
}

/// An instance's part in its process's output.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::InstanceRole::v8")]
pub enum InstanceRole {
    /// It publishes: the process's outputs are its outputs.
    #[default]
    Active,
    /// A replacement running beside the active instance: it computes every cycle from the
    /// handed-over state and checks its outputs, but publishes none of them.
    Standby,
    /// It has handed control to a replacement and waits for it to take over (or to die, in
    /// which case it takes control back).
    Released,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::HealthState::v8")]
pub enum HealthState {
    #[default]
    Starting,
    Running,
    /// The trigger input is late.
    DeadlineMissed,
    /// Running, but the process works around something of its own it has found wrong (a
    /// sensor or an actuator given up, a fallback flown): `Health.detail` says what.
    Degraded,
    Stopping,
    /// Running, but refusing an input for longer than it can hold over (a setpoint beyond what
    /// the vehicle can do): `Health.detail` says which. The fault is the input's producer's,
    /// not this process's, and not an actuator's. `Degraded` takes precedence when both hold:
    /// an actuator given up outlasts a refusal.
    InputRefused,
}
