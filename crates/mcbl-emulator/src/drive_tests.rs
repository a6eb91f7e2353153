//! Every command of the emulated drive, its answer modes, node addressing and faults, checked
//! through [`LineCore`] as a host sees them.

use crate::drive::{answer, ost, Drive, AMBIENT_TEMPERATURE_C, COUNTS_PER_MOTOR_REV};
use crate::fault::{Fault, FaultKind};
use crate::line::LineCore;

fn line(nodes: &[u8], answer_mode: u8) -> LineCore {
    let drives = nodes
        .iter()
        .map(|&n| (format!("d{n}"), Drive::new(n, answer_mode, 0.0)))
        .collect();
    LineCore::new(drives, 7)
}

/// Sends `frame` (a CR is added) and returns the answer text, CR LF checked and stripped.
fn ask(core: &mut LineCore, frame: &str) -> Option<String> {
    let mut bytes = frame.as_bytes().to_vec();
    bytes.push(b'\r');
    let mut out = core.receive(&bytes);
    assert!(out.len() <= 1, "{frame}: {} answers", out.len());
    let answer = out.pop()?.bytes;
    assert!(answer.ends_with(b"\r\n"), "{frame}: {answer:?}");
    Some(String::from_utf8_lossy(&answer[..answer.len() - 2]).into_owned())
}

#[test]
fn queries_answer_in_every_mode_and_commands_confirm_only_with_answ2() {
    for mode in 0..=2u8 {
        let mut core = line(&[0], mode);
        assert_eq!(ask(&mut core, "POS").as_deref(), Some("0"));
        assert_eq!(ask(&mut core, "GTYP").as_deref(), Some("MCBL 3002 S RS"));
        let confirm = ask(&mut core, "EN");
        let unknown = ask(&mut core, "FOO");
        if mode == 2 {
            assert_eq!(confirm.as_deref(), Some(answer::OK));
            assert_eq!(unknown.as_deref(), Some(answer::UNKNOWN_COMMAND));
        } else {
            assert_eq!((confirm, unknown), (None, None));
        }
    }
    let mut core = line(&[0], 0);
    assert_eq!(ask(&mut core, "ANSW2"), Some(answer::OK.into()));
    assert_eq!(ask(&mut core, "ANSW0"), None);
}

#[test]
fn every_position_command_does_what_the_manual_says() {
    let mut core = line(&[0], 2);
    let ok = Some(answer::OK.to_string());
    for cmd in [
        "SP 6000", "AC 1000", "DEC 1000", "LL 5000", "LL -4000", "APL1", "EN",
    ] {
        assert_eq!(ask(&mut core, cmd), ok, "{cmd}");
    }
    assert_eq!(ask(&mut core, "LA 3000"), ok);
    assert_eq!(ask(&mut core, "LR 500"), ok);
    assert_eq!(
        ask(&mut core, "TPOS").as_deref(),
        Some("0"),
        "LA waits for M"
    );
    assert_eq!(ask(&mut core, "M"), ok);
    assert_eq!(ask(&mut core, "TPOS").as_deref(), Some("3500"));
    // APL1: a target beyond LL is held at the limit.
    ask(&mut core, "LA 9000");
    ask(&mut core, "M");
    assert_eq!(ask(&mut core, "TPOS").as_deref(), Some("5000"));
    ask(&mut core, "LA -9000");
    ask(&mut core, "M");
    assert_eq!(ask(&mut core, "TPOS").as_deref(), Some("-4000"));
    // SP 6000 rpm = 300 000 counts/s: 0.01 s moves 3000 counts (lag 0).
    core.advance(0.01);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("-3000"));
    assert_eq!(ask(&mut core, "GN").as_deref(), Some("-6000"));
    assert_eq!(ask(&mut core, "HO 100"), ok);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("100"));
    assert_eq!(ask(&mut core, "HO"), ok);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("0"));
    assert_eq!(ask(&mut core, "DI"), ok);
    ask(&mut core, "LA 1000");
    ask(&mut core, "M");
    core.advance(0.01);
    assert_eq!(
        ask(&mut core, "POS").as_deref(),
        Some("0"),
        "disabled: no motion"
    );
    assert_eq!(
        ask(&mut core, "TEM"),
        Some(format!("{AMBIENT_TEMPERATURE_C}"))
    );
    assert_eq!(ask(&mut core, "GRC").as_deref(), Some("0"));
    assert_eq!(ask(&mut core, "NODEADR 9"), ok);
    assert_eq!(ask(&mut core, "9GNODEADR").as_deref(), Some("9"));
    assert_eq!(ask(&mut core, "BAUD 57600"), ok);
    assert!(ask(&mut core, "VER").unwrap().contains("MCBL"));
    assert!(ask(&mut core, "GSER").is_some());
}

#[test]
fn velocity_mode_runs_at_the_commanded_speed() {
    let mut core = line(&[0], 2);
    ask(&mut core, "EN");
    assert_eq!(ask(&mut core, "V -600"), Some(answer::OK.into()));
    core.advance(0.1);
    // 600 rpm for 0.1 s = 1 revolution = 3000 counts.
    let expected = -(600.0 / 60.0 * 0.1 * COUNTS_PER_MOTOR_REV) as i64;
    assert_eq!(ask(&mut core, "POS"), Some(expected.to_string()));
}

#[test]
fn bad_arguments_and_unknown_commands_get_the_manual_strings() {
    let mut core = line(&[0], 2);
    let invalid = Some(answer::INVALID_PARAMETER.to_string());
    for cmd in [
        "SP 30001",
        "AC -1",
        "APL 2",
        "ANSW 3",
        "LA",
        "LA 1800000001",
        "EN 1",
    ] {
        assert_eq!(ask(&mut core, cmd), invalid, "{cmd}");
    }
    assert_eq!(ask(&mut core, "BAUD 1000"), invalid);
    assert_eq!(ask(&mut core, "POS 1"), invalid);
    assert_eq!(ask(&mut core, "LA 12x"), invalid);
    assert_eq!(ask(&mut core, "JUMP"), Some(answer::UNKNOWN_COMMAND.into()));
    assert_eq!(ask(&mut core, "  "), None, "an empty frame is ignored");
}

#[test]
fn nodes_answer_only_to_their_address_and_broadcast_answers_collide() {
    let mut core = line(&[1, 2], 2);
    assert_eq!(ask(&mut core, "2LA 700"), Some(answer::OK.into()));
    assert_eq!(ask(&mut core, "3POS"), None, "no node 3");
    // A broadcast command reaches both; with ANSW0 nobody answers and nothing collides.
    // The new mode applies to the ANSW command's own confirmation.
    assert_eq!(ask(&mut core, "1ANSW0"), None);
    assert_eq!(ask(&mut core, "2ANSW0"), None);
    assert_eq!(ask(&mut core, "M"), None);
    assert_eq!(ask(&mut core, "2TPOS").as_deref(), Some("700"));
    assert_eq!(ask(&mut core, "1TPOS").as_deref(), Some("0"));
    // A broadcast query: both answer at once, and the host reads their bitwise AND.
    let out = core.receive(b"GTYP\r");
    assert_eq!(out.len(), 1);
    let a = b"MCBL 3002 S RS\r\n";
    assert_eq!(
        out[0].bytes,
        a.to_vec(),
        "identical answers survive a collision"
    );
    ask(&mut core, "1HO 7");
    let out = core.receive(b"POS\r");
    assert_eq!(out[0].bytes, vec![b'7' & b'0', b'\r', b'\n']);
    let log = core.log();
    assert!(log.bytes.starts_with(b"2LA 700\r"));
    assert_eq!(log.frames[0].node, Some(2));
}

#[test]
fn overtemperature_disables_and_refuses_motion_until_cleared_and_enabled() {
    let mut core = line(&[0], 2);
    ask(&mut core, "EN");
    core.inject(0, Fault::Overtemperature);
    let bits: u32 = ask(&mut core, "OST").unwrap().parse().unwrap();
    assert_ne!(bits & ost::OVERTEMPERATURE, 0);
    assert_eq!(ask(&mut core, "M"), Some(answer::OVERTEMPERATURE.into()));
    assert_eq!(ask(&mut core, "EN"), Some(answer::OVERTEMPERATURE.into()));
    assert!(ask(&mut core, "TEM").unwrap().parse::<f64>().unwrap() > 100.0);
    core.clear(0, FaultKind::Overtemperature);
    let bits: u32 = ask(&mut core, "OST").unwrap().parse().unwrap();
    assert_eq!(bits & ost::OVERTEMPERATURE, 0);
    assert!(!core.drive(0).unwrap().snapshot().enabled, "stays disabled");
    assert_eq!(ask(&mut core, "EN"), Some(answer::OK.into()));
}

#[test]
fn a_deviation_error_blocks_the_shaft_and_sets_ost_bit_5() {
    let mut core = line(&[0], 2);
    ask(&mut core, "EN");
    ask(&mut core, "LA 100000");
    ask(&mut core, "M");
    core.inject(0, Fault::DeviationError);
    core.advance(0.05);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("0"));
    let bits: u32 = ask(&mut core, "OST").unwrap().parse().unwrap();
    assert_eq!(bits & ost::DEVIATION_ERROR, ost::DEVIATION_ERROR);
    core.clear(0, FaultKind::DeviationError);
    core.advance(0.05);
    assert_ne!(ask(&mut core, "POS").as_deref(), Some("0"));
}

#[test]
fn notify_position_sends_p_once_when_attained_or_passed() {
    let mut core = line(&[0], 1);
    ask(&mut core, "EN");
    ask(&mut core, "LA 1000");
    ask(&mut core, "NP");
    ask(&mut core, "M");
    let notes: Vec<_> = (0..10).flat_map(|_| core.advance(0.01)).collect();
    assert_eq!(notes.len(), 1);
    assert_eq!(notes[0].bytes, b"p\r\n".to_vec());
    ask(&mut core, "NP 500");
    ask(&mut core, "LA 0");
    ask(&mut core, "M");
    let notes: Vec<_> = (0..10).flat_map(|_| core.advance(0.01)).collect();
    assert_eq!(notes.len(), 1, "passing 500 on the way down");
}

#[test]
fn wire_faults_garble_drop_delay_or_silence_the_answers() {
    let mut core = line(&[0], 2);
    core.inject(0, Fault::NoReply);
    assert_eq!(core.receive(b"POS\r"), vec![]);
    core.clear(0, FaultKind::NoReply);
    core.inject(0, Fault::DroppedByte);
    assert_eq!(core.receive(b"POS\r")[0].bytes.len(), 2);
    core.clear(0, FaultKind::DroppedByte);
    core.inject(
        0,
        Fault::LateReply {
            delay: std::time::Duration::from_millis(9),
        },
    );
    assert_eq!(core.receive(b"POS\r")[0].extra_delay.as_millis(), 9);
    core.clear(0, FaultKind::LateReply);
    core.inject(0, Fault::Vanish);
    assert_eq!(core.receive(b"EN\r"), vec![]);
    assert!(
        !core.drive(0).unwrap().snapshot().enabled,
        "a vanished node is deaf"
    );
}

#[test]
fn a_brown_out_silences_the_drive_then_restarts_it_in_its_power_on_state() {
    let mut core = line(&[0], 1);
    for cmd in [
        "ANSW2",
        "SP 6000",
        "LL 900000",
        "LL -900000",
        "APL1",
        "EN",
        "LA 3000",
        "M",
    ] {
        ask(&mut core, cmd);
    }
    core.advance(0.1);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("3000"));
    core.inject(
        0,
        Fault::BrownOut {
            silence: std::time::Duration::from_millis(100),
        },
    );
    assert!(core.has(0, FaultKind::BrownOut));
    assert_eq!(ask(&mut core, "POS"), None, "deaf and mute");
    core.advance(0.05);
    assert_eq!(ask(&mut core, "EN"), None);
    assert!(
        !core.drive(0).unwrap().snapshot().enabled,
        "it heard nothing"
    );
    core.advance(0.06);
    assert!(
        !core.has(0, FaultKind::BrownOut),
        "over once the supply is back"
    );
    let s = core.drive(0).unwrap().snapshot();
    assert_eq!((s.answer_mode, s.enabled, s.target_counts), (1, false, 0));
    assert_eq!(
        s.position_counts, 0.0,
        "the counter starts again where the shaft stands"
    );
    assert!(!s.limits_active);
    assert_eq!(ask(&mut core, "TPOS").as_deref(), Some("0"));
    assert_eq!(
        ask(&mut core, "EN"),
        None,
        "ANSW1: commands are not confirmed"
    );
    // The shaft did not move: a new target moves it from where it stood.
    ask(&mut core, "LA 500");
    ask(&mut core, "M");
    core.advance(0.1);
    assert_eq!(ask(&mut core, "POS").as_deref(), Some("500"));
}

#[test]
fn a_late_answer_delays_one_answer_and_then_clears_itself() {
    let mut core = line(&[0], 2);
    let delay = std::time::Duration::from_millis(45);
    core.inject(0, Fault::LateAnswer { delay });
    let first = core.receive(b"POS\r");
    assert_eq!(first[0].stall, delay);
    assert_eq!(
        first[0].request.as_ref().map(|f| f.command.as_str()),
        Some("POS")
    );
    assert!(!core.has(0, FaultKind::LateAnswer));
    assert!(core.receive(b"POS\r")[0].stall.is_zero());
}
