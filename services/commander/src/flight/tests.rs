use super::*;
use crate::scenario::{Keyframe, Scenario};
use voliro_runtime::prelude::interfaces::{GcsCommandKind, GcsCommandResult};

const MS: u64 = 1_000_000;

fn shipped() -> crate::CommanderConfig {
    toml::from_str::<crate::CommanderConfig>(include_str!("../../../../config/commander.toml"))
        .expect("the shipped commander.toml parses")
}

fn config() -> FlightConfig {
    shipped().flight
}

/// Ground at z = −0.15, climb to −1.5 by 5 s, hold to 10 s.
fn flight(arm_at_s: f64) -> Flight {
    let k = |t_s, z| Keyframe {
        t_s,
        position_m: [0.0, 0.0, z],
        yaw_roll_pitch_deg: [0.0, 0.0, 0.0],
        push_direction_w: None,
        push_force_n: 0.0,
    };
    let scenario = Scenario {
        description: String::new(),
        scored_from_s: 6.0,
        scored_until_s: 10.0,
        keyframes: vec![k(0.0, -0.15), k(2.0, -0.15), k(5.0, -1.5), k(10.0, -1.5)],
        endless: false,
        arm_at_s,
        faults: vec![],
        contact: None,
    };
    scenario.validate().unwrap();
    Flight::new(
        config(),
        shipped().prearm,
        Trajectory::new(scenario),
        Arming::Scenario,
    )
}

/// The same mission, armed only by an operator's command.
fn operated() -> Flight {
    let mut f = flight(0.0);
    f.arming = Arming::Operator;
    f
}

/// An estimate exactly on the setpoint of the previous cycle, at rest.
fn on_track(at: Vector3<f64>, cycle_ns: u64, quality: EstimateQuality) -> Observation {
    Observation {
        estimate: Some(EstimateView {
            cycle_stamp_ns: cycle_ns,
            quality,
            tracking: quality == EstimateQuality::Usable,
            position_m: at,
            velocity_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
        }),
        ..Default::default()
    }
}

/// Flies from `from_ns` to `to_ns` in 1 ms cycles with an estimate that follows the
/// setpoint (stopping at the ground, z = −0.15), returning the last output.
fn fly(
    f: &mut Flight,
    from_ns: u64,
    to_ns: u64,
    quality: impl Fn(u64) -> EstimateQuality,
) -> FlightOutput {
    let mut at = f.sample(from_ns).position_m;
    let mut last = None;
    let mut now = from_ns;
    while now <= to_ns {
        let seen = on_track(at, now.saturating_sub(MS), quality(now));
        let (out, _) = f.step(now, &seen);
        at = out.sample.position_m;
        at.z = at.z.min(-0.15);
        last = Some(out);
        now += MS;
    }
    last.unwrap()
}

#[test]
fn it_waits_disarmed_and_the_mission_clock_starts_at_arming() {
    let mut f = flight(3.0);
    let out = fly(&mut f, 0, 2_999 * MS, |_| EstimateQuality::Usable);
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    fly(&mut f, 3_000 * MS, 3_000 * MS, |_| EstimateQuality::Usable);
    assert_eq!(f.state().phase, Phase::Mission);
    // 4 s of mission time later the setpoint is the trajectory's at 4 s, not at 7 s.
    let out = fly(&mut f, 3_001 * MS, 7_000 * MS, |_| EstimateQuality::Usable);
    let expected = Trajectory::new(f.trajectory.scenario().clone()).sample(4.0);
    assert!((out.sample.position_m - expected.position_m).norm() < 1e-9);
    assert!(out.in_air, "it lifted off during the climb");
}

#[test]
fn it_does_not_arm_on_an_estimate_it_cannot_fly_on() {
    let mut f = flight(0.0);
    let out = fly(&mut f, 0, 1_000 * MS, |_| EstimateQuality::Unusable);
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    let out = fly(&mut f, 1_001 * MS, 1_001 * MS, |_| EstimateQuality::Usable);
    assert_eq!((out.phase, out.armed), (Phase::Mission, true));
}

#[test]
fn the_end_of_the_mission_lands_and_disarms_on_the_ground_and_only_there() {
    let mut f = flight(0.0);
    let out = fly(&mut f, 0, 10_000 * MS, |_| EstimateQuality::Usable);
    assert_eq!(
        (out.phase, out.cause),
        (Phase::Land, Cause::MissionFinished)
    );
    let mut now = 10_001 * MS;
    let mut at = out.sample.position_m;
    let mut previous_z = at.z;
    loop {
        let (out, _) = f.step(now, &on_track(at, now - MS, EstimateQuality::Usable));
        if out.phase == Phase::Disarmed {
            assert!(out.sample.finished && !out.armed && !out.in_air);
            // Disarmed only once the setpoint has gone past the ground.
            assert!(at.z >= -0.15 - 1e-9 && out.sample.position_m.z > -0.15);
            break;
        }
        assert!(out.armed, "armed in the air");
        assert!(
            out.sample.position_m.z >= previous_z - 1e-12,
            "it only descends"
        );
        previous_z = out.sample.position_m.z;
        at = out.sample.position_m;
        at.z = at.z.min(-0.15);
        now += MS;
        assert!(now < 30_000 * MS, "no touchdown");
    }
    // 1.35 m: 1.05 m fast (0.4 m/s with its ramps) and 0.3 m slow at 0.1 m/s, then the
    // touchdown's 0.1 m gap at 0.1 m/s plus 0.5 s.
    let landing_s = (now - 10_000 * MS) as f64 * 1e-9;
    assert!((6.0..8.5).contains(&landing_s), "{landing_s} s");
}

#[test]
fn mocap_lost_holds_then_lands_and_mocap_back_in_time_resumes_where_it_held() {
    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let held = f.sample(6_000 * MS).position_m;
    let out = fly(&mut f, 6_001 * MS, 8_000 * MS, |_| {
        EstimateQuality::DeadReckoning
    });
    assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::MocapLost));
    assert!((out.sample.position_m - held).norm() < 1e-12);
    // Back after 2 s (< 3 s): the mission goes on from 6 s of mission time.
    let out = fly(&mut f, 8_001 * MS, 8_001 * MS, |_| EstimateQuality::Usable);
    assert_eq!(out.phase, Phase::Mission);
    let out = fly(&mut f, 8_002 * MS, 11_990 * MS, |_| EstimateQuality::Usable);
    assert_eq!(
        out.phase,
        Phase::Mission,
        "about 4 s after resuming at 6 s: not yet 10 s of mission"
    );
    let out = fly(&mut f, 11_991 * MS, 12_010 * MS, |_| {
        EstimateQuality::Usable
    });
    assert_eq!(
        (out.phase, out.cause),
        (Phase::Land, Cause::MissionFinished)
    );

    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let out = fly(&mut f, 6_001 * MS, 9_002 * MS, |_| {
        EstimateQuality::DeadReckoning
    });
    assert_eq!((out.phase, out.cause), (Phase::Land, Cause::MocapLost));
    let out = fly(&mut f, 9_003 * MS, 9_100 * MS, |_| EstimateQuality::Usable);
    assert_eq!(out.phase, Phase::Land, "a landing is not taken back");
}

#[test]
fn an_unusable_estimate_lands_blind_in_the_air_and_disarms_on_the_ground() {
    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let out = fly(&mut f, 6_001 * MS, 6_001 * MS, |_| {
        EstimateQuality::Unusable
    });
    assert_eq!(
        (out.phase, out.cause, out.armed),
        (Phase::Land, Cause::EstimateUnusable, true)
    );
    // Blind, the touchdown cannot be seen: it never disarms on a guess.
    let out = fly(&mut f, 6_002 * MS, 66_000 * MS, |_| {
        EstimateQuality::Unusable
    });
    assert!(out.armed && out.phase == Phase::Land);
    // The estimate back: the landing goes on to a touchdown it can see.
    let out = fly(&mut f, 66_001 * MS, 90_000 * MS, |_| {
        EstimateQuality::Usable
    });
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));

    // Before lift-off an unusable estimate just disarms; the flight is not over, and the
    // scenario arms again once the estimate can be flown on (a stall at start costs time,
    // not the flight).
    let mut f = flight(0.0);
    fly(&mut f, 0, 500 * MS, |_| EstimateQuality::Usable);
    let out = fly(&mut f, 501 * MS, 501 * MS, |_| EstimateQuality::Unusable);
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    assert!(!out.sample.finished && !f.state().finished);
    let out = fly(&mut f, 502 * MS, 502 * MS, |_| EstimateQuality::Usable);
    assert_eq!((out.phase, out.armed), (Phase::Mission, true));
}

#[test]
fn a_stale_estimate_holds_and_a_lost_one_lands_blind() {
    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let held = f.sample(6_000 * MS).position_m;
    let at = Vector3::new(0.0, 0.0, -1.5);
    // 51 ms without a new estimate (a stall): hold what was flown.
    let stale = on_track(at, 6_000 * MS, EstimateQuality::Usable);
    let (out, _) = f.step(6_000 * MS + 51 * MS, &stale);
    assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::EstimateStale));
    assert!((out.sample.position_m - held).norm() < 1e-12 && out.armed);
    // Fresh again after 100 ms: the mission goes on.
    let (out, _) = f.step(
        6_101 * MS,
        &on_track(at, 6_100 * MS, EstimateQuality::Usable),
    );
    assert_eq!(out.phase, Phase::Mission);
    // Nothing new for longer than estimate_lost_s: the estimate is lost, a blind landing.
    let lost_ns = (config().estimate_lost_s * 1e9) as u64;
    let (out, _) = f.step(6_101 * MS + lost_ns + MS, &stale);
    assert_eq!(
        (out.phase, out.cause),
        (Phase::Land, Cause::EstimateUnusable)
    );
    assert!(out.armed);
}

#[test]
fn an_actuator_failure_holds_then_lands() {
    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let mut seen = on_track(
        f.sample(6_000 * MS).position_m,
        6_000 * MS,
        EstimateQuality::Usable,
    );
    seen.actuator_failed = Some("allocator: rotor 1 failed".into());
    let (out, _) = f.step(6_001 * MS, &seen);
    assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::ActuatorFailed));
    seen.estimate.as_mut().unwrap().cycle_stamp_ns = 11_000 * MS;
    let (out, _) = f.step(11_001 * MS, &seen);
    assert_eq!((out.phase, out.cause), (Phase::Land, Cause::ActuatorFailed));
}

/// An actuator failure that clears (the allocator uses it again) resumes the mission from its
/// hold, three times in a flight; the fourth lands.
#[test]
fn an_actuator_failure_that_clears_resumes_the_mission_three_times_then_lands() {
    let mut f = flight(0.0);
    fly(&mut f, 0, 6_000 * MS, |_| EstimateQuality::Usable);
    let mut now = 6_000 * MS;
    for round in 0..4 {
        let mut seen = on_track(f.sample(now).position_m, now, EstimateQuality::Usable);
        seen.actuator_failed = Some("allocator: tilt 1 fixed".into());
        now += MS;
        let (out, _) = f.step(now, &seen);
        assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::ActuatorFailed));
        seen.actuator_failed = None;
        seen.estimate.as_mut().unwrap().cycle_stamp_ns = now + 1_000 * MS;
        now += 1_001 * MS;
        let (out, _) = f.step(now, &seen);
        if round < 3 {
            assert_eq!(
                (out.phase, out.cause),
                (Phase::Mission, Cause::None),
                "{round}"
            );
        } else {
            assert_eq!((out.phase, out.cause), (Phase::Land, Cause::ActuatorFailed));
        }
    }
}

fn command(f: &mut Flight, now_ns: u64, kind: GcsCommandKind, at: Vector3<f64>) -> Answer {
    command_with(f, now_ns, OperatorCommand::new(kind), at)
}

fn command_with(f: &mut Flight, now_ns: u64, c: OperatorCommand, at: Vector3<f64>) -> Answer {
    let seen = on_track(at, now_ns.saturating_sub(MS), EstimateQuality::Usable);
    f.command(now_ns, &c, &seen).0
}

#[test]
fn an_operated_vehicle_never_arms_by_itself_and_an_early_arm_is_refused_with_its_reason() {
    let mut f = operated();
    let out = fly(&mut f, 0, 60_000 * MS, |_| EstimateQuality::Usable);
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    // Tracking for 60 s: an arm is accepted and the mission starts.
    let at = Vector3::new(0.0, 0.0, -0.15);
    let answer = command(&mut f, 60_001 * MS, GcsCommandKind::Arm, at);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "{answer:?}");
    assert_eq!(f.state().phase, Phase::Mission);

    // Tracking for less than the dwell: refused, saying so.
    let mut f = operated();
    fly(&mut f, 0, 100 * MS, |_| EstimateQuality::Usable);
    let answer = command(&mut f, 101 * MS, GcsCommandKind::Arm, at);
    assert_eq!(answer.result, GcsCommandResult::Denied);
    assert!(answer.reason.contains("tracking for"), "{}", answer.reason);
    // Not tracking: refused, saying why.
    let mut f = operated();
    fly(&mut f, 0, 5_000 * MS, |_| EstimateQuality::DeadReckoning);
    let seen = on_track(at, 5_000 * MS, EstimateQuality::DeadReckoning);
    let (answer, _) = f.command(
        5_001 * MS,
        &OperatorCommand::new(GcsCommandKind::Arm),
        &seen,
    );
    assert_eq!(answer.result, GcsCommandResult::Denied);
    assert!(
        answer.reason.contains("mocap is not fresh"),
        "{}",
        answer.reason
    );
    // A process not running, a failsafe: each refuses with its own reason.
    let mut f = operated();
    fly(&mut f, 0, 5_000 * MS, |_| EstimateQuality::Usable);
    let mut seen = on_track(at, 5_000 * MS, EstimateQuality::Usable);
    seen.stack.process_not_running = Some("allocator is Starting".into());
    let (answer, _) = f.command(
        5_001 * MS,
        &OperatorCommand::new(GcsCommandKind::Arm),
        &seen,
    );
    assert_eq!(
        (answer.result, answer.reason.as_str()),
        (
            GcsCommandResult::Denied,
            "arm refused: allocator is Starting"
        )
    );
    seen.stack.process_not_running = None;
    seen.actuator_failed = Some("rotor 2 failed".into());
    let (answer, _) = f.command(
        5_001 * MS,
        &OperatorCommand::new(GcsCommandKind::Arm),
        &seen,
    );
    assert!(
        answer.reason.contains("failsafe active: rotor 2"),
        "{}",
        answer.reason
    );
    assert_eq!(f.state().phase, Phase::Disarmed);
}

#[test]
fn take_off_hold_land_and_disarm_on_the_operators_commands() {
    let mut f = operated();
    fly(&mut f, 0, 2_000 * MS, |_| EstimateQuality::Usable);
    let ground = Vector3::new(0.0, 0.0, -0.15);
    // Out of range: refused before anything moves.
    for bad in [f64::NAN, 0.01, 50.0] {
        let c = OperatorCommand {
            altitude_m: bad,
            ..OperatorCommand::new(GcsCommandKind::Takeoff)
        };
        let answer = command_with(&mut f, 2_001 * MS, c, ground);
        assert_eq!(answer.result, GcsCommandResult::Denied, "{bad}");
        assert!(!f.state().armed);
    }
    let c = OperatorCommand {
        altitude_m: 1.0,
        ..OperatorCommand::new(GcsCommandKind::Takeoff)
    };
    let answer = command_with(&mut f, 2_001 * MS, c, ground);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "{answer:?}");
    assert_eq!((f.state().phase, f.state().armed), (Phase::Takeoff, true));
    let out = fly(&mut f, 2_002 * MS, 10_000 * MS, |_| EstimateQuality::Usable);
    assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::Commanded));
    assert!((out.sample.position_m.z + 1.15).abs() < 1e-9 && out.in_air);
    let up = out.sample.position_m;
    // In the air a disarm, and an unforced kill, are refused.
    let answer = command(&mut f, 10_001 * MS, GcsCommandKind::Disarm, up);
    assert_eq!(answer.result, GcsCommandResult::Denied);
    let answer = command(&mut f, 10_001 * MS, GcsCommandKind::Kill, up);
    assert_eq!(answer.result, GcsCommandResult::Denied);
    assert!(f.state().armed);
    // Land: touchdown, then disarmed; the operator may arm again after the flight.
    let answer = command(&mut f, 10_001 * MS, GcsCommandKind::Land, up);
    assert_eq!(answer.result, GcsCommandResult::Accepted);
    let out = fly(&mut f, 10_002 * MS, 30_000 * MS, |_| {
        EstimateQuality::Usable
    });
    assert_eq!(
        (out.phase, out.armed, out.in_air),
        (Phase::Disarmed, false, false)
    );
    assert!(f.state().finished);
    let answer = command(&mut f, 30_001 * MS, GcsCommandKind::Arm, ground);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "{answer:?}");
    let answer = command(&mut f, 30_002 * MS, GcsCommandKind::Disarm, ground);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "on the ground");
}

#[test]
fn a_forced_kill_stops_the_rotors_in_the_air_and_nothing_else_does() {
    let mut f = operated();
    fly(&mut f, 0, 2_000 * MS, |_| EstimateQuality::Usable);
    let c = OperatorCommand {
        altitude_m: 1.0,
        ..OperatorCommand::new(GcsCommandKind::Takeoff)
    };
    command_with(&mut f, 2_001 * MS, c, Vector3::new(0.0, 0.0, -0.15));
    let out = fly(&mut f, 2_002 * MS, 6_000 * MS, |_| EstimateQuality::Usable);
    assert!(out.in_air && out.armed);
    let c = OperatorCommand {
        force: true,
        ..OperatorCommand::new(GcsCommandKind::Kill)
    };
    let answer = command_with(&mut f, 6_001 * MS, c, out.sample.position_m);
    assert_eq!(answer.result, GcsCommandResult::Accepted);
    assert_eq!(
        (f.state().phase, f.state().cause, f.state().armed),
        (Phase::Disarmed, Cause::Killed, false)
    );
}

#[test]
fn a_fresh_commander_in_the_air_holds_where_the_vehicle_is_then_lands() {
    let mut f = operated();
    let at = Vector3::new(0.4, -0.2, -1.2);
    let mut seen = on_track(at, 0, EstimateQuality::Usable);
    seen.rotors_turning = true;
    let (out, transitions) = f.step(MS, &seen);
    assert_eq!(
        (out.phase, out.cause, out.armed, out.in_air),
        (Phase::Hold, Cause::StateLost, true, true),
        "{transitions:?}"
    );
    assert!(
        (out.sample.position_m - at).norm() < 1e-12,
        "not the mission's first keyframe"
    );
    let hold_s = config().state_lost_hold_s;
    let end_ns = MS + (hold_s * 1e9) as u64;
    let mut now = 2 * MS;
    let mut last = out;
    while now <= end_ns + MS {
        let (out, _) = f.step(now, &on_track(at, now - MS, EstimateQuality::Usable));
        assert!(out.armed, "never disarmed in the air");
        last = out;
        now += MS;
    }
    assert_eq!((last.phase, last.cause), (Phase::Land, Cause::StateLost));

    // Off the ground with the rotors said idle is airborne too; on the ground with idle
    // rotors it is a boot: disarmed.
    let mut f = operated();
    let (out, _) = f.step(MS, &on_track(at, 0, EstimateQuality::Usable));
    assert_eq!((out.phase, out.armed), (Phase::Hold, true));
    let mut f = operated();
    let ground = Vector3::new(0.0, 0.0, -0.15);
    let (out, _) = f.step(MS, &on_track(ground, 0, EstimateQuality::Usable));
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
}

/// The estimate of a vehicle that fell and lies at `at`, stopped, with `attitude`.
fn lying(at: Vector3<f64>, cycle_ns: u64, attitude: UnitQuaternion<f64>) -> Observation {
    let mut seen = on_track(at, cycle_ns, EstimateQuality::Usable);
    if let Some(e) = seen.estimate.as_mut() {
        e.attitude = attitude;
    }
    seen
}

#[test]
fn a_vehicle_that_fell_is_disarmed_on_the_ground_and_only_after_a_second_of_lying_there() {
    // In the air at 1.5 m (the mission's hold), then on the ground: first upright below its
    // setpoint, then tipped over.
    let ground = Vector3::new(0.0, 0.0, -0.15);
    let tipped = UnitQuaternion::from_euler_angles(80f64.to_radians(), 0.0, 0.0);
    for attitude in [UnitQuaternion::identity(), tipped] {
        let mut f = flight(0.0);
        let out = fly(&mut f, 0, 7_000 * MS, |_| EstimateQuality::Usable);
        assert!(out.armed && out.in_air);
        let mut now = 7_001 * MS;
        // Lying there for less than crash_detect_s: still armed.
        while now < 7_001 * MS + 900 * MS {
            let (out, _) = f.step(now, &lying(ground, now - MS, attitude));
            assert!(out.armed, "disarmed after {} ms", (now - 7_001 * MS) / MS);
            now += MS;
        }
        let mut disarmed = None;
        while now < 7_001 * MS + 1_200 * MS && disarmed.is_none() {
            let (out, transitions) = f.step(now, &lying(ground, now - MS, attitude));
            if !out.armed {
                disarmed = Some((out, transitions));
            }
            now += MS;
        }
        let (out, transitions) = disarmed.expect("never disarmed lying on the ground");
        assert_eq!((out.cause, out.in_air), (Cause::Crashed, false));
        assert!(transitions.iter().any(|t| t.why.contains("crashed")));
    }
}

#[test]
fn a_vehicle_tilted_in_the_air_or_on_its_way_up_is_not_a_crash() {
    // Upside down at the mission's height: flying, never a crash.
    let mut f = flight(0.0);
    fly(&mut f, 0, 7_000 * MS, |_| EstimateQuality::Usable);
    let up = Vector3::new(0.0, 0.0, -1.5);
    let flipped = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    for k in 0..3_000 {
        let now = 7_001 * MS + k * MS;
        let (out, _) = f.step(now, &lying(up, now - MS, flipped));
        assert!(out.armed, "disarmed upside down in the air");
    }
    // Armed on the ground and not yet lifted off (the setpoint climbs away from it): waiting
    // for the thrust, not crashed.
    let mut f = flight(0.0);
    fly(&mut f, 0, 1_000 * MS, |_| EstimateQuality::Usable);
    let ground = Vector3::new(0.0, 0.0, -0.15);
    for k in 0..5_000 {
        let now = 1_001 * MS + k * MS;
        let (out, _) = f.step(now, &lying(ground, now - MS, UnitQuaternion::identity()));
        assert!(out.armed, "disarmed before lift-off");
    }
}

#[test]
fn return_to_launch_flies_level_at_its_height_to_above_home_then_lands_there() {
    let mut f = operated();
    let ground = Vector3::new(0.0, 0.0, -0.15);
    assert_eq!(f.home_m(), None, "no home before an estimate");
    fly(&mut f, 0, 2_000 * MS, |_| EstimateQuality::Usable);
    assert_eq!(f.home_m(), Some(ground), "disarmed: where it would arm");
    let answer = command(&mut f, 2_001 * MS, GcsCommandKind::ReturnToLaunch, ground);
    assert_eq!(answer.result, GcsCommandResult::Denied, "{answer:?}");
    let c = OperatorCommand {
        altitude_m: 1.0,
        ..OperatorCommand::new(GcsCommandKind::Takeoff)
    };
    assert_eq!(
        command_with(&mut f, 2_001 * MS, c, ground).result,
        GcsCommandResult::Accepted
    );
    fly(&mut f, 2_002 * MS, 10_000 * MS, |_| EstimateQuality::Usable);
    // The vehicle held somewhere else (as offboard would have left it).
    let away = Vector3::new(0.8, -0.6, -1.15);
    let mut state = *f.state();
    state.pose.position_m = away;
    f.restore(state);
    assert_eq!(f.home_m(), Some(ground), "armed: where it armed");
    let answer = command(&mut f, 10_001 * MS, GcsCommandKind::ReturnToLaunch, away);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "{answer:?}");
    assert_eq!(f.state().phase, Phase::Return);
    let again = command(&mut f, 10_002 * MS, GcsCommandKind::ReturnToLaunch, away);
    assert_eq!(
        again.result,
        GcsCommandResult::Accepted,
        "already returning"
    );
    // On the way: at its height, on the straight line, no faster than the configured speed.
    let speed_m_s = config().return_speed_m_s;
    let mut now = 10_003 * MS;
    let mut at = away;
    let landing_from = loop {
        let (out, _) = f.step(now, &on_track(at, now - MS, EstimateQuality::Usable));
        if out.phase != Phase::Return {
            assert_eq!((out.phase, out.cause), (Phase::Land, Cause::Commanded));
            break out.sample.position_m;
        }
        let p = out.sample.position_m;
        assert!((p.z - away.z).abs() < 1e-12, "level: {p}");
        assert!((p.x * 0.6 + p.y * 0.8).abs() < 1e-9, "off the line: {p}");
        assert!(out.sample.velocity_m_s.norm() <= speed_m_s + 1e-9);
        at = p;
        now += MS;
        assert!(now < 30_000 * MS, "never arrived");
    };
    assert!(
        (landing_from.xy() - ground.xy()).norm() < 1e-9,
        "{landing_from}"
    );
    let answer = command(
        &mut f,
        now + MS,
        GcsCommandKind::ReturnToLaunch,
        landing_from,
    );
    assert_eq!(
        answer.result,
        GcsCommandResult::Denied,
        "landing: {answer:?}"
    );
    let out = fly(&mut f, now + 2 * MS, now + 20_000 * MS, |_| {
        EstimateQuality::Usable
    });
    assert_eq!((out.phase, out.armed), (Phase::Disarmed, false));
    assert!((out.sample.position_m.xy() - ground.xy()).norm() < 1e-9);
}

/// Two faults on the way home: the mocap goes (dead reckoning), then the estimate is lost. The
/// return is interrupted like a mission (a hold, then a blind landing), and the vehicle stays
/// armed, with thrust, until it is down.
#[test]
fn a_return_to_launch_interrupted_by_two_faults_holds_then_lands_armed() {
    let mut f = operated();
    let ground = Vector3::new(0.0, 0.0, -0.15);
    fly(&mut f, 0, 2_000 * MS, |_| EstimateQuality::Usable);
    let c = OperatorCommand {
        altitude_m: 1.0,
        ..OperatorCommand::new(GcsCommandKind::Takeoff)
    };
    command_with(&mut f, 2_001 * MS, c, ground);
    fly(&mut f, 2_002 * MS, 10_000 * MS, |_| EstimateQuality::Usable);
    let away = Vector3::new(0.8, -0.6, -1.15);
    let mut state = *f.state();
    state.pose.position_m = away;
    f.restore(state);
    let answer = command(&mut f, 10_001 * MS, GcsCommandKind::ReturnToLaunch, away);
    assert_eq!(answer.result, GcsCommandResult::Accepted, "{answer:?}");
    fly(&mut f, 10_002 * MS, 10_500 * MS, |_| {
        EstimateQuality::Usable
    });
    assert_eq!(f.state().phase, Phase::Return);
    let quality = |now: u64| {
        if now < 11_500 * MS {
            EstimateQuality::DeadReckoning
        } else {
            EstimateQuality::Unusable
        }
    };
    let out = fly(&mut f, 10_501 * MS, 11_400 * MS, quality);
    assert_eq!((out.phase, out.cause), (Phase::Hold, Cause::MocapLost));
    assert!(out.armed && out.in_air);
    let out = fly(&mut f, 11_401 * MS, 11_600 * MS, quality);
    assert_eq!(
        (out.phase, out.cause),
        (Phase::Land, Cause::EstimateUnusable)
    );
    assert!(out.armed, "never disarmed in the air");
}

/// The IMU and the rotors of a level vehicle: specific force `specific_up_m_s2` and rotor
/// force `rotor_up_n`, both straight up (−z in the body).
fn inertial(now_ns: u64, specific_up_m_s2: f64, rotor_up_n: f64) -> InertialView {
    InertialView {
        stamp_ns: now_ns,
        specific_force_body_m_s2: Vector3::new(0.0, 0.0, -specific_up_m_s2),
        rate_body_rad_s: Vector3::zeros(),
        rotor_force_body_n: Vector3::new(0.0, 0.0, -rotor_up_n),
    }
}

const MASS_KG: f64 = 3.2;
const G: f64 = voliro_vehicle::GRAVITY_M_S2;

/// Flies the mission to its hold at 1.5 m with the ground-contact detector fed a hover
/// (the rotors carrying the weight of `true_mass_kg`), so that it has learned that mass.
fn hovering_with_ground_contact(true_mass_kg: f64) -> (Flight, u64) {
    let mut f =
        flight(0.0).with_ground_contact(GroundContact::new(shipped().ground_contact, MASS_KG));
    let mut now = 0;
    while now <= 9_000 * MS {
        let at = f.sample(now.saturating_sub(MS)).position_m;
        let mut seen = on_track(
            Vector3::new(at.x, at.y, at.z.min(-0.15)),
            now.saturating_sub(MS),
            EstimateQuality::Usable,
        );
        seen.inertial = Some(inertial(now, G, true_mass_kg * G));
        f.step(now, &seen);
        now += MS;
    }
    assert!(f.state().in_air);
    let learned = f.effective_mass_kg().unwrap();
    assert!((learned / true_mass_kg - 1.0).abs() < 0.01, "{learned}");
    (f, now)
}

#[test]
fn a_blind_landing_is_disarmed_once_the_imu_and_rotors_show_it_resting_and_not_before() {
    // 4 % heavier than configured: without the learned mass the touchdown's 5 % of the weight
    // would read as 1 %.
    let true_kg = MASS_KG * 1.04;
    let (mut f, mut now) = hovering_with_ground_contact(true_kg);
    let blind_n = 0.95 * MASS_KG * G;
    // No estimate at all: a blind landing. For 2 s it descends at 0.95 of the nominal
    // weight: not at rest, and nothing carries it. It stays armed.
    let until = now + 2_000 * MS;
    while now < until {
        let seen = Observation {
            inertial: Some(inertial(now, blind_n / true_kg, blind_n)),
            ..Default::default()
        };
        let (out, _) = f.step(now, &seen);
        assert!(out.armed, "disarmed in the air");
        now += MS;
    }
    assert_eq!(
        (f.state().phase, f.state().cause),
        (Phase::Land, Cause::EstimateUnusable)
    );
    // On the ground: at rest, the ground carrying 9 % of the weight.
    let landed_ns = now;
    let mut disarmed = None;
    while now < landed_ns + 2_000 * MS && disarmed.is_none() {
        let seen = Observation {
            inertial: Some(inertial(now, G, blind_n)),
            ..Default::default()
        };
        let (out, transitions) = f.step(now, &seen);
        if !out.armed {
            disarmed = Some((now, out, transitions));
        }
        now += MS;
    }
    let (at_ns, out, transitions) = disarmed.expect("a blind touchdown never disarmed");
    assert!(!out.in_air, "the rotors stop only with in_air cleared");
    let after_s = (at_ns - landed_ns) as f64 * 1e-9;
    // The filter's settling to within the rest tolerance, then touchdown_s.
    assert!(after_s > 0.5 && after_s < 1.0, "{after_s} s");
    assert!(
        transitions
            .iter()
            .any(|t| t.why.contains("touchdown seen on the IMU")),
        "{transitions:?}"
    );
}

#[test]
fn a_fall_on_dead_reckoning_is_a_crash_seen_on_the_imu_but_a_dead_reckoned_hover_is_not() {
    let (mut f, mut now) = hovering_with_ground_contact(MASS_KG);
    let up = Vector3::new(0.0, 0.0, -1.5);
    // Dead reckoning: a hold (a landing after mocap_loss_hold_s, 3 s). Hovering still, the
    // rotors carrying all of the weight, for 1 s: at rest, but supported by nothing.
    let until = now + 1_000 * MS;
    while now < until {
        let mut seen = on_track(up, now - MS, EstimateQuality::DeadReckoning);
        seen.inertial = Some(inertial(now, G, MASS_KG * G));
        let (out, _) = f.step(now, &seen);
        assert!(out.armed, "a still hover on dead reckoning disarmed");
        now += MS;
    }
    assert_eq!(f.state().phase, Phase::Hold);
    // It fell and lies on its side, its dead-reckoned estimate still 1.5 m up; its rotors push
    // 20 N sideways into the floor. The ground carries all of the weight.
    let fell_ns = now;
    let mut disarmed = None;
    while now < fell_ns + 3_000 * MS && disarmed.is_none() {
        let mut seen = on_track(up, now - MS, EstimateQuality::DeadReckoning);
        seen.inertial = Some(InertialView {
            stamp_ns: now,
            specific_force_body_m_s2: Vector3::new(0.0, -G, 0.0),
            rate_body_rad_s: Vector3::zeros(),
            rotor_force_body_n: Vector3::new(20.0, 0.0, 0.0),
        });
        let (out, _) = f.step(now, &seen);
        if !out.armed {
            disarmed = Some((now, out));
        }
        now += MS;
    }
    let (at_ns, out) = disarmed.expect("the fall was never seen");
    assert_eq!(out.cause, Cause::Crashed);
    let after_s = (at_ns - fell_ns) as f64 * 1e-9;
    assert!((1.0..1.7).contains(&after_s), "{after_s} s");
}
