//! The allocator process: on each wrench setpoint, the twelve actuator commands, given the
//! tilts the drives report now: the tilt-driver's `TiltState` once it publishes (hardware,
//! emulated or real), else the simulator's `ActuatorState` (simulation). Before allocating it
//! judges the actuators (`monitor`): the rotor speeds the ESCs measure (`EscStatus`, once its
//! telemetry stamp is set; else the simulator's `ActuatorState`) against the commands, and each
//! tilt's fault flag, reading age and angle against its command; the allocation then goes
//! without a failed rotor, and treats a stuck or faulted tilt as fixed. Wrenches refused by
//! physics for longer than the hold are replaced by the fallback's (`fallback.rs`): the
//! commander's setpoint flown on the estimate.

use std::time::Duration;

use anyhow::Context;
use nalgebra::Vector3;
use voliro_allocator::fallback::{self, FallbackConfig, FallbackWrench, Plant};
use voliro_allocator::{
    produced_wrench, wrench_guard, Allocation, Allocator, AllocatorConfig, Availability,
    DriveReport, Monitor, MonitorState, ProducedWrench, RotorSpeeds, TiltReadings, WrenchGuard,
    WrenchLimits,
};
use voliro_runtime::convert::{array, is_unit_quaternion, quaternion, vector};
use voliro_runtime::prelude::*;
use voliro_vehicle::{RotorGeometry, VehicleParams};

use interfaces::{
    ActuatorCommand, ActuatorState, AllocatorState, DriveFault, EscStatus, EstimatorStatus,
    PoseSetpoint, StateEstimate, TiltState, Topic, WrenchSetpoint, ALLOCATOR_FLOOR_HISTORY,
};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
}

struct AllocatorTask {
    allocator: Allocator,
    measured: Subscriber<ActuatorState>,
    /// The tilt-driver's readings. Nobody publishes them in simulation, and then the
    /// simulator's actuator state is used exactly as before.
    tilt_state: Subscriber<TiltState>,
    /// The ESC bridge's status, with the ESCs' measured rotor speeds on hardware.
    esc_status: Subscriber<EscStatus>,
    command: Publisher<ActuatorCommand>,
    /// The actuator-fault detection and what it has found.
    monitor: Monitor,
    /// The availability the allocator refused last (rank below 6), so it is reported once.
    refused_availability: Option<Availability>,
    /// The newest command computed (rotor speeds, tilts): held for a cycle whose wrench is
    /// refused, and checked in shadow.
    last_command: Option<([f64; 6], [f64; 6])>,
    /// Wrenches refused (non-finite results, implausible values).
    refused_wrenches: u64,
    lockstep_timeout: Option<Duration>,
    /// The rotor model the measured speeds and tilts go through.
    geometry: RotorGeometry,
    /// This cycle's measured wrench, published with the command.
    produced: Option<ProducedWrench>,
    /// Refuses wrenches beyond the actuators' reach (`wrench_guard`).
    wrench_guard: WrenchGuard,
    wrench_limits: WrenchLimits,
    /// What flies once wrenches have been refused for the hold (`fallback.rs`), on the
    /// estimate and the commander's setpoint.
    fallback: FallbackConfig,
    plant: Plant,
    estimates: Subscriber<StateEstimate>,
    setpoints: Subscriber<PoseSetpoint>,
    /// Whether the last cycle flew the fallback (for the log and health).
    flying_fallback: bool,
}

impl Task for AllocatorTask {
    type Trigger = WrenchSetpoint;

    fn on_trigger(&mut self, wrench: &WrenchSetpoint) -> Result<Flow, TaskError> {
        let cycle = wrench.header.cycle_stamp_ns;
        self.tilt_state.receive()?;
        self.esc_status.receive()?;
        // Drained every cycle, so that the fallback finds this cycle's (published before the
        // wrench it caused) when it is needed.
        self.estimates.receive()?;
        self.setpoints.receive()?;
        let drives = self.tilt_state.latest().copied();
        let measured = if drives.is_some() {
            // On hardware nobody publishes it; in a simulation with drivers it has the rotors.
            self.measured.receive()?;
            self.measured.latest().copied()
        } else {
            match self.lockstep_timeout {
                Some(timeout) => self.measured.wait_for_cycle(cycle, timeout)?,
                None => {
                    self.measured.receive()?;
                    self.measured.latest().copied()
                }
            }
        };
        let tilts = match (&drives, &measured) {
            // The drives' newest readings (a faulted drive's is its last good one).
            (Some(d), _) => TiltReadings {
                tilt_rad: d.tilt_rad,
                read_stamp_ns: d.read_stamp_ns,
                report: d.fault.map(drive_report),
            },
            (None, Some(m)) => TiltReadings {
                tilt_rad: m.tilt_rad,
                read_stamp_ns: [m.measured_stamp_ns; 6],
                report: [DriveReport::Ok; 6],
            },
            // Until the drives have reported, assume they sit at the cable-neutral position
            // where they were homed.
            (None, None) => TiltReadings {
                tilt_rad: [0.0; 6],
                read_stamp_ns: [cycle; 6],
                report: [DriveReport::Ok; 6],
            },
        };
        let speeds = match (self.esc_status.latest(), &measured) {
            (Some(esc), _) if esc.rotor_speed_stamp_ns != 0 => Some(RotorSpeeds {
                speed_rad_s: esc.rotor_speed_rad_s,
                stamp_ns: esc.rotor_speed_stamp_ns,
            }),
            (_, Some(m)) => Some(RotorSpeeds {
                speed_rad_s: m.rotor_speed_rad_s,
                stamp_ns: m.measured_stamp_ns,
            }),
            _ => None,
        };
        self.produced = produced_wrench(&self.geometry, speeds.as_ref(), &tilts);
        let availability =
            self.monitor
                .observe(cycle, speeds.as_ref(), &tilts, self.last_command.as_ref());
        if let Err(e) = self.allocator.set_availability(&availability) {
            if self.refused_availability != Some(availability) {
                tracing::error!(
                    cycle_ns = cycle,
                    excluded_mask = availability.excluded_mask,
                    fixed_mask = availability.fixed_mask,
                    reason = %e,
                    "cannot allocate without these actuators: keeping the previous set"
                );
                self.refused_availability = Some(availability);
            }
        }
        // A rotor allocated without may have a reading that is no angle at all (that is why
        // it is without): the allocation gets the tilt it was last sent instead, which is
        // within the travel. Every other reading is checked by `allocate` as before.
        let in_use = self.allocator.availability();
        let mut tilt = tilts.tilt_rad;
        for (i, t) in tilt.iter_mut().enumerate() {
            if in_use.excluded_mask & (1 << i) != 0 {
                *t = self.last_command.map_or(0.0, |(_, tilts)| tilts[i]);
            }
        }
        let (force, moment) = (
            vector(&wrench.force_body_n),
            vector(&wrench.moment_body_n_m),
        );
        let verdict = self
            .wrench_guard
            .check(&self.wrench_limits, cycle, &force, &moment);
        if verdict == wrench_guard::Verdict::HoldLastCommand {
            let reason = self
                .wrench_guard
                .streak
                .last_refusal
                .unwrap_or("refused by physics");
            let fallback = self.fallback_wrench(cycle);
            self.note_fallback(cycle, fallback.is_some());
            let Some(fallback) = fallback else {
                return self.hold(wrench, &tilt, reason);
            };
            return match self.allocator.allocate_next(
                fallback.force_body_n,
                fallback.moment_body_n_m,
                &tilt,
                self.last_command.as_ref(),
            ) {
                Ok(allocation) => {
                    self.refused_wrenches += 1;
                    self.publish(wrench, &allocation)
                }
                Err(e) => self.hold(wrench, &tilt, &e.to_string()),
            };
        }
        self.note_fallback(cycle, false);
        // The differential allocation starts from the last command (handed over on a swap or
        // restart with the rest of the state, so a successor computes the same increment).
        let allocation = match self.allocator.allocate_next(
            vector(&wrench.force_body_n),
            vector(&wrench.moment_body_n_m),
            &tilt,
            self.last_command.as_ref(),
        ) {
            Ok(allocation) => allocation,
            Err(e) => return self.hold(wrench, &tilt, &e.to_string()),
        };
        self.publish(wrench, &allocation)
    }

    /// A restarted attitude-control waits in lockstep for the last command (its measured
    /// wrench): iceoryx2 delivers a topic's history only from inside the publisher.
    fn on_idle(&mut self) -> Result<(), TaskError> {
        self.command.update_connections()?;
        Ok(())
    }

    fn rejected_inputs(&self) -> u64 {
        self.measured.rejected()
            + self.tilt_state.rejected()
            + self.esc_status.rejected()
            + self.estimates.rejected()
            + self.setpoints.rejected()
            + self.refused_wrenches
    }

    fn degraded(&self) -> Option<String> {
        self.monitor.degraded_reason()
    }

    fn refusing_input(&self) -> Option<String> {
        if self.flying_fallback {
            return Some(format!(
                "wrench setpoints refused by physics for longer than {} s: the allocator flies the commander's setpoint itself",
                self.wrench_limits.hold_s
            ));
        }
        self.wrench_guard.degraded().map(str::to_string)
    }
}

impl AllocatorTask {
    /// Publishes `allocation` as this cycle's command, and keeps it as the last.
    fn publish(
        &mut self,
        wrench: &WrenchSetpoint,
        allocation: &Allocation,
    ) -> Result<Flow, TaskError> {
        let cycle = wrench.header.cycle_stamp_ns;
        if allocation.wrench_saturated {
            tracing::debug!(
                cycle_ns = cycle,
                mask = allocation.saturated_rotor_mask,
                "wrench saturated"
            );
        }
        self.last_command = Some((allocation.rotor_speed_rad_s, allocation.tilt_rad));
        self.command.publish(
            ActuatorCommand {
                rotor_speed_rad_s: allocation.rotor_speed_rad_s,
                tilt_rad: allocation.tilt_rad,
                achieved_force_body_n: array(&allocation.achieved_force_body_n),
                achieved_moment_body_n_m: array(&allocation.achieved_moment_body_n_m),
                saturated_rotor_mask: allocation.saturated_rotor_mask,
                wrench_saturated: allocation.wrench_saturated as u32,
                failed_rotor_mask: allocation.excluded_rotor_mask,
                fixed_tilt_mask: allocation.fixed_tilt_mask,
                ..self.with_produced_wrench()
            },
            wrench.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }

    /// The fallback's wrench for this cycle, once wrenches have been refused for the hold and
    /// if the estimate and the commander's setpoint are current and usable; else None (the
    /// last command is held). A disarmed setpoint (the commander disarms after a touchdown
    /// or on the operator's kill, never otherwise) asks for no wrench: the rotors stop.
    fn fallback_wrench(&self, cycle: u64) -> Option<FallbackWrench> {
        if !self.fallback.enabled || self.wrench_guard.degraded().is_none() {
            return None;
        }
        let max_age_ns = (self.fallback.input_max_age_s * 1e9) as u64;
        let current = |stamp_ns: u64| cycle.saturating_sub(stamp_ns) <= max_age_ns;
        let setpoint = self.setpoints.latest().filter(|s| {
            current(s.header.cycle_stamp_ns) && is_unit_quaternion(&s.attitude_q_wxyz)
        })?;
        if setpoint.armed == 0 {
            return Some(FallbackWrench {
                force_body_n: Vector3::zeros(),
                moment_body_n_m: Vector3::zeros(),
            });
        }
        let estimate = self.estimates.latest().filter(|e| {
            matches!(
                e.status,
                EstimatorStatus::Tracking
                    | EstimatorStatus::MocapTimeout
                    | EstimatorStatus::ImuDegraded
            ) && current(e.header.cycle_stamp_ns)
                && is_unit_quaternion(&e.attitude_q_wxyz)
        })?;
        let state = fallback::State {
            position_m: vector(&estimate.position_m),
            velocity_m_s: vector(&estimate.velocity_m_s),
            attitude: quaternion(&estimate.attitude_q_wxyz),
            body_rate_rad_s: vector(&estimate.body_rate_rad_s),
        };
        let reference = fallback::Reference {
            position_m: vector(&setpoint.position_m),
            velocity_m_s: vector(&setpoint.velocity_m_s),
            acceleration_m_s2: vector(&setpoint.acceleration_m_s2),
            attitude: quaternion(&setpoint.attitude_q_wxyz),
            body_rate_rad_s: vector(&setpoint.body_rate_rad_s),
        };
        let wrench = fallback::wrench(&self.fallback, &self.plant, &state, &reference);
        // Finite garbage in the setpoint or the estimate asks for a wrench beyond the
        // actuators' reach, as garbage wrenches do: not flown either.
        wrench_guard::within_reach(
            &self.wrench_limits,
            &wrench.force_body_n,
            &wrench.moment_body_n_m,
        )
        .then_some(wrench)
    }

    /// Logs the fallback's taking over and giving back.
    fn note_fallback(&mut self, cycle: u64, flying: bool) {
        if flying == std::mem::replace(&mut self.flying_fallback, flying) {
            return;
        }
        if flying {
            tracing::warn!(
                cycle_ns = cycle,
                refused_so_far = self.refused_wrenches,
                "wrenches refused for longer than the hold: the allocator flies the commander's setpoint itself (fallback)"
            );
        } else {
            tracing::info!(
                cycle_ns = cycle,
                refused_so_far = self.refused_wrenches,
                "the fallback gives control back"
            );
        }
    }
    /// A command carrying only this cycle's measured wrench (0 stamp: none).
    fn with_produced_wrench(&self) -> ActuatorCommand {
        match &self.produced {
            Some(p) => ActuatorCommand {
                measured_force_body_n: array(&p.force_body_n),
                measured_moment_body_n_m: array(&p.moment_body_n_m),
                measured_wrench_stamp_ns: p.stamp_ns,
                ..Default::default()
            },
            None => ActuatorCommand::default(),
        }
    }

    /// A wrench that cannot be allocated (corrupt, absurd) is refused, and the cycle is still
    /// answered: the actuators keep the last command (before any: the rotors stay idle, the
    /// tilts where they are). A command of zero thrust in flight is never the answer to a bad
    /// input.
    fn hold(
        &mut self,
        wrench: &WrenchSetpoint,
        measured_tilt_rad: &[f64; 6],
        reason: &str,
    ) -> Result<Flow, TaskError> {
        let cycle = wrench.header.cycle_stamp_ns;
        self.refused_wrenches += 1;
        // A burst of garbage is a thousand refusals a second: the 1st, 2nd, 4th, 8th ... are
        // logged, each with the count so far.
        if self.refused_wrenches.is_power_of_two() {
            tracing::warn!(
                cycle_ns = cycle,
                reason,
                refused_so_far = self.refused_wrenches,
                "wrench refused: holding the last command"
            );
        }
        let (mut rotor_speed_rad_s, tilt_rad) = self.last_command.unwrap_or((
            [0.0; 6],
            measured_tilt_rad.map(|t| {
                t.clamp(
                    -self.allocator.command_travel_rad(),
                    self.allocator.command_travel_rad(),
                )
            }),
        ));
        // A rotor found failed since that command was computed is not spun up by holding it.
        let excluded = self.allocator.availability().excluded_mask;
        for (i, speed) in rotor_speed_rad_s.iter_mut().enumerate() {
            if excluded & (1 << i) != 0 {
                *speed = 0.0;
            }
        }
        self.command.publish(
            ActuatorCommand {
                rotor_speed_rad_s,
                tilt_rad,
                // Not what the wrench asked: what the held command makes is not recomputed.
                wrench_saturated: 1,
                failed_rotor_mask: excluded,
                fixed_tilt_mask: self.allocator.availability().fixed_mask,
                ..self.with_produced_wrench()
            },
            wrench.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }
}

/// The driver's fault flag, as the detection reads it: whether the shaft is still where it was
/// last read.
fn drive_report(fault: DriveFault) -> DriveReport {
    match fault {
        DriveFault::None => DriveReport::Ok,
        // The drive holds its last target with its own loop (not answering), or is disabled
        // and held by its gear: the shaft is where it was read last, or moving to the last
        // target it was sent.
        DriveFault::NotReady => DriveReport::Faulted("not ready"),
        DriveFault::Timeout => DriveReport::Faulted("timeout"),
        DriveFault::Garbage => DriveReport::Faulted("garbage"),
        DriveFault::Overtemperature => DriveReport::Faulted("overtemperature"),
        DriveFault::DeviationError => DriveReport::Faulted("deviation error"),
        DriveFault::PortLost => DriveReport::Faulted("port lost"),
        DriveFault::CommandRejected => DriveReport::Faulted("command rejected"),
        // Its counts restarted wherever the shaft stood: the reading says nothing.
        DriveFault::NeedsHoming => DriveReport::PositionUnknown("needs homing"),
    }
}

fn floor_head(state: &AllocatorState) -> usize {
    state.floor_head as usize % ALLOCATOR_FLOOR_HISTORY
}

/// The last command carries over (it is what a refused wrench holds), and so does everything
/// the detection has found and the bounds and timers it judges with: a successor judges each
/// cycle exactly as the instance it replaces would have.
impl Swappable for AllocatorTask {
    type State = AllocatorState;

    fn state_topic() -> Topic<AllocatorState> {
        interfaces::ALLOCATOR_STATE
    }

    fn snapshot(&self) -> AllocatorState {
        let (rotor_speed_rad_s, tilt_rad) = self.last_command.unwrap_or_default();
        let m = self.monitor.state();
        AllocatorState {
            has_command: self.last_command.is_some() as u32,
            rotor_speed_rad_s,
            tilt_rad,
            monitor_cycle_ns: m.cycle_ns,
            previous_tilt_rad: m.previous_tilt_rad,
            has_previous_tilt: m.has_previous_tilt as u32,
            failed_rotor_mask: m.failed_rotor_mask,
            stuck_tilt_mask: m.stuck_tilt_mask,
            held_tilt_mask: m.held_tilt_mask,
            lost_tilt_mask: m.lost_tilt_mask,
            speed_floor_rad_s: m.speed_floor_rad_s,
            speed_deficit_since_ns: m.speed_deficit_since_ns,
            speed_judged_stamp_ns: m.speed_judged_stamp_ns,
            floor_history_rad_s: m.floor_history_rad_s,
            floor_history_stamp_ns: m.floor_history_stamp_ns,
            floor_head: m.floor_head as u32,
            tilt_lag_bound_rad: m.tilt_lag_bound_rad,
            tilt_off_since_ns: m.tilt_off_since_ns,
            tilt_clear_since_ns: m.tilt_clear_since_ns,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &AllocatorState) -> Result<(), String> {
        if state
            .floor_history_rad_s
            .iter()
            .flatten()
            .any(|v| !v.is_finite())
            || state.speed_floor_rad_s.iter().any(|v| !v.is_finite())
            || state.tilt_lag_bound_rad.iter().any(|v| !v.is_finite())
            || state.previous_tilt_rad.iter().any(|v| !v.is_finite())
        {
            return Err("allocator state has a non-finite detection bound".into());
        }
        self.last_command =
            (state.has_command != 0).then_some((state.rotor_speed_rad_s, state.tilt_rad));
        self.monitor.restore(&MonitorState {
            cycle_ns: state.monitor_cycle_ns,
            previous_tilt_rad: state.previous_tilt_rad,
            has_previous_tilt: state.has_previous_tilt != 0,
            failed_rotor_mask: state.failed_rotor_mask,
            stuck_tilt_mask: state.stuck_tilt_mask,
            held_tilt_mask: state.held_tilt_mask,
            lost_tilt_mask: state.lost_tilt_mask,
            speed_floor_rad_s: state.speed_floor_rad_s,
            speed_deficit_since_ns: state.speed_deficit_since_ns,
            speed_judged_stamp_ns: state.speed_judged_stamp_ns,
            floor_history_rad_s: state.floor_history_rad_s,
            floor_history_stamp_ns: state.floor_history_stamp_ns,
            floor_head: floor_head(state),
            tilt_lag_bound_rad: state.tilt_lag_bound_rad,
            tilt_off_since_ns: state.tilt_off_since_ns,
            tilt_clear_since_ns: state.tilt_clear_since_ns,
        });
        Ok(())
    }

    fn check_shadow_output(&self) -> Result<(), String> {
        match &self.last_command {
            Some((speeds, tilts)) => self.allocator.check_command(speeds, tilts),
            None => Err("no command computed".into()),
        }
    }
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: AllocatorConfig = load_config(dir, "allocator.toml", AllocatorConfig::validate)?;
    let allocator = Allocator::new(&vehicle, &config).context("building the allocation")?;
    let monitor = Monitor::new(&vehicle, &config);
    let bus = Bus::open("allocator", &args.service)?;
    let mut wrenches = bus.waking_subscriber(interfaces::WRENCH_SETPOINT, 4)?;
    let mut task = AllocatorTask {
        allocator,
        measured: bus.waking_subscriber(interfaces::ACTUATOR_STATE, 4)?,
        tilt_state: bus.subscriber(interfaces::TILT_STATE, 4)?,
        esc_status: bus.subscriber(interfaces::ESC_STATUS, 4)?,
        command: bus.publisher(interfaces::ACTUATOR_COMMAND)?,
        monitor,
        refused_availability: None,
        last_command: None,
        refused_wrenches: 0,
        lockstep_timeout: args.service.lockstep_wait(),
        geometry: RotorGeometry::new(&vehicle),
        wrench_guard: WrenchGuard::default(),
        wrench_limits: wrench_guard::limits(
            &vehicle,
            config.max_wrench_reach_factor,
            config.refused_wrench_hold_s,
        ),
        produced: None,
        fallback: config.fallback.clone(),
        plant: Plant {
            mass_kg: vehicle.mass_kg,
            inertia_kg_m2: vehicle.inertia(),
            com_offset_m: vector(&vehicle.com_offset_m),
            gravity_m_s2: voliro_vehicle::GRAVITY_M_S2,
        },
        estimates: bus.subscriber(interfaces::STATE_ESTIMATE, 4)?,
        setpoints: bus.subscriber(interfaces::POSE_SETPOINT, 4)?,
        flying_fallback: false,
    };
    run_swappable(
        &bus,
        &mut wrenches,
        &mut task,
        RunOptions::default(),
        &args.service,
    )
    .context("allocator loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("allocator", run_service)
}
