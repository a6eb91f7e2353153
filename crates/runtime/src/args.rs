//! The command-line arguments every service takes.

use std::path::PathBuf;

/// Arguments common to every service binary. Services flatten this into their own parser.
#[derive(Debug, Clone, clap::Args)]
pub struct ServiceArgs {
    /// Directory holding the stack's TOML files (vehicle.toml, <service>.toml, iceoryx2.toml).
    #[arg(long, env = "VOLIRO_CONFIG_DIR", default_value = "config")]
    pub config_dir: PathBuf,
    /// Namespace of this stack on the bus. Two stacks with different namespaces never see each
    /// other (parallel test runs use this).
    #[arg(long, env = "VOLIRO_NAMESPACE", default_value = "default")]
    pub namespace: String,
    /// Instance id written into every header and into the node's name; the supervisor gives
    /// each instance of a process a new one. Defaults to the process id.
    #[arg(long)]
    pub instance_id: Option<u32>,
    /// Run in lockstep with the simulator: wait for each cycle's inputs instead of using the
    /// newest sample.
    #[arg(long, env = "VOLIRO_LOCKSTEP")]
    pub lockstep: bool,
    /// In lockstep, how long to wait for an input of the current cycle before reporting the
    /// stage that feeds it as stalled, s (wall clock).
    #[arg(long, env = "VOLIRO_LOCKSTEP_TIMEOUT_S", default_value_t = 5.0)]
    pub lockstep_timeout_s: f64,
    #[command(flatten)]
    pub handover: HandoverArgs,
    /// Inject a fault into one of this process's outputs, for tests:
    /// `<kind>:<topic>[@<from_s>..<until_s>]` (see `voliro_runtime::faults`). Repeatable.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<crate::faults::FaultSpec>,
}

/// How a swappable process starts: fresh, resuming a dead instance's state, or as the
/// replacement of a running instance. See `voliro_runtime::handover`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct HandoverArgs {
    /// Resume from the state the supervisor kept of the previous instance (a restart).
    #[arg(long)]
    pub resume: bool,
    /// Start as a hot-swap replacement: run beside the active instance without publishing,
    /// then take over at a cycle boundary.
    #[arg(long, conflicts_with = "resume")]
    pub standby: bool,
    /// Cycles the replacement computes in shadow, each output checked, before it asks for
    /// control.
    #[arg(long, default_value_t = 50)]
    pub shadow_cycles: u32,
    /// Longest wait for the other instance at each step of a handover, or for the kept state
    /// on `--resume`, s (wall clock; in lockstep the lockstep timeout applies).
    #[arg(long, default_value_t = 2.0)]
    pub handover_timeout_s: f64,
    /// On `--resume`: the oldest kept state taken, s of stack time from the cycle it follows
    /// to this instance's first cycle. An older one belongs to a vehicle that has moved on (a
    /// process stopped and started much later, a restart that waited): the instance starts
    /// from its initial state instead, and says so.
    #[arg(long, default_value_t = 1.0)]
    pub kept_state_max_age_s: f64,
}

impl ServiceArgs {
    /// The arguments of a tool or test that joins the stack in `namespace`: real time, no
    /// instance id of its own (its pid), a fresh start.
    pub fn new(config_dir: impl Into<PathBuf>, namespace: impl Into<String>) -> Self {
        Self {
            config_dir: config_dir.into(),
            namespace: namespace.into(),
            instance_id: None,
            lockstep: false,
            lockstep_timeout_s: 5.0,
            handover: HandoverArgs {
                shadow_cycles: 50,
                handover_timeout_s: 2.0,
                kept_state_max_age_s: 1.0,
                ..Default::default()
            },
            faults: Vec::new(),
        }
    }

    pub fn lockstep_timeout(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.lockstep_timeout_s.max(0.0))
    }

    /// How long a stage waits for an input of its cycle: `Some` in lockstep, `None` in real
    /// time (take the newest). What [`crate::ports::Subscriber::cycle_input`] takes.
    pub fn lockstep_wait(&self) -> Option<std::time::Duration> {
        self.lockstep.then(|| self.lockstep_timeout())
    }
}
