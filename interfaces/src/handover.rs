//! Hot-swap and restart: the handover protocol's messages, and the state each swappable process
//! hands to its successor.
//!
//! Every swappable process publishes its internal state, stamped with the cycle it follows, on
//! its state topic (`handover/<process>`, e.g. [`crate::POSITION_CONTROL_STATE`]) at the end of
//! every cycle. The supervisor keeps the newest one, so the state outlives the process: a
//! restarted instance resumes from the dead one's last cycle. (An iceoryx2 blackboard would
//! keep it too, but a killed writer leaves its entry locked: iceoryx2 0.10 releases an entry's
//! producer only when the handle is dropped, and dead-node cleanup does not.) A replacement
//! takes the running instance's state at a cycle boundary; the protocol between the two
//! instances of a swap runs on [`crate::HANDOVER`]:
//!
//! 1. the new instance restores the state, announces itself (`Standby`) and computes every
//!    cycle beside the active one without publishing, checking each output (`ShadowOk`);
//! 2. after its shadow cycles it asks for control (`Request`);
//! 3. the active instance, at the top of its next cycle, answers no more: it leaves the
//!    state of its last answered cycle k on its state topic and says so (`Released`, k);
//! 4. the new instance restores k, answers k+1 onwards, and says so (`TookOver`); the old one
//!    exits. If the new one dies or stays silent instead, the old one takes control back
//!    (`Reclaimed`). A new instance that cannot take the state, or computes a bad output in
//!    its shadow cycles, says why (`Abort`) and exits; the old one never stopped.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{FailsafeCause, FlightPhase, Header};
use crate::ROTOR_COUNT;

/// What one handover message says.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::HandoverKind::v8")]
pub enum HandoverKind {
    /// A new instance has restored the state of `cycle_stamp_ns` and runs in shadow.
    #[default]
    Standby,
    /// The new instance's shadow output for `cycle_stamp_ns` passed its checks.
    ShadowOk,
    /// The new instance could not compute `cycle_stamp_ns` in shadow (no state of the cycle
    /// before it yet): not a verdict, but the active instance need not wait for one.
    ShadowSkipped,
    /// The new instance's shadow cycles are done (the last one `cycle_stamp_ns`): it asks the
    /// active instance for control.
    Request,
    /// The active instance answered up to `cycle_stamp_ns` and will answer nothing later; the
    /// state topic's newest sample is its state after that cycle.
    Released,
    /// The new instance answered `cycle_stamp_ns`, its first cycle: the swap is done.
    TookOver,
    /// The new instance gives up (`reason`); the active instance keeps control.
    Abort,
    /// The old instance took control back after `cycle_stamp_ns` (the new one died or went
    /// silent after the release).
    Reclaimed,
}

/// One step of the handover protocol, on [`HANDOVER`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::HandoverMessage::v8")]
pub struct HandoverMessage {
    pub header: Header,
    /// The process both instances are of, NUL-padded ASCII.
    pub process: [u8; 32],
    pub kind: HandoverKind,
    /// The instance the message is addressed to (0: any instance of `process`).
    pub to_instance_id: u32,
    /// The sender's process id, so that the peer can tell whether it is still alive.
    pub sender_pid: u32,
    /// The control epoch the sender holds (`voliro_runtime::fence`): on `Released`, the one a
    /// takeover must take control from.
    pub epoch: u32,
    pub cycle_stamp_ns: u64,
    /// Why (`Abort`, `Reclaimed`), NUL-padded UTF-8.
    pub reason: [u8; 128],
}

impl Default for HandoverMessage {
    fn default() -> Self {
        Self {
            header: Header::default(),
            process: [0; 32],
            kind: HandoverKind::default(),
            to_instance_id: 0,
            sender_pid: 0,
            epoch: 0,
            cycle_stamp_ns: 0,
            reason: [0; 128],
        }
    }
}

/// The position controller's state: its integrator, the stamp its `dt` counts from, and the
/// last attitude it knew.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::PositionControlState::v8")]
pub struct PositionControlState {
    /// `cycle_stamp_ns`: the cycle this state follows (0: never written).
    pub header: Header,
    /// The integral term per world axis, m/s².
    pub integral_m_s2: [f64; 3],
    /// Stamp of the estimate the integral was last advanced at, ns; valid if `has_last_stamp`.
    pub last_stamp_ns: u64,
    /// The last attitude of a usable estimate, `q_wb` (w, x, y, z): what a blind descent
    /// lifts in; valid if `has_known_attitude`.
    pub known_attitude_q_wxyz: [f64; 4],
    pub has_last_stamp: u32,
    pub has_known_attitude: u32,
    /// The external-force observer (position-control.toml): its momentum integral, N s, its
    /// estimate, N, and the force commanded last cycle, N, all in W; valid if
    /// `has_observer`.
    pub observer_integral_n_s: [f64; 3],
    pub external_force_w_n: [f64; 3],
    pub last_force_w_n: [f64; 3],
    /// The external force along the contact normal when force control began, N; valid if
    /// `has_contact_disturbance`.
    pub contact_disturbance_n: f64,
    pub has_observer: u32,
    pub has_contact_disturbance: u32,
}

/// The commander's state: its flight state machine (phase, mission clock, held pose, land
/// detector), so that a successor neither restarts the mission nor forgets a failsafe.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::CommanderState::v8")]
pub struct CommanderState {
    pub header: Header,
    /// Stack time of the first cycle, ns; valid if `has_stack_start`.
    pub stack_start_ns: u64,
    /// Stack time at which mission time 0 lies, ns.
    pub mission_origin_ns: u64,
    /// Mission time at which the current hold began, s.
    pub held_mission_s: f64,
    /// When the current phase began, ns.
    pub phase_start_ns: u64,
    /// Since when the touchdown conditions hold, ns; valid if `has_touchdown_since`.
    pub touchdown_since_ns: u64,
    /// The pose held, or where the landing began: W (NED), m, and `q_wb` (w, x, y, z).
    pub pose_position_m: [f64; 3],
    pub pose_attitude_q_wxyz: [f64; 4],
    /// Where the vehicle armed, W (NED), m.
    pub armed_position_m: [f64; 3],
    pub phase: FlightPhase,
    pub failsafe: FailsafeCause,
    pub armed: u32,
    pub in_air: u32,
    pub finished: u32,
    pub has_stack_start: u32,
    pub has_touchdown_since: u32,
    /// 1 once the vehicle has left the ground since it armed: only such a flight can be
    /// `finished`.
    pub flown: u32,
    /// `Takeoff`: the height the climb ends at, W (NED) z, m.
    pub takeoff_target_z_m: f64,
}

/// The state of a stage that keeps nothing between cycles (attitude control): only the cycle
/// it last answered, so that a successor neither answers it again nor skips the next.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::CycleOnlyState::v8")]
pub struct CycleOnlyState {
    pub header: Header,
}

/// The attitude controller's state: its external-moment observer (attitude-control.toml), so
/// that a successor estimates on from where it left off. All in B.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::AttitudeControlState::v8")]
pub struct AttitudeControlState {
    pub header: Header,
    /// The observer's angular-momentum integral, N m s.
    pub observer_integral_n_m_s: [f64; 3],
    /// Its estimate of the external moment about the CoG, N m.
    pub external_moment_n_m: [f64; 3],
    /// The moment about the CoG commanded last cycle, N m.
    pub last_moment_n_m: [f64; 3],
    /// The body rate of the last estimate, rad/s.
    pub last_body_rate_rad_s: [f64; 3],
    /// The estimate stamp the observer last advanced at, ns.
    pub last_stamp_ns: u64,
    /// 1 while the observer runs (in the air); the fields above are valid.
    pub has_observer: u32,
    pub reserved: u32,
}

/// Cycles of the rotor-speed floor the allocator keeps, so that a speed measured up to this
/// many cycles ago (ESC telemetry is late) is judged against the floor of its own instant.
pub const ALLOCATOR_FLOOR_HISTORY: usize = 64;

/// The allocator's state: the command it sent last, which it holds for a cycle whose wrench it
/// must refuse, and its actuator-fault detection (what it has found failed, and the bounds and
/// timers it judges the measurements with), so that a successor judges exactly as it would
/// have. Stamps are on the stack clock, ns; `u64::MAX` means "none".
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::AllocatorState::v8")]
pub struct AllocatorState {
    pub header: Header,
    /// 0: no command sent yet.
    pub has_command: u32,
    pub reserved: u32,
    pub rotor_speed_rad_s: [f64; ROTOR_COUNT],
    pub tilt_rad: [f64; ROTOR_COUNT],
    /// The cycle the detection last ran for; `u64::MAX`: not yet.
    pub monitor_cycle_ns: u64,
    /// The tilt command of the cycle before the last, rad (the last is `tilt_rad`).
    pub previous_tilt_rad: [f64; ROTOR_COUNT],
    /// 1 once `previous_tilt_rad` holds a command.
    pub has_previous_tilt: u32,
    /// Bit i: rotor i+1 found failed (latched).
    pub failed_rotor_mask: u32,
    /// Bit i: tilt i+1 found stuck (latched).
    pub stuck_tilt_mask: u32,
    /// Bit i: tilt i+1 held at its reading for a fault flag or a stale reading.
    pub held_tilt_mask: u32,
    /// Bit i: tilt i+1's angle unknown (non-finite, beyond the travel, needs homing).
    pub lost_tilt_mask: u32,
    pub reserved2: u32,
    /// The slowest speed a healthy rotor could have now, rad/s.
    pub speed_floor_rad_s: [f64; ROTOR_COUNT],
    /// Since when each rotor's measured speed has been below its floor, ns.
    pub speed_deficit_since_ns: [u64; ROTOR_COUNT],
    /// The newest rotor-speed measurement judged, ns.
    pub speed_judged_stamp_ns: u64,
    /// Ring of the floor at the last cycles, and their stamps; `floor_head` is the next slot.
    pub floor_history_rad_s: [[f64; ROTOR_COUNT]; ALLOCATOR_FLOOR_HISTORY],
    pub floor_history_stamp_ns: [u64; ALLOCATOR_FLOOR_HISTORY],
    pub floor_head: u32,
    pub reserved3: u32,
    /// How far a healthy tilt may be from its command now, rad.
    pub tilt_lag_bound_rad: [f64; ROTOR_COUNT],
    /// Since when each tilt has been farther from its command than the bound, ns.
    pub tilt_off_since_ns: [u64; ROTOR_COUNT],
    /// Since when each held or lost tilt has been healthy again, ns.
    pub tilt_clear_since_ns: [u64; ROTOR_COUNT],
}

impl Default for AllocatorState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            has_command: 0,
            reserved: 0,
            rotor_speed_rad_s: [0.0; ROTOR_COUNT],
            tilt_rad: [0.0; ROTOR_COUNT],
            monitor_cycle_ns: u64::MAX,
            previous_tilt_rad: [0.0; ROTOR_COUNT],
            has_previous_tilt: 0,
            failed_rotor_mask: 0,
            stuck_tilt_mask: 0,
            held_tilt_mask: 0,
            lost_tilt_mask: 0,
            reserved2: 0,
            speed_floor_rad_s: [0.0; ROTOR_COUNT],
            speed_deficit_since_ns: [u64::MAX; ROTOR_COUNT],
            speed_judged_stamp_ns: u64::MAX,
            floor_history_rad_s: [[0.0; ROTOR_COUNT]; ALLOCATOR_FLOOR_HISTORY],
            floor_history_stamp_ns: [u64::MAX; ALLOCATOR_FLOOR_HISTORY],
            floor_head: 0,
            reserved3: 0,
            tilt_lag_bound_rad: [0.0; ROTOR_COUNT],
            tilt_off_since_ns: [u64::MAX; ROTOR_COUNT],
            tilt_clear_since_ns: [u64::MAX; ROTOR_COUNT],
        }
    }
}

/// One IMU reading inside the estimator's state.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ImuReadingState::v8")]
pub struct ImuReadingState {
    pub stamp_ns: u64,
    pub gyro_rad_s: [f64; 3],
    pub accel_m_s2: [f64; 3],
    /// 0: no reading.
    pub valid: u32,
    pub reserved: u32,
}

/// The estimator's state: the newest filter state with its full covariance, the IMU noise it
/// has measured, and its bookkeeping. The older states of its latency buffer are not part of
/// it (0.5 s of them would be ~1 MB a cycle): a successor's buffer starts at the handed-over
/// state, so a pose captured before it is fused at that state instead.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::EstimatorState::v8")]
pub struct EstimatorState {
    pub header: Header,
    /// 0 initializing, 1 running, 2 fault, 3 acquiring (a candidate filter, gated
    /// re-initialisation), 4 IMU lost.
    pub mode: u32,
    pub consecutive_rejections: u32,
    /// Stamp of the filter state, ns.
    pub stamp_ns: u64,
    /// p (3), v (3), q_wb (w, x, y, z), gyro bias (3), accel bias (3).
    pub nominal: [f64; 16],
    /// The 15×15 error-state covariance, row-major.
    pub covariance: [f64; 225],
    /// The reading the filter state was propagated with last.
    pub state_last_imu: ImuReadingState,
    /// The newest accepted reading.
    pub latest_imu: ImuReadingState,
    /// The noise monitor's last two readings and its averaged PSDs.
    pub noise_previous: [ImuReadingState; 2],
    pub noise_gyro_psd: [f64; 3],
    pub noise_accel_psd: [f64; 3],
    pub noise_weight: f64,
    pub last_fused_capture_ns: u64,
    pub has_last_fused_capture: u32,
    /// The IMU's trust after a refusal (`imu_trust`): 0 trusted, else 1 + the in-range samples
    /// in a row since the last refused one.
    pub imu_trust_count: u32,
    pub timeout_reference_ns: u64,
    pub fused_count: u64,
    pub rejected_count: u64,
    /// IMU samples refused so far.
    pub refused_imu_count: u64,
    /// Poses in a row the candidate filter has taken (mode 3).
    pub acquired_poses: u32,
    /// Bit 0: an IMU outage is going on (`imu_outage_since_ns` valid); bit 1: an outage was
    /// bridged and no pose captured after it (`uncorrected_since_ns`) is fused yet.
    pub imu_outage_flags: u32,
    /// The last good IMU sample's stamp before the outage, ns.
    pub imu_outage_since_ns: u64,
    /// The end of the bridged outage, ns.
    pub uncorrected_since_ns: u64,
    /// The mocap noise measurement's windows, oldest first: per pose the mean squared
    /// innovation per axis and the part the state covariance predicted, 2 values a pose, for
    /// up to 32 poses; position (m²), then attitude (rad²).
    pub mocap_position_innovations: [f64; 64],
    pub mocap_attitude_innovations: [f64; 64],
    /// Poses in those windows.
    pub mocap_position_innovation_count: u32,
    pub mocap_attitude_innovation_count: u32,
    /// The biases of the last state that was tracking before a fault or an IMU loss, and
    /// their 6×6 covariance (row-major, gyro then accelerometer): the prior of every
    /// candidate filter until tracking again; valid if `has_bias_prior`.
    pub bias_prior: [f64; 6],
    pub bias_prior_covariance: [f64; 36],
    pub has_bias_prior: u32,
    pub reserved2: u32,
    /// The offset of the published estimate still being slid in: position (m), velocity (m/s).
    pub slide_offset: [f64; 6],
}

impl Default for EstimatorState {
    fn default() -> Self {
        Self {
            header: Header::default(),
            mode: 0,
            consecutive_rejections: 0,
            stamp_ns: 0,
            nominal: [0.0; 16],
            covariance: [0.0; 225],
            state_last_imu: ImuReadingState::default(),
            latest_imu: ImuReadingState::default(),
            noise_previous: [ImuReadingState::default(); 2],
            noise_gyro_psd: [0.0; 3],
            noise_accel_psd: [0.0; 3],
            noise_weight: 0.0,
            last_fused_capture_ns: 0,
            has_last_fused_capture: 0,
            imu_trust_count: 0,
            timeout_reference_ns: 0,
            fused_count: 0,
            rejected_count: 0,
            refused_imu_count: 0,
            acquired_poses: 0,
            imu_outage_flags: 0,
            imu_outage_since_ns: 0,
            uncorrected_since_ns: 0,
            mocap_position_innovations: [0.0; 64],
            mocap_attitude_innovations: [0.0; 64],
            mocap_position_innovation_count: 0,
            mocap_attitude_innovation_count: 0,
            bias_prior: [0.0; 6],
            bias_prior_covariance: [0.0; 36],
            has_bias_prior: 0,
            reserved2: 0,
            slide_offset: [0.0; 6],
        }
    }
}
