//! One tilt drive as the driver sees it: its setup, its fault state, and the signs by which a
//! drive that has reset gives itself away. The start-up probe is in [`crate::probe`].

use std::time::{Duration, Instant};

use crate::link::LinkError;
use crate::protocol::ErrorAnswer;
use crate::units::{TiltConversion, TiltLimits, HALL_COUNTS_PER_MOTOR_REV};

pub use crate::protocol::{NUMBER_ANSWER_BYTES, OK_ANSWER_BYTES};
pub use crate::values::{OST_DEVIATION_ERROR, OST_OVERTEMPERATURE};

/// A position within this of 0 counts reads as a counter that started again (the slack of the
/// position jump check).
pub const ZERO_TOLERANCE_COUNTS: i64 = 300;
/// A reset shows in the position only if the shaft was at least this far from 0 counts
/// (1.4° at the output with the 256:1 gear): nearer, a real drive's overshoot towards 0 could
/// pass for it.
pub const RESET_VISIBLE_COUNTS: i64 = 10 * ZERO_TOLERANCE_COUNTS;

/// What is wrong with a drive (mirrors the bus's `DriveFault`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum TiltFault {
    /// Answering and enabled.
    None,
    /// Not yet through start-up.
    #[default]
    NotReady,
    Timeout,
    Garbage,
    Overtemperature,
    DeviationError,
    PortLost,
    CommandRejected,
    /// The drive has reset since it was homed: its position counter no longer tells where the
    /// shaft is. Never cleared by the driver itself (`--rehome`, see `crate::homing`).
    NeedsHoming,
}

impl TiltFault {
    pub fn from_link(error: &LinkError) -> Self {
        match error {
            LinkError::Timeout { .. } | LinkError::Unsettled { .. } => TiltFault::Timeout,
            LinkError::Garbage { .. }
            | LinkError::Unexpected { .. }
            | LinkError::Impossible { .. } => TiltFault::Garbage,
            LinkError::Rejected {
                error: ErrorAnswer::Overtemperature,
                ..
            } => TiltFault::Overtemperature,
            LinkError::Rejected { .. } => TiltFault::CommandRejected,
            LinkError::Io(_) => TiltFault::PortLost,
        }
    }
}

/// A drive's fixed setup, from the config.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSetup {
    pub name: String,
    /// 0..6, the paper's rotor number minus one.
    pub rotor_index: usize,
    /// Sent in front of every frame on a shared line.
    pub node: Option<u8>,
    pub conversion: TiltConversion,
    pub limits: TiltLimits,
    /// `SP`, rpm at the motor.
    pub speed_rpm: i64,
    /// `AC` and `DEC`, 1/s² at the motor.
    pub acceleration_rev_s2: i64,
}

impl DriveSetup {
    /// Fastest the position can change, counts per second.
    pub fn max_rate_counts_s(&self) -> f64 {
        self.speed_rpm as f64 * HALL_COUNTS_PER_MOTOR_REV / 60.0
    }
}

/// A measured position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub counts: i64,
    pub tilt_rad: f64,
    /// When the drive sampled it, on the driver's clock, ns: fixed when it is read, from when
    /// its `POS` had gone out (see `Reply::sent_at`).
    pub stamp_ns: u64,
    /// When the `POS` that produced it had gone out.
    pub(crate) asked_at: Instant,
}

/// A drive and its state.
#[derive(Debug, Clone)]
pub struct DriveSlot {
    pub setup: DriveSetup,
    pub fault: TiltFault,
    pub reading: Option<Reading>,
    /// Where the shaft was last known to be, counts: the newest reading, or the position the
    /// probe found.
    pub place: Option<i64>,
    /// The count last sent with `LA`.
    pub last_target: Option<i64>,
    /// The one before it, until an `M` for the newest went out: the drive still holds it if
    /// that `M` was not executed.
    pub held_target: Option<i64>,
    /// The newest target the drive itself showed it holds (an `M` it confirmed, a `TPOS` it
    /// answered): a drive that never took a target other than 0 can report 0 without a reset.
    pub confirmed_target: Option<i64>,
    /// `GTYP` and `VER`, once probed.
    pub identity: Option<(String, String)>,
    /// Why the drive is faulted, for messages.
    pub reason: Option<String>,
    /// How a faulted drive is brought back when `next_probe` comes.
    pub recovery: Recovery,
    /// A sign of a reset was seen once: the next check decides.
    pub reset_suspected: bool,
    pub(crate) next_probe: Instant,
}

/// How a faulted drive is brought back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recovery {
    /// The drive was configured and running when one exchange failed (a lost or late answer,
    /// a corrupted byte): it still holds its settings and its last target, so reading its
    /// position and status is enough to trust it again. `left` such checks remain before a
    /// full probe.
    Resume { left: u8 },
    /// Start-up again from `ANSW`/`GTYP`: the drive's settings and state are unknown.
    Probe,
    /// Never: the drive needs homing. It is not probed, not enabled, not sent anything.
    Homing,
}

/// Quick checks of a drive that lost an answer before it is probed from scratch.
pub const RESUME_ATTEMPTS: u8 = 3;

/// Far enough never to come: the next probe of a drive that needs homing.
const NEVER: Duration = Duration::from_secs(100 * 365 * 24 * 3600);

impl DriveSlot {
    pub fn new(setup: DriveSetup) -> Self {
        Self {
            setup,
            fault: TiltFault::NotReady,
            reading: None,
            place: None,
            last_target: None,
            held_target: None,
            confirmed_target: None,
            identity: None,
            reason: None,
            recovery: Recovery::Probe,
            reset_suspected: false,
            next_probe: Instant::now(),
        }
    }

    pub fn is_ready(&self) -> bool {
        self.fault == TiltFault::None
    }

    /// Takes `reading` as the drive's newest.
    pub fn read(&mut self, reading: Reading) {
        self.place = Some(reading.counts);
        self.reading = Some(reading);
    }

    /// A new target went out with `LA`.
    pub fn target_sent(&mut self, counts: i64) {
        if self.last_target != Some(counts) {
            self.held_target = self.last_target;
            self.last_target = Some(counts);
        }
    }

    /// The `M` for the newest target went out (and, on a confirming line, was confirmed).
    pub fn target_moved(&mut self) {
        self.held_target = None;
    }

    /// The drive showed that it holds `counts` as its target.
    pub fn target_confirmed(&mut self, counts: i64) {
        self.confirmed_target = Some(counts);
    }

    /// Latches the drive as needing homing.
    pub fn latch_homing(&mut self, reason: String) {
        self.fault = TiltFault::NeedsHoming;
        self.reason = Some(reason);
        self.recovery = Recovery::Homing;
        self.next_probe = Instant::now() + NEVER;
    }

    /// Why a drive that was running reports what only a reset gives, if it does: the
    /// power-on target 0 (`TPOS`) though it had taken another target since and none sent
    /// lately was 0, or a position counter back at 0 although the shaft was well away from 0
    /// and has not been sent there. A drive never probed in this driver's life has nothing to
    /// compare with.
    pub fn reset_sign(&self, position: Option<i64>, target: Option<i64>) -> Option<String> {
        let last = self.last_target?;
        let targets: Vec<i64> = [Some(last), self.held_target]
            .into_iter()
            .flatten()
            .collect();
        let moved_off_zero = self.confirmed_target.is_some_and(|c| c != 0);
        if target == Some(0) && moved_off_zero && !targets.contains(&0) {
            return Some(format!(
                "TPOS 0, its power-on target, but the last targets sent were {targets:?}"
            ));
        }
        let p = position?;
        // Since the shaft was last seen, it has been on its way to one of these targets.
        let places = targets.iter().copied().chain(self.place);
        let (low, high) = places.fold((i64::MAX, i64::MIN), |(l, h), c| (l.min(c), h.max(c)));
        let distance_from_zero = if low > 0 { low } else { (-high).max(0) };
        (p.abs() <= ZERO_TOLERANCE_COUNTS && distance_from_zero >= RESET_VISIBLE_COUNTS).then(|| {
            format!("POS {p}: its counter starts from 0 again, but the shaft was between {low} and {high}")
        })
    }
}
