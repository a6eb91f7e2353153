//! The commander process: on each IMU sample (the stack's clock), the flight state machine's
//! pose setpoint for that instant, from the mission and what the commander sees of the
//! estimate (the previous cycle's) and of the processes' health.

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::Context;
use voliro_commander::{
    facts, Arming, Cause, CommanderConfig, EstimateQuality, EstimateView, Flight, FlightState,
    GroundContact, HealthWatch, Observation, Offboard, OperatorCommand, Phase, Pose, Report,
    Scenario, StackFacts, Trajectory,
};
use voliro_runtime::convert::{array, is_unit_quaternion, quaternion, vector, wxyz};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{
    ActuatorCommand, CommanderState, CommanderStatus, EscStatus, EstimatorStatus, FailsafeCause,
    FlightPhase, GcsCommand, GcsCommandResult, Health, HealthState, ImuSample, InstanceRole,
    OffboardSetpoint, PoseSetpoint, StateEstimate, TiltState, Topic,
};

/// CommanderStatus goes out at this period of stack time, and at once after a command, ns.
const STATUS_PERIOD_NS: u64 = 100_000_000;

/// An operator's command older than this on arrival is not carried out, ns.
const COMMAND_MAX_AGE_NS: u64 = 1_000_000_000;

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// Scenario name: `<config-dir>/scenarios/<name>.toml`.
    #[arg(long)]
    scenario: String,
    /// The scenario arms the vehicle at its `arm_at_s` (`voliro sim`: its simulated operator).
    /// Without it only an operator's command arms (`voliro launch`, the systemd units).
    #[arg(long)]
    scenario_arms: bool,
    /// The processes an arm needs Running (comma-separated), each one of `[health] watched`;
    /// the tilt-driver and the esc-bridge among them also make the drives and the FC link
    /// pre-arm checks.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "estimator,position-control,attitude-control,allocator"
    )]
    require: Vec<String>,
}

struct Commander {
    flight: Flight,
    health: HealthWatch,
    estimates: Subscriber<StateEstimate>,
    /// The newest estimates, so that the one of the previous cycle is found even when it
    /// arrived with an older or a newer one.
    recent_estimates: VecDeque<StateEstimate>,
    /// The newest cycle of any estimate received, well-formed or not.
    seen_estimate_cycle_ns: Option<u64>,
    /// Estimates refused as malformed.
    refused_estimates: u64,
    healths: Subscriber<Health>,
    setpoint: Publisher<PoseSetpoint>,
    /// The last two cycles run, newest first: the estimate of the first and the health as of
    /// the second are what this cycle decides on.
    previous_cycles_ns: [Option<u64>; 2],
    lockstep_timeout: Option<Duration>,
    /// The ground link (gcs-bridge): its setpoints and commands, and the answers.
    gcs: GcsPorts,
    /// What the pre-arm checks need of the rest of the stack.
    required: Vec<String>,
    commands_out: Subscriber<ActuatorCommand>,
    tilt_state: Option<Subscriber<TiltState>>,
    esc_status: Option<Subscriber<EscStatus>>,
}

struct GcsPorts {
    setpoints: Subscriber<OffboardSetpoint>,
    commands: Subscriber<GcsCommand>,
    status: Publisher<CommanderStatus>,
    last: CommanderStatus,
    last_published_ns: Option<u64>,
    /// The commands have been looked at once.
    looked: bool,
}

fn flight_state_name(state: HealthState) -> String {
    format!("{state:?}")
}

fn quality(status: EstimatorStatus) -> EstimateQuality {
    match status {
        EstimatorStatus::Tracking | EstimatorStatus::ImuDegraded => EstimateQuality::Usable,
        EstimatorStatus::MocapTimeout => EstimateQuality::DeadReckoning,
        EstimatorStatus::Initializing | EstimatorStatus::Fault | EstimatorStatus::ImuLost => {
            EstimateQuality::Unusable
        }
    }
}

fn flight_phase(phase: Phase) -> FlightPhase {
    match phase {
        Phase::Disarmed => FlightPhase::Disarmed,
        Phase::Mission => FlightPhase::Mission,
        Phase::Hold => FlightPhase::Hold,
        Phase::Land => FlightPhase::Land,
        Phase::Offboard => FlightPhase::Offboard,
        Phase::Takeoff => FlightPhase::Takeoff,
        Phase::Return => FlightPhase::Return,
    }
}

fn phase_of(phase: FlightPhase) -> Phase {
    match phase {
        FlightPhase::Disarmed => Phase::Disarmed,
        FlightPhase::Mission => Phase::Mission,
        FlightPhase::Hold => Phase::Hold,
        FlightPhase::Land => Phase::Land,
        FlightPhase::Offboard => Phase::Offboard,
        FlightPhase::Takeoff => Phase::Takeoff,
        FlightPhase::Return => Phase::Return,
    }
}

fn failsafe_cause(cause: Cause) -> FailsafeCause {
    match cause {
        Cause::None => FailsafeCause::None,
        Cause::Commanded => FailsafeCause::Commanded,
        Cause::OffboardLost => FailsafeCause::OffboardLost,
        Cause::MissionFinished => FailsafeCause::MissionFinished,
        Cause::ProcessUnhealthy => FailsafeCause::ProcessUnhealthy,
        Cause::ActuatorFailed => FailsafeCause::ActuatorFailed,
        Cause::MocapLost => FailsafeCause::MocapLost,
        Cause::EstimateUnusable => FailsafeCause::EstimateUnusable,
        Cause::EstimateStale => FailsafeCause::EstimateStale,
        Cause::StateLost => FailsafeCause::StateLost,
        Cause::Killed => FailsafeCause::Killed,
        Cause::Crashed => FailsafeCause::Crashed,
    }
}

fn cause_of(cause: FailsafeCause) -> Cause {
    match cause {
        FailsafeCause::None => Cause::None,
        FailsafeCause::Commanded => Cause::Commanded,
        FailsafeCause::OffboardLost => Cause::OffboardLost,
        FailsafeCause::MissionFinished => Cause::MissionFinished,
        FailsafeCause::ProcessUnhealthy => Cause::ProcessUnhealthy,
        FailsafeCause::ActuatorFailed => Cause::ActuatorFailed,
        FailsafeCause::MocapLost => Cause::MocapLost,
        FailsafeCause::EstimateUnusable => Cause::EstimateUnusable,
        FailsafeCause::EstimateStale => Cause::EstimateStale,
        FailsafeCause::StateLost => Cause::StateLost,
        FailsafeCause::Killed => Cause::Killed,
        FailsafeCause::Crashed => Cause::Crashed,
    }
}

impl Commander {
    /// Takes the estimates that arrived: the well-formed ones are kept (garbage in every
    /// value is finite; a quaternion that is not unit gives it away), the others counted.
    fn take_estimates(&mut self) -> Result<(), TaskError> {
        let (recent, seen, refused) = (
            &mut self.recent_estimates,
            &mut self.seen_estimate_cycle_ns,
            &mut self.refused_estimates,
        );
        self.estimates.receive_each(|e| {
            *seen = (*seen).max(Some(e.header.cycle_stamp_ns));
            if !is_unit_quaternion(&e.attitude_q_wxyz) {
                *refused += 1;
                tracing::warn!(
                    cycle_ns = e.header.cycle_stamp_ns,
                    "refused a malformed estimate"
                );
                return;
            }
            recent.push_back(*e);
            if recent.len() > 8 {
                recent.pop_front();
            }
        })?;
        Ok(())
    }

    /// The estimate the cycle decides on: in lockstep the newest well-formed one of the
    /// previous cycle or before, once that cycle's has arrived (the estimator answers every
    /// cycle); in real time the newest.
    fn previous_estimate(&mut self) -> Result<Option<StateEstimate>, TaskError> {
        self.take_estimates()?;
        let (Some(timeout), Some(previous_ns)) =
            (self.lockstep_timeout, self.previous_cycles_ns[0])
        else {
            return Ok(self.recent_estimates.back().copied());
        };
        let start = std::time::Instant::now();
        while self
            .seen_estimate_cycle_ns
            .is_none_or(|seen| seen < previous_ns)
            && start.elapsed() < timeout
        {
            self.estimates.wait(Duration::from_millis(20))?;
            self.take_estimates()?;
        }
        // None of the previous cycle or before: the estimator restarted too (a double death)
        // and the estimates before its restart went with the dead instance's history. Its
        // first one, of this cycle, is the cycle's view: the chain cannot have gone further.
        let previous = self
            .recent_estimates
            .iter()
            .rev()
            .find(|e| e.header.cycle_stamp_ns <= previous_ns);
        Ok(previous.or(self.recent_estimates.front()).copied())
    }
}

impl Commander {
    /// The ground station's setpoints (checked into the offboard target) and the operators'
    /// commands (each answered at once in `CommanderStatus`, with its reason). Without a
    /// ground link or an operator nothing arrives and nothing changes: lockstep flights stay
    /// what they were.
    fn take_operators(
        &mut self,
        now_ns: u64,
        seen: &Observation,
    ) -> Result<Vec<voliro_commander::Transition>, TaskError> {
        let flight = &mut self.flight;
        self.gcs.setpoints.receive_each(|s| {
            if let Some(offboard) = flight.offboard_mut() {
                if let Err(refusal) = offboard.offer(now_ns, &s.position_m, &s.attitude_q_wxyz) {
                    tracing::warn!(
                        ?refusal,
                        position_m = ?s.position_m,
                        attitude_q_wxyz = ?s.attitude_q_wxyz,
                        source_system_id = s.source_system_id,
                        "offboard setpoint refused"
                    );
                }
            }
        })?;
        let mut commands = Vec::new();
        // The first look at the commands is before this instance has answered anything:
        // what waits there was sent to an instance before it (iceoryx2's history hands a new
        // subscriber its senders' last sample), and is not carried out again.
        let first_look = !std::mem::replace(&mut self.gcs.looked, true);
        self.gcs.commands.receive_each(|c| {
            if first_look {
                tracing::warn!(command_id = c.command_id, kind = ?c.kind, "operator command sent before this instance started: not carried out");
                return;
            }
            // A command that old waited somewhere (a stalled machine): the operator's intent
            // may have changed since. In simulation the stack clock runs behind the sender's,
            // so nothing is too old there.
            let age_ns = now_ns.saturating_sub(c.header.stamp_ns);
            if age_ns > COMMAND_MAX_AGE_NS {
                tracing::warn!(command_id = c.command_id, kind = ?c.kind, age_s = age_ns as f64 * 1e-9, "operator command too old: not carried out");
                return;
            }
            commands.push(*c)
        })?;
        let mut transitions = Vec::new();
        for c in commands {
            let command = OperatorCommand {
                kind: c.kind,
                altitude_m: c.altitude_m,
                force: c.force != 0,
            };
            let (answer, t) = self.flight.command(now_ns, &command, seen);
            if answer.result == GcsCommandResult::Accepted {
                tracing::info!(command_id = c.command_id, kind = ?c.kind, source_system_id = c.source_system_id, reason = %answer.reason, "operator command accepted");
            } else {
                tracing::warn!(command_id = c.command_id, kind = ?c.kind, source_system_id = c.source_system_id, reason = %answer.reason, "operator command refused");
            }
            transitions.extend(t);
            self.gcs.last.command_id = c.command_id;
            self.gcs.last.command_result = answer.result;
            self.gcs.last.command_instance_id = c.header.instance_id;
            self.gcs.last.command_reason = voliro_runtime::text::fixed(&answer.reason);
            // Every command gets its own answer, even several in one cycle.
            self.publish_status(now_ns)?;
        }
        if let Some(o) = self.flight.offboard() {
            let c = o.counters();
            self.gcs.last.offboard_accepted = c.accepted;
            self.gcs.last.offboard_refused_malformed = c.refused_malformed;
            self.gcs.last.offboard_refused_outside_fence = c.refused_outside_fence;
        }
        Ok(transitions)
    }

    /// `CommanderStatus` now: the last answer, the phase and the pre-arm verdict.
    fn publish_status(&mut self, now_ns: u64) -> Result<(), TaskError> {
        let state = self.flight.state();
        let status = &mut self.gcs.last;
        status.phase = flight_phase(state.phase);
        status.armed = state.armed as u32;
        status.in_air = state.in_air as u32;
        let failure = self.flight.prearm_failure();
        status.prearm_ok = failure.is_none() as u32;
        status.prearm_failure = voliro_runtime::text::fixed(failure.unwrap_or(""));
        if let Some(home) = self.flight.home_m() {
            status.home_position_m = [home.x, home.y, home.z];
            status.home_set = 1;
        }
        self.gcs.status.publish(self.gcs.last, now_ns, now_ns)?;
        self.gcs.last_published_ns = Some(now_ns);
        Ok(())
    }

    /// The pre-arm checks' view of the rest of the stack at `now_ns`.
    fn stack_facts(&mut self, now_ns: u64) -> Result<StackFacts, TaskError> {
        let drives_not_ready = match self.tilt_state.as_mut() {
            Some(s) => {
                s.receive()?;
                facts::drives_not_ready(s.latest(), now_ns)
            }
            None => None,
        };
        let fc_link_down = match self.esc_status.as_mut() {
            Some(s) => {
                s.receive()?;
                facts::fc_link_down(s.latest(), now_ns)
            }
            None => None,
        };
        Ok(StackFacts {
            process_not_running: self.health.not_running(&self.required),
            drives_not_ready,
            fc_link_down,
        })
    }
}

impl Task for Commander {
    type Trigger = ImuSample;

    fn on_trigger(&mut self, imu: &ImuSample) -> Result<Flow, TaskError> {
        let now_ns = imu.sample_stamp_ns;
        let estimate = self.previous_estimate()?.map(|e| EstimateView {
            cycle_stamp_ns: e.header.cycle_stamp_ns,
            quality: quality(e.status),
            tracking: e.status == EstimatorStatus::Tracking,
            position_m: vector(&e.position_m),
            velocity_m_s: vector(&e.velocity_m_s),
            attitude: quaternion(&e.attitude_q_wxyz),
        });
        let health = &mut self.health;
        self.healths.receive_each(|h| {
            health.hear(
                Report {
                    process: voliro_runtime::text::text(&h.name),
                    active: h.role == InstanceRole::Active,
                    degraded: matches!(h.state, HealthState::Degraded | HealthState::InputRefused)
                        .then(|| voliro_runtime::text::text(&h.detail)),
                    input_refused: h.state == HealthState::InputRefused,
                    state: flight_state_name(h.state),
                    cycle_stamp_ns: h.header.cycle_stamp_ns,
                },
                now_ns,
            )
        })?;
        let applied_up_to_ns = match self.lockstep_timeout {
            Some(_) => Some(self.previous_cycles_ns[1].unwrap_or(0)),
            None => None,
        };
        let verdict = self.health.verdict(now_ns, applied_up_to_ns);
        // The newest actuator command matters to a fresh instance's first cycle (is the
        // vehicle flying?) and, armed, to the ground-contact detector (the rotors' measured
        // force): no receive on the ground. In lockstep the newest is the previous cycle's: the
        // simulator took it before it sampled this IMU sample, and this cycle's needs this
        // cycle's setpoint.
        let first_cycle = self.flight.state().stack_start_ns.is_none();
        let armed = self.flight.state().armed;
        if first_cycle || armed {
            self.commands_out.receive()?;
        }
        let seen = Observation {
            estimate,
            actuator_failed: verdict.actuator_failed,
            unhealthy: verdict.unhealthy,
            // Only the pre-arm checks read these, and only while disarmed: in flight no driver
            // status is received for them.
            stack: match self.flight.state().armed {
                false => self.stack_facts(now_ns)?,
                true => StackFacts::default(),
            },
            rotors_turning: first_cycle
                && facts::rotors_turning(self.commands_out.latest(), now_ns),
            inertial: match armed {
                true => facts::inertial_view(imu, self.commands_out.latest()),
                false => None,
            },
        };
        let mut transitions = self.take_operators(now_ns, &seen)?;
        let (output, stepped) = self.flight.step(now_ns, &seen);
        transitions.extend(stepped);
        let due = self
            .gcs
            .last_published_ns
            .is_none_or(|t| now_ns.saturating_sub(t) >= STATUS_PERIOD_NS);
        if due {
            self.publish_status(now_ns)?;
        }
        for t in &transitions {
            tracing::warn!(
                t_s = now_ns as f64 * 1e-9,
                from = ?t.from,
                to = ?t.to,
                cause = ?t.cause,
                "{}",
                t.why
            );
        }
        self.previous_cycles_ns = [Some(imu.header.cycle_stamp_ns), self.previous_cycles_ns[0]];
        let sample = output.sample;
        self.setpoint.publish(
            PoseSetpoint {
                position_m: array(&sample.position_m),
                velocity_m_s: array(&sample.velocity_m_s),
                acceleration_m_s2: array(&sample.acceleration_m_s2),
                attitude_q_wxyz: wxyz(&sample.attitude),
                body_rate_rad_s: array(&sample.body_rate_rad_s),
                scored: sample.scored as u32,
                finished: sample.finished as u32,
                phase: flight_phase(output.phase),
                failsafe: failsafe_cause(output.cause),
                armed: output.armed as u32,
                in_air: output.in_air as u32,
                contact_normal_w: sample.contact.map_or([0.0; 3], |c| array(&c.normal_w)),
                contact_force_n: sample.contact.map_or(0.0, |c| c.force_n),
                ..Default::default()
            },
            imu.header.stamp_ns,
            imu.header.cycle_stamp_ns,
        )?;
        Ok(Flow::Continue)
    }

    fn rejected_inputs(&self) -> u64 {
        let offboard = self.flight.offboard().map_or(0, |o| {
            let c = o.counters();
            c.refused_malformed + c.refused_outside_fence
        });
        self.estimates.rejected()
            + self.healths.rejected()
            + self.refused_estimates
            + self.gcs.setpoints.rejected()
            + self.gcs.commands.rejected()
            + offboard
    }
}

/// The flight state machine carries over: a successor neither restarts the mission from the
/// ground nor forgets a failsafe.
impl Swappable for Commander {
    type State = CommanderState;

    fn state_topic() -> Topic<CommanderState> {
        interfaces::COMMANDER_STATE
    }

    fn snapshot(&self) -> CommanderState {
        let s = self.flight.state();
        CommanderState {
            stack_start_ns: s.stack_start_ns.unwrap_or(0),
            has_stack_start: s.stack_start_ns.is_some() as u32,
            mission_origin_ns: s.mission_origin_ns,
            held_mission_s: s.held_mission_s,
            phase_start_ns: s.phase_start_ns,
            touchdown_since_ns: s.touchdown_since_ns.unwrap_or(0),
            has_touchdown_since: s.touchdown_since_ns.is_some() as u32,
            pose_position_m: array(&s.pose.position_m),
            pose_attitude_q_wxyz: wxyz(&s.pose.attitude),
            armed_position_m: array(&s.armed_position_m),
            phase: flight_phase(s.phase),
            failsafe: failsafe_cause(s.cause),
            armed: s.armed as u32,
            in_air: s.in_air as u32,
            finished: s.finished as u32,
            flown: s.flown as u32,
            takeoff_target_z_m: s.takeoff_target_z_m,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &CommanderState) -> Result<(), String> {
        let q = state.pose_attitude_q_wxyz;
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6) {
            return Err(format!("the held attitude {q:?} is not a unit quaternion"));
        }
        let attitude = quaternion(&q);
        self.flight.restore(FlightState {
            phase: phase_of(state.phase),
            cause: cause_of(state.failsafe),
            armed: state.armed != 0,
            in_air: state.in_air != 0,
            flown: state.flown != 0,
            finished: state.finished != 0,
            stack_start_ns: (state.has_stack_start != 0).then_some(state.stack_start_ns),
            mission_origin_ns: state.mission_origin_ns,
            held_mission_s: state.held_mission_s,
            phase_start_ns: state.phase_start_ns,
            pose: Pose {
                position_m: vector(&state.pose_position_m),
                attitude,
            },
            armed_position_m: vector(&state.armed_position_m),
            touchdown_since_ns: (state.has_touchdown_since != 0)
                .then_some(state.touchdown_since_ns),
            takeoff_target_z_m: state.takeoff_target_z_m,
        });
        // The state follows the cycle in its header: the next estimate to read is that one's.
        self.previous_cycles_ns = [Some(state.header.cycle_stamp_ns), None];
        Ok(())
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let file = format!("scenarios/{}.toml", args.scenario);
    let scenario: Scenario = load_config(dir, &file, Scenario::validate)?;
    let config: CommanderConfig = load_config(dir, "commander.toml", CommanderConfig::validate)?;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    for name in &args.require {
        if !config.health.watched.contains(name) {
            anyhow::bail!(
                "--require {name}: not among commander.toml's [health] watched {:?}, so its health would never be heard",
                config.health.watched
            );
        }
    }
    let arming = if args.scenario_arms {
        Arming::Scenario
    } else {
        Arming::Operator
    };
    tracing::info!(
        scenario = %args.scenario,
        duration_s = scenario.duration_s(),
        arm_at_s = args.scenario_arms.then_some(scenario.arm_at_s),
        required = ?args.require,
        "{}{}",
        scenario.description,
        if args.scenario_arms { "" } else { " Disarmed until an operator arms." }
    );
    let requires = |name: &str| args.require.iter().any(|r| r == name);
    let bus = Bus::open("commander", &args.service)?;
    let mut imu = bus.waking_subscriber(interfaces::IMU, 4)?;
    let mut task = Commander {
        flight: Flight::new(
            config.flight,
            config.prearm,
            Trajectory::new(scenario),
            arming,
        )
        .with_offboard(Offboard::new(config.offboard))
        .with_ground_contact(GroundContact::new(config.ground_contact, vehicle.mass_kg)),
        health: HealthWatch::new(config.health),
        estimates: bus.waking_subscriber(interfaces::STATE_ESTIMATE, 8)?,
        recent_estimates: VecDeque::new(),
        seen_estimate_cycle_ns: None,
        refused_estimates: 0,
        healths: bus.subscriber(interfaces::HEALTH, 64)?,
        setpoint: bus.publisher(interfaces::POSE_SETPOINT)?,
        previous_cycles_ns: [None, None],
        lockstep_timeout: args.service.lockstep_wait(),
        gcs: GcsPorts {
            setpoints: bus.subscriber(interfaces::OFFBOARD_SETPOINT, 64)?,
            commands: bus.subscriber(interfaces::GCS_COMMAND, 16)?,
            status: bus.publisher(interfaces::COMMANDER_STATUS)?,
            last: CommanderStatus::default(),
            last_published_ns: None,
            looked: false,
        },
        commands_out: bus.subscriber(interfaces::ACTUATOR_COMMAND, 4)?,
        tilt_state: match requires("tilt-driver") {
            true => Some(bus.subscriber(interfaces::TILT_STATE, 4)?),
            false => None,
        },
        esc_status: match requires("esc-bridge") {
            true => Some(bus.subscriber(interfaces::ESC_STATUS, 4)?),
            false => None,
        },
        required: args.require.clone(),
    };
    run_swappable(
        &bus,
        &mut imu,
        &mut task,
        RunOptions::default(),
        &args.service,
    )
    .context("commander loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("commander", run_service)
}
