//! The allocator process: on each wrench setpoint, the twelve actuator commands, given the
//! tilts the drives report now: the tilt-driver's `TiltState` once it publishes (hardware,
//! emulated or real), else the simulator's `ActuatorState` (simulation).

use std::time::Duration;

use anyhow::Context;
use voliro_allocator::{Allocator, AllocatorConfig};
use voliro_runtime::convert::{array, vector};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{
    ActuatorCommand, ActuatorState, AllocatorState, TiltState, Topic, WrenchSetpoint,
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
    command: Publisher<ActuatorCommand>,
    /// The newest command computed (rotor speeds, tilts): held for a cycle whose wrench is
    /// refused, and checked in shadow.
    last_command: Option<([f64; 6], [f64; 6])>,
    /// Wrenches refused (non-finite results, implausible values).
    refused_wrenches: u64,
    lockstep_timeout: Option<Duration>,
}

impl Task for AllocatorTask {
    type Trigger = WrenchSetpoint;

    fn on_trigger(&mut self, wrench: &WrenchSetpoint) -> Result<Flow, TaskError> {
        let cycle = wrench.header.cycle_stamp_ns;
        self.tilt_state.receive()?;
        let tilt = if let Some(drives) = self.tilt_state.latest() {
            // The drives' newest readings (a faulted drive's is its last good one).
            drives.tilt_rad
        } else {
            let measured = match self.lockstep_timeout {
                Some(timeout) => self.measured.wait_for_cycle(cycle, timeout)?,
                None => {
                    self.measured.receive()?;
                    self.measured.latest().copied()
                }
            };
            // Until the drives have reported, assume they sit at the cable-neutral position
            // where they were homed.
            measured.map_or([0.0; 6], |m| m.tilt_rad)
        };
        let allocation = match self.allocator.allocate(
            vector(&wrench.force_body_n),
            vector(&wrench.moment_body_n_m),
            &tilt,
        ) {
            Ok(allocation) => allocation,
            Err(e) => return self.hold(wrench, &tilt, &e.to_string()),
        };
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
                ..Default::default()
            },
            wrench.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }

    fn rejected_inputs(&self) -> u64 {
        self.measured.rejected() + self.tilt_state.rejected() + self.refused_wrenches
    }
}

impl AllocatorTask {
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
        tracing::warn!(
            cycle_ns = cycle,
            reason,
            "wrench refused: holding the last command"
        );
        let (rotor_speed_rad_s, tilt_rad) = self.last_command.unwrap_or((
            [0.0; 6],
            measured_tilt_rad.map(|t| {
                t.clamp(
                    -self.allocator.command_travel_rad(),
                    self.allocator.command_travel_rad(),
                )
            }),
        ));
        self.command.publish(
            ActuatorCommand {
                rotor_speed_rad_s,
                tilt_rad,
                // Not what the wrench asked: what the held command makes is not recomputed.
                wrench_saturated: 1,
                ..Default::default()
            },
            wrench.header.stamp_ns,
            cycle,
        )?;
        Ok(Flow::Continue)
    }
}

/// The last command carries over (it is what a refused wrench holds).
impl Swappable for AllocatorTask {
    type State = AllocatorState;

    fn state_topic() -> Topic<AllocatorState> {
        interfaces::ALLOCATOR_STATE
    }

    fn snapshot(&self) -> AllocatorState {
        let (rotor_speed_rad_s, tilt_rad) = self.last_command.unwrap_or_default();
        AllocatorState {
            has_command: self.last_command.is_some() as u32,
            rotor_speed_rad_s,
            tilt_rad,
            ..Default::default()
        }
    }

    fn restore(&mut self, state: &AllocatorState) -> Result<(), String> {
        self.last_command =
            (state.has_command != 0).then_some((state.rotor_speed_rad_s, state.tilt_rad));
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
    let bus = Bus::open("allocator", &args.service)?;
    let mut wrenches = bus.waking_subscriber(interfaces::WRENCH_SETPOINT, 4)?;
    let mut task = AllocatorTask {
        allocator,
        measured: bus.waking_subscriber(interfaces::ACTUATOR_STATE, 4)?,
        tilt_state: bus.subscriber(interfaces::TILT_STATE, 4)?,
        command: bus.publisher(interfaces::ACTUATOR_COMMAND)?,
        last_command: None,
        refused_wrenches: 0,
        lockstep_timeout: args.service.lockstep_wait(),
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
