//! The send side, one tick per output period: command → throttle → gate → frames, plus the
//! bridge's TIMESYNC requests and answers, its heartbeat and the status report.

use voliro_vehicle::VehicleParams;

use crate::config::EscBridgeConfig;
use crate::curve::{CurveError, SpeedError, ThrottleCurve};
use crate::link::LinkView;
use crate::outbound::Outbound;
use crate::output::{FutureStamp, Output, OutputParams, OutputStage, OutputState};
use crate::ROTOR_COUNT;

/// Why an ActuatorCommand was not taken.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CommandRefused {
    #[error(transparent)]
    Speed(#[from] SpeedError),
    #[error(transparent)]
    Stamp(#[from] FutureStamp),
}

/// What one tick produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// A TIMESYNC request, when one is due (stamped with the tick's time: send it first).
    pub timesync_frame: Option<Vec<u8>>,
    /// The SET_ACTUATOR_CONTROL_TARGET frame to send now; none once released (see
    /// [`crate::output`]).
    pub actuator_frame: Option<Vec<u8>>,
    /// The bridge's HEARTBEAT, when one is due.
    pub heartbeat_frame: Option<Vec<u8>>,
    pub output: Output,
    pub link: LinkView,
    /// The status should be published now: its period is up, or something changed.
    pub status_due: bool,
}

/// The bridge's view for `EscStatus`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusReport {
    pub armed: bool,
    pub link_alive: bool,
    /// [`OutputState::failsafe_code`]: 0 none, 1 holding, 2 released.
    pub failsafe: u32,
    pub output: [f64; ROTOR_COUNT],
    pub dropped_frames: u64,
    /// `u64::MAX` while no heartbeat has ever arrived.
    pub heartbeat_age_ms: u64,
}

impl StatusReport {
    pub fn new(tick: &Tick, dropped_frames: u64) -> Self {
        Self {
            armed: tick.link.armed,
            link_alive: tick.link.alive,
            failsafe: tick.output.state.failsafe_code(),
            output: tick.output.throttle,
            dropped_frames,
            heartbeat_age_ms: tick
                .link
                .heartbeat_age_ns
                .map_or(u64::MAX, |ns| ns / 1_000_000),
        }
    }
}

/// Periodic schedule on the caller's clock.
#[derive(Debug, Clone, Copy)]
struct Every {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl Every {
    fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz) as u64,
            next_ns: None,
        }
    }

    fn due(&mut self, now_ns: u64) -> bool {
        match self.next_ns {
            Some(next) if now_ns < next => false,
            // A late tick does not make up for the missed ones.
            _ => {
                self.next_ns = Some(now_ns + self.period_ns);
                true
            }
        }
    }
}

/// The send side of the bridge.
#[derive(Debug, Clone)]
pub struct SendSide {
    curve: ThrottleCurve,
    stage: OutputStage,
    outbound: Outbound,
    heartbeat: Every,
    timesync: Every,
    status: Every,
    last_flags: Option<(bool, bool, OutputState)>,
    refused_commands: u64,
}

impl SendSide {
    /// From a validated config and the vehicle the curve must cover.
    pub fn new(vehicle: &VehicleParams, config: &EscBridgeConfig) -> Result<Self, CurveError> {
        Ok(Self {
            curve: ThrottleCurve::new(vehicle, &config.curve_thrust_n, &config.curve_throttle)?,
            stage: OutputStage::new(OutputParams {
                command_timeout_s: config.command_timeout_s,
                command_hold_s: config.command_hold_s,
            }),
            outbound: Outbound::new(config),
            heartbeat: Every::new(config.heartbeat_rate_hz),
            timesync: Every::new(config.timesync_rate_hz),
            status: Every::new(config.status_rate_hz),
            last_flags: None,
            refused_commands: 0,
        })
    }

    /// Commands refused by the curve so far.
    pub fn refused_commands(&self) -> u64 {
        self.refused_commands
    }

    /// A new ActuatorCommand stamped `stamp_ns` (its header's, on the stack clock) with these
    /// rotor speeds arrived at `now_ns`. A refused command leaves the previous one in force, and
    /// so ageing towards the hold and the release.
    pub fn on_command(
        &mut self,
        now_ns: u64,
        stamp_ns: u64,
        rotor_speed_rad_s: &[f64; ROTOR_COUNT],
    ) -> Result<(), CommandRefused> {
        let result = self
            .curve
            .throttles(rotor_speed_rad_s)
            .map_err(CommandRefused::from)
            .and_then(|throttle| Ok(self.stage.on_command(now_ns, stamp_ns, throttle)?));
        if result.is_err() {
            self.refused_commands += 1;
        }
        result
    }

    /// Whether a command stamped `stamp_ns` is fresh at `now_ns` (its own age, not its
    /// arrival's).
    pub fn is_fresh(&self, now_ns: u64, stamp_ns: u64) -> bool {
        self.stage.is_fresh(now_ns, stamp_ns)
    }

    /// The answer to the FC's TIMESYNC request `ts1`, stamped `now_ns`: build it just before
    /// sending it.
    pub fn timesync_answer(&mut self, now_ns: u64, ts1: i64) -> Vec<u8> {
        self.outbound.timesync_answer_frame(now_ns, ts1)
    }

    /// One output period at `now_ns` with the link as `link`.
    pub fn tick(&mut self, now_ns: u64, link: LinkView) -> Tick {
        let timesync_frame = self
            .timesync
            .due(now_ns)
            .then(|| self.outbound.timesync_request_frame(now_ns));
        let output = self.stage.update(now_ns, link);
        let actuator_frame = output.send.then(|| {
            self.outbound
                .actuator_frame(now_ns / 1000, &output.throttle)
        });
        let heartbeat_frame = self
            .heartbeat
            .due(now_ns)
            .then(|| self.outbound.heartbeat_frame());
        let flags = (link.alive, link.armed, output.state);
        let changed = self.last_flags != Some(flags);
        self.last_flags = Some(flags);
        // Evaluated always, so a change does not push the next periodic report back.
        let periodic = self.status.due(now_ns);
        Tick {
            timesync_frame,
            actuator_frame,
            heartbeat_frame,
            output,
            link,
            status_due: periodic || changed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FrameDecoder;
    use mavlink::dialects::common::MavMessage;

    const MS: u64 = 1_000_000;

    fn side() -> SendSide {
        SendSide::new(&VehicleParams::voliro_2018(), &crate::config::test_config()).unwrap()
    }

    fn controls(frame: &Option<Vec<u8>>) -> [f32; 8] {
        let frame = frame.as_deref().expect("an actuator frame this tick");
        let mut got = None;
        FrameDecoder::new().push_datagram(frame, |f| {
            if let MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) = f.message {
                got = Some(m.controls);
            }
        });
        got.expect("an actuator frame")
    }

    fn link(armed: bool) -> LinkView {
        LinkView::live(armed)
    }

    #[test]
    fn a_commanded_speed_reaches_the_wire_as_its_throttle() {
        let mut s = side();
        let v = VehicleParams::voliro_2018();
        // The test curve has a point at 5 N, throttle 0.5.
        let n = (5.0 / v.thrust_coefficient_n_s2_per_rad2).sqrt();
        s.on_command(0, 0, &[n; 6]).unwrap();
        let tick = s.tick(MS, link(true));
        // Throttle 0.5 is control 0 on the wire (2u − 1).
        for c in &controls(&tick.actuator_frame)[..6] {
            assert!(c.abs() < 1e-6, "{c}");
        }
        assert!((tick.output.throttle[0] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_refused_command_is_counted_and_the_previous_one_ages() {
        let mut s = side();
        s.on_command(0, 0, &[500.0; 6]).unwrap();
        let before = s.tick(MS, link(true)).output;
        let mut bad = [500.0; 6];
        bad[3] = f64::NAN;
        assert!(matches!(
            s.on_command(2 * MS, 2 * MS, &bad),
            Err(CommandRefused::Speed(_))
        ));
        assert!(matches!(
            s.on_command(2 * MS, 200 * MS, &[500.0; 6]),
            Err(CommandRefused::Stamp(_))
        ));
        assert_eq!(s.refused_commands(), 2);
        assert_eq!(s.tick(3 * MS, link(true)).output, before);
        let late = s.tick(100 * MS, link(true));
        assert_eq!(late.output.state, OutputState::Holding);
        assert_eq!(late.output.throttle, before.throttle, "held, not ramped");
        assert!(late.actuator_frame.is_some());
    }

    #[test]
    fn once_released_no_actuator_frame_goes_out_and_the_heartbeat_does() {
        let mut s = side();
        s.on_command(0, 0, &[500.0; 6]).unwrap();
        s.tick(MS, link(true));
        let hold_ns = (crate::config::test_config().command_hold_s * 1e9) as u64;
        let mut heartbeats = 0;
        for k in 1..=1000u64 {
            let tick = s.tick(hold_ns + k * 2_500_000, link(true));
            assert_eq!(tick.output.state, OutputState::Released);
            assert!(tick.actuator_frame.is_none());
            heartbeats += usize::from(tick.heartbeat_frame.is_some());
            let report = StatusReport::new(&tick, 0);
            assert_eq!(report.failsafe, 2);
        }
        assert!(heartbeats >= 2, "the bridge stays on the link");
        s.on_command(hold_ns + 3_000 * MS, hold_ns + 3_000 * MS, &[500.0; 6])
            .unwrap();
        let back = s.tick(hold_ns + 3_000 * MS, link(true));
        assert!(back.actuator_frame.is_some());
        assert_eq!(back.output.state, OutputState::Following);
    }

    #[test]
    fn heartbeats_and_status_follow_their_rates_and_changes() {
        let mut s = side();
        let mut heartbeats = 0;
        let mut statuses = 0;
        let mut requests = Vec::new();
        // 2 s at 400 Hz, disarmed then armed half way: 1 Hz heartbeat, 10 Hz TIMESYNC, 20 Hz
        // status + changes.
        for k in 0..800u64 {
            let now = k * 2_500_000;
            let tick = s.tick(now, link(k >= 401));
            heartbeats += usize::from(tick.heartbeat_frame.is_some());
            statuses += usize::from(tick.status_due);
            if let Some(frame) = &tick.timesync_frame {
                FrameDecoder::new().push_datagram(frame, |f| {
                    if let MavMessage::TIMESYNC(t) = f.message {
                        requests.push((now, t.tc1, t.ts1));
                    }
                });
            }
        }
        assert_eq!(heartbeats, 2);
        assert_eq!(requests.len(), 20);
        assert!(requests
            .iter()
            .all(|&(now, tc1, ts1)| tc1 == 0 && ts1 == now as i64));
        let answer = s.timesync_answer(7_000, 99);
        let mut got = None;
        FrameDecoder::new().push_datagram(&answer, |f| {
            if let MavMessage::TIMESYNC(t) = f.message {
                got = Some((t.tc1, t.ts1));
            }
        });
        assert_eq!(got, Some((7_000, 99)));
        assert_eq!(statuses, 40 + 1, "periodic reports plus the arming");
    }

    #[test]
    fn the_report_says_never_for_a_missing_heartbeat() {
        let mut s = side();
        let tick = s.tick(
            0,
            LinkView {
                alive: false,
                armed: false,
                heartbeat_age_ns: None,
                frame_age_ns: None,
                disarmed_seen: false,
            },
        );
        let report = StatusReport::new(&tick, 3);
        assert_eq!(report.heartbeat_age_ms, u64::MAX);
        assert!(!report.link_alive && report.failsafe == 0);
        assert_eq!(report.dropped_frames, 3);
    }
}
