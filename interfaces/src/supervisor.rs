//! The supervisor's messages: what it is asked to do (`voliro swap`), what happened to the
//! processes it runs, the stack's status (`voliro status`), and the lockstep pause it uses to
//! act at an exact simulated instant.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{Header, HealthState};

/// Most processes one stack runs.
pub const MAX_STACK_PROCESSES: usize = 16;

/// What the supervisor is asked to do.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::SupervisorRequestKind::v8")]
pub enum SupervisorRequestKind {
    /// Replace the running instance of `process` by a new one (hot-swap).
    #[default]
    Swap,
}

/// A request to the supervisor, on [`crate::SUPERVISOR_REQUEST`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::SupervisorRequest::v8")]
pub struct SupervisorRequest {
    pub header: Header,
    /// Chosen by the requester; the supervisor's answer carries it.
    pub request_id: u64,
    pub kind: SupervisorRequestKind,
    pub reserved: u32,
    /// NUL-padded ASCII.
    pub process: [u8; 32],
    /// The new instance's binary, an absolute path; empty: the running one's.
    pub binary: [u8; 256],
    /// The new instance's config directory, an absolute path; empty: the running one's.
    pub config_dir: [u8; 256],
}

impl Default for SupervisorRequest {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            kind: SupervisorRequestKind::default(),
            reserved: 0,
            process: [0; 32],
            binary: [0; 256],
            config_dir: [0; 256],
        }
    }
}

/// What happened.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::SupervisorEventKind::v8")]
pub enum SupervisorEventKind {
    /// A process was started.
    #[default]
    Started,
    /// A process exited or was killed (`exit_code`, `signal`).
    Exited,
    /// A process stopped cycling while its trigger kept coming, or stopped reporting health:
    /// the supervisor killed it.
    Hung,
    /// A process that had died published its first output again, `latency_us` after its
    /// death.
    Restarted,
    /// A process died more often than its restart limit allows: it stays down.
    GaveUp,
    /// A swap of `process` is done: `pid` is the new instance, `previous_pid` the old.
    SwapDone,
    /// A swap was refused (`detail` says why); the old instance keeps control.
    SwapRefused,
}

/// One supervisor event, on [`crate::SUPERVISOR_EVENT`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::SupervisorEvent::v8")]
pub struct SupervisorEvent {
    pub header: Header,
    /// The request this answers, 0 for events nobody asked for.
    pub request_id: u64,
    pub kind: SupervisorEventKind,
    pub instance_id: u32,
    pub process: [u8; 32],
    pub pid: u32,
    pub previous_pid: u32,
    /// Exit code, or -1 if it was killed by a signal.
    pub exit_code: i32,
    /// The signal that killed it, 0 if none.
    pub signal: i32,
    /// `Restarted`: from the death to the new instance's first output; `SwapDone`: from the
    /// request to the new instance's first output, µs.
    pub latency_us: u64,
    /// Why, in words (NUL-padded UTF-8).
    pub detail: [u8; 192],
}

impl Default for SupervisorEvent {
    fn default() -> Self {
        Self {
            header: Header::default(),
            request_id: 0,
            kind: SupervisorEventKind::default(),
            instance_id: 0,
            process: [0; 32],
            pid: 0,
            previous_pid: 0,
            exit_code: 0,
            signal: 0,
            latency_us: 0,
            detail: [0; 192],
        }
    }
}

/// Where a supervised process is in its life.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::ProcessRunState::v8")]
pub enum ProcessRunState {
    #[default]
    Starting,
    Running,
    /// A replacement is in shadow beside it.
    Swapping,
    /// Dead, to be restarted.
    Restarting,
    /// Dead, and stays so (policy `never`, or the restart limit was reached).
    Down,
    /// Exited as planned (the flight is over).
    Stopped,
}

/// One process in [`StackStatus`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::ProcessStatus::v8")]
pub struct ProcessStatus {
    pub name: [u8; 32],
    pub pid: u32,
    /// The instance whose outputs count.
    pub active_instance_id: u32,
    pub restarts: u32,
    pub state: ProcessRunState,
    /// The newest health report of the active instance.
    pub health: HealthState,
    pub reserved: u32,
    /// Cycles of the active instance.
    pub cycles: u64,
}

/// The supervisor's view of the stack, at 2 Hz and on every change, on
/// [`crate::STACK_STATUS`].
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::StackStatus::v8")]
pub struct StackStatus {
    pub header: Header,
    /// The supervisor's process id.
    pub supervisor_pid: u32,
    /// Entries of `processes` in use.
    pub count: u32,
    pub processes: [ProcessStatus; MAX_STACK_PROCESSES],
}

/// The lockstep pause.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::LockstepPhase::v8")]
pub enum LockstepPhase {
    /// The simulator has applied the command of `cycle_stamp_ns` and waits before the next
    /// step: every stage is idle.
    #[default]
    Paused,
    /// The supervisor is done: the simulator may step on.
    Resume,
}

/// On [`crate::LOCKSTEP_CONTROL`]: the simulator (Paused) and the supervisor (Resume).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::LockstepControl::v8")]
pub struct LockstepControl {
    pub header: Header,
    pub phase: LockstepPhase,
    pub reserved: u32,
    pub cycle_stamp_ns: u64,
}
