//! Records a flight from the bus into a [`FlightLog`]: every message of every cycle, joined by
//! the cycle stamp. Like PX4's logger it only listens; it never slows the chain down.

use std::collections::BTreeMap;

use voliro_interfaces as ifc;
use voliro_runtime::prelude::*;

use crate::drive_monitor::{DriveMonitor, DriveSummary};
use crate::flight_log::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};

/// Deep enough to hold several seconds of simulated flight between two drains.
const RECORD_BUFFER: usize = 4096;

/// How often [`Recorder::drain_when_due`] drains. The recorder shares two cores with the chain:
/// draining on every pass of the supervisor's 2 ms poll read five topics 500 times a second.
/// At 20 ms a drain reads 20 cycles in real time and, in lockstep at up to 25 cycles per ms,
/// 500: an eighth of the buffer, which leaves the recorder 140 ms of being descheduled.
const DRAIN_PERIOD: std::time::Duration = std::time::Duration::from_millis(20);

pub struct Recorder {
    truth: Subscriber<ifc::GroundTruth>,
    setpoint: Subscriber<ifc::PoseSetpoint>,
    estimate: Subscriber<ifc::StateEstimate>,
    command: Subscriber<ifc::ActuatorCommand>,
    /// The tilt-driver's reports (only a stack with the real driver has them).
    tilt_state: Subscriber<ifc::TiltState>,
    drives: DriveMonitor,
    log: FlightLog,
    /// The actuators' true (rotor speed, tilt) of each cycle, waiting for that cycle's command.
    pending_state: BTreeMap<u64, ([f64; 6], [f64; 6])>,
    /// Commands waiting for the truth of their cycle.
    pending_commands: std::collections::VecDeque<ifc::ActuatorCommand>,
    last_command_cycle_ns: Option<u64>,
    last_drain: std::time::Instant,
}

impl Recorder {
    /// Subscribes to every recorded topic. Call before the stack starts publishing.
    pub fn new(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            truth: bus.subscriber(ifc::GROUND_TRUTH, RECORD_BUFFER)?,
            setpoint: bus.subscriber(ifc::POSE_SETPOINT, RECORD_BUFFER)?,
            estimate: bus.subscriber(ifc::STATE_ESTIMATE, RECORD_BUFFER)?,
            command: bus.subscriber(ifc::ACTUATOR_COMMAND, RECORD_BUFFER)?,
            tilt_state: bus.subscriber(ifc::TILT_STATE, RECORD_BUFFER)?,
            drives: DriveMonitor::default(),
            log: FlightLog::default(),
            pending_state: BTreeMap::new(),
            pending_commands: Default::default(),
            last_command_cycle_ns: None,
            last_drain: std::time::Instant::now(),
        })
    }

    /// Drains if the last drain is [`DRAIN_PERIOD`] ago: the call for a polling loop.
    pub fn drain_when_due(&mut self) -> Result<(), BusError> {
        if self.last_drain.elapsed() < DRAIN_PERIOD {
            return Ok(());
        }
        self.drain()
    }

    /// Drains everything pending into the log.
    pub fn drain(&mut self) -> Result<(), BusError> {
        self.last_drain = std::time::Instant::now();
        let log = &mut self.log;
        let pending = &mut self.pending_state;
        self.truth.receive_each(|m| {
            pending.insert(m.header.cycle_stamp_ns, (m.rotor_speed_rad_s, m.tilt_rad));
            log.ground_truth.push(GroundTruthRow::from(m))
        })?;
        self.setpoint
            .receive_each(|m| log.setpoint.push(SetpointRow::from(m)))?;
        self.estimate
            .receive_each(|m| log.estimate.push(EstimateRow::from(m)))?;
        let drives = &mut self.drives;
        self.tilt_state.receive_each(|m| drives.observe(m))?;
        let commands = &mut self.pending_commands;
        self.command.receive_each(|m| commands.push_back(*m))?;
        // A command becomes a row once the truth of its cycle is here. The truth was published
        // first, but this drain may have read the truth topic before it arrived and the
        // command topic after: such a command waits for the next drain.
        while let Some(command) = self.pending_commands.front().copied() {
            let cycle = command.header.cycle_stamp_ns;
            let Some((measured_speed, measured_tilt)) = self.pending_state.remove(&cycle) else {
                // A range, not a scan: when truth and commands share no cycle (stamps on two
                // clocks) nothing is ever pruned, and a scan per command made the recorder fall
                // behind the bus until it overran.
                let newer_truth = self
                    .pending_state
                    .range(cycle.saturating_add(1)..)
                    .next()
                    .is_some();
                if newer_truth {
                    // Its truth will never come (real time skipped it): drop the command.
                    self.pending_commands.pop_front();
                    continue;
                }
                break;
            };
            self.pending_commands.pop_front();
            self.log.actuators.push(ActuatorRow::from_command(
                &command,
                measured_speed,
                measured_tilt,
            ));
            self.last_command_cycle_ns = Some(cycle);
        }
        self.pending_state
            .retain(|&cycle, _| Some(cycle) > self.last_command_cycle_ns);
        Ok(())
    }

    /// What the tilt-driver reported, if it ran.
    pub fn drive_summary(&self) -> Option<DriveSummary> {
        self.drives.summary()
    }

    /// Cycle stamp of the newest actuator command recorded: the end of the chain.
    pub fn last_command_cycle_ns(&self) -> Option<u64> {
        self.last_command_cycle_ns
    }

    /// Messages the recorder missed (buffer overrun) or refused, per topic. A complete log has
    /// none.
    pub fn losses(&self) -> Vec<(String, u64)> {
        [
            (
                self.truth.service(),
                self.truth.lost() + self.truth.rejected(),
            ),
            (
                self.setpoint.service(),
                self.setpoint.lost() + self.setpoint.rejected(),
            ),
            (
                self.estimate.service(),
                self.estimate.lost() + self.estimate.rejected(),
            ),
            (
                self.command.service(),
                self.command.lost() + self.command.rejected(),
            ),
            (
                self.tilt_state.service(),
                self.tilt_state.lost() + self.tilt_state.rejected(),
            ),
        ]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .map(|(s, n)| (s.to_string(), n))
        .collect()
    }

    /// The log of the cycles every stream has a row for, and how many cycles were dropped
    /// for missing one. In lockstep none may be; in real time a stage that falls behind
    /// skips a sample, and that cycle cannot be scored.
    pub fn into_complete_log(self) -> (FlightLog, usize) {
        use std::collections::HashSet;
        let FlightLog {
            ground_truth,
            setpoint,
            estimate,
            actuators,
        } = self.log;
        let key = |t: f64| t.to_bits();
        let all: Vec<HashSet<u64>> = vec![
            ground_truth.iter().map(|r| key(r.t_s)).collect(),
            setpoint.iter().map(|r| key(r.t_s)).collect(),
            estimate.iter().map(|r| key(r.t_s)).collect(),
            actuators.iter().map(|r| key(r.t_s)).collect(),
        ];
        let complete = |t: f64| all.iter().all(|set| set.contains(&key(t)));
        let cycles = all.iter().map(HashSet::len).max().unwrap_or(0);
        let log = FlightLog {
            ground_truth: ground_truth
                .into_iter()
                .filter(|r| complete(r.t_s))
                .collect(),
            setpoint: setpoint.into_iter().filter(|r| complete(r.t_s)).collect(),
            estimate: estimate.into_iter().filter(|r| complete(r.t_s)).collect(),
            actuators: actuators.into_iter().filter(|r| complete(r.t_s)).collect(),
        };
        let dropped = cycles - log.ground_truth.len();
        (log, dropped)
    }
}
