//! The running driver: a thread per serial line, fed through a single-slot mailbox, so that a
//! slow 9600-baud line never blocks the bus loop and never sends a stale command.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::budget::RateMeter;
use crate::config::{DriveConfig, TiltDriverConfig, ROTOR_COUNT};
use crate::drive::{DriveSetup, TiltFault};
use crate::homing::Homing;
use crate::line::{is_silent, Clock, LineDriver, LineSettings};
use crate::mailbox::{Mailbox, Posted};
use crate::transport::{Connector, SerialConnector};
use crate::units::{LimitError, TiltLimits};

/// The measured state of every tilt, as the bus message wants it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltSnapshot {
    pub tilt_rad: [f64; ROTOR_COUNT],
    /// When each reading was taken, on the driver's clock, ns (0: never read).
    pub read_stamp_ns: [u64; ROTOR_COUNT],
    /// `NotReady` for a rotor without a configured drive.
    pub fault: [TiltFault; ROTOR_COUNT],
    pub budget_command_rate_hz: f64,
    pub achieved_command_rate_hz: f64,
    pub refused_commands: u64,
}

/// The driver could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// These drives did not come up; each is named with its port and the reason.
    #[error("tilt drives not ready: {}", .0.iter().map(|(d, r)| format!("{d} ({r})")).collect::<Vec<_>>().join("; "))]
    DrivesNotReady(Vec<(String, String)>),
    /// The number of connectors does not match the config's lines.
    #[error("{lines} serial lines in the config but {connectors} connectors")]
    Connectors { lines: usize, connectors: usize },
    /// `--rehome` or the homing state names a drive the config does not have.
    #[error("no drive named `{0}` in the config")]
    UnknownDrive(String),
    /// A line thread could not be spawned.
    #[error("cannot start the thread of line {port}: {source}")]
    Thread {
        port: String,
        source: std::io::Error,
    },
}

/// A tilt command that was refused: nothing of it was sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("tilt command refused: drive {drive} (rotor {rotor}): {error}")]
pub struct CommandRefused {
    pub drive: String,
    pub rotor: usize,
    pub error: LimitError,
}

/// One drive as its line thread last saw it.
struct SlotReport {
    rotor_index: usize,
    fault: TiltFault,
    /// Tilt (rad) and read stamp (ns) of the newest reading.
    reading: Option<(f64, u64)>,
}

struct LineReport {
    slots: Vec<SlotReport>,
    budget_hz: f64,
    achieved_hz: f64,
}

struct Shared {
    mailbox: Mailbox,
    stop: AtomicBool,
    refused: AtomicU64,
    reports: Mutex<Vec<LineReport>>,
}

impl Shared {
    fn reports(&self) -> MutexGuard<'_, Vec<LineReport>> {
        self.reports.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The tilt driver.
pub struct TiltDriver {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
    limits: Vec<(usize, String, TiltLimits)>,
    last: Mutex<TiltSnapshot>,
}

impl TiltDriver {
    /// Opens the configured serial ports and starts every drive. `travel_rad` is the vehicle's
    /// tilt travel (±), `clock` stamps the readings.
    pub fn start(
        config: &TiltDriverConfig,
        travel_rad: f64,
        clock: Clock,
    ) -> Result<Self, StartError> {
        Self::start_homing(config, travel_rad, clock, &Homing::default())
    }

    /// As [`TiltDriver::start`], with drives latched as needing homing or to be re-homed.
    pub fn start_homing(
        config: &TiltDriverConfig,
        travel_rad: f64,
        clock: Clock,
        homing: &Homing,
    ) -> Result<Self, StartError> {
        let connectors = config
            .lines()
            .into_iter()
            .map(|(port, drives)| {
                // The manual asks for XON/XOFF on rapid command sequences: a silent line sends
                // its LA and M frames back to back, with no answer between them. A confirming
                // line has one frame in the drive at a time and runs without it.
                let silent = is_silent(drives.len(), config.confirm_commands);
                Box::new(SerialConnector {
                    path: port,
                    baud_rate: config.baud_rate,
                    xon_xoff: config.xon_xoff && silent,
                }) as Box<dyn Connector>
            })
            .collect();
        Self::start_with(config, travel_rad, clock, connectors, homing)
    }

    /// As [`TiltDriver::start_homing`], with one connector per line of `config.lines()`, in
    /// order.
    pub fn start_with(
        config: &TiltDriverConfig,
        travel_rad: f64,
        clock: Clock,
        connectors: Vec<Box<dyn Connector>>,
        homing: &Homing,
    ) -> Result<Self, StartError> {
        let lines = config.lines();
        if lines.len() != connectors.len() {
            return Err(StartError::Connectors {
                lines: lines.len(),
                connectors: connectors.len(),
            });
        }
        let settings = line_settings(config);
        let mut limits = Vec::new();
        let mut drivers = Vec::new();
        for ((_, drives), connector) in lines.into_iter().zip(connectors) {
            let setups: Vec<DriveSetup> = drives
                .iter()
                .map(|d| drive_setup(config, d, travel_rad))
                .collect();
            limits.extend(
                setups
                    .iter()
                    .map(|s| (s.rotor_index, s.name.clone(), s.limits)),
            );
            drivers.push(LineDriver::new(
                connector,
                setups,
                settings.clone(),
                clock.clone(),
            ));
        }
        for name in &homing.latched {
            let reason = "it needed homing when the driver last ran";
            if !drivers.iter_mut().any(|d| d.latch_homing(name, reason)) {
                return Err(StartError::UnknownDrive(name.clone()));
            }
        }
        for name in &homing.rehome {
            if !drivers.iter_mut().any(|d| d.rehome(name)) {
                return Err(StartError::UnknownDrive(name.clone()));
            }
        }
        let failures: Vec<(String, String)> = drivers.iter_mut().flat_map(|d| d.start()).collect();
        if !failures.is_empty() {
            return Err(StartError::DrivesNotReady(failures));
        }
        let shared = Arc::new(Shared {
            mailbox: Mailbox::default(),
            stop: AtomicBool::new(false),
            refused: AtomicU64::new(0),
            reports: Mutex::new(drivers.iter().map(|d| report_of(d, d.budget().1)).collect()),
        });
        let max_age = Duration::from_secs_f64(config.command_max_age_s);
        let idle = Duration::from_secs_f64(config.idle_poll_period_s);
        let mut threads = Vec::new();
        for (index, driver) in drivers.into_iter().enumerate() {
            let port = driver.port().to_string();
            let shared = shared.clone();
            let thread = std::thread::Builder::new()
                .name(format!("tilt-line-{index}"))
                .spawn(move || run_line(driver, index, &shared, max_age, idle))
                .map_err(|source| StartError::Thread { port, source })?;
            threads.push(thread);
        }
        let driver = Self {
            shared,
            threads,
            limits,
            last: Mutex::new(empty_snapshot()),
        };
        driver.snapshot();
        Ok(driver)
    }

    /// Every configured drive's rotor index (0-based) and name.
    pub fn drive_names(&self) -> Vec<(usize, String)> {
        self.limits
            .iter()
            .map(|(r, n, _)| (*r, n.clone()))
            .collect()
    }

    /// Checks every configured tilt of `tilt_rad` and hands the command to the lines. A
    /// refused command is counted and nothing of it is sent; the previous one is not resent.
    pub fn submit(&self, tilt_rad: &[f64; ROTOR_COUNT]) -> Result<(), CommandRefused> {
        for (rotor_index, name, limits) in &self.limits {
            if let Err(error) = limits.check(tilt_rad[*rotor_index]) {
                self.shared.refused.fetch_add(1, Ordering::Relaxed);
                return Err(CommandRefused {
                    drive: name.clone(),
                    rotor: rotor_index + 1,
                    error,
                });
            }
        }
        self.shared.mailbox.post(*tilt_rad);
        Ok(())
    }

    /// The newest readings and faults of every tilt. A tilt keeps its last reading (and stamp)
    /// while its drive is faulted.
    pub fn snapshot(&self) -> TiltSnapshot {
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        let reports = self.shared.reports();
        let mut budget = f64::INFINITY;
        let mut achieved = f64::INFINITY;
        for report in reports.iter() {
            budget = budget.min(report.budget_hz);
            achieved = achieved.min(report.achieved_hz);
            for slot in &report.slots {
                last.fault[slot.rotor_index] = slot.fault;
                if let Some((tilt, stamp)) = slot.reading {
                    last.tilt_rad[slot.rotor_index] = tilt;
                    last.read_stamp_ns[slot.rotor_index] = stamp;
                }
            }
        }
        last.budget_command_rate_hz = if budget.is_finite() { budget } else { 0.0 };
        last.achieved_command_rate_hz = if achieved.is_finite() { achieved } else { 0.0 };
        last.refused_commands = self.shared.refused.load(Ordering::Relaxed);
        *last
    }
}

impl Drop for TiltDriver {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.shared.mailbox.wake_all();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

fn empty_snapshot() -> TiltSnapshot {
    TiltSnapshot {
        tilt_rad: [0.0; ROTOR_COUNT],
        read_stamp_ns: [0; ROTOR_COUNT],
        fault: [TiltFault::NotReady; ROTOR_COUNT],
        budget_command_rate_hz: 0.0,
        achieved_command_rate_hz: 0.0,
        refused_commands: 0,
    }
}

fn report_of(driver: &LineDriver, budget_hz: f64) -> LineReport {
    LineReport {
        slots: driver
            .slots()
            .iter()
            .map(|s| SlotReport {
                rotor_index: s.setup.rotor_index,
                fault: s.fault,
                reading: s.reading.map(|r| (r.tilt_rad, r.stamp_ns)),
            })
            .collect(),
        budget_hz,
        achieved_hz: 0.0,
    }
}

/// The command a line may send now. Each command is taken once and never again; one that
/// waited longer than `max_age` (a line busy with a slow re-probe) is dropped, not sent.
fn fresh(
    posted: Option<Posted>,
    seen: &mut u64,
    now: Instant,
    max_age: Duration,
) -> Option<[f64; ROTOR_COUNT]> {
    let p = posted?;
    if p.seq <= *seen {
        return None;
    }
    *seen = p.seq;
    (now.saturating_duration_since(p.posted_at) <= max_age).then_some(p.tilt_rad)
}

fn run_line(
    mut driver: LineDriver,
    index: usize,
    shared: &Shared,
    max_age: Duration,
    idle: Duration,
) {
    let mut meter = RateMeter::new(Duration::from_secs(1));
    let budget_hz = driver.budget().1;
    let mut seen = 0;
    while !shared.stop.load(Ordering::Relaxed) {
        let posted = shared.mailbox.wait_newer(seen, idle);
        let command = fresh(posted, &mut seen, Instant::now(), max_age);
        let outcome = driver.cycle(command.as_ref());
        let now = Instant::now();
        if outcome.commanded {
            meter.record(now);
        }
        shared.refused.fetch_add(outcome.refused, Ordering::Relaxed);
        let mut report = report_of(&driver, budget_hz);
        report.achieved_hz = meter.rate_hz(now);
        if let Some(slot) = shared.reports().get_mut(index) {
            *slot = report;
        }
    }
}

/// How one drive is set up from the config: its conversion, its limits within `travel_rad`, and
/// the speed and acceleration the drive is given.
pub(crate) fn drive_setup(
    config: &TiltDriverConfig,
    d: &DriveConfig,
    travel_rad: f64,
) -> DriveSetup {
    DriveSetup {
        name: d.name.clone(),
        rotor_index: d.rotor - 1,
        node: d.node,
        conversion: config.conversion(d),
        limits: TiltLimits {
            min_rad: d.min_rad,
            max_rad: d.max_rad,
            travel_rad,
        },
        speed_rpm: config.speed_limit_rpm().round() as i64,
        acceleration_rev_s2: config.acceleration_rev_s2().round() as i64,
    }
}

/// The timing and protocol settings every line of the config shares.
pub(crate) fn line_settings(config: &TiltDriverConfig) -> LineSettings {
    LineSettings {
        baud_rate: config.baud_rate,
        reply_margin: Duration::from_secs_f64(config.reply_margin_s),
        resync_quiet: Duration::from_secs_f64(config.resync_quiet_s),
        reprobe_period: Duration::from_secs_f64(config.reprobe_period_s),
        status_every: config.status_poll_every_cycles,
        confirm_single: config.confirm_commands,
        expected_type: config.expected_type.clone(),
        home_at_startup: config.home_at_startup,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_is_sent_once_and_never_when_stale() {
        let t0 = Instant::now();
        let max_age = Duration::from_millis(50);
        let posted = |seq: u64| Posted {
            seq,
            tilt_rad: [seq as f64; ROTOR_COUNT],
            posted_at: t0,
        };
        let mut seen = 0;
        let soon = t0 + Duration::from_millis(10);
        assert_eq!(
            fresh(Some(posted(1)), &mut seen, soon, max_age),
            Some([1.0; 6])
        );
        assert_eq!(
            fresh(Some(posted(1)), &mut seen, soon, max_age),
            None,
            "not twice"
        );
        let late = t0 + Duration::from_millis(80);
        assert_eq!(
            fresh(Some(posted(2)), &mut seen, late, max_age),
            None,
            "stale"
        );
        assert_eq!(seen, 2, "a stale command is consumed, not retried");
        assert_eq!(fresh(None, &mut seen, late, max_age), None);
    }
}
