//! The tilt-driver process: on each actuator command, the tilt targets to the MCBL drives; the
//! measured tilts published as `TiltState`.
//!
//! Stamps: the line threads stamp each reading with this process's wall clock
//! (`monotonic_ns`) when its `POS` had gone out, the earliest the drive can have sampled it.
//! Each reading's stamp is moved onto the stack clock once, when it is first published, with
//! the offset between the newest command's header stamp and the wall clock at its arrival, so
//! that it compares with the stack's other stamps (exactly so in real time; before the first
//! command they are the process clock) and does not move with later commands (`StackStamps`).
//!
//! Homing: see `voliro_tilt_driver::homing`. `--rehome <drive>` after putting the tilt at its
//! zero by hand; the drives that need homing are kept in `--homing-state`.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use voliro_runtime::prelude::*;
use voliro_tilt_driver::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{ActuatorCommand, DriveFault, TiltState, ROTOR_COUNT};

#[derive(clap::Parser)]
struct Args {
    #[command(flatten)]
    service: ServiceArgs,
    /// The driver's config file in the config directory.
    #[arg(long, default_value = "tilt-driver.toml")]
    config: String,
    /// Re-home this drive at start-up (`HO`: its present position becomes 0): only after
    /// putting its tilt where the drive is to read 0 by hand. Repeatable; `all` for every drive.
    #[arg(long, value_name = "DRIVE")]
    rehome: Vec<String>,
    /// The file that keeps the drives that need homing across restarts (default: in the
    /// temporary directory, named after the namespace).
    #[arg(long, value_name = "FILE")]
    homing_state: Option<PathBuf>,
}

struct TiltTask {
    driver: TiltDriver,
    state: Publisher<TiltState>,
    /// The readings' stamps on the stack clock, each fixed when first published.
    stamps: StackStamps,
    homing: HomingState,
    /// The drives that need homing as last written to `homing`.
    needs_homing: Vec<String>,
}

fn fault(f: TiltFault) -> DriveFault {
    match f {
        TiltFault::None => DriveFault::None,
        TiltFault::NotReady => DriveFault::NotReady,
        TiltFault::Timeout => DriveFault::Timeout,
        TiltFault::Garbage => DriveFault::Garbage,
        TiltFault::Overtemperature => DriveFault::Overtemperature,
        TiltFault::DeviationError => DriveFault::DeviationError,
        TiltFault::PortLost => DriveFault::PortLost,
        TiltFault::CommandRejected => DriveFault::CommandRejected,
        TiltFault::NeedsHoming => DriveFault::NeedsHoming,
    }
}

impl TiltTask {
    /// Keeps the file of drives that need homing up to date.
    fn record_homing(&mut self, faults: &[TiltFault; ROTOR_COUNT]) {
        let mut names: Vec<String> = self
            .driver
            .drive_names()
            .into_iter()
            .filter(|(r, _)| faults[*r] == TiltFault::NeedsHoming)
            .map(|(_, n)| n)
            .collect();
        names.sort();
        if names != self.needs_homing {
            if let Err(e) = self.homing.store(&names) {
                tracing::error!(file = %self.homing.path().display(), error = %e,
                    "cannot record the drives that need homing");
                return;
            }
            self.needs_homing = names;
        }
    }

    fn publish(&mut self, cycle_stamp_ns: u64) -> Result<(), TaskError> {
        let s = self.driver.snapshot();
        self.record_homing(&s.fault);
        let message = TiltState {
            tilt_rad: s.tilt_rad,
            read_stamp_ns: self.stamps.readings(s.read_stamp_ns),
            fault: s.fault.map(fault),
            budget_command_rate_hz: s.budget_command_rate_hz,
            achieved_command_rate_hz: s.achieved_command_rate_hz,
            refused_commands: s.refused_commands,
            ..Default::default()
        };
        let now = self.stamps.to_stack(monotonic_ns());
        self.state.publish(message, now, cycle_stamp_ns)?;
        Ok(())
    }
}

impl Task for TiltTask {
    type Trigger = ActuatorCommand;

    fn on_trigger(&mut self, command: &ActuatorCommand) -> Result<Flow, TaskError> {
        self.stamps
            .command_arrived(command.header.stamp_ns, monotonic_ns());
        let submitted = self.driver.submit(&command.tilt_rad);
        self.publish(command.header.cycle_stamp_ns)?;
        submitted.map_err(|e| {
            TaskError::Input(format!("cycle {} ns: {e}", command.header.cycle_stamp_ns))
        })?;
        Ok(Flow::Continue)
    }

    fn on_deadline_missed(&mut self, _silent_for: std::time::Duration) -> Result<Flow, TaskError> {
        // The drives hold their last targets; the state still goes out.
        self.publish(0)?;
        Ok(Flow::Continue)
    }

    fn rejected_inputs(&self) -> u64 {
        self.driver.snapshot().refused_commands
    }
}

/// Who needs homing and who is re-homed now: the state file's drives, less those named with
/// `--rehome`.
fn homing_at_start(
    config: &TiltDriverConfig,
    state: &HomingState,
    rehome: &[String],
) -> anyhow::Result<Homing> {
    let rehome: Vec<String> = if rehome.iter().any(|r| r == "all") {
        config.drives.iter().map(|d| d.name.clone()).collect()
    } else {
        rehome.to_vec()
    };
    let latched = state
        .load()
        .with_context(|| format!("reading {}", state.path().display()))?
        .into_iter()
        .filter(|d| !rehome.contains(d))
        .collect();
    Ok(Homing { latched, rehome })
}

fn run_service(args: Args) -> anyhow::Result<()> {
    let dir = &args.service.config_dir;
    let vehicle: VehicleParams = load_config(dir, "vehicle.toml", VehicleParams::validate)?;
    let config: TiltDriverConfig = load_config(dir, &args.config, TiltDriverConfig::validate)?;
    let homing_state = args.homing_state.clone().map_or_else(
        || HomingState::default_for(&args.service.namespace),
        HomingState::new,
    );
    let homing = homing_at_start(&config, &homing_state, &args.rehome)?;
    let bus = Bus::open("tilt-driver", &args.service)?;
    let mut commands = bus.waking_subscriber(interfaces::ACTUATOR_COMMAND, 4)?;
    let state = bus.publisher(interfaces::TILT_STATE)?;
    // Start-up before the loop: a drive that does not come up is named, and the process never
    // reports Running.
    let clock = Arc::new(monotonic_ns);
    let driver = TiltDriver::start_homing(&config, vehicle.tilt_travel_rad, clock, &homing)
        .context("starting the tilt drives")?;
    let s = driver.snapshot();
    tracing::info!(
        budget_command_rate_hz = s.budget_command_rate_hz,
        baud = config.baud_rate,
        needs_homing = ?homing.latched,
        rehomed = ?homing.rehome,
        "tilt drives ready"
    );
    let mut task = TiltTask {
        driver,
        state,
        stamps: StackStamps::default(),
        homing: homing_state,
        // Unknown until written: the first publish rewrites the file (a re-homed drive leaves it).
        needs_homing: vec!["?".into()],
    };
    run(&bus, &mut commands, &mut task, RunOptions::default()).context("tilt-driver loop")?;
    Ok(())
}

fn main() -> std::process::ExitCode {
    service_main("tilt-driver", run_service)
}
