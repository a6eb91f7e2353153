//! The emulated flight controller's MAVLink 2 endpoint over UDP: PX4's side of the companion
//! link, as far as the ESC bridge uses it.
//!
//! - It binds a loopback address (port 0: a free one) and answers the sender of the newest
//!   valid frame, as PX4's `udpin`-style companion link does.
//! - In: SET_ACTUATOR_CONTROL_TARGET addressed to this FC in the configured control group
//!   becomes the newest actuator controls, which PX4's output path ([`super::px4`]: the mixer
//!   file's simple mixers, the PWM limits, the ESC's calibration) turns into each ESC's
//!   throttle; other groups, other targets and other messages are counted and ignored.
//! - In: TIMESYNC requests (`tc1` = 0) are answered at once as PX4's `mavlink_timesync.cpp`
//!   does: `tc1` = the FC's clock in ns (whole µs), `ts1` echoed. The FC's clock is a crystal
//!   with a configurable drift ([`FcCrystal`]).
//! - Out: HEARTBEAT at its rate, the first one as soon as the bridge is heard: disarmed, the
//!   next one 0.1 s later armed (the operator arms the vehicle once the companion computer is
//!   connected) and armed from then on; HIGHRES_IMU whenever [`FcEndpoint::send_imu`]
//!   is called (the simulator calls it at every IMU sample); ESC_STATUS whenever
//!   [`FcEndpoint::send_esc_status`] is called (the simulator calls it at the ESC telemetry
//!   rate, with the simulated rotors' true speeds), in PX4's batches of four ESCs.
//! - Faults of the link ([`LinkFault`], the fault desk's `fc-link` target): the FC goes silent
//!   and/or deaf, or garbage (random bytes before each datagram, frames with a byte changed)
//!   rides on the link in either direction. Every frame a fault suppressed or spoiled is
//!   counted ([`FcCounters`]).
//!
//! A background thread receives and heartbeats, so the link lives while the simulator waits
//! for its peers. Frames are decoded with the mavlink crate's own reader, independently of the
//! bridge's decoder.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    HighresImuUpdatedFlags, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
    ESC_STATUS_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA, TIMESYNC_DATA,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use voliro_runtime::clock::monotonic_ns;

use super::px4::{Px4Outputs, GROUPS};

/// Controls in one SET_ACTUATOR_CONTROL_TARGET.
pub const CONTROLS: usize = 8;

/// The FC's clock: PX4's boot clock (`hrt_absolute_time`), driven by its own crystal. It reads
/// `boot_ns` at stack time `start_ns` and runs `1 + drift_ppm·10⁻⁶` times as fast as the stack
/// clock, in whole µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcCrystal {
    pub start_ns: u64,
    pub boot_ns: u64,
    pub drift_ppm: f64,
}

impl FcCrystal {
    /// The FC's clock at stack time `stack_ns`, ns (whole µs).
    pub fn fc_ns(&self, stack_ns: u64) -> u64 {
        let elapsed = (i128::from(stack_ns) - i128::from(self.start_ns)) as f64;
        let exact = self.boot_ns as f64 + elapsed * (1.0 + self.drift_ppm * 1e-6);
        (exact.max(0.0) / 1000.0).floor() as u64 * 1000
    }
}

/// How the flight controller is set up: its ids, the IMU instance it streams, the mixer's
/// group and channels, and its watchdogs.
#[derive(Debug, Clone, PartialEq)]
pub struct FcSettings {
    pub bind: SocketAddr,
    pub system_id: u8,
    pub component_id: u8,
    /// HIGHRES_IMU `id`.
    pub imu_id: u8,
    /// The actuator control group the mixer takes the ESC outputs from.
    pub control_group: u8,
    /// Control index of each rotor, rotor order 1..6.
    pub output_channel: [u8; 6],
    pub heartbeat_period: Duration,
    /// Outputs older than this count as a lost offboard link: the motors stop.
    pub offboard_loss_timeout: Duration,
    pub crystal: FcCrystal,
    /// The mixer file and PWM limits.
    pub outputs: Px4Outputs,
}

/// What the endpoint has seen and sent.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FcCounters {
    /// SET_ACTUATOR_CONTROL_TARGET frames used as ESC outputs.
    pub actuator_frames: u64,
    /// SET_ACTUATOR_CONTROL_TARGET for another group or another target: ignored.
    pub ignored_actuator_frames: u64,
    /// Valid frames of other messages (the bridge's HEARTBEAT among them).
    pub other_frames: u64,
    /// Datagrams or frames the mavlink reader refused.
    pub refused_frames: u64,
    /// Datagrams in which the mavlink reader found no valid frame. The bridge sends one frame
    /// per datagram, so each is a frame the FC lost; the reader itself skips a bad checksum
    /// without a word, so `refused_frames` does not see them.
    pub undecodable_datagrams: u64,
    pub heartbeats_sent: u64,
    /// TIMESYNC requests of the bridge answered.
    pub timesync_answered: u64,
    pub imu_sent: u64,
    /// IMU samples not sent because no peer was known yet.
    pub imu_without_peer: u64,
    /// ESC_STATUS messages sent (two per call: six ESCs in batches of four).
    pub esc_status_sent: u64,
    pub send_errors: u64,
    /// Frames a `fc-link off` fault kept from the bridge.
    pub suppressed_to_bridge: u64,
    /// Datagrams from the bridge a `fc-link off` fault kept the FC from hearing.
    pub unheard_from_bridge: u64,
    /// Datagrams a `fc-link garbage` fault sent with noise before their frame.
    pub noisy_to_bridge: u64,
    /// Frames to the bridge a `fc-link garbage` fault changed a byte of.
    pub corrupted_to_bridge: u64,
    /// Datagrams from the bridge a `fc-link garbage` fault spoiled before the FC read them.
    pub spoiled_from_bridge: u64,
}

/// A fault of the companion link, applied by the flight controller's endpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkFault {
    /// The FC sends nothing (`to_bridge`) and/or hears nothing (`to_fc`): a broken wire, an FC
    /// that hangs. The motors then hold the last outputs up to the offboard-loss timeout.
    Off { to_bridge: bool, to_fc: bool },
    /// In each affected direction, every datagram gets `noise_bytes` random bytes before its
    /// frame, and its frame has one byte changed to another value with `corrupt_probability`:
    /// line noise, a wrong baud rate, a flaky connector. Seeded on `seed`.
    Garbage {
        to_bridge: bool,
        to_fc: bool,
        noise_bytes: usize,
        corrupt_probability: f64,
        seed: u64,
    },
}

impl LinkFault {
    /// The parameters within their ranges (the catalog checks them too: this guards the API).
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            LinkFault::Off { to_bridge, to_fc }
            | LinkFault::Garbage {
                to_bridge, to_fc, ..
            } if !(to_bridge || to_fc) => {
                Err("neither direction is affected (to_bridge = to_fc = 0)".into())
            }
            LinkFault::Garbage {
                noise_bytes,
                corrupt_probability,
                ..
            } => {
                if noise_bytes > MAX_NOISE_BYTES {
                    Err(format!(
                        "noise_bytes {noise_bytes} is above {MAX_NOISE_BYTES}"
                    ))
                } else if !(0.0..=1.0).contains(&corrupt_probability) {
                    Err(format!(
                        "corrupt_probability {corrupt_probability} is outside [0, 1]"
                    ))
                } else {
                    Ok(())
                }
            }
            LinkFault::Off { .. } => Ok(()),
        }
    }
}

/// Noise bytes per datagram at most: a UDP datagram on loopback holds 64 kB, a MAVLink frame
/// at most 280 bytes; more noise than this is no longer "garbage on a link".
pub const MAX_NOISE_BYTES: usize = 4096;

/// What the faults in force do to one direction.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Direction {
    off: bool,
    noise_bytes: usize,
    corrupt_probability: f64,
}

impl Direction {
    fn garbage(&self) -> bool {
        self.noise_bytes > 0 || self.corrupt_probability > 0.0
    }
}

/// What happened to one send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// On the wire (perhaps spoiled by a garbage fault).
    Sent,
    /// No peer is known yet.
    NoPeer,
    /// A `fc-link off` fault kept it back.
    Suppressed,
}

#[derive(Debug, Default)]
struct State {
    peer: Option<SocketAddr>,
    /// The newest controls of the configured group, and when they arrived.
    controls: Option<([f32; CONTROLS], Instant)>,
    /// Whether the FC has reported itself armed (its second heartbeat on).
    armed: bool,
    next_heartbeat: Option<Instant>,
    sequence: u8,
    counters: FcCounters,
    /// The link faults in force, by id, each with its own generator.
    faults: Vec<(u64, LinkFault, ChaCha8Rng)>,
}

impl State {
    /// The faults' combined effect on (to the bridge, to the FC): off wins, the largest noise
    /// and probability of corruption count.
    fn directions(&self) -> (Direction, Direction) {
        let (mut to_bridge, mut to_fc) = (Direction::default(), Direction::default());
        for (_, fault, _) in &self.faults {
            let (b, f, d) = match *fault {
                LinkFault::Off { to_bridge, to_fc } => (
                    to_bridge,
                    to_fc,
                    Direction {
                        off: true,
                        ..Default::default()
                    },
                ),
                LinkFault::Garbage {
                    to_bridge,
                    to_fc,
                    noise_bytes,
                    corrupt_probability,
                    ..
                } => (
                    to_bridge,
                    to_fc,
                    Direction {
                        off: false,
                        noise_bytes,
                        corrupt_probability,
                    },
                ),
            };
            for (affected, dir) in [(b, &mut to_bridge), (f, &mut to_fc)] {
                if affected {
                    dir.off |= d.off;
                    dir.noise_bytes = dir.noise_bytes.max(d.noise_bytes);
                    dir.corrupt_probability = dir.corrupt_probability.max(d.corrupt_probability);
                }
            }
        }
        (to_bridge, to_fc)
    }

    /// `frame` as a garbage fault puts it on the wire: noise before it, perhaps a byte
    /// changed. Draws from the first garbage fault's generator (each fault has its own seed).
    fn spoil(&mut self, dir: Direction, frame: &[u8]) -> (Vec<u8>, bool) {
        let Some((_, _, rng)) = self
            .faults
            .iter_mut()
            .find(|(_, f, _)| matches!(f, LinkFault::Garbage { .. }))
        else {
            return (frame.to_vec(), false);
        };
        let mut out: Vec<u8> = (0..dir.noise_bytes).map(|_| rng.random::<u8>()).collect();
        let start = out.len();
        out.extend_from_slice(frame);
        let corrupt = !frame.is_empty() && rng.random_bool(dir.corrupt_probability);
        if corrupt {
            let at = start + rng.random_range(0..frame.len());
            // Never the same value: a "changed" byte that did not change is no corruption.
            out[at] ^= rng.random_range(1..=255u8);
        }
        (out, corrupt)
    }
}

struct Shared {
    settings: FcSettings,
    state: Mutex<State>,
    stop: AtomicBool,
}

impl Shared {
    fn state(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A running flight-controller endpoint. Dropping it stops its thread.
pub struct FcEndpoint {
    shared: Arc<Shared>,
    socket: UdpSocket,
    local: SocketAddr,
    thread: Option<JoinHandle<()>>,
}

/// The endpoint could not be started.
#[derive(Debug, thiserror::Error)]
pub enum FcError {
    /// The socket could not be bound or configured.
    #[error("UDP {address}: {source}")]
    Socket {
        address: SocketAddr,
        source: io::Error,
    },
    /// The receive thread could not be spawned.
    #[error("cannot start the flight-controller thread: {0}")]
    Thread(io::Error),
}

/// How long a receive may block before the thread looks at the stop flag and the heartbeat.
const POLL: Duration = Duration::from_millis(20);

impl FcEndpoint {
    pub fn start(settings: FcSettings) -> Result<Self, FcError> {
        let address = settings.bind;
        let socket_error = |source| FcError::Socket { address, source };
        let socket = UdpSocket::bind(address).map_err(socket_error)?;
        socket.set_read_timeout(Some(POLL)).map_err(socket_error)?;
        let local = socket.local_addr().map_err(socket_error)?;
        let receiver = socket.try_clone().map_err(socket_error)?;
        let shared = Arc::new(Shared {
            settings,
            state: Mutex::new(State::default()),
            stop: AtomicBool::new(false),
        });
        let thread = std::thread::Builder::new()
            .name("fc-endpoint".into())
            .spawn({
                let shared = shared.clone();
                move || receive_loop(&shared, &receiver)
            })
            .map_err(FcError::Thread)?;
        Ok(Self {
            shared,
            socket,
            local,
            thread: Some(thread),
        })
    }

    /// The address the bridge must send to.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Whether the bridge has been heard (there is someone to send the IMU to).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.shared.state().peer
    }

    pub fn counters(&self) -> FcCounters {
        self.shared.state().counters
    }

    /// Whether the FC reports itself armed.
    pub fn armed(&self) -> bool {
        self.shared.state().armed
    }

    /// The FC's clock at stack time `stack_ns`, ns.
    pub fn fc_ns(&self, stack_ns: u64) -> u64 {
        self.shared.settings.crystal.fc_ns(stack_ns)
    }

    /// The PWM of every main output (MAIN 1.. in mixer order) at `now`, µs: the newest
    /// controls through the mixer and the output limits, or `None` when none has arrived
    /// within the offboard-loss timeout.
    pub fn pwm_us(&self, now: Instant) -> Option<Vec<u16>> {
        let state = self.shared.state();
        let (controls, at) = state.controls?;
        if now.saturating_duration_since(at) > self.shared.settings.offboard_loss_timeout {
            return None;
        }
        let mut groups = [[0.0f32; CONTROLS]; GROUPS];
        groups[usize::from(self.shared.settings.control_group) % GROUPS] = controls;
        Some(self.shared.settings.outputs.pwm_us(state.armed, &groups))
    }

    /// The ESCs' throttles in force at `now`, rotor order (rotor r's ESC is on MAIN
    /// `output_channel[r] + 1`), or `None` when no frame arrived within the offboard-loss
    /// timeout (the motors stop). An ESC on an output no mixer drives does not turn.
    pub fn outputs(&self, now: Instant) -> Option<[f64; 6]> {
        let pwm = self.pwm_us(now)?;
        let limits = self.shared.settings.outputs.pwm;
        Some(self.shared.settings.output_channel.map(|channel| {
            pwm.get(usize::from(channel))
                .map_or(0.0, |&us| limits.esc_throttle(us))
        }))
    }

    /// Starts link fault `id` (another with the same id is replaced); in effect for the next
    /// datagram either way.
    pub fn start_link_fault(&self, id: u64, fault: LinkFault) -> Result<(), String> {
        fault.validate()?;
        let seed = match fault {
            LinkFault::Garbage { seed, .. } => seed,
            LinkFault::Off { .. } => 0,
        };
        let mut state = self.shared.state();
        state.faults.retain(|(i, _, _)| *i != id);
        state
            .faults
            .push((id, fault, ChaCha8Rng::seed_from_u64(seed)));
        Ok(())
    }

    /// Ends link fault `id`; false if it is not in force.
    pub fn end_link_fault(&self, id: u64) -> bool {
        let mut state = self.shared.state();
        let before = state.faults.len();
        state.faults.retain(|(i, _, _)| *i != id);
        state.faults.len() != before
    }

    /// Sends the six ESCs' measured speeds as PX4 does (`streams/ESC_STATUS.hpp`): one
    /// ESC_STATUS per four ESCs, batch `index` 0 and 4, all stamped `time_usec`. `rpm_by_esc`
    /// is in ESC (motor output) order; ESCs 6 and 7 do not exist and report 0.
    pub fn send_esc_status(&self, time_usec: u64, rpm_by_esc: [i32; CONTROLS]) -> io::Result<Sent> {
        let mut result = Ok(Sent::NoPeer);
        for index in [0u8, 4] {
            let first = usize::from(index);
            let mut rpm = [0i32; 4];
            rpm.copy_from_slice(&rpm_by_esc[first..first + 4]);
            let message = MavMessage::ESC_STATUS(ESC_STATUS_DATA {
                time_usec,
                rpm,
                // The emulated ESCs measure no electrics: 0 V, 0 A, as an ESC without those
                // sensors reports.
                voltage: [0.0; 4],
                current: [0.0; 4],
                index,
            });
            result = send(&self.shared, &self.socket, &message);
            let mut state = self.shared.state();
            match &result {
                Ok(Sent::Sent) => state.counters.esc_status_sent += 1,
                Ok(_) => {}
                Err(_) => state.counters.send_errors += 1,
            }
        }
        result
    }

    /// Sends one HIGHRES_IMU sample (body FRD, specific force).
    pub fn send_imu(
        &self,
        time_usec: u64,
        gyro_rad_s: [f32; 3],
        accel_m_s2: [f32; 3],
    ) -> io::Result<Sent> {
        let message = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec,
            xacc: accel_m_s2[0],
            yacc: accel_m_s2[1],
            zacc: accel_m_s2[2],
            xgyro: gyro_rad_s[0],
            ygyro: gyro_rad_s[1],
            zgyro: gyro_rad_s[2],
            // Accelerometer and gyro (bits 0-5) only: the emulated FC has no magnetometer or
            // barometer, and says so.
            fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x3F),
            id: self.shared.settings.imu_id,
            ..HIGHRES_IMU_DATA::DEFAULT
        });
        let sent = send(&self.shared, &self.socket, &message);
        let mut state = self.shared.state();
        match &sent {
            Ok(Sent::Sent) => state.counters.imu_sent += 1,
            Ok(Sent::NoPeer) => state.counters.imu_without_peer += 1,
            Ok(Sent::Suppressed) => {}
            Err(_) => state.counters.send_errors += 1,
        }
        sent
    }
}

impl Drop for FcEndpoint {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Encodes `message` as this FC and sends it to the peer, through the link faults in force.
fn send(shared: &Shared, socket: &UdpSocket, message: &MavMessage) -> io::Result<Sent> {
    let (peer, sequence, to_bridge) = {
        let mut state = shared.state();
        let Some(peer) = state.peer else {
            return Ok(Sent::NoPeer);
        };
        let to_bridge = state.directions().0;
        if to_bridge.off {
            state.counters.suppressed_to_bridge += 1;
            return Ok(Sent::Suppressed);
        }
        // A silent FC still numbers its frames: the bridge may see the gap.
        let sequence = state.sequence;
        state.sequence = state.sequence.wrapping_add(1);
        (peer, sequence, to_bridge)
    };
    let header = MavHeader {
        system_id: shared.settings.system_id.into(),
        component_id: shared.settings.component_id,
        sequence,
    };
    let mut frame = Vec::with_capacity(64);
    mavlink::write_v2_msg(&mut frame, header, message)
        .map_err(|e| io::Error::other(format!("encoding: {e}")))?;
    if to_bridge.garbage() {
        let mut state = shared.state();
        let (spoiled, corrupted) = state.spoil(to_bridge, &frame);
        state.counters.noisy_to_bridge += u64::from(to_bridge.noise_bytes > 0);
        state.counters.corrupted_to_bridge += u64::from(corrupted);
        frame = spoiled;
    }
    socket.send_to(&frame, peer).map(|_| Sent::Sent)
}

/// From the first (disarmed) heartbeat to the arming.
const ARMING_DELAY: Duration = Duration::from_millis(100);

fn heartbeat(armed: bool) -> MavMessage {
    let armed_flag = if armed {
        MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
    } else {
        MavModeFlag::empty()
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: armed_flag | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn receive_loop(shared: &Shared, socket: &UdpSocket) {
    let mut buf = vec![0u8; 65_536];
    while !shared.stop.load(Ordering::Relaxed) {
        match socket.recv_from(&mut buf) {
            Ok((len, from)) => on_datagram(shared, socket, &buf[..len], from),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) => {}
            // A peer that went away makes the next receive report it once (ICMP unreachable).
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
            Err(e) => {
                tracing::warn!(error = %e, "flight-controller endpoint: receive failed");
                std::thread::sleep(POLL);
            }
        }
        let due = {
            let mut state = shared.state();
            let now = Instant::now();
            match (state.peer, state.next_heartbeat) {
                (Some(_), Some(at)) if now >= at => {
                    // The first heartbeat says disarmed; the operator arms 0.1 s later.
                    let first = !state.armed && state.counters.heartbeats_sent == 0;
                    state.next_heartbeat = Some(
                        now + if first {
                            ARMING_DELAY
                        } else {
                            shared.settings.heartbeat_period
                        },
                    );
                    Some(!first)
                }
                _ => None,
            }
        };
        if let Some(armed) = due {
            let sent = send(shared, socket, &heartbeat(armed));
            let mut state = shared.state();
            state.armed |= armed;
            match sent {
                Ok(Sent::Sent) => state.counters.heartbeats_sent += 1,
                Ok(_) => {}
                Err(_) => state.counters.send_errors += 1,
            }
        }
    }
}

fn on_datagram(shared: &Shared, socket: &UdpSocket, datagram: &[u8], from: SocketAddr) {
    let settings = &shared.settings;
    let spoiled;
    let datagram = {
        let mut state = shared.state();
        let to_fc = state.directions().1;
        if to_fc.off {
            // Deaf: not even the peer is learned from it.
            state.counters.unheard_from_bridge += 1;
            return;
        }
        if to_fc.garbage() {
            spoiled = state.spoil(to_fc, datagram).0;
            state.counters.spoiled_from_bridge += 1;
            &spoiled[..]
        } else {
            datagram
        }
    };
    let mut reader = MavlinkReader::new(datagram);
    let mut valid = 0u64;
    let mut timesync_requests = Vec::new();
    // Every message takes at least 12 bytes: the bound only guards against a reader that
    // would report the same error forever.
    for _ in 0..=datagram.len() {
        match reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            Ok((header, message)) => {
                valid += 1;
                let mut state = shared.state();
                match message {
                    MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                        // Answered with the FC's clock at receipt, as PX4 does.
                        let now_ns = settings.crystal.fc_ns(monotonic_ns());
                        timesync_requests.push(TIMESYNC_DATA {
                            tc1: now_ns as i64,
                            ts1: t.ts1,
                            target_system: u8::try_from(header.system_id).unwrap_or(0),
                            target_component: header.component_id,
                        });
                        state.counters.other_frames += 1;
                    }
                    MavMessage::SET_ACTUATOR_CONTROL_TARGET(m)
                        if m.group_mlx == settings.control_group
                            && m.target_system == settings.system_id
                            && m.target_component == settings.component_id =>
                    {
                        state.controls = Some((m.controls, Instant::now()));
                        state.counters.actuator_frames += 1;
                    }
                    MavMessage::SET_ACTUATOR_CONTROL_TARGET(_) => {
                        state.counters.ignored_actuator_frames += 1;
                    }
                    _ => state.counters.other_frames += 1,
                }
            }
            Err(mavlink::error::MessageReadError::Io(_)) => break,
            Err(_) => shared.state().counters.refused_frames += 1,
        }
    }
    if valid == 0 {
        shared.state().counters.undecodable_datagrams += 1;
    }
    if valid > 0 {
        let mut state = shared.state();
        if state.peer != Some(from) {
            tracing::info!(%from, "flight-controller endpoint: companion computer heard");
            state.peer = Some(from);
            // The first heartbeat goes out at once: the bridge is waiting for the arming state.
            state.next_heartbeat = Some(Instant::now());
        }
    }
    for answer in timesync_requests {
        if let Ok(Sent::Sent) = send(shared, socket, &MavMessage::TIMESYNC(answer)) {
            shared.state().counters.timesync_answered += 1;
        }
    }
}

#[cfg(test)]
mod tests;
