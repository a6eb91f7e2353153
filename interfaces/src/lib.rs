//! The contract between the Voliro stack's processes: every message type, every service name and
//! every QoS setting. No logic lives here.
//!
//! Frames and units, everywhere on the bus:
//! - world frame W is **NED** (x north, y east, z down), metres;
//! - body frame B is **FRD** (x forward, y right, z down), origin at the centre of gravity;
//! - quaternions are Hamilton, scalar first, `q_wb` rotates body vectors into the world frame;
//! - times are nanoseconds on the stack clock (simulated time in lockstep, `CLOCK_MONOTONIC`
//!   otherwise).
//!
//! Every payload is `#[repr(C)]`, fixed size and [`ZeroCopySend`], and carries a [`Header`].
//! Type names carry the [`INTERFACE_VERSION`], so a process built from another revision fails to
//! open the service instead of misreading its memory.

pub mod drivers;
pub mod faults;
pub mod gcs;
pub mod handover;
pub mod messages;
pub mod services;
pub mod supervisor;

pub use drivers::*;
pub use faults::*;
pub use gcs::*;
pub use handover::*;
pub use messages::*;
pub use services::*;
pub use supervisor::*;

pub use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever the layout or meaning of any message changes.
pub const INTERFACE_VERSION: u32 = 8;

/// Number of rotor units (each one a rotor speed and a tilt angle).
pub const ROTOR_COUNT: usize = 6;
