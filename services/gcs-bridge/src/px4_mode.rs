//! The flight mode as PX4 encodes it, so that ground stations name it.
//!
//! MAVLink leaves `custom_mode` to the autopilot. MAVSDK, QGroundControl and MAVProxy decode it
//! by the HEARTBEAT's `autopilot`: for MAV_AUTOPILOT_PX4 as PX4's `px4_custom_mode` union
//! (`main_mode` in bits 16-23, `sub_mode` in 24-31); for a generic autopilot MAVSDK shows
//! nothing and MAVProxy guesses ArduCopter's table. The commander's phases map onto PX4's
//! modes one to one, so the bridge says PX4 and encodes them that way (ARCHITECTURE.md, "The
//! ground link"). The same table reads a ground station's MAV_CMD_DO_SET_MODE back into the
//! operator's commands.

use voliro_runtime::prelude::interfaces::{FlightPhase, GcsCommandKind};

/// PX4's main modes (`PX4_CUSTOM_MAIN_MODE_*`).
pub mod main {
    pub const MANUAL: u8 = 1;
    pub const ALTCTL: u8 = 2;
    pub const POSCTL: u8 = 3;
    pub const AUTO: u8 = 4;
    pub const ACRO: u8 = 5;
    pub const OFFBOARD: u8 = 6;
    pub const STABILIZED: u8 = 7;
}

/// PX4's sub-modes of AUTO (`PX4_CUSTOM_SUB_MODE_AUTO_*`).
pub mod auto {
    pub const READY: u8 = 1;
    pub const TAKEOFF: u8 = 2;
    pub const LOITER: u8 = 3;
    pub const MISSION: u8 = 4;
    pub const RTL: u8 = 5;
    pub const LAND: u8 = 6;
}

/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: DO_SET_MODE's param1 must have it for param2/3 to count.
const CUSTOM_MODE_ENABLED: f32 = 1.0;

/// `custom_mode` of a (main, sub) mode.
pub fn custom_mode(main_mode: u8, sub_mode: u8) -> u32 {
    (u32::from(main_mode) << 16) | (u32::from(sub_mode) << 24)
}

/// The PX4 mode a phase is: disarmed is AUTO.READY (MAVSDK's "Ready"), a hold AUTO.LOITER
/// ("Hold"), the scenario's mission AUTO.MISSION.
pub fn of_phase(phase: FlightPhase) -> (u8, u8) {
    match phase {
        FlightPhase::Disarmed => (main::AUTO, auto::READY),
        FlightPhase::Mission => (main::AUTO, auto::MISSION),
        FlightPhase::Hold => (main::AUTO, auto::LOITER),
        FlightPhase::Land => (main::AUTO, auto::LAND),
        FlightPhase::Offboard => (main::OFFBOARD, 0),
        FlightPhase::Takeoff => (main::AUTO, auto::TAKEOFF),
        FlightPhase::Return => (main::AUTO, auto::RTL),
    }
}

/// The name PX4 (and MAVProxy) gives a mode, for replies and logs.
pub fn name(main_mode: u8, sub_mode: u8) -> String {
    match (main_mode, sub_mode) {
        (main::MANUAL, _) => "MANUAL".into(),
        (main::ALTCTL, _) => "ALTCTL".into(),
        (main::POSCTL, _) => "POSCTL".into(),
        (main::ACRO, _) => "ACRO".into(),
        (main::OFFBOARD, _) => "OFFBOARD".into(),
        (main::STABILIZED, _) => "STABILIZED".into(),
        (main::AUTO, auto::READY) => "AUTO.READY".into(),
        (main::AUTO, auto::TAKEOFF) => "AUTO.TAKEOFF".into(),
        (main::AUTO, auto::LOITER) => "AUTO.LOITER".into(),
        (main::AUTO, auto::MISSION) => "AUTO.MISSION".into(),
        (main::AUTO, auto::RTL) => "AUTO.RTL".into(),
        (main::AUTO, auto::LAND) => "AUTO.LAND".into(),
        (m, s) => format!("mode {m}.{s}"),
    }
}

/// What MAV_CMD_DO_SET_MODE (param1 base mode, param2 main mode, param3 sub mode) asks the
/// commander for, or why it is not supported. Position and altitude control are what this
/// vehicle's hold does; the manual modes need a stick it does not have, and a ground
/// station's mission is not implemented yet.
pub fn requested(params: &[f32; 7]) -> Result<GcsCommandKind, String> {
    let (base, main_mode, sub_mode) = (params[0], params[1], params[2]);
    if !(base.is_finite() && (base as u32) & (CUSTOM_MODE_ENABLED as u32) != 0) {
        return Err(
            "DO_SET_MODE without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: the mode is PX4's custom mode"
                .into(),
        );
    }
    let as_u8 = |v: f32| (v.is_finite() && (0.0..=255.0).contains(&v)).then_some(v as u8);
    let (Some(main_mode), Some(sub_mode)) = (as_u8(main_mode), as_u8(sub_mode)) else {
        return Err(format!("DO_SET_MODE to no mode: {main_mode}.{sub_mode}"));
    };
    match (main_mode, sub_mode) {
        (main::AUTO, auto::LOITER) | (main::POSCTL, _) | (main::ALTCTL, _) => {
            Ok(GcsCommandKind::Hold)
        }
        (main::AUTO, auto::LAND) => Ok(GcsCommandKind::Land),
        (main::AUTO, auto::TAKEOFF) => Ok(GcsCommandKind::Takeoff),
        (main::AUTO, auto::RTL) => Ok(GcsCommandKind::ReturnToLaunch),
        (main::OFFBOARD, _) => Ok(GcsCommandKind::OffboardStart),
        (m, s) => Err(format!("{} is not a mode of this vehicle", name(m, s))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn custom_mode_packs_main_and_sub_as_px4_does() {
        // px4_custom_mode: reserved (16 bits), main_mode (8), sub_mode (8), little-endian.
        assert_eq!(custom_mode(main::AUTO, auto::LOITER), 0x0304_0000);
        assert_eq!(custom_mode(main::OFFBOARD, 0), 0x0006_0000);
        let (m, s) = of_phase(FlightPhase::Land);
        assert_eq!(custom_mode(m, s).to_le_bytes(), [0, 0, 4, 6]);
    }

    #[test]
    fn every_phase_has_a_distinct_mode() {
        let phases = [
            FlightPhase::Disarmed,
            FlightPhase::Mission,
            FlightPhase::Hold,
            FlightPhase::Land,
            FlightPhase::Offboard,
            FlightPhase::Takeoff,
            FlightPhase::Return,
        ];
        let modes: std::collections::HashSet<_> = phases.iter().map(|&p| of_phase(p)).collect();
        assert_eq!(modes.len(), phases.len());
    }

    #[test]
    fn do_set_mode_reads_back_into_the_operator_commands() {
        let set = |main_mode: u8, sub_mode: u8| {
            requested(&[
                1.0,
                f32::from(main_mode),
                f32::from(sub_mode),
                0.0,
                0.0,
                0.0,
                0.0,
            ])
        };
        // MAVSDK's hold(), offboard.start(), and QGroundControl's Land and Position.
        assert_eq!(set(main::AUTO, auto::LOITER), Ok(GcsCommandKind::Hold));
        assert_eq!(set(main::OFFBOARD, 0), Ok(GcsCommandKind::OffboardStart));
        assert_eq!(set(main::AUTO, auto::LAND), Ok(GcsCommandKind::Land));
        assert_eq!(set(main::POSCTL, 0), Ok(GcsCommandKind::Hold));
        assert_eq!(set(main::AUTO, auto::TAKEOFF), Ok(GcsCommandKind::Takeoff));
        let refused = set(main::MANUAL, 0).unwrap_err();
        assert!(refused.contains("MANUAL is not a mode"), "{refused}");
        assert_eq!(
            set(main::AUTO, auto::RTL),
            Ok(GcsCommandKind::ReturnToLaunch)
        );
        assert!(set(main::AUTO, auto::MISSION).is_err());
        // Without the custom-mode flag, or with NaN: no mode.
        assert!(requested(&[0.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(requested(&[1.0, f32::NAN, 3.0, 0.0, 0.0, 0.0, 0.0]).is_err());
    }
}
