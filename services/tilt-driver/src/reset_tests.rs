//! The line driver against the in-memory emulator: late answers are never read as a later
//! request's, and a drive that has reset is latched as needing homing and sent nothing that
//! could move it, until it is re-homed.

use std::time::{Duration, Instant};

use voliro_mcbl_emulator::prelude::*;

use crate::drive::TiltFault;
use crate::line::LineDriver;
use crate::line_tests::{clear_log, config, cycle_until, frames, rig};

const BROWN_OUT: Fault = Fault::BrownOut {
    silence: Duration::from_millis(100),
};

/// Frames that enable, move or re-zero a drive, or load a target it would move to.
fn moves(frame: &str) -> bool {
    let command = frame.trim_start_matches(|c: char| c.is_ascii_digit());
    ["EN", "M", "HO", "V"].contains(&command)
        || command.starts_with("LA")
        || command.starts_with("LR")
}

/// Cycles until every drive has reached the target it was sent.
fn settle_at(driver: &mut LineDriver, tilt: &[f64; 6]) {
    let guard = Instant::now() + Duration::from_secs(5);
    let arrived = |d: &LineDriver| {
        d.slots()
            .iter()
            .all(|s| s.is_ready() && s.reading.map(|r| r.counts) == s.last_target)
    };
    while !arrived(driver) {
        assert!(
            Instant::now() < guard,
            "never settled: {:?}",
            driver.slots()
        );
        driver.cycle(Some(tilt));
    }
}

/// Cycles after a brown-out of drive `victim` until it is reported as needing homing. From the
/// first fault it reports on, it must never be fault-free again, and nothing that could move
/// it may go out; returns the frames sent from then on.
fn until_needs_homing(
    driver: &mut LineDriver,
    memory: &MemoryLine,
    victim: usize,
    tilt: &[f64; 6],
) -> Vec<String> {
    memory.with_core(|c| c.inject(victim, BROWN_OUT));
    let guard = Instant::now() + Duration::from_secs(5);
    let mut noticed = false;
    while driver.slots()[victim].fault != TiltFault::NeedsHoming {
        assert!(
            Instant::now() < guard,
            "never NeedsHoming: {:?}",
            driver.slots()[victim]
        );
        driver.cycle(Some(tilt));
        let fault = driver.slots()[victim].fault;
        if !noticed && fault != TiltFault::None {
            noticed = true;
            clear_log(memory);
        }
        assert!(
            !noticed || fault != TiltFault::None,
            "fault-free while off: {:?}",
            frames(memory)
        );
    }
    for _ in 0..200 {
        driver.cycle(Some(tilt));
        assert_eq!(
            driver.slots()[victim].fault,
            TiltFault::NeedsHoming,
            "latched"
        );
    }
    frames(memory)
}

#[test]
fn a_late_answer_lands_on_its_own_request_and_never_on_a_later_one() {
    for confirm in [true, false] {
        let mut config = config(&[("/dev/a", None)]);
        config.confirm_commands = confirm;
        let (mut driver, memory) = rig(&config, 1);
        assert!(driver.start().is_empty());
        memory.with_core(|c| {
            c.drive_mut(0)
                .unwrap()
                .set_shaft_model(Box::new(ExternalShaft))
        });
        let mut asked = None;
        for k in 1..=60i64 {
            // The shaft moves before every cycle, so each POS answer tells its request apart.
            memory.with_core(|c| {
                c.drive_mut(0)
                    .unwrap()
                    .set_position_counts((100 * k) as f64)
            });
            if k == 20 {
                let delay = Duration::from_millis(45);
                memory.with_core(|c| c.inject(0, Fault::LateAnswer { delay }));
            }
            driver.cycle(None);
            let slot = &driver.slots()[0];
            assert!(
                matches!(slot.fault, TiltFault::None | TiltFault::Timeout),
                "confirm {confirm}, cycle {k}: {slot:?}"
            );
            let reading = slot.reading.expect("read at start-up");
            if asked != Some(reading.asked_at) {
                asked = Some(reading.asked_at);
                assert_eq!(
                    reading.counts,
                    100 * k,
                    "confirm {confirm}: cycle {k} read another's"
                );
            }
        }
        assert_eq!(driver.slots()[0].fault, TiltFault::None);
        assert!(
            driver.link().unwrap().stats.late_answers >= 1,
            "the late answer came"
        );
    }
}

#[test]
fn a_browned_out_drive_needs_homing_and_is_never_moved_again() {
    for confirm in [true, false] {
        let mut config = config(&[("/dev/a", None)]);
        config.confirm_commands = confirm;
        let (mut driver, memory) = rig(&config, 1);
        assert!(driver.start().is_empty());
        let tilt = [0.4, 0.0, 0.0, 0.0, 0.0, 0.0];
        settle_at(&mut driver, &tilt);
        let sent = until_needs_homing(&mut driver, &memory, 0, &tilt);
        assert!(
            !sent.iter().any(|f| moves(f)),
            "confirm {confirm}: {sent:?}"
        );
        assert!(!memory.with_core(|c| c.drive(0).unwrap().snapshot().enabled));
        assert!(driver.slots()[0]
            .reason
            .as_deref()
            .unwrap()
            .contains("reset"));
    }
}

#[test]
fn a_reset_at_target_zero_shows_in_the_commands_no_longer_confirmed() {
    // At 0 counts a reset leaves the position and the target as they were: only the lost
    // ANSW2 tells.
    let (mut driver, memory) = rig(&config(&[("/dev/a", None)]), 1);
    assert!(driver.start().is_empty());
    let tilt = [0.0; 6];
    settle_at(&mut driver, &tilt);
    let sent = until_needs_homing(&mut driver, &memory, 0, &tilt);
    assert!(!sent.iter().any(|f| moves(f)), "{sent:?}");
    let reason = driver.slots()[0].reason.clone().unwrap();
    assert!(reason.contains("ANSW2"), "{reason}");
}

#[test]
fn a_browned_out_node_gets_no_broadcast_move_and_the_others_go_on() {
    let config = config(&[
        ("/dev/bus", Some(1)),
        ("/dev/bus", Some(2)),
        ("/dev/bus", Some(3)),
    ]);
    let (mut driver, memory) = rig(&config, 1);
    assert!(driver.start().is_empty());
    let tilt = [0.4, 0.4, 0.4, 0.0, 0.0, 0.0];
    settle_at(&mut driver, &tilt);
    let sent = until_needs_homing(&mut driver, &memory, 1, &tilt);
    let to_node_2_or_all = |f: &&String| f.starts_with('2') || !f.starts_with(['1', '3']);
    let bad: Vec<_> = sent
        .iter()
        .filter(to_node_2_or_all)
        .filter(|f| moves(f))
        .collect();
    assert!(bad.is_empty(), "{bad:?}");
    assert!(sent.iter().any(|f| f == "1M") && sent.iter().any(|f| f == "3M"));
    assert_eq!(driver.slots()[0].fault, TiltFault::None);
    assert_eq!(driver.slots()[2].fault, TiltFault::None);
}

#[test]
fn a_drive_that_needs_homing_is_sent_nothing_until_it_is_rehomed() {
    let config = config(&[("/dev/a", None)]);
    let (mut latched, memory) = rig(&config, 1);
    assert!(latched.latch_homing("tilt1", "it needed homing"));
    assert!(latched.start().is_empty());
    for _ in 0..20 {
        latched.cycle(Some(&[0.3; 6]));
    }
    assert_eq!(latched.slots()[0].fault, TiltFault::NeedsHoming);
    assert_eq!(frames(&memory), Vec::<String>::new());

    // The operator put the tilt at its zero; the drive's counter says otherwise.
    let (mut rehomed, memory) = rig(&config, 1);
    memory.with_core(|c| c.drive_mut(0).unwrap().set_position_counts(-5000.0));
    assert!(rehomed.rehome("tilt1"));
    assert!(rehomed.start().is_empty());
    assert!(frames(&memory).iter().any(|f| f == "HO"));
    let s = memory.with_core(|c| c.drive(0).unwrap().snapshot());
    assert!(s.enabled && s.position_counts == 0.0);
    assert!(cycle_until(&mut rehomed, &[0.3; 6], TiltFault::None));
    assert!(!rehomed.latch_homing("tilt9", "no such drive"));
}
