//! The driver against three emulated drives on one RS232 network (one pseudo-terminal, nodes
//! 1..3): silent answer mode, one broadcast `M`, addressed queries only, and each fault named on
//! the right node without disturbing the others.

mod common;

use std::time::Duration;

use common::{round_trip, stream_until, Rig};
use voliro_mcbl_emulator::prelude::*;
use voliro_tilt_driver::prelude::*;

const BAUD: u32 = 115_200;

fn shared() -> Rig {
    Rig::new(3, BAUD, true)
}

#[test]
fn overtemperature_on_one_node_is_found_through_its_status() {
    round_trip(
        &shared(),
        1,
        Fault::Overtemperature,
        &[TiltFault::Overtemperature],
    );
}

#[test]
fn a_silent_node_times_out_alone() {
    round_trip(&shared(), 2, Fault::NoReply, &[TiltFault::Timeout]);
}

#[test]
fn garbage_from_one_node_is_pinned_on_it() {
    round_trip(&shared(), 0, Fault::Garbage, &[TiltFault::Garbage]);
}

#[test]
fn a_deviation_error_on_one_node_is_named() {
    round_trip(
        &shared(),
        1,
        Fault::DeviationError,
        &[TiltFault::DeviationError],
    );
}

#[test]
fn a_node_gone_from_the_network_times_out() {
    round_trip(&shared(), 2, Fault::Vanish, &[TiltFault::Timeout]);
}

#[test]
fn the_line_runs_silent_with_one_broadcast_move_and_no_broadcast_query() {
    let rig = shared();
    let driver = rig.start_driver().expect("every node comes up");
    for name in ["tilt1", "tilt2", "tilt3"] {
        assert_eq!(
            rig.emulator.snapshot(name).unwrap().answer_mode,
            0,
            "{name}"
        );
    }
    rig.emulator.clear_received("bus").unwrap();
    stream_until(&driver, 0.2, |s| s.achieved_command_rate_hz > 0.0).expect("commands flow");
    drop(driver);
    let log = rig.emulator.received("bus").unwrap();
    let broadcast: Vec<_> = log.frames.iter().filter(|f| f.node.is_none()).collect();
    assert!(!broadcast.is_empty());
    assert!(
        broadcast.iter().all(|f| f.command == "M"),
        "only M is broadcast: {broadcast:?}"
    );
    let la = log.frames.iter().filter(|f| f.command == "LA").count();
    let m = broadcast.len();
    assert!(la >= 3 * m, "one broadcast M per three LA: {la} LA, {m} M");
}

#[test]
fn the_whole_line_vanishing_loses_every_drive_and_all_come_back() {
    let rig = shared();
    let driver = rig.start_driver().expect("every node comes up");
    rig.emulator.set_line_present("bus", false).unwrap();
    let lost = stream_until(&driver, 0.1, |s| s.fault[..3] == [TiltFault::PortLost; 3]);
    assert!(lost.is_some(), "{:?}", driver.snapshot().fault);
    std::thread::sleep(Duration::from_millis(20));
    rig.emulator.set_line_present("bus", true).unwrap();
    let back = stream_until(&driver, 0.1, |s| s.fault[..3] == [TiltFault::None; 3]);
    assert!(back.is_some(), "{:?}", driver.snapshot().fault);
}

#[test]
fn a_browned_out_node_needs_homing_and_no_move_reaches_it() {
    let rig = shared();
    let driver = rig.start_driver().expect("every node comes up");
    let at_target = stream_until(&driver, 0.4, |s| {
        s.fault[..3] == [TiltFault::None; 3] && (s.tilt_rad[1] - 0.4).abs() < 1e-3
    });
    assert!(at_target.is_some(), "never at 0.4 rad");
    rig.emulator
        .inject(
            "tilt2",
            Fault::BrownOut {
                silence: Duration::from_millis(100),
            },
        )
        .unwrap();
    // Fault-free at most with the last reading from before (the driver cannot know at once).
    let off = rig.clock_ns(std::time::Instant::now());
    let reported = stream_until(&driver, 0.4, |s| {
        let fresh = s.read_stamp_ns[1] > off;
        assert!(
            s.fault[1] != TiltFault::None || !fresh,
            "fault-free while off"
        );
        s.fault[1] == TiltFault::NeedsHoming
    });
    assert!(reported.is_some(), "{:?}", driver.snapshot().fault);
    rig.emulator.clear_received("bus").unwrap();
    let la_to_node_1 = || {
        let log = rig.emulator.received("bus").unwrap();
        log.frames
            .iter()
            .filter(|f| f.node == Some(1) && f.command == "LA")
            .count()
    };
    let until = la_to_node_1() + 50;
    // A loaded machine may time the others out now and then; they never need homing.
    let going_on = stream_until(&driver, 0.3, |s| {
        assert_eq!(s.fault[1], TiltFault::NeedsHoming, "latched");
        assert!(![s.fault[0], s.fault[2]].contains(&TiltFault::NeedsHoming));
        la_to_node_1() >= until && [s.fault[0], s.fault[2]] == [TiltFault::None; 2]
    });
    assert!(going_on.is_some(), "{:?}", driver.snapshot().fault);
    let log = rig.emulator.received("bus").unwrap();
    let reaching_node_2: Vec<_> = log
        .frames
        .iter()
        .filter(|f| f.node.is_none_or(|n| n == 2))
        .filter(|f| ["EN", "M", "HO", "V", "LA", "LR"].contains(&f.command.as_str()))
        .collect();
    assert!(reaching_node_2.is_empty(), "{reaching_node_2:?}");
}
