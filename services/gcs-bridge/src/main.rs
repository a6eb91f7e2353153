//! The gcs-bridge process: a receive thread queues the ground link's datagrams (bounded: the
//! excess is dropped and counted); the paced loop takes a bounded number of them per cycle,
//! publishes setpoints, commands and mocap on the bus, answers commands once the commander
//! has, and sends the telemetry at its rates.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use anyhow::Context;
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, MavSeverity};
use mavlink::{SigningConfig, SigningData};
use voliro_gcs_bridge::commands::{self, Commands};
use voliro_gcs_bridge::inbound::CommandRequest;
use voliro_gcs_bridge::inject::{Decision, Injections, Verdict};
use voliro_gcs_bridge::param_protocol::ParamProtocol;
use voliro_gcs_bridge::params::Params;
use voliro_gcs_bridge::requests::{self, Known};
use voliro_gcs_bridge::telemetry::{
    self, Encoder, Schedule, ServiceHealth, VehicleChecks, SERVICE_BITS,
};
use voliro_gcs_bridge::udp::{
    receive_loop, socket_drops, socket_inode, LinkDrops, ReadBudget, StackClock,
    RECEIVE_BUDGET_CYCLES, SOCKET_DROPS_HZ,
};
use voliro_gcs_bridge::unknown_command::RawCommandAck;
use voliro_gcs_bridge::{
    read_signing_key, GcsBridgeConfig, Inbound, InboundCounters, InboundSettings, InboundSide,
};
use voliro_runtime::faults::client::{new_fault_id, FaultClient};
use voliro_runtime::prelude::*;
use voliro_runtime::task::Runs;

use interfaces::{
    ActuatorState, CommanderStatus, EstimatorStatus, FlightPhase, Health, HealthState, MocapPose,
    OffboardSetpoint, PoseSetpoint, StateEstimate, SupervisorEvent, SupervisorEventKind,
    SupervisorRequest, SupervisorRequestKind,
};

/// How long a read may block before the receive thread looks at the stop flag.
const READ_TIMEOUT: Duration = Duration::from_millis(50);
/// A service whose health has not been heard for this long is reported not running, s.
const SILENT_AFTER_NS: u64 = 1_000_000_000;
/// Refusals are summarised in the log and a STATUSTEXT at most this often.
const REFUSAL_REPORT_NS: u64 = 1_000_000_000;

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Default, Clone, Copy)]
struct ServiceSeen {
    heard_ns: u64,
    state: HealthState,
}

fn signing(key: Option<[u8; 32]>, link_id: u8) -> Option<SigningConfig> {
    key.map(|key| SigningConfig::new(key, link_id, true, false))
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let config: GcsBridgeConfig = load_config(dir, "gcs-bridge.toml", GcsBridgeConfig::validate)?;
    let key = match config.signing_key_path(dir) {
        Some(path) => Some(read_signing_key(&path)?),
        None => None,
    };
    let listen = config.listen_address()?;
    let ground_station = config.ground_station_address()?;
    let socket = UdpSocket::bind(listen).with_context(|| format!("binding {listen}"))?;
    let socket_inode = socket_inode(&socket);
    socket.set_read_timeout(Some(READ_TIMEOUT))?;
    let sender = socket.try_clone()?;
    tracing::info!(
        %listen,
        %ground_station,
        signing = key.is_some(),
        mocap_relay = config.mocap_relay,
        "ground link open"
    );

    let stop = Arc::new(AtomicBool::new(false));
    let dropped = Arc::new(LinkDrops::default());
    let (queue_tx, queue_rx) = mpsc::sync_channel::<(u64, Vec<u8>)>(config.queue_datagrams);
    let receiver = std::thread::Builder::new().name("gcs-rx".into()).spawn({
        let (stop, dropped) = (stop.clone(), dropped.clone());
        let budget = ReadBudget {
            datagrams: RECEIVE_BUDGET_CYCLES * config.max_datagrams_per_cycle,
            period: Duration::from_secs_f64(1.0 / config.cycle_rate_hz),
        };
        move || receive_loop(socket, &queue_tx, &stop, &dropped, budget)
    })?;

    let bus = Bus::open("gcs-bridge", &args.service)?;
    let mut estimates = bus.subscriber(interfaces::STATE_ESTIMATE, 8)?;
    let mut setpoints = bus.subscriber(interfaces::POSE_SETPOINT, 8)?;
    let mut healths = bus.subscriber(interfaces::HEALTH, 64)?;
    let mut actuators = bus.subscriber(interfaces::ACTUATOR_STATE, 8)?;
    let mut commander_status = bus.subscriber(interfaces::COMMANDER_STATUS, 16)?;
    // The stack clock: CLOCK_MONOTONIC on the vehicle, simulated time in a simulation. The
    // bridge reads it off the IMU stream (see StackClock).
    let mut imu = bus.subscriber(interfaces::IMU, 64)?;
    let mut clock = StackClock::default();
    let mut offboard_out = bus.publisher(interfaces::OFFBOARD_SETPOINT)?;
    let mut command_out = bus.publisher(interfaces::GCS_COMMAND)?;
    let mut mocap_out = if config.mocap_relay {
        Some(bus.publisher(interfaces::MOCAP)?)
    } else {
        None
    };
    let instance_id = bus.instance_id();
    // The parameter protocol: a set is a hot-swap of its process onto a new config directory,
    // asked of the supervisor (`voliro launch`, `voliro sim --realtime`).
    let mut params = ParamProtocol::new(
        Params::load(&args.service.config_dir).context("the parameters in the config")?,
        &std::env::temp_dir().join(format!(
            "voliro-params-{}-{}",
            args.service.namespace,
            std::process::id()
        )),
        u64::from(std::process::id()) << 32,
    );
    let mut swap_requests = bus.status_publisher(interfaces::SUPERVISOR_REQUEST)?;
    let mut supervisor_events = bus.subscriber(interfaces::SUPERVISOR_EVENT, 64)?;
    // MAV_CMD_INJECT_FAILURE through the fault tool's client: sent in the cycle the command
    // arrives, answered in the cycle the applier's FaultStatus does; the loop never waits.
    let mut faults = FaultClient::new(&bus)?;
    let mut injections = Injections::new(config.inject_failure);

    let mut inbound = InboundSide::new(
        InboundSettings {
            own_system_id: config.system_id,
            ground_station_system_ids: config.ground_station_system_ids.clone(),
            mocap_system_ids: config.mocap_system_ids.clone(),
            mocap_relay: config.mocap_relay,
            mocap_latency_ns: (config.mocap_latency_s * 1e9).round() as u64,
            pairing_window_ms: config.pairing_window_ms,
            signing: key.is_some(),
        },
        signing(key, config.signing_link_id),
    );
    let mut encoder = Encoder::new(
        config.system_id,
        config.component_id,
        signing(key, config.signing_link_id).map(SigningData::from_config),
    );
    let rates = &config.rates;
    let mut heartbeat_due = Schedule::new(rates.heartbeat_hz);
    let mut sys_status_due = Schedule::new(rates.sys_status_hz);
    let mut attitude_due = Schedule::new(rates.attitude_quaternion_hz);
    let mut position_due = Schedule::new(rates.local_position_ned_hz);
    let mut odometry_due = Schedule::new(rates.odometry_hz);
    let mut actuator_due = Schedule::new(rates.actuator_output_status_hz);
    let mut counters_due = Schedule::new(rates.counters_hz);
    let mut socket_drops_due = Schedule::new(SOCKET_DROPS_HZ);

    let mut services = [ServiceSeen::default(); SERVICE_BITS.len()];
    let mut commands = Commands::new(
        (config.command_timeout_s * 1e9).round() as u64,
        config.takeoff_altitude_m,
    );
    let mut last_phase: Option<(FlightPhase, interfaces::FailsafeCause)> = None;
    let mut latest_status: Option<CommanderStatus> = None;
    let mut home_sent_for: Option<(u32, u32)> = None;
    let mut reported = InboundCounters::default();
    let mut reported_decode = inbound.decode_counters();
    let mut reported_at_ns = 0u64;
    let mut dropped_at_report = 0u64;
    let mut frames_at_report = 0u64;
    let mut send_failures = 0u64;
    let mut events = Vec::new();
    let mut unknown_acks: Vec<RawCommandAck> = Vec::new();
    let period = Duration::from_secs_f64(1.0 / config.cycle_rate_hz);

    // The link's refusals and drops, for the process's health report (rejected_inputs,
    // lost_messages).
    let link_health = std::cell::Cell::new(PacedReport::default());
    let result = run_paced_reporting(
        &bus,
        period,
        || {
            let monotonic = monotonic_ns();
            imu.receive_each(|s| clock.observe(s.header.stamp_ns, monotonic))?;
            let now_ns = clock.stack_time(monotonic);
            let mut out: Vec<MavMessage> = Vec::new();

            // A bounded amount of the link per cycle: the rest waits, or is dropped by the
            // receive thread once the queue is full.
            for _ in 0..config.max_datagrams_per_cycle {
                let Ok((arrival_ns, datagram)) = queue_rx.try_recv() else {
                    break;
                };
                inbound.on_datagram(clock.stack_time(arrival_ns), &datagram, |e| events.push(e));
            }
            inbound.expire(now_ns);
            inbound.count_link_drops(
                dropped.queue_full.load(Ordering::Relaxed),
                dropped.oversized.load(Ordering::Relaxed),
            );
            if socket_drops_due.due(now_ns) {
                if let Some(drops) = socket_drops(socket_inode) {
                    inbound.count_socket_drops(drops);
                }
            }
            let link = inbound.counters();
            link_health.set(PacedReport {
                rejected: link.refused(&inbound.decode_counters()) - link.link_dropped(),
                lost: link.link_dropped(),
                // The ground link starts no cycle downstream.
                last_cycle_ns: 0,
            });
            for event in events.drain(..) {
                match event {
                    Inbound::Setpoint(target) => {
                        let setpoint = OffboardSetpoint {
                            source_time_boot_ms: target.time_boot_ms,
                            source_system_id: target.system_id.into(),
                            position_m: target.position_m,
                            attitude_q_wxyz: target.attitude_q_wxyz,
                            ..Default::default()
                        };
                        offboard_out.publish(setpoint, now_ns, now_ns)?;
                    }
                    Inbound::Command(request)
                        if request.command == MavCmd::MAV_CMD_INJECT_FAILURE =>
                    {
                        match injections.on_command(&request, new_fault_id()) {
                            Decision::Answer { verdict, text } => {
                                tracing::warn!(%text, ?verdict, "INJECT_FAILURE not carried out");
                                out.push(injection_ack(&request, verdict));
                                out.extend(telemetry::status_text(
                                    MavSeverity::MAV_SEVERITY_INFO,
                                    &format!("inject: {text}"),
                                ));
                            }
                            Decision::Send {
                                request: fault,
                                text,
                            } => {
                                let verdict = match faults.send(*fault) {
                                    Ok(()) => {
                                        tracing::info!(%text, "INJECT_FAILURE");
                                        Verdict::InProgress
                                    }
                                    Err(e) => {
                                        tracing::warn!(error = %e, %text, "cannot send a fault request");
                                        Verdict::Failed
                                    }
                                };
                                out.push(injection_ack(&request, verdict));
                            }
                            Decision::AlreadyInProgress => {
                                out.push(injection_ack(&request, Verdict::InProgress));
                            }
                        }
                    }
                    Inbound::Command(request)
                        if request.command == MavCmd::MAV_CMD_PREFLIGHT_STORAGE =>
                    {
                        // param1 = 1: write the parameters in effect to the stack's config.
                        let (result, text) = if request.params[0] == 1.0 {
                            params.save()
                        } else {
                            (
                                MavResult::MAV_RESULT_UNSUPPORTED,
                                "PREFLIGHT_STORAGE: only param1 = 1 (save) is supported".into(),
                            )
                        };
                        out.push(commands::ack(&request, result));
                        out.extend(telemetry::status_text(
                            MavSeverity::MAV_SEVERITY_INFO,
                            &text,
                        ));
                    }
                    Inbound::Mission {
                        request,
                        system_id,
                        component_id,
                    } => {
                        let (answer, why) = voliro_gcs_bridge::missions::answer(
                            &request,
                            (system_id, component_id),
                        );
                        out.push(answer);
                        if let Some(why) = why {
                            tracing::info!(?request, %why, "mission request refused");
                            out.extend(telemetry::status_text(
                                MavSeverity::MAV_SEVERITY_INFO,
                                &why,
                            ));
                        }
                    }
                    Inbound::Param {
                        request,
                        system_id,
                        component_id,
                    } => {
                        let from = (system_id, component_id);
                        if let Some(order) = params.on_request(&request, from, now_ns, &mut out) {
                            swap_requests.publish(
                                SupervisorRequest {
                                    request_id: order.request_id,
                                    kind: SupervisorRequestKind::Swap,
                                    process: voliro_runtime::text::fixed(order.process),
                                    config_dir: voliro_runtime::text::fixed(
                                        &order.config_dir.display().to_string(),
                                    ),
                                    ..Default::default()
                                },
                                now_ns,
                                0,
                            )?;
                        }
                    }
                    Inbound::Command(request) => {
                        let known = Known {
                            home_m: latest_status
                                .filter(|s| s.home_set == 1)
                                .map(|s| s.home_position_m),
                        };
                        commands.on_request(&request, &known, now_ns, &mut out, |command| {
                            command_out.publish(command, now_ns, now_ns)
                        })?;
                    }
                    Inbound::UnknownCommand {
                        command,
                        system_id,
                        component_id,
                    } => {
                        tracing::info!(
                            command,
                            system_id,
                            "command outside the dialect answered UNSUPPORTED"
                        );
                        unknown_acks.push(RawCommandAck {
                            command,
                            result: MavResult::MAV_RESULT_UNSUPPORTED,
                            target_system: system_id,
                            target_component: component_id,
                        });
                        out.extend(telemetry::status_text(
                            MavSeverity::MAV_SEVERITY_INFO,
                            &format!("command {command} is not known to this vehicle"),
                        ));
                    }
                    Inbound::Timesync {
                        ts1,
                        system_id,
                        component_id,
                    } => out.push(telemetry::timesync_reply(
                        ts1,
                        now_ns,
                        system_id,
                        component_id,
                    )),
                    Inbound::Ping {
                        seq,
                        time_usec,
                        system_id,
                        component_id,
                    } => out.push(telemetry::ping_reply(
                        seq,
                        time_usec,
                        system_id,
                        component_id,
                    )),
                    Inbound::Mocap {
                        pose,
                        capture_stamp_ns,
                    } => {
                        if let Some(mocap) = mocap_out.as_mut() {
                            let q = pose.attitude;
                            mocap.publish(
                                MocapPose {
                                    capture_stamp_ns,
                                    position_m: [
                                        pose.position_m.x,
                                        pose.position_m.y,
                                        pose.position_m.z,
                                    ],
                                    attitude_q_wxyz: [q.w, q.i, q.j, q.k],
                                    ..Default::default()
                                },
                                now_ns,
                                capture_stamp_ns,
                            )?;
                        }
                    }
                }
            }

            // The bus.
            estimates.receive()?;
            setpoints.receive()?;
            actuators.receive()?;
            healths.receive_each(|h: &Health| {
                let name = voliro_runtime::text::text(&h.name);
                let Some(i) = SERVICE_BITS.iter().position(|(n, _)| *n == name) else {
                    return;
                };
                let before = services[i];
                services[i] = ServiceSeen {
                    heard_ns: now_ns,
                    state: h.state,
                };
                if before.state != h.state
                    && matches!(h.state, HealthState::Degraded | HealthState::InputRefused)
                {
                    let detail = voliro_runtime::text::text(&h.detail);
                    out.extend(telemetry::status_text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("{name}: {detail}"),
                    ));
                }
            })?;
            commander_status.receive_each(|s: &CommanderStatus| latest_status = Some(*s))?;
            supervisor_events.receive_each(|e: &SupervisorEvent| {
                let done = match e.kind {
                    SupervisorEventKind::SwapDone => true,
                    SupervisorEventKind::SwapRefused => false,
                    _ => return,
                };
                let detail = voliro_runtime::text::text(&e.detail);
                params.on_swap_answer(e.request_id, done, &detail, &mut out);
            })?;
            params.poll(now_ns, &mut out);
            for answer in faults.poll()? {
                let Some(outcome) = injections.on_answer(&answer) else {
                    continue;
                };
                tracing::warn!(text = %outcome.text, verdict = ?outcome.verdict, "INJECT_FAILURE answered");
                out.push(injection_ack(&outcome.reply_to, outcome.verdict));
                let severity = match outcome.verdict {
                    Verdict::Accepted | Verdict::Failed => MavSeverity::MAV_SEVERITY_WARNING,
                    _ => MavSeverity::MAV_SEVERITY_INFO,
                };
                out.extend(telemetry::status_text(
                    severity,
                    &format!("inject {}", outcome.summary),
                ));
                if let Some(cancel) = outcome.cancel {
                    if let Err(e) = faults.send(cancel) {
                        tracing::warn!(error = %e, "cannot cancel an unconfirmed fault");
                    }
                }
            }
            if let Some(status) = latest_status {
                commands.on_status(&status, instance_id, now_ns, &mut out);
                // Home goes out when it is first known and when the vehicle arms (where it
                // armed is the new home), as PX4 sends it; at other times on request.
                let home_moment = (status.home_set, status.armed);
                if status.home_set == 1 && home_sent_for != Some(home_moment) {
                    out.push(requests::home_position(
                        status.home_position_m,
                        now_ns / 1000,
                    ));
                }
                home_sent_for = Some(home_moment);
            }
            commands.expire(now_ns, &mut out);

            let setpoint: Option<PoseSetpoint> = setpoints.latest().copied();
            // A phase change is announced at once, not at the next 1 Hz heartbeat: the ground
            // station's mode and landed state follow within a cycle, and a flight that ends
            // with its touchdown shows "on ground" before the stack stops.
            let mut announce = false;
            if let Some(s) = setpoint {
                let now = (s.phase, s.failsafe);
                if last_phase != Some(now) {
                    announce = last_phase.map(|(phase, _)| phase) != Some(s.phase);
                    last_phase = Some(now);
                    let severity = match s.failsafe {
                        interfaces::FailsafeCause::None
                        | interfaces::FailsafeCause::Commanded
                        | interfaces::FailsafeCause::MissionFinished => {
                            MavSeverity::MAV_SEVERITY_INFO
                        }
                        _ => MavSeverity::MAV_SEVERITY_CRITICAL,
                    };
                    out.extend(telemetry::status_text(
                        severity,
                        &format!("mode {:?}, cause {:?}", s.phase, s.failsafe),
                    ));
                }
            }

            // Telemetry.
            if heartbeat_due.due(now_ns) || (announce && rates.heartbeat_hz > 0.0) {
                out.push(telemetry::heartbeat(setpoint.as_ref()));
                out.push(telemetry::extended_sys_state(setpoint.as_ref()));
            }
            let estimate: Option<StateEstimate> = estimates.latest().copied();
            if let Some(e) = estimate {
                if attitude_due.due(now_ns) {
                    out.push(telemetry::attitude_quaternion(&e));
                }
                if position_due.due(now_ns) {
                    out.push(telemetry::local_position_ned(&e));
                }
                if odometry_due.due(now_ns) {
                    out.push(telemetry::odometry(&e));
                }
            }
            if let Some(a) = actuators.latest().copied() {
                let a: ActuatorState = a;
                if actuator_due.due(now_ns) {
                    out.push(telemetry::actuator_output_status(&a));
                }
            }
            let counters = inbound.counters();
            let decode = inbound.decode_counters();
            if sys_status_due.due(now_ns) {
                let health = services.map(|s| {
                    let present = s.heard_ns > 0;
                    let running = present
                        && now_ns.saturating_sub(s.heard_ns) < SILENT_AFTER_NS
                        && s.state.runs();
                    ServiceHealth {
                        present,
                        running,
                        healthy: running && s.state == HealthState::Running,
                    }
                });
                // The share of this report period's datagrams that the flood guard dropped.
                let dropped_now = counters.link_dropped() - dropped_at_report;
                let taken_now = decode.frames - frames_at_report;
                dropped_at_report = counters.link_dropped();
                frames_at_report = decode.frames;
                let arrived = dropped_now + taken_now;
                let rate = (dropped_now * 10_000)
                    .checked_div(arrived)
                    .unwrap_or(0)
                    .min(10_000) as u16;
                let (fence_min, fence_max) = params.params().fence_m();
                let estimate = estimates.latest().copied();
                let vehicle = VehicleChecks {
                    prearm_ok: latest_status.map(|s| s.prearm_ok == 1),
                    position_tracking: estimate
                        .map(|e: StateEstimate| e.status == EstimatorStatus::Tracking),
                    // The fence is configured from the start; it is breached by a vehicle seen
                    // in the air beside the box or above its ceiling. Its floor binds setpoints
                    // (none is flown below it), not the vehicle, which passes below it at every
                    // take-off and landing; and no estimate shows no breach.
                    inside_fence: Some(estimate.is_none_or(|e| {
                        let in_air = latest_status.is_some_and(|s| s.in_air == 1);
                        let p = e.position_m;
                        let beside = (0..2).any(|k| p[k] < fence_min[k] || p[k] > fence_max[k]);
                        !(in_air && (beside || p[2] < fence_min[2]))
                    })),
                };
                out.push(telemetry::sys_status(
                    &health,
                    &vehicle,
                    counters.refused(&decode),
                    rate,
                ));
            }
            if counters_due.due(now_ns) {
                let s = latest_status.unwrap_or_default();
                for (name, value) in [
                    ("garbage", counters.garbage_datagrams),
                    ("crc_etc", decode.malformed()),
                    ("unsigned", counters.unsigned),
                    ("bad_sig", counters.bad_signature),
                    ("foreign", counters.foreign_system),
                    ("other_tgt", counters.other_target),
                    ("malformed", counters.malformed),
                    ("unsup_sp", counters.unsupported_setpoint),
                    ("unpaired", counters.unpaired),
                    ("mocap_ref", counters.mocap_refused),
                    ("flood", counters.flood_dropped),
                    ("oversized", counters.oversized),
                    ("sock_drops", counters.socket_drops),
                    ("setpoints", counters.setpoints),
                    ("mocap", counters.mocap_poses),
                    ("sp_used", s.offboard_accepted),
                    ("sp_fence", s.offboard_refused_outside_fence),
                    ("sp_malf", s.offboard_refused_malformed),
                ] {
                    out.push(telemetry::named_value(now_ns, name, value));
                }
            }
            if counters != reported && now_ns.saturating_sub(reported_at_ns) >= REFUSAL_REPORT_NS {
                // Frames read and refused, and datagrams dropped unread (a flood), each summarised
                // at most once a period.
                let flooded = counters.link_dropped() - reported.link_dropped();
                let refused = (counters.refused(&decode) - counters.link_dropped())
                    .saturating_sub(reported.refused(&reported_decode) - reported.link_dropped());
                if refused > 0 {
                    tracing::warn!(refused, ?counters, ?decode, "ground link: frames refused");
                    out.extend(telemetry::status_text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("gcs-bridge refused {refused} frames"),
                    ));
                }
                if flooded > 0 {
                    tracing::warn!(
                        dropped = flooded,
                        queue_full = counters.flood_dropped,
                        oversized = counters.oversized,
                        socket = counters.socket_drops,
                        "ground link flooded: datagrams dropped unread"
                    );
                    out.extend(telemetry::status_text(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("gcs-bridge flood: dropped {flooded} datagrams"),
                    ));
                }
                reported = counters;
                reported_decode = decode;
                reported_at_ns = now_ns;
            }

            let acks = unknown_acks.drain(..).map(|a| encoder.encode_any(&a));
            let frames: Vec<Vec<u8>> = acks.collect();
            let frames = frames
                .into_iter()
                .chain(out.iter().map(|m| encoder.encode(m)));
            for frame in frames {
                if sender.send_to(&frame, ground_station).is_err() {
                    send_failures += 1;
                    if send_failures.is_power_of_two() {
                        tracing::warn!(send_failures, %ground_station, "sending to the ground station failed");
                    }
                }
            }
            Ok(Flow::Continue)
        },
        || link_health.get(),
    );
    stop.store(true, Ordering::Relaxed);
    if receiver.join().is_err() {
        tracing::error!("the receive thread panicked");
    }
    result.context("gcs-bridge loop")?;
    let counters = inbound.counters();
    tracing::info!(?counters, decode = ?inbound.decode_counters(), "ground link closed");
    Ok(())
}

/// The COMMAND_ACK of an INJECT_FAILURE.
fn injection_ack(request: &CommandRequest, verdict: Verdict) -> MavMessage {
    let result = match verdict {
        Verdict::Accepted => MavResult::MAV_RESULT_ACCEPTED,
        Verdict::Denied => MavResult::MAV_RESULT_DENIED,
        Verdict::Unsupported => MavResult::MAV_RESULT_UNSUPPORTED,
        Verdict::Failed => MavResult::MAV_RESULT_FAILED,
        Verdict::InProgress => MavResult::MAV_RESULT_IN_PROGRESS,
    };
    commands::ack(request, result)
}

fn main() -> std::process::ExitCode {
    service_main("gcs-bridge", run_service)
}
