//! The receive side: bytes from the link → trusted events from the flight controller.
//!
//! Only frames from the configured FC system and component id are used; everything else is
//! counted and dropped. From the FC, HEARTBEAT gives the arming state, HIGHRES_IMU the IMU
//! stream, ESC_STATUS the measured rotor speeds ([`crate::telemetry`]) and TIMESYNC its clock
//! (answers to our requests feed [`crate::timesync`]; its own requests are passed on to be
//! answered); other messages are legitimate traffic the bridge has no use for.

use mavlink::dialects::common::{MavMessage, MavModeFlag};

use crate::frame::{DecodeCounters, Frame, FrameDecoder};
use crate::imu::{ImuError, ImuMapper, ImuReading};
use crate::telemetry::{EscTelemetry, RotorSpeeds, TelemetryCounters};
use crate::timesync::{FcClock, TimesyncCounters};

/// What the flight controller said.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    Heartbeat {
        armed: bool,
    },
    Imu(ImuReading),
    /// All six rotors' measured speeds, after an ESC_STATUS batch.
    RotorSpeeds(RotorSpeeds),
    /// The FC asks for our clock (TIMESYNC with `tc1 = 0`): answer with `ts1` echoed.
    TimesyncRequest {
        ts1: i64,
    },
}

/// Everything the receive side counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiveCounters {
    pub decode: DecodeCounters,
    /// Valid frames from another system or component.
    pub foreign_frames: u64,
    /// Valid FC frames of messages the bridge does not use.
    pub ignored_messages: u64,
    /// HIGHRES_IMU messages that gave no sample (see [`ImuError`]), but for the next.
    pub refused_imu: u64,
    /// HIGHRES_IMU messages that arrived before the FC's clock was known (no TIMESYNC yet).
    pub unsynced_imu: u64,
    /// TIMESYNC answers, used and refused (see [`crate::timesync`]).
    pub timesync: TimesyncCounters,
    /// TIMESYNC requests of the FC (to be answered).
    pub timesync_requests: u64,
    /// TIMESYNC answers addressed to another component.
    pub timesync_not_for_us: u64,
    pub heartbeats: u64,
    pub imu_samples: u64,
    /// ESC_STATUS batches, accepted and refused by reason.
    pub telemetry: TelemetryCounters,
}

impl ReceiveCounters {
    /// Frames dropped as malformed or foreign: `EscStatus::dropped_frames`.
    pub fn dropped_frames(&self) -> u64 {
        self.decode.malformed() + self.foreign_frames
    }
}

/// What one chunk of bytes did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChunkOutcome {
    /// Frames from the flight controller in it: for UDP, proof that its sender is the FC.
    pub fc_frames: usize,
}

/// Decoder, id filter and IMU mapping.
#[derive(Debug, Clone)]
pub struct ReceiveSide {
    fc_system_id: u8,
    fc_component_id: u8,
    own_component_id: u8,
    decoder: FrameDecoder,
    imu: ImuMapper,
    telemetry: Option<EscTelemetry>,
    counters: ReceiveCounters,
}

impl ReceiveSide {
    /// Trusts frames of `fc_system_id`/`fc_component_id`; TIMESYNC answers addressed to
    /// another component than `own_component_id` are not ours.
    pub fn new(
        fc_system_id: u8,
        fc_component_id: u8,
        own_component_id: u8,
        imu_id: u8,
        clock: FcClock,
    ) -> Self {
        Self {
            fc_system_id,
            fc_component_id,
            own_component_id,
            decoder: FrameDecoder::new(),
            imu: ImuMapper::new(imu_id, clock),
            telemetry: None,
            counters: ReceiveCounters::default(),
        }
    }

    /// Reads ESC_STATUS as the rotors' measured speeds (without it, ESC_STATUS is ignored).
    pub fn with_esc_telemetry(mut self, telemetry: EscTelemetry) -> Self {
        self.telemetry = Some(telemetry);
        self
    }

    pub fn counters(&self) -> ReceiveCounters {
        ReceiveCounters {
            decode: self.decoder.counters(),
            telemetry: self
                .telemetry
                .as_ref()
                .map(EscTelemetry::counters)
                .unwrap_or_default(),
            timesync: self.imu.clock().counters(),
            ..self.counters
        }
    }

    /// The FC's clock as estimated so far.
    pub fn clock(&self) -> &FcClock {
        self.imu.clock()
    }

    /// Bytes of a stream (serial) that arrived at `now_ns`.
    pub fn on_stream(
        &mut self,
        now_ns: u64,
        bytes: &[u8],
        on_event: impl FnMut(Inbound),
    ) -> ChunkOutcome {
        let mut frames = Vec::new();
        self.decoder.push(bytes, |f| frames.push(f));
        self.handle(now_ns, frames, on_event)
    }

    /// One datagram (UDP) that arrived at `now_ns`.
    pub fn on_datagram(
        &mut self,
        now_ns: u64,
        datagram: &[u8],
        on_event: impl FnMut(Inbound),
    ) -> ChunkOutcome {
        let mut frames = Vec::new();
        self.decoder.push_datagram(datagram, |f| frames.push(f));
        self.handle(now_ns, frames, on_event)
    }

    fn handle(
        &mut self,
        now_ns: u64,
        frames: Vec<Frame>,
        mut on_event: impl FnMut(Inbound),
    ) -> ChunkOutcome {
        let mut outcome = ChunkOutcome::default();
        for frame in frames {
            if (frame.system_id, frame.component_id) != (self.fc_system_id, self.fc_component_id) {
                self.counters.foreign_frames += 1;
                tracing::debug!(
                    system_id = frame.system_id,
                    component_id = frame.component_id,
                    message_id = mavlink::Message::message_id(&frame.message),
                    "dropped a frame from a foreign system"
                );
                continue;
            }
            outcome.fc_frames += 1;
            match &frame.message {
                MavMessage::HEARTBEAT(hb) => {
                    self.counters.heartbeats += 1;
                    on_event(Inbound::Heartbeat {
                        armed: hb
                            .base_mode
                            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                    });
                }
                MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                    self.counters.timesync_requests += 1;
                    on_event(Inbound::TimesyncRequest { ts1: t.ts1 });
                }
                MavMessage::TIMESYNC(t)
                    if t.target_component != 0 && t.target_component != self.own_component_id =>
                {
                    self.counters.timesync_not_for_us += 1;
                }
                MavMessage::TIMESYNC(t) => {
                    if let Err(e) = self.imu.clock_mut().on_answer(now_ns, t.tc1, t.ts1) {
                        // Counted; summarised by the event log (a slow link refuses many).
                        tracing::debug!(tc1 = t.tc1, ts1 = t.ts1, error = %e, "TIMESYNC answer not used");
                    }
                }
                MavMessage::HIGHRES_IMU(data) => match self.imu.map(data) {
                    Ok(reading) => {
                        self.counters.imu_samples += 1;
                        on_event(Inbound::Imu(reading));
                    }
                    Err(ImuError::Unsynced) => {
                        self.counters.unsynced_imu += 1;
                        tracing::trace!("HIGHRES_IMU before the FC's clock is known");
                    }
                    Err(e @ ImuError::OtherInstance { .. }) => {
                        self.counters.ignored_messages += 1;
                        tracing::trace!(error = %e, "HIGHRES_IMU ignored");
                    }
                    Err(e) => {
                        self.counters.refused_imu += 1;
                        tracing::warn!(time_usec = data.time_usec, error = %e, "HIGHRES_IMU refused");
                    }
                },
                MavMessage::ESC_STATUS(data) if self.telemetry.is_some() => {
                    let Some(telemetry) = self.telemetry.as_mut() else {
                        continue;
                    };
                    match telemetry.on_status(data, &self.imu) {
                        Ok(Some(speeds)) => on_event(Inbound::RotorSpeeds(speeds)),
                        Ok(None) => {}
                        Err(e) => {
                            // Summarised at most once a second by the event log: a broken
                            // ESC reports at the telemetry rate.
                            tracing::debug!(index = data.index, time_usec = data.time_usec, rpm = ?data.rpm, error = %e, "ESC_STATUS refused");
                        }
                    }
                }
                _ => self.counters.ignored_messages += 1,
            }
        }
        outcome
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        HighresImuUpdatedFlags, MavAutopilot, MavState, MavType, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
        SYS_STATUS_DATA,
    };
    use mavlink::MavHeader;

    fn frame(system_id: u8, component_id: u8, message: &MavMessage) -> Vec<u8> {
        let mut out = Vec::new();
        let header = MavHeader {
            system_id: system_id.into(),
            component_id,
            sequence: 0,
        };
        mavlink::write_v2_msg(&mut out, header, message).unwrap();
        out
    }

    fn heartbeat(armed: bool) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_HEXAROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            } else {
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn events(side: &mut ReceiveSide, bytes: &[u8]) -> (Vec<Inbound>, ChunkOutcome) {
        let mut got = Vec::new();
        let outcome = side.on_datagram(1_000, bytes, |e| got.push(e));
        (got, outcome)
    }

    fn unsynced() -> FcClock {
        FcClock::new(crate::timesync::TimesyncParams {
            max_rtt_ns: 10_000_000,
            window_ns: 60_000_000_000,
        })
    }

    #[test]
    fn esc_status_after_the_first_timesync_answer_gives_the_rotor_speeds() {
        use mavlink::dialects::common::{ESC_STATUS_DATA, TIMESYNC_DATA};
        let mut side = ReceiveSide::new(1, 1, 191, 0, unsynced())
            .with_esc_telemetry(EscTelemetry::new([0, 1, 2, 3, 4, 5], 1000.0));
        let esc = |index, rpm| {
            MavMessage::ESC_STATUS(ESC_STATUS_DATA {
                time_usec: 2_000,
                rpm,
                index,
                ..ESC_STATUS_DATA::DEFAULT
            })
        };
        // Before any TIMESYNC answer the FC's clock is unknown: refused and counted, and so
        // is the IMU.
        let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 1_500,
            zacc: -9.5,
            fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x3F),
            ..HIGHRES_IMU_DATA::DEFAULT
        });
        let mut bytes = frame(1, 1, &esc(0, [600; 4]));
        bytes.extend(frame(1, 1, &imu));
        let (got, _) = events(&mut side, &bytes);
        assert!(got.is_empty());
        assert_eq!(side.counters().telemetry.unanchored, 1);
        assert_eq!(side.counters().unsynced_imu, 1);
        // Our request went out at 500 ns and is answered at 1000 ns (the test's arrival time):
        // the FC read 1.00075 ms at the midpoint, 750 ns. An answer for another component
        // changes nothing.
        let answer = |target_component| {
            MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 1_000_750,
                ts1: 500,
                target_system: 1,
                target_component,
            })
        };
        let mut bytes = frame(1, 1, &answer(42));
        bytes.extend(frame(1, 1, &answer(191)));
        bytes.extend(frame(1, 1, &esc(0, [600; 4])));
        bytes.extend(frame(1, 1, &esc(4, [600, 600, 0, 0])));
        // A foreign ESC_STATUS is dropped like every foreign frame.
        bytes.extend(frame(42, 1, &esc(0, [-1; 4])));
        let (got, _) = events(&mut side, &bytes);
        let speeds: Vec<_> = got
            .iter()
            .filter_map(|e| match e {
                Inbound::RotorSpeeds(s) => Some(*s),
                _ => None,
            })
            .collect();
        assert_eq!(speeds.len(), 1, "{got:?}");
        // 600 rpm is 20π rad/s; the FC is 1 ms ahead: 2 ms on it is 1 ms on the stack.
        assert!((speeds[0].rotor_speed_rad_s[5] - 20.0 * std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(speeds[0].stamp_ns, 1_000_000);
        let c = side.counters();
        assert_eq!((c.telemetry.batches, c.foreign_frames), (2, 1));
        assert_eq!((c.timesync.accepted, c.timesync_not_for_us), (1, 1));
        // Without telemetry configured, ESC_STATUS is ignored traffic.
        let mut plain = ReceiveSide::new(1, 1, 191, 0, FcClock::fixed(0));
        events(&mut plain, &frame(1, 1, &esc(0, [600; 4])));
        assert_eq!(plain.counters().ignored_messages, 1);
    }

    #[test]
    fn the_fc_s_timesync_requests_are_passed_on_to_be_answered() {
        use mavlink::dialects::common::TIMESYNC_DATA;
        let mut side = ReceiveSide::new(1, 1, 191, 0, unsynced());
        let request = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 123_456_789_000,
            target_system: 0,
            target_component: 0,
        });
        let (got, _) = events(&mut side, &frame(1, 1, &request));
        assert_eq!(
            got,
            vec![Inbound::TimesyncRequest {
                ts1: 123_456_789_000
            }]
        );
        assert_eq!(side.counters().timesync_requests, 1);
        assert!(!side.clock().synced(), "a request is no clock sample");
    }

    #[test]
    fn fc_heartbeats_give_the_arming_state() {
        let mut side = ReceiveSide::new(1, 1, 191, 0, FcClock::fixed(0));
        let (got, outcome) = events(&mut side, &frame(1, 1, &heartbeat(true)));
        assert_eq!(got, vec![Inbound::Heartbeat { armed: true }]);
        assert_eq!(outcome.fc_frames, 1);
        let (got, _) = events(&mut side, &frame(1, 1, &heartbeat(false)));
        assert_eq!(got, vec![Inbound::Heartbeat { armed: false }]);
    }

    #[test]
    fn a_foreign_disarm_is_dropped_not_obeyed() {
        let mut side = ReceiveSide::new(1, 1, 191, 0, FcClock::fixed(0));
        let mut bytes = frame(42, 1, &heartbeat(false));
        bytes.extend(frame(1, 190, &heartbeat(false)));
        let (got, outcome) = events(&mut side, &bytes);
        assert!(got.is_empty());
        assert_eq!(outcome.fc_frames, 0);
        assert_eq!(side.counters().foreign_frames, 2);
        assert_eq!(side.counters().dropped_frames(), 2);
    }

    #[test]
    fn the_imu_stream_becomes_samples_and_other_traffic_is_ignored() {
        let mut side = ReceiveSide::new(1, 1, 191, 0, FcClock::fixed(0));
        let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: 77,
            zacc: -9.5,
            fields_updated: HighresImuUpdatedFlags::from_bits_retain(0x3F),
            ..HIGHRES_IMU_DATA::DEFAULT
        });
        let mut bytes = frame(1, 1, &imu);
        bytes.extend(frame(
            1,
            1,
            &MavMessage::SYS_STATUS(SYS_STATUS_DATA::DEFAULT),
        ));
        let (got, _) = events(&mut side, &bytes);
        assert_eq!(got.len(), 1);
        let Inbound::Imu(reading) = got[0] else {
            panic!("{got:?}")
        };
        assert_eq!(reading.fc_time_usec, 77);
        assert_eq!(reading.accel_m_s2.z, -9.5);
        let c = side.counters();
        assert_eq!(
            (c.imu_samples, c.ignored_messages, c.dropped_frames()),
            (1, 1, 0)
        );
    }
}
