use super::*;
use mavlink::dialects::common::*;
use mavlink::{MavHeader, SigningConfig, SigningData};

const KEY: [u8; 32] = [7; 32];

fn settings(signing: bool) -> InboundSettings {
    InboundSettings {
        own_system_id: 1,
        ground_station_system_ids: vec![255],
        mocap_system_ids: vec![200],
        mocap_relay: true,
        mocap_latency_ns: 30_000_000,
        pairing_window_ms: 20,
        signing,
    }
}

fn side(signing: bool) -> InboundSide {
    let data = signing.then(|| SigningConfig::new(KEY, 0, true, false));
    InboundSide::new(settings(signing), data)
}

fn frame(system_id: u8, message: &MavMessage, signing: Option<&SigningData>) -> Vec<u8> {
    let header = MavHeader {
        system_id: system_id.into(),
        component_id: 190,
        sequence: 0,
    };
    let mut bytes = Vec::new();
    mavlink::write_v2_msg_signed(&mut bytes, header, message, signing).unwrap();
    bytes
}

fn position(t_ms: u32, x: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: t_ms,
        x,
        y: 0.0,
        z: -1.5,
        target_system: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        // The position half of a full pose: its yaw comes with the attitude half.
        type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE,
        ..Default::default()
    })
}

/// A position with its yaw, as MAVSDK's `offboard.set_position_ned` sends it (velocity,
/// acceleration and yaw rate ignored).
fn position_with_yaw(t_ms: u32, x: f32, yaw_rad: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: t_ms,
        x,
        y: 0.5,
        z: -1.0,
        yaw: yaw_rad,
        target_system: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: PositionTargetTypemask::from_bits_truncate(0x9F8),
        ..Default::default()
    })
}

fn attitude(t_ms: u32, q: [f32; 4]) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: t_ms,
        q,
        target_system: 1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
        ..Default::default()
    })
}

fn feed(side: &mut InboundSide, now_ns: u64, bytes: &[u8]) -> Vec<Inbound> {
    let mut out = Vec::new();
    side.on_datagram(now_ns, bytes, |e| out.push(e));
    out
}

#[test]
fn two_halves_with_the_same_time_boot_ms_make_one_setpoint() {
    let mut s = side(false);
    assert!(feed(&mut s, 0, &frame(255, &position(100, 1.0), None)).is_empty());
    let out = feed(
        &mut s,
        1,
        &frame(255, &attitude(100, [1.0, 0.0, 0.0, 0.0]), None),
    );
    let [Inbound::Setpoint(t)] = out.as_slice() else {
        panic!("{out:?}")
    };
    assert_eq!(t.position_m, [1.0, 0.0, -1.5]);
    assert_eq!(t.attitude_q_wxyz, [1.0, 0.0, 0.0, 0.0]);
    // Halves too far apart in time_boot_ms stay unpaired, and expire counted.
    feed(&mut s, 2, &frame(255, &position(200, 1.0), None));
    assert!(feed(
        &mut s,
        3,
        &frame(255, &attitude(260, [1.0, 0.0, 0.0, 0.0]), None)
    )
    .is_empty());
    s.expire(1_000_000_000);
    assert_eq!(s.counters().unpaired, 2);
    assert_eq!(s.counters().setpoints, 1);
}

#[test]
fn a_position_with_its_yaw_is_a_level_setpoint_by_itself() {
    let mut s = side(false);
    let yaw = std::f32::consts::FRAC_PI_2;
    let out = feed(
        &mut s,
        0,
        &frame(255, &position_with_yaw(40, 0.5, yaw), None),
    );
    let [Inbound::Setpoint(t)] = out.as_slice() else {
        panic!("{out:?}")
    };
    assert_eq!(t.position_m, [0.5, 0.5, -1.0]);
    assert_eq!(t.time_boot_ms, 40);
    // Level, nose east: body x along W's y, body z down.
    let q = t.attitude_q_wxyz;
    let q = UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]));
    let nose = q * Vector3::x();
    let down = q * Vector3::z();
    assert!((nose - Vector3::y()).norm() < 1e-6, "{nose}");
    assert!((down - Vector3::z()).norm() < 1e-6, "{down}");
    // With velocity feed-forward as well (set_position_velocity_ned): still a setpoint.
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut p) = position_with_yaw(60, 0.5, 0.0) else {
        unreachable!()
    };
    p.type_mask = PositionTargetTypemask::from_bits_truncate(0x9C0);
    p.vx = 0.2;
    let out = feed(
        &mut s,
        1,
        &frame(255, &MavMessage::SET_POSITION_TARGET_LOCAL_NED(p), None),
    );
    assert!(matches!(out.as_slice(), [Inbound::Setpoint(_)]), "{out:?}");
    // A NaN yaw is malformed, not level at some yaw.
    assert!(feed(
        &mut s,
        2,
        &frame(255, &position_with_yaw(80, 0.5, f32::NAN), None)
    )
    .is_empty());
    assert_eq!(s.counters().malformed, 1);
    assert_eq!(s.counters().setpoints, 2);
    assert_eq!(s.counters().unpaired, 0);
}

#[test]
fn nan_garbage_foreign_and_unsupported_are_refused_and_counted() {
    let mut s = side(false);
    assert!(feed(&mut s, 0, &frame(255, &position(1, f32::NAN), None)).is_empty());
    assert!(feed(
        &mut s,
        0,
        &frame(255, &attitude(1, [0.5, 0.0, 0.0, 0.0]), None)
    )
    .is_empty());
    assert_eq!(s.counters().malformed, 2);
    assert!(feed(&mut s, 0, b"\xfd\x09garbage that is no frame at all").is_empty());
    assert_eq!(s.counters().garbage_datagrams, 1);
    assert!(feed(&mut s, 0, &frame(42, &position(1, 1.0), None)).is_empty());
    assert_eq!(s.counters().foreign_system, 1);
    let MavMessage::SET_POSITION_TARGET_LOCAL_NED(mut p) = position(1, 1.0) else {
        unreachable!()
    };
    p.coordinate_frame = MavFrame::MAV_FRAME_BODY_FRD;
    let body = MavMessage::SET_POSITION_TARGET_LOCAL_NED(p);
    assert!(feed(&mut s, 0, &frame(255, &body, None)).is_empty());
    assert_eq!(s.counters().unsupported_setpoint, 1);
    assert_eq!(s.counters().setpoints, 0);
}

#[test]
fn with_a_key_only_validly_signed_frames_count() {
    let mut s = side(true);
    let ours = SigningData::from_config(SigningConfig::new(KEY, 0, true, false));
    let theirs = SigningData::from_config(SigningConfig::new([8; 32], 0, true, false));
    feed(&mut s, 0, &frame(255, &position(5, 1.0), None));
    feed(
        &mut s,
        0,
        &frame(255, &attitude(5, [1.0, 0.0, 0.0, 0.0]), None),
    );
    assert_eq!(s.counters().unsigned, 2);
    feed(&mut s, 0, &frame(255, &position(6, 1.0), Some(&theirs)));
    assert_eq!(s.counters().bad_signature, 1);
    feed(&mut s, 0, &frame(255, &position(7, 1.0), Some(&ours)));
    let out = feed(
        &mut s,
        0,
        &frame(255, &attitude(7, [1.0, 0.0, 0.0, 0.0]), Some(&ours)),
    );
    assert!(matches!(out.as_slice(), [Inbound::Setpoint(_)]), "{out:?}");
    // A replayed frame (the same signature timestamp) is refused.
    let signed = frame(255, &position(8, 1.0), Some(&ours));
    feed(&mut s, 0, &signed);
    feed(&mut s, 0, &signed);
    assert_eq!(s.counters().bad_signature, 2);
}

#[test]
fn commands_map_or_are_unsupported() {
    let mut s = side(false);
    let command = |command, param1| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1,
            target_system: 1,
            ..Default::default()
        })
    };
    let kinds: Vec<_> = [
        command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
        command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
        command(MavCmd::MAV_CMD_NAV_LAND, 0.0),
        command(MavCmd::MAV_CMD_NAV_GUIDED_ENABLE, 1.0),
        command(MavCmd::MAV_CMD_INJECT_FAILURE, 0.0),
    ]
    .iter()
    .flat_map(|m| feed(&mut s, 0, &frame(255, m, None)))
    .map(|e| match e {
        Inbound::Command(c) => c.kind,
        other => panic!("{other:?}"),
    })
    .collect();
    assert_eq!(
        kinds,
        [
            Some(GcsCommandKind::Arm),
            Some(GcsCommandKind::Disarm),
            Some(GcsCommandKind::Land),
            Some(GcsCommandKind::OffboardStart),
            None
        ]
    );
}

/// COMMAND_INT carries the same commands (MAVSDK and QGroundControl send some so), PX4's
/// DO_SET_MODE reads back into the operator's commands, and a take-off without a height (NaN,
/// MAVSDK's) or by mode climbs to the configured one.
#[test]
fn command_int_and_px4_modes_map_as_command_long_does() {
    let mut s = side(false);
    let int = |command, params: [f32; 4], z: f32| {
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            z,
            target_system: 1,
            frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        })
    };
    let long = |command, params: [f32; 7]| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param7: params[6],
            target_system: 1,
            ..Default::default()
        })
    };
    let requests: Vec<CommandRequest> = [
        int(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
        ),
        int(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0, 0.0, 0.0], 0.0),
        long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
        ),
        long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
        int(MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 4], 1.5),
        long(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]),
        long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        ),
        long(MavCmd::MAV_CMD_DO_REPOSITION, [0.0; 7]),
    ]
    .iter()
    .flat_map(|m| feed(&mut s, 0, &frame(255, m, None)))
    .map(|e| match e {
        Inbound::Command(c) => c,
        other => panic!("{other:?}"),
    })
    .collect();
    let kinds: Vec<_> = requests.iter().map(|r| r.kind).collect();
    assert_eq!(
        kinds,
        [
            Some(GcsCommandKind::Arm),
            Some(GcsCommandKind::OffboardStart),
            Some(GcsCommandKind::Hold),
            None,
            Some(GcsCommandKind::Takeoff),
            Some(GcsCommandKind::Takeoff),
            Some(GcsCommandKind::Takeoff),
            None,
        ]
    );
    let heights: Vec<f64> = requests[4..7]
        .iter()
        .map(|r| command_args(r, 1.0).0)
        .collect();
    assert_eq!(heights, [1.5, 1.0, 1.0]);
    assert_eq!(
        unsupported_reason(&requests[3]),
        "MANUAL is not a mode of this vehicle"
    );
    assert_eq!(
        unsupported_reason(&requests[7]),
        "MAV_CMD_DO_REPOSITION is not supported"
    );
    assert_eq!(s.counters().commands, 8);
}

/// A ground station's TIMESYNC and PING requests are passed on for an answer; answers to
/// someone else's requests (tc1 set, a PING addressed to a system) are not.
#[test]
#[allow(deprecated)]
fn timesync_and_ping_requests_are_answered_not_answers() {
    let mut s = side(false);
    let request = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 42,
        ..Default::default()
    });
    let answer = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 7,
        ts1: 42,
        ..Default::default()
    });
    let ping = MavMessage::PING(PING_DATA {
        time_usec: 99,
        seq: 3,
        target_system: 0,
        target_component: 0,
    });
    let pong = MavMessage::PING(PING_DATA {
        time_usec: 99,
        seq: 3,
        target_system: 255,
        target_component: 190,
    });
    let out: Vec<_> = [request, answer, ping, pong]
        .iter()
        .flat_map(|m| feed(&mut s, 0, &frame(255, m, None)))
        .collect();
    assert_eq!(
        out,
        [
            Inbound::Timesync {
                ts1: 42,
                system_id: 255,
                component_id: 190
            },
            Inbound::Ping {
                seq: 3,
                time_usec: 99,
                system_id: 255,
                component_id: 190
            }
        ]
    );
}

#[test]
fn mocap_is_stamped_at_arrival_minus_the_latency() {
    let mut s = side(false);
    let m = MavMessage::ATT_POS_MOCAP(ATT_POS_MOCAP_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        x: 1.0,
        y: 2.0,
        z: -3.0,
        ..Default::default()
    });
    let out = feed(&mut s, 1_000_000_000, &frame(200, &m, None));
    let [Inbound::Mocap {
        pose,
        capture_stamp_ns,
    }] = out.as_slice()
    else {
        panic!("{out:?}")
    };
    assert_eq!(*capture_stamp_ns, 970_000_000);
    assert_eq!(pose.position_m, Vector3::new(1.0, 2.0, -3.0));
    // A ground station is not a relay.
    assert!(feed(&mut s, 0, &frame(255, &m, None)).is_empty());
}

#[test]
fn a_command_outside_the_dialect_is_answered_only_for_a_ground_station_and_us() {
    use crate::unknown_command::command_long_of_id;
    let mut s = side(false);
    let out = feed(&mut s, 0, &command_long_of_id(45000, 255, 1));
    let [Inbound::UnknownCommand {
        command: 45000,
        system_id: 255,
        component_id: 190,
    }] = out.as_slice()
    else {
        panic!("{out:?}")
    };
    // Another system's, or for another vehicle: no answer (and nothing else).
    assert!(feed(&mut s, 0, &command_long_of_id(45000, 42, 1)).is_empty());
    assert!(feed(&mut s, 0, &command_long_of_id(45000, 255, 9)).is_empty());
    // With a key, an unsigned one is not answered either.
    let mut signed = side(true);
    assert!(feed(&mut signed, 0, &command_long_of_id(45000, 255, 1)).is_empty());
    assert_eq!(s.counters().unknown_commands, 1);
    // Each counted once, as the decoder's parse error, never as garbage.
    assert_eq!(s.decode_counters().parse_errors, 3);
    assert_eq!(s.counters().garbage_datagrams, 0);
}
