//! The `voliro` command's library: launching and recording a flight of the whole stack
//! (`sim`, `schedule`, `recorder`; the processes are run by `voliro_supervisor`), flight logs with their metrics and plots, one-shot allocation
//! (`alloc`), and the estimator run offline on recorded files (`offline`).

pub mod alloc;
pub mod bench;
pub mod drive_monitor;
pub mod euler;
pub mod fault;
pub mod flight_log;
pub mod hardware;
pub mod inspect;
pub mod keeper;
pub mod launch;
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
pub mod schedule;
pub mod scheduled_faults;
pub mod sim;
pub mod stack_plan;
pub mod summary;
pub mod systemd_units;
