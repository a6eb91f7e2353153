//! The endpoint against a UDP peer that speaks with the ESC bridge's own encoder and decoder:
//! what the real bridge sends is understood, what the endpoint sends the real bridge accepts.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use voliro_esc_bridge::outbound::Outbound;
use voliro_esc_bridge::timesync::FcClock;
use voliro_esc_bridge::{EscBridgeConfig, EscTelemetry, Inbound, ReceiveSide};

use crate::hardware::px4::{parse_mixer_file, PwmLimits};

use super::*;

/// Only a guard against a hang; nothing here is timed.
const GUARD: Duration = Duration::from_secs(10);

const CHANNELS: [u8; 6] = [6, 4, 2, 0, 1, 3];

fn settings() -> FcSettings {
    FcSettings {
        bind: "127.0.0.1:0".parse().unwrap(),
        system_id: 1,
        component_id: 1,
        imu_id: 0,
        control_group: 2,
        output_channel: CHANNELS,
        heartbeat_period: Duration::from_secs(1),
        offboard_loss_timeout: Duration::from_secs(1),
        crystal: FcCrystal {
            start_ns: 0,
            boot_ns: 0,
            drift_ppm: 0.0,
        },
        outputs: Px4Outputs {
            mixers: eight_outputs_in_group(2),
            pwm: LIMITS,
        },
    }
}

const LIMITS: PwmLimits = PwmLimits {
    min_us: 1000,
    max_us: 2000,
    disarmed_us: 900,
};

/// The shipped pass-through mixer, reading group `group` instead of 0.
fn shipped_mixer_in_group(group: u8) -> Vec<crate::hardware::px4::SimpleMixer> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/px4/voliro.main.mix"
    );
    let text = std::fs::read_to_string(path).unwrap();
    parse_mixer_file(&text.replace("S: 0 ", &format!("S: {group} "))).unwrap()
}

/// The shipped mixer in group `group`, with MAIN 7 and 8 passed through too (the tests' channel
/// map uses control 6).
fn eight_outputs_in_group(group: u8) -> Vec<crate::hardware::px4::SimpleMixer> {
    let mut mixers = shipped_mixer_in_group(group);
    let extra = format!(
        "M: 1\nS: {group} 6 10000 10000 0 -10000 10000\nM: 1\nS: {group} 7 10000 10000 0 -10000 10000\n"
    );
    mixers.extend(parse_mixer_file(&extra).unwrap());
    mixers
}

fn side() -> ReceiveSide {
    ReceiveSide::new(1, 1, 191, 0, FcClock::fixed(0))
}

/// The bridge's config with the test's group and channels.
fn bridge_config(group: u8) -> EscBridgeConfig {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/esc-bridge.toml");
    let mut c: EscBridgeConfig = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    c.control_group = group;
    c.output_channel = CHANNELS;
    c
}

fn peer() -> UdpSocket {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    socket
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < GUARD, "hung waiting for {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Receives datagrams and decodes them with the bridge's receive side until `f` accepts one of
/// the events.
fn receive_until(
    socket: &UdpSocket,
    side: &mut ReceiveSide,
    f: impl Fn(&Inbound) -> bool,
) -> Inbound {
    let start = Instant::now();
    let mut buf = [0u8; 512];
    loop {
        assert!(start.elapsed() < GUARD, "hung waiting for a frame");
        let Ok((len, _)) = socket.recv_from(&mut buf) else {
            continue;
        };
        let mut events = Vec::new();
        side.on_datagram(0, &buf[..len], |e| events.push(e));
        if let Some(event) = events.into_iter().find(|e| f(e)) {
            return event;
        }
    }
}

#[test]
fn the_bridges_frames_become_outputs_on_their_channels_and_other_groups_are_ignored() {
    let fc = FcEndpoint::start(settings()).unwrap();
    assert_eq!(
        fc.outputs(Instant::now()),
        None,
        "nothing before the first frame"
    );
    let bridge = peer();
    let throttle = [0.1, 0.2, 0.3, 0.4, 0.5, 0.625];
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.actuator_frame(1234, &throttle), fc.local_addr())
        .unwrap();
    wait_until("the frame", || fc.counters().actuator_frames == 1);
    // Disarmed (its first heartbeat): PWM_DISARMED on every output, the motors stopped.
    assert_eq!(fc.pwm_us(Instant::now()), Some(vec![900; 8]));
    wait_until("the FC armed", || fc.armed());
    let got = fc.outputs(Instant::now()).expect("outputs");
    // Through the mixer to whole µs of PWM: 1 µs is 0.001 of throttle.
    for (g, t) in got.iter().zip(throttle) {
        assert!((g - t).abs() <= 0.0011, "{g} vs {t}");
    }
    // The same controls in group 0 are not for this mixer.
    let mut other = Outbound::new(&bridge_config(0));
    bridge
        .send_to(&other.actuator_frame(1235, &[1.0; 6]), fc.local_addr())
        .unwrap();
    wait_until("the ignored frame", || {
        fc.counters().ignored_actuator_frames == 1
    });
    assert_eq!(fc.outputs(Instant::now()), Some(got));
    // Past the offboard-loss timeout the motors stop.
    assert_eq!(fc.outputs(Instant::now() + Duration::from_secs(2)), None);
    assert_eq!(fc.peer(), Some(bridge.local_addr().unwrap()));
}

#[test]
fn the_bridge_hears_an_armed_heartbeat_and_exact_imu_samples() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    // Nobody to send to yet.
    assert_eq!(fc.send_imu(1, [0.0; 3], [0.0; 3]).unwrap(), Sent::NoPeer);
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.heartbeat_frame(), fc.local_addr())
        .unwrap();
    let mut side = side();
    let hb = receive_until(&bridge, &mut side, |e| {
        matches!(e, Inbound::Heartbeat { .. })
    });
    assert_eq!(hb, Inbound::Heartbeat { armed: false }, "first disarmed");
    let hb = receive_until(&bridge, &mut side, |e| {
        matches!(e, Inbound::Heartbeat { .. })
    });
    assert_eq!(hb, Inbound::Heartbeat { armed: true }, "then armed");

    let gyro = [0.0123f32, -0.5, 3.25];
    let accel = [0.25f32, -0.125, -9.80665];
    assert_eq!(fc.send_imu(2_000_000, gyro, accel).unwrap(), Sent::Sent);
    let Inbound::Imu(reading) = receive_until(&bridge, &mut side, |e| matches!(e, Inbound::Imu(_)))
    else {
        unreachable!()
    };
    assert_eq!(reading.fc_time_usec, 2_000_000);
    for i in 0..3 {
        assert_eq!(reading.gyro_rad_s[i], f64::from(gyro[i]));
        assert_eq!(reading.accel_m_s2[i], f64::from(accel[i]));
    }
    let c = fc.counters();
    assert_eq!((c.imu_sent, c.imu_without_peer), (1, 1));
    // The endpoint's thread counts a heartbeat once its send returned, which may be after the
    // bridge already has it: wait for the count (the guard only keeps a broken build from
    // hanging).
    let guard = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while fc.counters().heartbeats_sent == 0 {
        assert!(std::time::Instant::now() < guard, "no heartbeat counted");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert_eq!(side.counters().dropped_frames(), 0, "every frame was valid");
}

#[test]
fn garbage_neither_finds_a_peer_nor_moves_a_motor() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    let mut garbage: Vec<u8> = (0..300u32).map(|i| (i * 37 % 251) as u8).collect();
    // A start marker with a broken frame behind it.
    garbage.extend([0xFD, 9, 0, 0, 0, 1, 191, 139, 0, 0, 1, 2, 3]);
    bridge.send_to(&garbage, fc.local_addr()).unwrap();
    // Then a valid frame, so that the garbage is known to have been processed.
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.heartbeat_frame(), fc.local_addr())
        .unwrap();
    wait_until("the heartbeat", || fc.counters().other_frames == 1);
    assert_eq!(fc.outputs(Instant::now()), None);
    assert_eq!(fc.counters().actuator_frames, 0);
}

/// The bridge heard: its heartbeat reached the FC, and the FC's first heartbeat came back.
fn heard(fc: &FcEndpoint, bridge: &UdpSocket, side: &mut ReceiveSide) {
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.heartbeat_frame(), fc.local_addr())
        .unwrap();
    receive_until(bridge, side, |e| matches!(e, Inbound::Heartbeat { .. }));
}

#[test]
fn esc_status_goes_out_as_px4_batches_and_the_bridge_reads_the_rotor_speeds() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    let n_max = 1200.0;
    let mut side = side().with_esc_telemetry(EscTelemetry::new(CHANNELS, n_max));
    heard(&fc, &bridge, &mut side);
    // The receive side's clock is fixed here (FC clock = stack clock); the IMU sample shows
    // the stream is up.
    fc.send_imu(1_000, [0.0; 3], [0.0, 0.0, -9.8]).unwrap();
    receive_until(&bridge, &mut side, |e| matches!(e, Inbound::Imu(_)));
    let speeds = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0];
    let rpm = crate::hardware::rig::esc_rpm(&speeds, &CHANNELS.map(usize::from));
    assert_eq!(fc.send_esc_status(3_000, rpm).unwrap(), Sent::Sent);
    let Inbound::RotorSpeeds(got) =
        receive_until(&bridge, &mut side, |e| matches!(e, Inbound::RotorSpeeds(_)))
    else {
        unreachable!()
    };
    for (g, n) in got.rotor_speed_rad_s.iter().zip(speeds) {
        // Whole rpm: within half an rpm, 0.052 rad/s.
        assert!(
            (g - n).abs() <= 0.5 * std::f64::consts::TAU / 60.0,
            "{g} vs {n}"
        );
    }
    // 3 ms on the FC's clock is 3 ms on the stack clock here.
    assert_eq!(got.stamp_ns, 3_000_000);
    assert_eq!(fc.counters().esc_status_sent, 2, "two batches of four");
    let t = side.counters().telemetry;
    assert_eq!((t.batches, t.refused()), (2, 0));
}

#[test]
fn a_silent_and_deaf_fc_sends_and_hears_nothing_until_the_fault_ends() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    let mut side = side();
    heard(&fc, &bridge, &mut side);
    let off = LinkFault::Off {
        to_bridge: true,
        to_fc: true,
    };
    fc.start_link_fault(7, off).unwrap();
    assert_eq!(
        fc.send_imu(5, [0.0; 3], [0.0; 3]).unwrap(),
        Sent::Suppressed
    );
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.actuator_frame(1, &[0.5; 6]), fc.local_addr())
        .unwrap();
    wait_until("the unheard frame", || {
        fc.counters().unheard_from_bridge == 1
    });
    assert_eq!(fc.counters().actuator_frames, 0);
    assert_eq!(fc.outputs(Instant::now()), None);
    assert!(fc.end_link_fault(7));
    assert!(!fc.end_link_fault(7), "only once");
    assert_eq!(fc.send_imu(6, [0.0; 3], [0.0; 3]).unwrap(), Sent::Sent);
    let Inbound::Imu(r) = receive_until(&bridge, &mut side, |e| matches!(e, Inbound::Imu(_)))
    else {
        unreachable!()
    };
    assert_eq!(r.fc_time_usec, 6, "the suppressed sample never arrived");
    assert!(fc.counters().suppressed_to_bridge >= 1);
    // Neither direction is no fault at all.
    assert!(fc
        .start_link_fault(
            8,
            LinkFault::Off {
                to_bridge: false,
                to_fc: false
            }
        )
        .is_err());
}

#[test]
fn garbage_to_the_bridge_is_dropped_and_counted_by_the_bridges_decoder() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    let mut side = side();
    heard(&fc, &bridge, &mut side);
    fc.start_link_fault(
        3,
        LinkFault::Garbage {
            to_bridge: true,
            to_fc: false,
            noise_bytes: 32,
            corrupt_probability: 1.0,
            seed: 3,
        },
    )
    .unwrap();
    for k in 0..50 {
        fc.send_imu(10 + k, [0.0; 3], [0.0, 0.0, -9.8]).unwrap();
    }
    // Every frame was spoiled: not one sample may pass; all 50 must be refused by the decoder.
    let mut buf = [0u8; 2048];
    let mut datagrams = 0;
    while datagrams < 50 {
        let Ok((len, _)) = bridge.recv_from(&mut buf) else {
            panic!("only {datagrams} of 50 datagrams arrived on loopback");
        };
        datagrams += 1;
        side.on_datagram(0, &buf[..len], |e| {
            assert!(
                !matches!(e, Inbound::Imu(_)),
                "a corrupted sample passed: {e:?}"
            )
        });
    }
    let c = fc.counters();
    assert_eq!((c.noisy_to_bridge, c.corrupted_to_bridge), (50, 50));
    let decode = side.counters().decode;
    assert!(decode.noise_bytes >= 50 * 32 - 50, "{decode:?}");
    // A changed byte in the marker makes the frame noise; anywhere else it is a refused
    // candidate. Either way it is counted, never silently lost.
    assert!(
        decode.malformed() + decode.noise_bytes > 50 * 32,
        "{decode:?}"
    );
    assert!(fc.end_link_fault(3));
    fc.send_imu(100, [0.0; 3], [0.0, 0.0, -9.8]).unwrap();
    let Inbound::Imu(r) = receive_until(&bridge, &mut side, |e| matches!(e, Inbound::Imu(_)))
    else {
        unreachable!()
    };
    assert_eq!(r.fc_time_usec, 100);
}

#[test]
fn garbage_to_the_fc_keeps_the_last_good_outputs() {
    let fc = FcEndpoint::start(settings()).unwrap();
    let bridge = peer();
    let mut out = Outbound::new(&bridge_config(2));
    bridge
        .send_to(&out.actuator_frame(1, &[0.25; 6]), fc.local_addr())
        .unwrap();
    wait_until("the good frame", || fc.counters().actuator_frames == 1);
    wait_until("the FC armed", || fc.armed());
    fc.start_link_fault(
        4,
        LinkFault::Garbage {
            to_bridge: false,
            to_fc: true,
            noise_bytes: 0,
            corrupt_probability: 1.0,
            seed: 4,
        },
    )
    .unwrap();
    for k in 0..20 {
        bridge
            .send_to(&out.actuator_frame(2 + k, &[0.75; 6]), fc.local_addr())
            .unwrap();
    }
    wait_until("20 spoiled datagrams", || {
        fc.counters().spoiled_from_bridge == 20
    });
    // Every byte of a frame is its start marker or under its CRC: no spoiled frame may pass.
    assert_eq!(fc.counters().actuator_frames, 1);
    assert_eq!(
        fc.counters().undecodable_datagrams,
        20,
        "each spoiled frame is counted lost"
    );
    assert_eq!(fc.outputs(Instant::now()), Some([0.25; 6]));
}

/// The output range end to end: the bridge's encoder → the emulated FC running PX4's mixer
/// arithmetic on the shipped mixer file → PWM → the ESC's throttle. Stopped is PWM_MIN, full is
/// PWM_MAX, disarmed is PWM_DISARMED; and the mapping before this fix (throttle u sent as the
/// control itself) is shown to put "stopped" at half throttle.
#[test]
fn stopped_is_pwm_min_full_is_pwm_max_and_disarmed_is_pwm_disarmed_end_to_end() {
    let mut s = settings();
    s.control_group = 0;
    s.output_channel = [0, 1, 2, 3, 4, 5];
    s.outputs.mixers = shipped_mixer_in_group(0);
    let fc = FcEndpoint::start(s).unwrap();
    let bridge = peer();
    let mut config = bridge_config(0);
    config.output_channel = [0, 1, 2, 3, 4, 5];
    let mut out = Outbound::new(&config);
    let throttle = [0.0, 1.0, 0.5, 0.25, 0.75, 0.1];
    bridge
        .send_to(&out.actuator_frame(1, &throttle), fc.local_addr())
        .unwrap();
    wait_until("the frame", || fc.counters().actuator_frames == 1);
    let disarmed = fc.pwm_us(Instant::now()).unwrap();
    wait_until("the FC armed", || fc.armed());
    let armed = fc.pwm_us(Instant::now()).unwrap();
    assert_eq!(armed.len(), 6, "the shipped file drives MAIN 1-6");
    let esc = fc.outputs(Instant::now()).unwrap();
    eprintln!("bridge throttle {throttle:?} -> PWM disarmed {disarmed:?} µs, armed {armed:?} µs -> ESC throttle {esc:?}");
    assert_eq!(disarmed, vec![900; 6]);
    // (2u − 1)·500 + 1500 in f32, truncated: 0.1 may land on 1099 or 1100.
    assert_eq!(armed[..5], [1000, 2000, 1500, 1250, 1750]);
    assert!((1099..=1100).contains(&armed[5]), "{armed:?}");
    assert_eq!(esc[..5], [0.0, 1.0, 0.5, 0.25, 0.75]);

    // Today's mapping before this change sent u itself: a pass-through puts it at half
    // throttle and above.
    let old = MavMessage::SET_ACTUATOR_CONTROL_TARGET(
        mavlink::dialects::common::SET_ACTUATOR_CONTROL_TARGET_DATA {
            time_usec: 2,
            controls: [0.0, 1.0, 0.5, 0.25, 0.75, 0.1, 0.0, 0.0],
            group_mlx: 0,
            target_system: 1,
            target_component: 1,
        },
    );
    let mut frame = Vec::new();
    let header = mavlink::MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 9,
    };
    mavlink::write_v2_msg(&mut frame, header, &old).unwrap();
    bridge.send_to(&frame, fc.local_addr()).unwrap();
    wait_until("the old-style frame", || fc.counters().actuator_frames == 2);
    let old_pwm = fc.pwm_us(Instant::now()).unwrap();
    eprintln!("the former 0..1 controls through the same mixer: PWM {old_pwm:?} µs");
    assert_eq!(old_pwm[..5], [1500, 2000, 1750, 1625, 1875]);
}
