//! What the operator is told: link, arming and failsafe transitions, and dropped frames, at
//! a rate a 400 Hz loop cannot turn into a flood.

use crate::inbound::ReceiveCounters;
use crate::output::OutputState;
use crate::send::Tick;
pub use voliro_runtime::logging::Throttle;

/// Logs changes of what the bridge sees.
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    previous: Option<(bool, bool, OutputState)>,
    reported_dropped: u64,
    dropped: Throttle,
    reported_telemetry_refused: u64,
    telemetry_refused: Throttle,
}

impl EventLog {
    pub fn observe(&mut self, now_ns: u64, tick: &Tick, counters: &ReceiveCounters) {
        let now = (tick.link.alive, tick.link.armed, tick.output.state);
        let before = self.previous.replace(now);
        let (was_alive, was_armed, was_state) =
            before.unwrap_or((false, false, OutputState::Disarmed));
        if now.0 != was_alive {
            if now.0 {
                tracing::info!("flight-controller link up: heartbeats and frames arriving");
            } else if before.is_some() {
                tracing::warn!(
                    heartbeat_age_ms = tick.link.heartbeat_age_ns.map(|a| a / 1_000_000),
                    frame_age_ms = tick.link.frame_age_ns.map(|a| a / 1_000_000),
                    "flight-controller link LOST: no heartbeat within its timeout, or no frame \
                     within the silence timeout (the outputs do not change)"
                );
            }
        }
        if now.1 != was_armed {
            tracing::info!(
                armed = now.1,
                "flight controller reports {}",
                if now.1 { "ARMED" } else { "disarmed" }
            );
        }
        if now.2 != was_state {
            match now.2 {
                OutputState::Holding => tracing::warn!(
                    output = ?tick.output.throttle,
                    "FAILSAFE: the actuator commands are stale; holding the last one unchanged"
                ),
                OutputState::Released => tracing::error!(
                    output = ?tick.output.throttle,
                    "FAILSAFE: no actuator command within the hold; no more setpoints go to \
                     the flight controller, whose offboard-loss failsafe takes over"
                ),
                OutputState::JoinedArmed => tracing::warn!(
                    "the FC was armed when this bridge first heard it (a restart, perhaps in \
                     flight): no actuator setpoints until a fresh command arrives"
                ),
                OutputState::Following
                    if matches!(
                        was_state,
                        OutputState::Holding | OutputState::Released | OutputState::JoinedArmed
                    ) =>
                {
                    tracing::info!(after = ?was_state, "fresh commands again: failsafe over")
                }
                state => tracing::debug!(?state, "output state"),
            }
        }
        let dropped = counters.dropped_frames();
        if dropped > self.reported_dropped {
            if let Some(held_back) = self.dropped.allow(now_ns) {
                tracing::warn!(
                    new = dropped - self.reported_dropped,
                    total = dropped,
                    crc_errors = counters.decode.crc_errors,
                    unknown_messages = counters.decode.unknown_messages,
                    unsupported_flags = counters.decode.unsupported_flags,
                    truncated = counters.decode.truncated,
                    parse_errors = counters.decode.parse_errors,
                    foreign = counters.foreign_frames,
                    noise_bytes = counters.decode.noise_bytes,
                    held_back,
                    "dropped malformed or foreign MAVLink frames"
                );
                self.reported_dropped = dropped;
            }
        }
        let t = counters.telemetry;
        if t.refused() > self.reported_telemetry_refused {
            if let Some(held_back) = self.telemetry_refused.allow(now_ns) {
                tracing::warn!(
                    new = t.refused() - self.reported_telemetry_refused,
                    total = t.refused(),
                    impossible_speed = t.impossible_speed,
                    not_newer = t.not_newer,
                    bad_index = t.bad_index,
                    unanchored = t.unanchored,
                    accepted = t.batches,
                    held_back,
                    "refused ESC_STATUS telemetry; the rotors' previous speeds stay"
                );
                self.reported_telemetry_refused = t.refused();
            }
        }
    }
}
