//! Frames to the flight controller: the ESC outputs, TIMESYNC and the bridge's own heartbeat.
//!
//! # The ESC outputs: throttle u ∈ [0, 1] goes on the wire as 2u − 1 ∈ [−1, 1]
//! They go out as SET_ACTUATOR_CONTROL_TARGET (139): eight controls of one actuator control
//! group per frame, 55 bytes on the wire. PX4 v1.13 copies the controls unchanged into
//! `actuator_controls_<group>` (`mavlink_receiver.cpp`, `handle_message_set_actuator_control_target`,
//! in OFFBOARD only). The message's definition says "throttle for single rotation direction
//! motors is 0..1", but that is the convention of the attitude controls' thrust channel, which
//! PX4's *multirotor* mixer rescales; a pass-through mixer does not. Its simple mixer
//! (`src/lib/mixer/SimpleMixer/SimpleMixer.cpp`, `scale()`) computes
//! `clamp(c · scale + offset, min, max)`, the identity for PX4's pass-through lines
//! `S: 0 i 10000 10000 0 -10000 10000` (`ROMFS/px4fmu_common/mixers/IO_pass.main.mix`), and
//! the output stage (`src/lib/output_limit/output_limit.cpp`) maps an output o ∈ [−1, 1] to
//! `o · (PWM_MAX − PWM_MIN)/2 + (PWM_MAX + PWM_MIN)/2`: o = 0 is **half throttle** (1500 µs of
//! 1000–2000). Sending u itself would spin a "stopped" rotor at half throttle and compress
//! the whole range into its upper half. So the bridge sends 2u − 1: stopped is −1 (PWM_MIN),
//! full is +1 (PWM_MAX), and the shipped mixer (`config/px4/voliro.main.mix`) is the plain
//! pass-through of controls 0..5 of group 0, the file every PX4 user knows; a wrong
//! pass-through mixer loaded by mistake then still maps −1 to PWM_MIN. Controls no rotor uses
//! go out as −1, stopped.
//!
//! # TIMESYNC (111)
//! Requests `{tc1: 0, ts1: now}` and answers `{tc1: now, ts1: echoed}`, both on the stack
//! clock in ns, addressed to the FC ([`crate::timesync`]).

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    SET_ACTUATOR_CONTROL_TARGET_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;

use crate::config::{EscBridgeConfig, CONTROLS_PER_GROUP};
use crate::ROTOR_COUNT;

/// The control of a stopped rotor: PWM_MIN through a pass-through mixer.
pub const STOPPED_CONTROL: f32 = -1.0;

/// Normalised throttle u ∈ [0, 1] → the control on the wire, 2u − 1 ∈ [−1, 1]. (u is checked
/// by the throttle curve before it gets here.)
pub fn throttle_to_control(u: f64) -> f32 {
    (2.0 * u - 1.0) as f32
}

/// Builds the bridge's frames, numbering them in one sequence as MAVLink asks.
#[derive(Debug, Clone)]
pub struct Outbound {
    own_system_id: u8,
    own_component_id: u8,
    fc_system_id: u8,
    fc_component_id: u8,
    control_group: u8,
    output_channel: [u8; ROTOR_COUNT],
    sequence: u8,
}

impl Outbound {
    /// From a validated config (channels distinct and below 8).
    pub fn new(config: &EscBridgeConfig) -> Self {
        Self {
            own_system_id: config.own_system_id,
            own_component_id: config.own_component_id,
            fc_system_id: config.fc_system_id,
            fc_component_id: config.fc_component_id,
            control_group: config.control_group,
            output_channel: config.output_channel,
            sequence: 0,
        }
    }

    /// The ESC outputs `throttle` (normalised, 0..1, rotor order 1..6), stamped `time_usec` on
    /// the bridge's clock, as controls 2u − 1 (see the module's doc).
    pub fn actuator_frame(&mut self, time_usec: u64, throttle: &[f64; ROTOR_COUNT]) -> Vec<u8> {
        // Controls no rotor uses are stopped too, so an output wired by mistake stays stopped.
        let mut controls = [STOPPED_CONTROL; CONTROLS_PER_GROUP];
        for (&channel, &u) in self.output_channel.iter().zip(throttle) {
            controls[usize::from(channel)] = throttle_to_control(u);
        }
        let message = MavMessage::SET_ACTUATOR_CONTROL_TARGET(SET_ACTUATOR_CONTROL_TARGET_DATA {
            time_usec,
            controls,
            group_mlx: self.control_group,
            target_system: self.fc_system_id,
            target_component: self.fc_component_id,
        });
        self.encode(&message)
    }

    /// A TIMESYNC request: our clock `now_ns` in `ts1`, `tc1` = 0.
    pub fn timesync_request_frame(&mut self, now_ns: u64) -> Vec<u8> {
        let message = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: now_ns as i64,
            target_system: self.fc_system_id,
            target_component: self.fc_component_id,
        });
        self.encode(&message)
    }

    /// The answer to the FC's TIMESYNC request `ts1`: our clock `now_ns` in `tc1`.
    pub fn timesync_answer_frame(&mut self, now_ns: u64, ts1: i64) -> Vec<u8> {
        let message = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: now_ns as i64,
            ts1,
            target_system: self.fc_system_id,
            target_component: self.fc_component_id,
        });
        self.encode(&message)
    }

    /// The bridge's heartbeat: a companion computer, not an autopilot.
    pub fn heartbeat_frame(&mut self) -> Vec<u8> {
        let message = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        self.encode(&message)
    }

    fn encode(&mut self, message: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: self.own_system_id.into(),
            component_id: self.own_component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut out = Vec::with_capacity(64);
        // Writing to a Vec cannot fail, and every message here is in the dialect.
        if let Err(e) = mavlink::write_v2_msg(&mut out, header, message) {
            tracing::error!(error = %e, "encoding a MAVLink frame failed");
            out.clear();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::FrameDecoder;

    fn decode(bytes: &[u8]) -> Vec<crate::frame::Frame> {
        let mut frames = Vec::new();
        FrameDecoder::new().push_datagram(bytes, |f| frames.push(f));
        frames
    }

    #[test]
    fn outputs_land_on_their_channels_in_the_configured_group() {
        let mut config = crate::config::test_config();
        config.output_channel = [5, 4, 7, 0, 1, 2];
        config.control_group = 2;
        let mut out = Outbound::new(&config);
        let bytes = out.actuator_frame(123, &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        let frames = decode(&bytes);
        assert_eq!(frames.len(), 1);
        let MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) = &frames[0].message else {
            panic!("{:?}", frames[0].message)
        };
        // 2u − 1, the unused controls 3 and 6 stopped.
        let c = |u: f64| (2.0 * u - 1.0) as f32;
        assert_eq!(
            m.controls,
            [c(0.4), c(0.5), c(0.6), -1.0, c(0.2), c(0.1), -1.0, c(0.3)]
        );
        assert_eq!(
            (
                m.group_mlx,
                m.target_system,
                m.target_component,
                m.time_usec
            ),
            (2, 1, 1, 123)
        );
        assert_eq!((frames[0].system_id, frames[0].component_id), (1, 191));
    }

    #[test]
    fn frames_share_one_sequence_and_the_heartbeat_is_a_companion_computer() {
        let mut out = Outbound::new(&crate::config::test_config());
        let a = decode(&out.actuator_frame(0, &[0.0; 6]));
        let h = decode(&out.heartbeat_frame());
        assert_eq!((a[0].sequence, h[0].sequence), (0, 1));
        let MavMessage::HEARTBEAT(hb) = &h[0].message else {
            panic!()
        };
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
        // 10 header + 43 payload + 2 CRC bytes: at 400 Hz, 220 kbit/s of a 921.6 kbaud link.
        assert_eq!(out.actuator_frame(u64::MAX, &[1.0; 6]).len(), 55);
    }

    #[test]
    fn stopped_is_minus_one_and_full_is_plus_one() {
        assert_eq!(throttle_to_control(0.0), -1.0);
        assert_eq!(throttle_to_control(1.0), 1.0);
        assert_eq!(throttle_to_control(0.5), 0.0);
        let mut out = Outbound::new(&crate::config::test_config());
        let MavMessage::SET_ACTUATOR_CONTROL_TARGET(m) =
            &decode(&out.actuator_frame(0, &[0.0; 6]))[0].message
        else {
            panic!()
        };
        assert_eq!(m.controls, [-1.0; 8]);
    }

    #[test]
    fn timesync_frames_carry_the_stack_clock_in_ns() {
        let mut out = Outbound::new(&crate::config::test_config());
        let request = decode(&out.timesync_request_frame(1_234_567_890_123));
        let MavMessage::TIMESYNC(r) = &request[0].message else {
            panic!()
        };
        assert_eq!((r.tc1, r.ts1), (0, 1_234_567_890_123));
        assert_eq!((r.target_system, r.target_component), (1, 1));
        let answer = decode(&out.timesync_answer_frame(42_000, 987));
        let MavMessage::TIMESYNC(a) = &answer[0].message else {
            panic!()
        };
        assert_eq!((a.tc1, a.ts1), (42_000, 987));
    }
}
