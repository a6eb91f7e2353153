//! The contract's own guard. iceoryx2 checks a payload's type name, size and alignment when a
//! process opens a service, and nothing else: a field moved within the same size would be read
//! as another field. So every type name must carry [`INTERFACE_VERSION`], and every layout
//! (size, alignment, each field's offset) must match the table recorded for that version in
//! `tests/layout-v<INTERFACE_VERSION>.txt`. Changing a message means bumping the version and
//! recording the new table (`VOLIRO_RECORD_LAYOUT=1 cargo test -p voliro-interfaces`), which
//! every process of the old revision then refuses to open.

use voliro_interfaces::*;

/// One payload type's name and layout, as a line of the table.
fn describe<T: ZeroCopySend>(
    size: usize,
    align: usize,
    fields: &[(&str, usize)],
) -> (String, String) {
    // SAFETY: type_name has no preconditions; it is `unsafe` only to be implemented.
    let name = unsafe { <T as ZeroCopySend>::type_name() }.to_string();
    let fields: Vec<String> = fields.iter().map(|(f, o)| format!("{f}@{o}")).collect();
    let line = format!("{name} size={size} align={align} {}", fields.join(" "));
    (name, line.trim_end().to_string())
}

macro_rules! layout {
    ($ty:ident { $($field:ident),* $(,)? }) => {
        describe::<$ty>(
            core::mem::size_of::<$ty>(),
            core::mem::align_of::<$ty>(),
            &[$((stringify!($field), core::mem::offset_of!($ty, $field))),*],
        )
    };
    ($ty:ident) => {
        describe::<$ty>(core::mem::size_of::<$ty>(), core::mem::align_of::<$ty>(), &[])
    };
}

fn every_payload() -> Vec<(String, String)> {
    vec![
        layout!(AllocatorState {
            header,
            has_command,
            reserved,
            rotor_speed_rad_s,
            tilt_rad,
            monitor_cycle_ns,
            previous_tilt_rad,
            has_previous_tilt,
            failed_rotor_mask,
            stuck_tilt_mask,
            held_tilt_mask,
            lost_tilt_mask,
            reserved2,
            speed_floor_rad_s,
            speed_deficit_since_ns,
            speed_judged_stamp_ns,
            floor_history_rad_s,
            floor_history_stamp_ns,
            floor_head,
            reserved3,
            tilt_lag_bound_rad,
            tilt_off_since_ns,
            tilt_clear_since_ns
        }),
        layout!(FaultParam { key, value }),
        layout!(FaultAction),
        layout!(FaultRequest {
            header,
            fault_id,
            action,
            param_count,
            target,
            kind,
            duration_ns,
            params
        }),
        layout!(FaultState),
        layout!(FaultStatus {
            header,
            fault_id,
            state,
            applied_by_pid,
            target,
            kind,
            start_cycle_ns,
            end_cycle_ns,
            reason
        }),
        layout!(OffboardSetpoint {
            header,
            source_time_boot_ms,
            source_system_id,
            position_m,
            attitude_q_wxyz
        }),
        layout!(GcsCommandKind),
        layout!(GcsCommand {
            header,
            command_id,
            kind,
            source_system_id,
            altitude_m,
            force,
            reserved
        }),
        layout!(GcsCommandResult),
        layout!(CommanderStatus {
            header,
            command_id,
            command_result,
            command_instance_id,
            offboard_accepted,
            offboard_refused_malformed,
            offboard_refused_outside_fence,
            command_reason,
            prearm_ok,
            armed,
            in_air,
            phase,
            prearm_failure,
            home_position_m,
            home_set,
            reserved
        }),
        layout!(Header {
            stamp_ns,
            cycle_stamp_ns,
            seq,
            instance_id,
            epoch
        }),
        layout!(ImuSample {
            header,
            sample_stamp_ns,
            gyro_rad_s,
            accel_m_s2
        }),
        layout!(MocapPose {
            header,
            capture_stamp_ns,
            position_m,
            attitude_q_wxyz
        }),
        layout!(EstimatorStatus),
        layout!(StateEstimate {
            header,
            status,
            reserved,
            position_m,
            velocity_m_s,
            attitude_q_wxyz,
            body_rate_rad_s,
            gyro_bias_rad_s,
            accel_bias_m_s2,
            covariance_diagonal,
            mocap_fused_count,
            mocap_rejected_count,
            imu_refused_count,
            mocap_position_std_m,
            mocap_attitude_std_rad,
            last_fused_capture_ns,
            propagated_stamp_ns
        }),
        layout!(PoseSetpoint {
            header,
            position_m,
            velocity_m_s,
            acceleration_m_s2,
            attitude_q_wxyz,
            body_rate_rad_s,
            scored,
            finished,
            phase,
            failsafe,
            armed,
            in_air,
            contact_normal_w,
            contact_force_n
        }),
        layout!(FlightPhase),
        layout!(FailsafeCause),
        layout!(ForceSetpoint {
            header,
            force_body_n
        }),
        layout!(WrenchSetpoint {
            header,
            force_body_n,
            moment_body_n_m
        }),
        layout!(ActuatorCommand {
            header,
            rotor_speed_rad_s,
            tilt_rad,
            achieved_force_body_n,
            achieved_moment_body_n_m,
            saturated_rotor_mask,
            wrench_saturated,
            failed_rotor_mask,
            fixed_tilt_mask,
            measured_force_body_n,
            measured_moment_body_n_m,
            measured_wrench_stamp_ns
        }),
        layout!(ActuatorState {
            header,
            measured_stamp_ns,
            rotor_speed_rad_s,
            tilt_rad,
            tilt_rate_rad_s
        }),
        layout!(GroundTruth {
            header,
            position_m,
            velocity_m_s,
            attitude_q_wxyz,
            body_rate_rad_s,
            rotor_speed_rad_s,
            tilt_rad,
            on_ground,
            crashed,
            contact_force_w_n,
            in_contact,
            reserved
        }),
        layout!(Health {
            header,
            name,
            pid,
            state,
            cycles,
            deadline_misses,
            rejected_inputs,
            lost_messages,
            max_cycle_compute_us,
            role,
            skipped_triggers,
            duplicate_inputs,
            resumed_after_cycle_ns,
            detail
        }),
        layout!(InstanceRole),
        layout!(HealthState),
        layout!(DriveFault),
        layout!(TiltState {
            header,
            tilt_rad,
            read_stamp_ns,
            fault,
            budget_command_rate_hz,
            achieved_command_rate_hz,
            refused_commands
        }),
        layout!(EscStatus {
            header,
            armed,
            link_alive,
            failsafe,
            reserved,
            output,
            dropped_frames,
            heartbeat_age_ms,
            rotor_speed_rad_s,
            rotor_speed_stamp_ns
        }),
        layout!(HandoverKind),
        layout!(HandoverMessage {
            header,
            process,
            kind,
            to_instance_id,
            sender_pid,
            epoch,
            cycle_stamp_ns,
            reason
        }),
        layout!(PositionControlState {
            header,
            integral_m_s2,
            last_stamp_ns,
            known_attitude_q_wxyz,
            has_last_stamp,
            has_known_attitude,
            observer_integral_n_s,
            external_force_w_n,
            last_force_w_n,
            contact_disturbance_n,
            has_observer,
            has_contact_disturbance
        }),
        layout!(CommanderState {
            header,
            stack_start_ns,
            mission_origin_ns,
            held_mission_s,
            phase_start_ns,
            touchdown_since_ns,
            pose_position_m,
            pose_attitude_q_wxyz,
            armed_position_m,
            phase,
            failsafe,
            armed,
            in_air,
            finished,
            has_stack_start,
            has_touchdown_since,
            flown,
            takeoff_target_z_m
        }),
        layout!(CycleOnlyState { header }),
        layout!(AttitudeControlState {
            header,
            observer_integral_n_m_s,
            external_moment_n_m,
            last_moment_n_m,
            last_body_rate_rad_s,
            last_stamp_ns,
            has_observer,
            reserved
        }),
        layout!(ImuReadingState {
            stamp_ns,
            gyro_rad_s,
            accel_m_s2,
            valid,
            reserved
        }),
        layout!(EstimatorState {
            header,
            mode,
            consecutive_rejections,
            stamp_ns,
            nominal,
            covariance,
            state_last_imu,
            latest_imu,
            noise_previous,
            noise_gyro_psd,
            noise_accel_psd,
            noise_weight,
            last_fused_capture_ns,
            has_last_fused_capture,
            imu_trust_count,
            timeout_reference_ns,
            fused_count,
            rejected_count,
            refused_imu_count,
            acquired_poses,
            imu_outage_flags,
            imu_outage_since_ns,
            uncorrected_since_ns,
            mocap_position_innovations,
            mocap_attitude_innovations,
            mocap_position_innovation_count,
            mocap_attitude_innovation_count,
            bias_prior,
            bias_prior_covariance,
            has_bias_prior,
            reserved2,
            slide_offset
        }),
        layout!(SupervisorRequestKind),
        layout!(SupervisorRequest {
            header,
            request_id,
            kind,
            reserved,
            process,
            binary,
            config_dir
        }),
        layout!(SupervisorEventKind),
        layout!(SupervisorEvent {
            header,
            request_id,
            kind,
            instance_id,
            process,
            pid,
            previous_pid,
            exit_code,
            signal,
            latency_us,
            detail
        }),
        layout!(ProcessRunState),
        layout!(ProcessStatus {
            name,
            pid,
            active_instance_id,
            restarts,
            state,
            health,
            reserved,
            cycles
        }),
        layout!(StackStatus {
            header,
            supervisor_pid,
            count,
            processes
        }),
        layout!(LockstepPhase),
        layout!(LockstepControl {
            header,
            phase,
            reserved,
            cycle_stamp_ns
        }),
    ]
}

#[test]
fn every_type_name_carries_the_interface_version() {
    let suffix = format!("::v{INTERFACE_VERSION}");
    for (name, _) in every_payload() {
        assert!(
            name.starts_with("voliro::") && name.ends_with(&suffix),
            "type name {name:?} does not end in {suffix:?}: derive it from INTERFACE_VERSION"
        );
    }
}

#[test]
fn every_layout_matches_the_table_recorded_for_this_version() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("tests/layout-v{INTERFACE_VERSION}.txt"));
    let table: Vec<String> = every_payload().into_iter().map(|(_, line)| line).collect();
    let text = table.join("\n") + "\n";
    if std::env::var_os("VOLIRO_RECORD_LAYOUT").is_some() {
        std::fs::write(&path, &text).unwrap();
    }
    let recorded = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e}. A new INTERFACE_VERSION needs its layout table: \
             VOLIRO_RECORD_LAYOUT=1 cargo test -p voliro-interfaces",
            path.display()
        )
    });
    for (line, expected) in table.iter().zip(recorded.lines()) {
        assert_eq!(
            line, expected,
            "a payload's layout changed without a new INTERFACE_VERSION: bump it, then record \
             the table (VOLIRO_RECORD_LAYOUT=1)"
        );
    }
    assert_eq!(
        table.len(),
        recorded.lines().count(),
        "payload types added or removed"
    );
}

#[test]
fn every_service_name_carries_namespace_and_version() {
    assert_eq!(
        IMU.service_name("ns"),
        format!("voliro/v{INTERFACE_VERSION}/ns/sensors/imu")
    );
    assert_eq!(
        POSITION_CONTROL_STATE.service_name("ns"),
        format!("voliro/v{INTERFACE_VERSION}/ns/handover/position-control")
    );
}
