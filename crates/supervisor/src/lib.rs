//! The supervisor every way of running the stack shares (`voliro sim`, `voliro launch`, the
//! systemd units, the tests): the stack's one description (`config/stack.toml`) and the plan
//! made from it, starting each process as its own binary, noticing one that exits, is killed or
//! hangs, restarting it per its policy with the state its dead instance left (the keeper), and
//! hot-swapping one while the vehicle flies. The `voliro` command is the command line over it.
//!
//! - `config`, `stack_plan`: what the stack is, and which processes a run starts, with what.
//! - `member`, `supervisor` (with its `swap`, `faults` and `hangs` parts), `child`, `placement`: the
//!   processes while they run.
//! - `keeper`: the state a dead instance left, kept for its restart (and its own service).
//! - `schedule`, `scheduled_faults`: a lockstep run's timed swaps, kills, hangs and faults.
//! - `launch`: a real-time stack in the foreground; `systemd_units`: the same as system services.
//! - `hardware`: emulated hardware's per-run config; `fault_target`: what a fault may name.

pub mod child;
pub mod config;
pub mod fault_target;
pub mod hardware;
pub mod keeper;
pub mod launch;
pub mod member;
pub mod placement;
pub mod schedule;
pub mod scheduled_faults;
pub mod stack_plan;
pub mod supervisor;
pub mod systemd_units;

pub use child::{Ending, ProcessSpec, Start};
pub use config::{
    KeeperConfig, ProcessConfig, RestartLimit, RestartPolicy, StackConfig, StackConfigError,
    SwapLimits, WhenMissing,
};
pub use member::{ActionRecord, SwapTo};
pub use placement::{CpuClaim, Placement, PlacementConfig};
pub use supervisor::{Ended, Supervisor};
