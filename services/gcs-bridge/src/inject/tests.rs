use mavlink::dialects::common::MavCmd;
use voliro_runtime::prelude::interfaces::{FaultAction, FaultState, FaultStatus};
use voliro_runtime::text::{fixed, text};

use super::*;

fn unsupported(p1: f32, p2: f32, p3: f32) -> String {
    match map(p1, p2, p3) {
        Err(Refusal::Unsupported(why)) => why,
        other => panic!("{p1} {p2} {p3}: {other:?}"),
    }
}

fn denied(p1: f32, p2: f32, p3: f32) -> String {
    match map(p1, p2, p3) {
        Err(Refusal::Denied(why)) => why,
        other => panic!("{p1} {p2} {p3}: {other:?}"),
    }
}

fn started(p1: f32, p2: f32, p3: f32) -> (String, &'static str) {
    match map(p1, p2, p3) {
        Ok(Mapped::Start { target, kind, .. }) => (target, kind.name),
        other => panic!("{p1} {p2} {p3}: {other:?}"),
    }
}

#[test]
fn the_table_maps_units_types_and_instances_onto_the_catalog() {
    assert_eq!(started(101.0, 1.0, 3.0), ("rotor-3".into(), "off"));
    assert_eq!(started(102.0, 2.0, 6.0), ("tilt-6".into(), "stuck"));
    // Every FAILURE_TYPE but OK has the message kind of its name, for both IMU units and mocap.
    for (t, kind) in [
        (1.0, "off"),
        (2.0, "stuck"),
        (3.0, "garbage"),
        (4.0, "wrong"),
        (5.0, "slow"),
        (6.0, "delayed"),
        (7.0, "intermittent"),
    ] {
        assert_eq!(started(0.0, t, 0.0), ("estimator:sensors/imu".into(), kind));
        assert_eq!(started(1.0, t, 1.0), ("estimator:sensors/imu".into(), kind));
        assert_eq!(
            started(6.0, t, 0.0),
            ("estimator:sensors/mocap".into(), kind)
        );
    }
    // The defaults the catalog gives are carried.
    let Ok(Mapped::Start { params, .. }) = map(0.0, 5.0, 0.0) else {
        panic!()
    };
    assert_eq!(params, vec![("keep_every", 10.0)]);
    assert_eq!(
        map(101.0, 0.0, 2.0),
        Ok(Mapped::End {
            unit: 101,
            instance: 2
        })
    );
}

#[test]
fn what_nothing_implements_is_unsupported_and_bad_instances_denied() {
    // Units the vehicle does not have: mag, baro, GPS, battery, RC.
    for unit in [2.0, 3.0, 4.0, 100.0, 104.0] {
        assert!(unsupported(unit, 1.0, 0.0).contains("no such part"));
    }
    assert!(unsupported(101.0, 9.0, 1.0).contains("FAILURE_TYPE 9"));
    // A rotor has no stuck; a weak rotor needs an amount the command does not carry.
    assert!(unsupported(101.0, 2.0, 1.0).contains("nothing implements"));
    assert!(unsupported(101.0, 4.0, 1.0).contains("thrust_scale"));
    assert!(unsupported(102.0, 5.0, 1.0).contains("rate_scale"));
    assert!(unsupported(101.0, 1.0, 0.0).contains("all at once"));
    assert!(denied(101.0, 1.0, 7.0).contains("rotor-1..6"));
    assert!(denied(102.0, 2.0, 9.0).contains("tilt-1..6"));
    assert!(denied(0.0, 1.0, 2.0).contains("one"));
    assert!(denied(f32::NAN, 1.0, 1.0).contains("FAILURE_UNIT"));
    assert!(denied(101.0, 1.5, 1.0).contains("FAILURE_TYPE"));
    assert!(denied(101.0, 1.0, -1.0).contains("instance"));
}

fn command(p1: f32, p2: f32, p3: f32) -> CommandRequest {
    CommandRequest {
        command: MavCmd::MAV_CMD_INJECT_FAILURE,
        kind: None,
        params: [p1, p2, p3, 0.0, 0.0, 0.0, 0.0],
        system_id: 255,
        component_id: 190,
        confirmation: 0,
    }
}

fn status(fault_id: u64, state: FaultState, reason: &str) -> FaultStatus {
    FaultStatus {
        fault_id,
        state,
        applied_by_pid: 42,
        reason: fixed(reason),
        ..Default::default()
    }
}

#[test]
fn accepted_only_once_the_applier_says_so_and_ok_ends_it() {
    let mut faults = Injections::new(true);
    let Decision::Send { request, .. } = faults.on_command(&command(101.0, 1.0, 3.0), 11) else {
        panic!()
    };
    assert_eq!((request.fault_id, request.action), (11, FaultAction::Start));
    assert_eq!(
        (text(&request.target), text(&request.kind)),
        ("rotor-3".into(), "off".into())
    );
    // A retransmission while it is on its way starts nothing.
    assert_eq!(
        faults.on_command(&command(101.0, 1.0, 3.0), 12),
        Decision::AlreadyInProgress
    );
    // Someone else's answer is not ours.
    assert!(faults
        .on_answer(&FaultAnswer::Applied(status(99, FaultState::Applied, "")))
        .is_none());
    let done = faults
        .on_answer(&FaultAnswer::Applied(status(11, FaultState::Applied, "")))
        .unwrap();
    assert_eq!(done.verdict, Verdict::Accepted);
    assert_eq!(done.summary, "rotor-3 off: in effect");
    assert_eq!(done.reply_to, command(101.0, 1.0, 3.0));
    // In effect: a second one of the same rotor is denied; another rotor is fine.
    assert!(matches!(
        faults.on_command(&command(101.0, 1.0, 3.0), 13),
        Decision::Answer {
            verdict: Verdict::Denied,
            ..
        }
    ));
    assert!(matches!(
        faults.on_command(&command(101.0, 1.0, 4.0), 14),
        Decision::Send { .. }
    ));
    // OK ends fault 11.
    let Decision::Send { request, .. } = faults.on_command(&command(101.0, 0.0, 3.0), 15) else {
        panic!()
    };
    assert_eq!((request.fault_id, request.action), (11, FaultAction::End));
    let done = faults
        .on_answer(&FaultAnswer::Ended(status(11, FaultState::Ended, "")))
        .unwrap();
    assert_eq!(done.verdict, Verdict::Accepted);
    // Over: another OK has nothing to end.
    assert!(matches!(
        faults.on_command(&command(101.0, 0.0, 3.0), 16),
        Decision::Answer {
            verdict: Verdict::Denied,
            ..
        }
    ));
}

#[test]
fn refusals_are_denied_silence_fails_and_off_is_denied() {
    let mut faults = Injections::new(true);
    faults.on_command(&command(0.0, 1.0, 0.0), 21);
    let done = faults
        .on_answer(&FaultAnswer::Refused(status(
            21,
            FaultState::Refused,
            "no port",
        )))
        .unwrap();
    assert_eq!(done.verdict, Verdict::Denied);
    assert!(done.text.contains("no port"), "{}", done.text);
    assert!(done.cancel.is_none());
    // Refused, it is not in effect: the same may be asked again.
    assert!(matches!(
        faults.on_command(&command(0.0, 1.0, 0.0), 22),
        Decision::Send { .. }
    ));
    let done = faults
        .on_answer(&FaultAnswer::Silent { fault_id: 22 })
        .unwrap();
    assert_eq!(done.verdict, Verdict::Failed);
    let cancel = done.cancel.expect("an unconfirmed start is cancelled");
    assert_eq!((cancel.fault_id, cancel.action), (22, FaultAction::End));

    let mut off = Injections::new(false);
    assert!(matches!(
        off.on_command(&command(101.0, 1.0, 3.0), 1),
        Decision::Answer {
            verdict: Verdict::Denied,
            ..
        }
    ));
    // Unsupported stays unsupported whether injection is on or not.
    assert!(matches!(
        off.on_command(&command(3.0, 1.0, 0.0), 1),
        Decision::Answer {
            verdict: Verdict::Unsupported,
            ..
        }
    ));
}
