//! The runtime every Voliro service shares: command-line arguments, typed config loading,
//! tracing, the iceoryx2 node and typed ports, the event-driven trigger loop with its deadline
//! and health reporting, lockstep waits, real-time scheduling, and clean shutdown on
//! SIGINT/SIGTERM.
//!
//! A service is a [`Task`]: it creates its ports from a [`Bus`] and the runtime calls
//! [`Task::on_trigger`] each time its trigger input arrives. No service writes its own loop.
//! A [`Swappable`](handover::Swappable) task also says what its state is, and the runtime
//! hands it over: to a restarted instance, and to a hot-swapped replacement.

pub mod args;
pub mod bus;
pub mod clock;
pub mod config;
pub mod convert;
pub mod doorbell;
pub mod faults;
pub mod fence;
pub mod handover;
pub mod logging;
pub mod message;
pub mod operator;
pub mod peers;
pub mod plausibility;
pub mod ports;
pub mod realtime;
pub mod service_main;
pub mod systemd;
pub mod task;
pub mod text;
pub mod wakeups;

pub mod prelude {
    pub use crate::args::{HandoverArgs, ServiceArgs};
    pub use crate::bus::{Bus, BusError};
    pub use crate::clock::monotonic_ns;
    pub use crate::config::{load_config, ConfigError};
    pub use crate::handover::{run_swappable, Swappable};
    pub use crate::logging::init_tracing;
    pub use crate::message::Message;
    pub use crate::peers::wait_until_running;
    pub use crate::ports::{Publisher, ReceiveOutcome, Subscriber};
    pub use crate::service_main::service_main;
    pub use crate::task::{
        run, run_paced, run_paced_reporting, run_paced_waking, shutdown_requested, Flow, Paced,
        PacedReport, RunOptions, Task, TaskError, TriggerPolicy,
    };
    pub use voliro_interfaces as interfaces;
}
