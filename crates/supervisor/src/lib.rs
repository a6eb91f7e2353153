//! The supervisor every way of running the stack shares (`voliro sim`, `voliro launch`, the
//! tests): the stack's one description (`config/stack.toml`), starting each process as its own
//! binary, noticing one that exits, is killed or hangs, restarting it per its policy with the
//! state its dead instance left, and hot-swapping one while the vehicle flies.

pub mod child;
pub mod config;
pub mod faults;
pub mod keeper;
pub mod placement;
pub mod supervisor;
pub mod swap;

pub use child::{Ending, ProcessSpec, Start};
pub use config::{
    KeeperConfig, ProcessConfig, RestartLimit, RestartPolicy, StackConfig, StackConfigError,
    SwapLimits, WhenMissing,
};
pub use placement::{CpuClaim, Placement, PlacementConfig};
pub use supervisor::{ActionRecord, Ended, Supervisor};
pub use swap::SwapTo;
