//! The driver against the emulator over real pseudo-terminals, through the two faults of
//! issue 8: an answer 45 ms late (past `reply_margin_s` and `resync_quiet_s` together) is never
//! paired with a later request (on its own port and on a shared line), and a drive that browns out is reported as needing homing and
//! never commanded again, across a restart of the driver too, until it is re-homed. Waits are
//! bounded "until" loops; nothing is asserted on how long anything took.

mod common;

use std::time::{Duration, Instant};

use common::{counts, stream_until, Rig};
use voliro_mcbl_emulator::prelude::*;
use voliro_tilt_driver::prelude::*;

const BAUD: u32 = 115_200;
const GUARD: Duration = Duration::from_secs(10);

/// Frames that enable, move or re-zero a drive, or load a target it would move to.
fn moves(frame: &HostFrame) -> bool {
    ["EN", "M", "HO", "V", "LA", "LR"].contains(&frame.command.as_str())
}

fn la_frames(rig: &Rig, line: &str) -> usize {
    let log = rig.emulator.received(line).expect("line exists");
    log.frames.iter().filter(|f| f.command == "LA").count()
}

/// Streams until `line` has taken `n` more `LA` frames and rotor 0 is fault-free (a loaded
/// machine may time it out now and then), checking `each` snapshot.
fn stream_for_frames(
    rig: &Rig,
    driver: &TiltDriver,
    line: &str,
    n: usize,
    each: impl Fn(&TiltSnapshot),
) {
    let until = la_frames(rig, line) + n;
    let done = stream_until(driver, 0.3, |s| {
        each(s);
        la_frames(rig, line) >= until && s.fault[0] == TiltFault::None
    });
    assert!(done.is_some(), "{line} was not commanded");
}

/// Drive `name` (rotor `victim`) browns out; follows the driver until it reports the drive as
/// needing homing, then clears the record of `line`, so that it holds what was sent from then
/// on. Until then it may still report the drive fault-free from before the brown-out (its
/// report is one cycle old, and it cannot know at once), but never with a reading taken since.
fn brown_out_until_needs_homing(
    rig: &Rig,
    driver: &TiltDriver,
    name: &str,
    victim: usize,
    line: &str,
) {
    let silence = Duration::from_millis(100);
    rig.emulator
        .inject(name, Fault::BrownOut { silence })
        .unwrap();
    let off = rig.clock_ns(Instant::now());
    let reported = stream_until(driver, 0.4, |s| {
        let fresh = s.read_stamp_ns[victim] > off;
        assert!(
            s.fault[victim] != TiltFault::None || !fresh,
            "fault-free with a reading taken after the brown-out"
        );
        s.fault[victim] == TiltFault::NeedsHoming
    });
    assert!(
        reported.is_some(),
        "never NeedsHoming: {:?}",
        driver.snapshot().fault
    );
    // For the record only (`--nocapture`): how long it took on this machine.
    let taken_ms = (rig.clock_ns(Instant::now()) - off) as f64 * 1e-6;
    eprintln!("{name}: NeedsHoming {taken_ms:.0} ms after the brown-out began");
    rig.emulator.clear_received(line).unwrap();
}

/// Starts the driver; on a loaded machine a probe may miss its reply margin, so it is tried a
/// few times.
fn start(rig: &Rig, homing: &Homing) -> TiltDriver {
    let mut last = None;
    for _ in 0..5 {
        match rig.start_driver_homing(homing) {
            Ok(driver) => return driver,
            Err(e) => last = Some(e),
        }
    }
    panic!("the driver does not start: {last:?}");
}

#[test]
fn a_45_ms_late_answer_is_never_paired_with_a_later_request() {
    for confirm in [true, false] {
        let mut rig = Rig::new(2, BAUD, false);
        rig.config.confirm_commands = confirm;
        late_answer_case(rig, "tilt2", None, &format!("confirm {confirm}"));
    }
}

#[test]
fn a_45_ms_late_answer_on_a_shared_line_is_never_paired_with_another_request() {
    late_answer_case(Rig::new(3, BAUD, true), "bus", Some(2), "shared");
}

/// Rotor 1 (drive `tilt2`, on `line`, node `node`) answers one request 45 ms late while it
/// moves: no fault but Timeout, every reading published is a value its own `POS` answered,
/// stamped no later than that `POS` went out, and the drive is commanded again afterwards.
fn late_answer_case(mut rig: Rig, line: &str, node: Option<u8>, label: &str) {
    // The vehicle's timing, as in the issue: 45 ms is past both.
    rig.config.reply_margin_s = 0.02;
    rig.config.resync_quiet_s = 0.01;
    let driver = start(&rig, &Homing::default());
    let at_start = stream_until(&driver, -1.0, |s| {
        s.fault[..2] == [TiltFault::None; 2] && (s.tilt_rad[1] + 1.0).abs() < 1e-3
    });
    assert!(at_start.is_some(), "{label}: never at -1 rad");
    // One command (offered until the drive has it: a busy line drops a stale one), then
    // none: the line only polls while the shaft crosses 2 rad, so every POS answer has a
    // value of its own.
    let guard = Instant::now() + GUARD;
    while rig.emulator.snapshot("tilt2").unwrap().target_counts != counts(1.0) {
        assert!(Instant::now() < guard, "{label}: the move never started");
        driver.submit(&[1.0; 6]).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    rig.emulator.clear_received(line).unwrap();
    let cleared = rig.clock_ns(Instant::now());
    let delay = Duration::from_millis(45);
    rig.emulator
        .inject("tilt2", Fault::LateAnswer { delay })
        .unwrap();
    let to_victim = |a: &SentAnswer| a.request.as_ref().is_some_and(|f| f.node == node);

    let mut seen: Vec<(TiltFault, f64, u64)> = Vec::new();
    let guard = Instant::now() + GUARD;
    loop {
        assert!(Instant::now() < guard, "{label}: never recovered: {seen:?}");
        let s = driver.snapshot();
        let now = (s.fault[1], s.tilt_rad[1], s.read_stamp_ns[1]);
        if seen.last() != Some(&now) {
            seen.push(now);
        }
        for other in [0, 2] {
            assert!(
                matches!(
                    s.fault[other],
                    TiltFault::None | TiltFault::Timeout | TiltFault::NotReady
                ),
                "{label}: rotor {other} {:?} from tilt2's late answer",
                s.fault[other]
            );
        }
        let late_written = rig
            .emulator
            .answers(line)
            .unwrap()
            .into_iter()
            .filter(|a| to_victim(a))
            .find(|a| a.written_at >= a.request_at + delay);
        if let Some(late) = late_written {
            if s.fault[1] == TiltFault::None && s.read_stamp_ns[1] > rig.clock_ns(late.written_at) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    // For the record only (`--nocapture`).
    let taken_ms = (rig.clock_ns(Instant::now()) - cleared) as f64 * 1e-6;
    eprintln!("{label}: fault-free with a fresh reading {taken_ms:.0} ms after the late answer was injected: {seen:?}");
    let answers = rig.emulator.answers(line).unwrap();
    for &(fault, tilt, stamp) in &seen {
        assert!(
            matches!(fault, TiltFault::None | TiltFault::Timeout),
            "{label}: {fault:?} from a late answer: {seen:?}"
        );
        if stamp < cleared {
            continue;
        }
        let value = counts(tilt).to_string();
        let sources: Vec<&SentAnswer> = answers
            .iter()
            .filter(|a| to_victim(a))
            .filter(|a| a.request.as_ref().is_some_and(|f| f.command == "POS"))
            .filter(|a| a.text() == value)
            .collect();
        assert!(!sources.is_empty(), "{label}: {value} no POS answered");
        assert!(
            sources.iter().any(|a| stamp <= rig.clock_ns(a.request_at)),
            "{label}: reading {value} stamped {stamp} ns, after the POS it answers"
        );
        assert!(
            sources.iter().any(|a| stamp <= rig.clock_ns(a.written_at)),
            "{label}: reading {value} stamped from the future"
        );
    }
    let target = counts(-0.7);
    let reached = stream_until(&driver, -0.7, |_| {
        rig.emulator.snapshot("tilt2").ok().map(|d| d.target_counts) == Some(target)
    });
    assert!(reached.is_some(), "{label}: commands no longer reach tilt2");
}

#[test]
fn a_browned_out_drive_needs_homing_and_is_never_commanded_again() {
    let rig = Rig::new(2, BAUD, false);
    let driver = start(&rig, &Homing::default());
    let at_target = stream_until(&driver, 0.4, |s| {
        s.fault[..2] == [TiltFault::None; 2] && (s.tilt_rad[1] - 0.4).abs() < 1e-3
    });
    assert!(at_target.is_some(), "never at 0.4 rad");
    brown_out_until_needs_homing(&rig, &driver, "tilt2", 1, "tilt2");
    stream_for_frames(&rig, &driver, "tilt1", 50, |s| {
        assert_eq!(s.fault[1], TiltFault::NeedsHoming, "latched");
        assert_ne!(s.fault[0], TiltFault::NeedsHoming, "tilt1 has not reset");
    });
    let sent = rig.emulator.received("tilt2").unwrap().frames;
    let moving: Vec<_> = sent.iter().filter(|f| moves(f)).collect();
    assert!(moving.is_empty(), "sent after the brown-out: {moving:?}");
    assert!(
        !rig.emulator.snapshot("tilt2").unwrap().enabled,
        "never enabled again"
    );
}

#[test]
fn a_restarted_driver_keeps_a_drive_that_needs_homing_until_it_is_rehomed() {
    let rig = Rig::new(2, BAUD, false);
    let latched = Homing {
        latched: vec!["tilt2".into()],
        ..Homing::default()
    };
    let driver = start(&rig, &latched);
    stream_for_frames(&rig, &driver, "tilt1", 50, |s| {
        assert_eq!(s.fault[1], TiltFault::NeedsHoming);
        assert_ne!(s.fault[0], TiltFault::NeedsHoming);
    });
    drop(driver);
    assert_eq!(
        rig.emulator.received("tilt2").unwrap().bytes,
        Vec::<u8>::new()
    );

    // The operator has put the tilt at its zero; its counter still says something else.
    rig.emulator
        .with_drive("tilt2", |d| d.set_position_counts(12_345.0))
        .unwrap();
    let rehomed = Homing {
        rehome: vec!["tilt2".into()],
        ..Homing::default()
    };
    let driver = start(&rig, &rehomed);
    let sent = rig.emulator.received("tilt2").unwrap().frames;
    assert!(sent.iter().any(|f| f.command == "HO"), "{sent:?}");
    let reached = stream_until(&driver, 0.3, |s| {
        s.fault[1] == TiltFault::None && (s.tilt_rad[1] - 0.3).abs() < 1e-3
    });
    assert!(reached.is_some(), "the re-homed drive follows again");
    let unknown = Homing {
        rehome: vec!["tilt9".into()],
        ..Homing::default()
    };
    drop(driver);
    assert!(matches!(
        rig.start_driver_homing(&unknown),
        Err(StartError::UnknownDrive(name)) if name == "tilt9"
    ));
}
