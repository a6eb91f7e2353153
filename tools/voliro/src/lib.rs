//! The `voliro` command's library: the command line over `voliro_supervisor` (which runs the
//! stack, in lockstep, real time or as services). Here: recording a flight (`sim`, `recorder`),
//! flight logs with their metrics and plots, the bus tools (`inspect`, `ops`, `fault`, the
//! operator's commands), one-shot allocation (`alloc`), benchmarks, and the estimator run offline
//! on recorded files (`offline`).

pub mod alloc;
pub mod bench;
pub mod drive_monitor;
pub mod euler;
pub mod fault;
pub mod flight_log;
pub mod inspect;
pub mod mcap_log;
pub mod metrics;
pub mod montecarlo;
pub mod offline;
pub mod operator_cli;
pub mod ops;
pub mod plots;
pub mod recorder;
pub mod recording_cli;
pub mod replay;
pub mod sim;
pub mod summary;
