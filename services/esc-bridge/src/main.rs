//! The ESC bridge process: a receive thread turns the flight controller's frames into heartbeat
//! state, the FC's clock (TIMESYNC), `ImuSample`s and the measured rotor speeds; the paced send
//! loop turns the newest `ActuatorCommand` into ESC outputs, sends the bridge's TIMESYNC
//! requests and answers and its heartbeat, and publishes `EscStatus`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use anyhow::Context;
use voliro_esc_bridge::events::{EventLog, Throttle};
use voliro_esc_bridge::timesync::{FcClock, TimesyncParams};
use voliro_esc_bridge::transport::{self, Address, Chunk, LinkReader};
use voliro_esc_bridge::{
    EscBridgeConfig, EscTelemetry, Inbound, LinkMonitor, ReceiveCounters, ReceiveSide, RotorSpeeds,
    SendSide, StatusReport,
};
use voliro_runtime::convert::array;
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{EscStatus, ImuSample};

/// How long a read may block before the receive thread looks at the stop flag.
const READ_TIMEOUT: Duration = Duration::from_millis(50);

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

/// What the receive thread tells the send loop.
struct Shared {
    link: LinkMonitor,
    counters: ReceiveCounters,
    /// The newest six measured rotor speeds (ESC telemetry), if any.
    rotor_speeds: Option<RotorSpeeds>,
    /// The FC's TIMESYNC requests (their `ts1`), to be answered by the send loop.
    timesync_requests: Vec<i64>,
    /// The clock estimate: (skew ppm, samples in the fit), once synced.
    clock: Option<(f64, usize)>,
    receiver_running: bool,
    /// The stamp of the newest IMU sample published: the health report's cycle, which stops
    /// while the flight controller is silent (the send loop ticks on).
    newest_imu_cycle_ns: u64,
}

/// How often the clock estimate is logged.
const CLOCK_LOG_PERIOD_NS: u64 = 10_000_000_000;

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: EscBridgeConfig = load_config(dir, "esc-bridge.toml", EscBridgeConfig::validate)?;
    let mut send = SendSide::new(&vehicle, &config).context("building the throttle curve")?;
    let address: Address = config.address.parse()?;
    let (reader, mut writer) = transport::open(&address, READ_TIMEOUT)
        .with_context(|| format!("opening the flight-controller link {}", config.address))?;
    tracing::info!(address = %config.address, "flight-controller link open");

    let shared = Arc::new(Mutex::new(Shared {
        link: LinkMonitor::new(config.heartbeat_timeout_s, config.fc_silence_timeout_s),
        counters: ReceiveCounters::default(),
        rotor_speeds: None,
        timesync_requests: Vec::new(),
        clock: None,
        receiver_running: true,
        newest_imu_cycle_ns: 0,
    }));
    let stop = Arc::new(AtomicBool::new(false));
    let (started_tx, started_rx) = mpsc::sync_channel(1);
    let receiver = std::thread::Builder::new()
        .name("mavlink-rx".into())
        .spawn({
            let (service, shared, stop) = (args.service.clone(), shared.clone(), stop.clone());
            let clock = FcClock::new(TimesyncParams {
                max_rtt_ns: (config.timesync_max_rtt_s * 1e9) as u64,
                window_ns: (config.timesync_window_s * 1e9) as u64,
            });
            let side = ReceiveSide::new(
                config.fc_system_id,
                config.fc_component_id,
                config.own_component_id,
                config.imu_id,
                clock,
            )
            .with_esc_telemetry(EscTelemetry::new(
                config.output_channel,
                vehicle.max_rotor_speed_rad_s(),
            ));
            move || receive_loop(&service, reader, side, &shared, &stop, started_tx)
        })?;
    started_rx
        .recv()
        .context("the receive thread ended before it started")??;

    let bus = Bus::open("esc-bridge", &args.service)?;
    let mut commands = bus.subscriber(interfaces::ACTUATOR_COMMAND, 4)?;
    let mut status = bus.publisher(interfaces::ESC_STATUS)?;
    let mut events = EventLog::default();
    let mut refusals = Throttle::default();
    let mut send_errors = Throttle::default();
    let mut stale_on_arrival = Throttle::default();
    let mut next_clock_log_ns = 0u64;
    let mut was_synced = false;
    let period = Duration::from_secs_f64(1.0 / config.output_rate_hz);
    // New telemetry is published at once (the allocator's rotor-failure check wants it fresh),
    // the rest at the status rate and on every change.
    let mut published_speeds_ns = 0u64;
    let newest_imu_cycle_ns = || shared.lock().map_or(0, |s| s.newest_imu_cycle_ns);
    let result = run_paced_reporting(
        &bus,
        period,
        || {
            let now_ns = monotonic_ns();
            if commands.receive()? == ReceiveOutcome::New {
                if let Some(command) = commands.latest() {
                    let stamp_ns = command.header.stamp_ns;
                    if let Err(e) = send.on_command(now_ns, stamp_ns, &command.rotor_speed_rad_s) {
                        if let Some(held_back) = refusals.allow(now_ns) {
                            tracing::warn!(seq = command.header.seq, error = %e, held_back, "ActuatorCommand refused");
                        }
                    } else if !send.is_fresh(now_ns, stamp_ns) {
                        // The bus's history hands a new subscriber the last command ever published.
                        if let Some(held_back) = stale_on_arrival.allow(now_ns) {
                            tracing::info!(
                            seq = command.header.seq,
                            age_ms = now_ns.saturating_sub(stamp_ns) / 1_000_000,
                            held_back,
                            "ActuatorCommand already stale on arrival (judged by its stamp): not followed"
                        );
                        }
                    }
                }
            }
            let (link, counters, rotor_speeds, timesync_requests, clock) = {
                let mut shared = shared
                    .lock()
                    .map_err(|_| TaskError::Fatal("the receive thread panicked".into()))?;
                if !shared.receiver_running {
                    return Err(TaskError::Fatal("the receive thread stopped".into()));
                }
                (
                    shared.link.view(now_ns),
                    shared.counters,
                    shared.rotor_speeds,
                    std::mem::take(&mut shared.timesync_requests),
                    shared.clock,
                )
            };
            let tick = send.tick(now_ns, link);
            // The FC's requests are answered with the time of the answer itself.
            let answers: Vec<Vec<u8>> = timesync_requests
                .iter()
                .map(|&ts1| send.timesync_answer(monotonic_ns(), ts1))
                .collect();
            for frame in tick
                .timesync_frame
                .iter()
                .chain(&answers)
                .chain(&tick.actuator_frame)
                .chain(&tick.heartbeat_frame)
            {
                if let Err(e) = writer.send(frame) {
                    if let Some(held_back) = send_errors.allow(now_ns) {
                        tracing::warn!(error = %e, held_back, "sending to the flight controller failed");
                    }
                }
            }
            events.observe(now_ns, &tick, &counters);
            match clock {
                Some((skew_ppm, samples)) if !was_synced || now_ns >= next_clock_log_ns => {
                    if !was_synced {
                        tracing::info!(
                            samples,
                            "FC clock synced (TIMESYNC): IMU samples are published from now on"
                        );
                    }
                    let t = counters.timesync;
                    tracing::info!(
                        skew_ppm = format!("{skew_ppm:+.2}"),
                        samples,
                        accepted = t.accepted,
                        high_rtt = t.high_rtt,
                        deviating = t.deviating,
                        not_ours = t.not_ours,
                        resets = t.resets,
                        unsynced_imu = counters.unsynced_imu,
                        fc_requests_answered = counters.timesync_requests,
                        "FC clock estimate"
                    );
                    was_synced = true;
                    next_clock_log_ns = now_ns + CLOCK_LOG_PERIOD_NS;
                }
                None if was_synced => {
                    tracing::warn!(
                        "FC clock lost (an FC reboot): no IMU sample until TIMESYNC answers again"
                    );
                    was_synced = false;
                }
                _ => {}
            }
            let new_speeds = rotor_speeds.is_some_and(|s| s.stamp_ns != published_speeds_ns);
            if tick.status_due || new_speeds {
                let report = StatusReport::new(&tick, counters.dropped_frames());
                if let Some(speeds) = rotor_speeds {
                    published_speeds_ns = speeds.stamp_ns;
                }
                status.publish(esc_status(&report, rotor_speeds.as_ref()), now_ns, 0)?;
            }
            Ok(Flow::Continue)
        },
        || PacedReport {
            last_cycle_ns: newest_imu_cycle_ns(),
            ..Default::default()
        },
    );
    stop.store(true, Ordering::Relaxed);
    if receiver.join().is_err() {
        tracing::error!("the receive thread panicked");
    }
    result.context("esc-bridge send loop")?;
    Ok(())
}

/// Reads the link until `stop`, publishing the IMU stream on a bus node of its own (iceoryx2
/// ports stay on the thread that made them).
fn receive_loop(
    service: &ServiceArgs,
    mut reader: LinkReader,
    mut side: ReceiveSide,
    shared: &Mutex<Shared>,
    stop: &AtomicBool,
    started: mpsc::SyncSender<anyhow::Result<()>>,
) {
    let opened = Bus::open("esc-bridge-rx", service).and_then(|bus| {
        let imu = bus.publisher(interfaces::IMU)?;
        Ok((bus, imu))
    });
    let (_bus, mut imu) = match opened {
        Ok(ports) => ports,
        Err(e) => {
            let _ = started.send(Err(e.into()));
            return;
        }
    };
    let _ = started.send(Ok(()));
    let mut buf = vec![0u8; 65_536];
    let mut read_errors = Throttle::default();
    let mut publish_errors = Throttle::default();
    let mut inbound = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let chunk = reader.read(&mut buf);
        let now_ns = monotonic_ns();
        let outcome = match chunk {
            Ok(Chunk::Timeout) => continue,
            Ok(Chunk::Stream { len }) => side.on_stream(now_ns, &buf[..len], |e| inbound.push(e)),
            Ok(Chunk::Datagram { len, from }) => {
                let outcome = side.on_datagram(now_ns, &buf[..len], |e| inbound.push(e));
                if outcome.fc_frames > 0 {
                    reader.confirm_peer(from);
                }
                outcome
            }
            Err(e) => {
                if let Some(held_back) = read_errors.allow(now_ns) {
                    tracing::warn!(error = %e, held_back, "reading the flight-controller link failed");
                }
                // A refused UDP port reports itself once; a failing serial port keeps failing.
                if e.kind() != std::io::ErrorKind::ConnectionRefused {
                    std::thread::sleep(Duration::from_millis(100));
                }
                continue;
            }
        };
        if let Ok(mut shared) = shared.lock() {
            if outcome.fc_frames > 0 {
                shared.link.on_frames(now_ns);
            }
            for event in &inbound {
                match event {
                    Inbound::Heartbeat { armed } => shared.link.on_heartbeat(now_ns, *armed),
                    Inbound::RotorSpeeds(speeds) => shared.rotor_speeds = Some(*speeds),
                    // At most a few per tick even from a runaway FC: the send loop takes them
                    // all every 2.5 ms.
                    Inbound::TimesyncRequest { ts1 } if shared.timesync_requests.len() < 16 => {
                        shared.timesync_requests.push(*ts1)
                    }
                    Inbound::TimesyncRequest { .. } | Inbound::Imu(_) => {}
                }
            }
            shared.counters = side.counters();
            // As of the previous chunk's samples, in the lock the chunk takes anyway: a chunk
            // behind can only make the supervisor's hang watch see the bridge behind, never
            // ahead of its consumers.
            shared.newest_imu_cycle_ns = imu.last_sent_cycle_ns();
            let clock = side.clock();
            shared.clock = clock.skew_ppm().map(|skew| (skew, clock.samples()));
        }
        for event in inbound.drain(..) {
            let Inbound::Imu(reading) = event else {
                continue;
            };
            let sample = ImuSample {
                sample_stamp_ns: reading.sample_stamp_ns,
                gyro_rad_s: array(&reading.gyro_rad_s),
                accel_m_s2: array(&reading.accel_m_s2),
                ..Default::default()
            };
            // The sample starts a control cycle, as the simulator's do.
            if let Err(e) = imu.publish(sample, now_ns, reading.sample_stamp_ns) {
                if let Some(held_back) = publish_errors.allow(now_ns) {
                    tracing::warn!(error = %e, held_back, "publishing an IMU sample failed");
                }
            }
        }
    }
    // Normally the send loop stopped first; should this thread end on its own, it must too.
    if let Ok(mut shared) = shared.lock() {
        shared.receiver_running = false;
    }
}

fn esc_status(report: &StatusReport, speeds: Option<&RotorSpeeds>) -> EscStatus {
    EscStatus {
        rotor_speed_rad_s: speeds.map_or([0.0; 6], |s| s.rotor_speed_rad_s),
        rotor_speed_stamp_ns: speeds.map_or(0, |s| s.stamp_ns),
        armed: report.armed.into(),
        link_alive: report.link_alive.into(),
        failsafe: report.failsafe,
        output: report.output,
        dropped_frames: report.dropped_frames,
        heartbeat_age_ms: report.heartbeat_age_ms,
        ..Default::default()
    }
}

fn main() -> std::process::ExitCode {
    service_main("esc-bridge", run_service)
}
