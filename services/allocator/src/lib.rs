//! Control allocation for Voliro: the static 6×12 effectiveness, the pseudo-inverse, the rotor limits and the tilt choice.
//!
//! Following PX4's split, `effectiveness` turns the geometry into A_static (derived from
//! first principles, not copied from the paper), `solver` finds the decomposed forces within
//! the limits, `tilt` and `tilt_aware` turn them into tilts and speeds, and `allocator` puts it
//! together behind [`Allocator::allocate`]. No iceoryx2 here: `main.rs` converts messages.

pub mod allocator;
pub mod bench;
pub mod config;
pub mod differential;
pub mod effectiveness;
pub mod fallback;
pub mod monitor;
pub mod produced;
pub mod solver;
pub mod tilt;
pub mod tilt_aware;
pub mod wrench_guard;

pub use allocator::{
    Allocation, AllocationError, Allocator, AllocatorBuildError, Availability, PreviousCommand,
};
pub use config::{
    AllocationMethod, AllocatorConfig, ConfigError, ConfigLoadError, DifferentialConfig,
};
pub use effectiveness::{DecomposedForces, Effectiveness, Wrench};
pub use monitor::{DriveReport, Monitor, MonitorState, RotorSpeeds, TiltReadings};
pub use produced::{produced_wrench, ProducedWrench};
pub use solver::{Solution, SolveOutcome, Solver, SolverBuildError};
pub use wrench_guard::{WrenchGuard, WrenchLimits};

/// The types a service needs.
pub mod prelude {
    pub use crate::{
        Allocation, AllocationError, Allocator, AllocatorBuildError, AllocatorConfig, Availability,
        ConfigLoadError, SolveOutcome,
    };
}
