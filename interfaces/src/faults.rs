//! Fault injection on a running stack (`voliro fault`): the request, and the answer of the
//! process that applies it. A fault is acknowledged only by the process that applies it, once
//! it is in effect; a target or kind that nothing implements is refused before anything is
//! sent (the catalog is `voliro_runtime::faults::CATALOG`).

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::Header;

/// Most parameters one fault takes.
pub const FAULT_PARAMS: usize = 6;

/// One named parameter, its unit in its name (`thrust_scale`, `extra_s`, `offset_rad`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("voliro::FaultParam::v8")]
pub struct FaultParam {
    /// NUL-padded ASCII; empty: unused.
    pub key: [u8; 24],
    pub value: f64,
}

/// Start or end a fault.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::FaultAction::v8")]
pub enum FaultAction {
    #[default]
    Start,
    End,
}

/// A fault to apply, on [`crate::FAULT_REQUEST`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::FaultRequest::v8")]
pub struct FaultRequest {
    pub header: Header,
    /// Chosen by the requester; every answer carries it.
    pub fault_id: u64,
    pub action: FaultAction,
    pub param_count: u32,
    /// `<process>`, `<process>:<topic>`, or a part of the simulated vehicle (`rotor-3`,
    /// `mocap`, ...), NUL-padded ASCII.
    pub target: [u8; 48],
    /// `off`, `stuck`, `garbage`, ... (NUL-padded ASCII).
    pub kind: [u8; 16],
    /// How long it lasts once applied, ns; 0: until ended.
    pub duration_ns: u64,
    pub params: [FaultParam; FAULT_PARAMS],
}

impl Default for FaultRequest {
    fn default() -> Self {
        Self {
            header: Header::default(),
            fault_id: 0,
            action: FaultAction::default(),
            param_count: 0,
            target: [0; 48],
            kind: [0; 16],
            duration_ns: 0,
            params: [FaultParam::default(); FAULT_PARAMS],
        }
    }
}

/// Where a fault is.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("voliro::FaultState::v8")]
pub enum FaultState {
    /// In effect from `start_cycle_ns`.
    #[default]
    Applied,
    /// The process that would apply it cannot (`reason`); nothing changed.
    Refused,
    /// Over at `end_cycle_ns`.
    Ended,
}

/// The applying process's answer, on [`crate::FAULT_STATUS`]. Scheduled faults (a scenario's
/// `[[fault]]`) are answered the same way when they take effect and when they end.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("voliro::FaultStatus::v8")]
pub struct FaultStatus {
    pub header: Header,
    pub fault_id: u64,
    pub state: FaultState,
    /// The process that applied (or refused) it.
    pub applied_by_pid: u32,
    pub target: [u8; 48],
    pub kind: [u8; 16],
    /// The first cycle it acted on, ns (stack clock).
    pub start_cycle_ns: u64,
    /// The first cycle it no longer acted on, ns; 0 while it lasts.
    pub end_cycle_ns: u64,
    /// Why it was refused (NUL-padded UTF-8).
    pub reason: [u8; 128],
}

impl Default for FaultStatus {
    fn default() -> Self {
        Self {
            header: Header::default(),
            fault_id: 0,
            state: FaultState::default(),
            applied_by_pid: 0,
            target: [0; 48],
            kind: [0; 16],
            start_cycle_ns: 0,
            end_cycle_ns: 0,
            reason: [0; 128],
        }
    }
}
