//! The line driver against the emulator's in-memory line (no byte timing, no threads): what goes
//! on the wire, what comes back, and how each fault is named and recovered from.

use std::io;
use std::sync::Arc;
use std::time::Duration;

use voliro_mcbl_emulator::prelude::*;

use crate::config::TiltDriverConfig;
use crate::drive::TiltFault;
use crate::line::{LineDriver, LineSettings};
use crate::service::{drive_setup, line_settings};
use crate::transport::IoConnector;

pub(crate) const BAUD: u32 = 115_200;

pub(crate) fn config(ports: &[(&str, Option<u8>)]) -> TiltDriverConfig {
    let mut text = String::from(
        "baud_rate = 115200\ngear_ratio = 256.0\nmax_tilt_rate_rad_s = 7.85\n\
         max_tilt_acceleration_rad_s2 = 390.0\nexpected_type = \"MCBL\"\nreply_margin_s = 0.002\n\
         resync_quiet_s = 0.001\nreprobe_period_s = 0.0001\ncommand_max_age_s = 0.05\n\
         idle_poll_period_s = 0.001\nstatus_poll_every_cycles = 1\nconfirm_commands = true\n\
         home_at_startup = false\nxon_xoff = false\n",
    );
    for (i, (port, node)) in ports.iter().enumerate() {
        text.push_str(&format!(
            "[[drive]]\nname = \"tilt{}\"\nrotor = {}\nport = \"{port}\"\n{}zero_offset_rad = 0.0\n\
             direction = {}\nmin_rad = -3.0\nmax_rad = 3.0\n",
            i + 1,
            i + 1,
            node.map_or(String::new(), |n| format!("node = {n}\n")),
            if i % 2 == 0 { 1 } else { -1 },
        ));
    }
    let config: TiltDriverConfig = toml::from_str(&text).unwrap();
    config.validate().unwrap();
    config
}

/// A line driver for every drive of `config` (all on one port), on an in-memory line whose
/// drives answer on the given nodes.
pub(crate) fn rig(config: &TiltDriverConfig, answer_mode: u8) -> (LineDriver, MemoryLine) {
    let lines = config.lines();
    let (port, drives) = &lines[0];
    let emulated = drives
        .iter()
        .map(|d| {
            (
                d.name.clone(),
                Drive::new(d.node.unwrap_or(0), answer_mode, 0.0),
            )
        })
        .collect();
    let memory = MemoryLine::new(LineCore::new(emulated, 3), 0.001);
    let handle = memory.clone();
    let connector = IoConnector {
        name: port.clone(),
        open: move || {
            if handle.is_present() {
                Ok(handle.clone())
            } else {
                Err(io::Error::new(io::ErrorKind::NotFound, "no such device"))
            }
        },
    };
    let setups = drives
        .iter()
        .map(|d| drive_setup(config, d, std::f64::consts::TAU))
        .collect();
    let settings = LineSettings {
        baud_rate: BAUD,
        ..line_settings(config)
    };
    let clock = Arc::new(|| 1_000_000_000u64);
    (
        LineDriver::new(Box::new(connector), setups, settings, clock),
        memory,
    )
}

pub(crate) fn frames(memory: &MemoryLine) -> Vec<String> {
    memory.with_core(|c| {
        c.log()
            .frames
            .iter()
            .map(|f| {
                let node = f.node.map_or(String::new(), |n| n.to_string());
                let arg = f.argument.map_or(String::new(), |a| a.to_string());
                format!("{node}{}{arg}", f.command)
            })
            .collect()
    })
}

pub(crate) fn clear_log(memory: &MemoryLine) {
    memory.with_core(|c| c.clear_log());
}

/// Cycles until drive 0 reports `fault`; the 2 s guard only keeps a broken build from hanging.
pub(crate) fn cycle_until(driver: &mut LineDriver, tilt: &[f64; 6], fault: TiltFault) -> bool {
    let guard = std::time::Instant::now() + Duration::from_secs(2);
    while std::time::Instant::now() < guard {
        driver.cycle(Some(tilt));
        if driver.slots()[0].fault == fault {
            return true;
        }
    }
    false
}

#[test]
fn start_up_checks_configures_and_enables_each_drive() {
    let config = config(&[("/dev/a", None)]);
    let (mut driver, memory) = rig(&config, 0);
    assert_eq!(driver.start(), vec![]);
    let sent = frames(&memory);
    // SP for 7.85 rad/s through 256:1 and LL at ±3 rad of 768 000 counts per revolution,
    // computed here independently of the driver.
    let sp = (7.85f64 * 60.0 / std::f64::consts::TAU * 256.0).round() as i64;
    let ll = (3.0f64 / std::f64::consts::TAU * 768_000.0).round() as i64;
    let expected = [
        "ANSW2".to_string(),
        "GTYP".into(),
        "VER".into(),
        format!("SP{sp}"),
        format!("AC{}", (390.0f64 / std::f64::consts::TAU * 256.0).round()),
        format!("DEC{}", (390.0f64 / std::f64::consts::TAU * 256.0).round()),
        format!("LL{ll}"),
        format!("LL-{ll}"),
        "APL1".into(),
        "POS".into(),
        "OST".into(),
        "EN".into(),
        "LA0".into(),
        "M".into(),
    ];
    assert_eq!(sent, expected);
    let s = memory.with_core(|c| c.drive(0).unwrap().snapshot());
    assert!(s.enabled && s.limits_active && s.answer_mode == 2);
    assert_eq!(s.limits_counts, (-ll, ll));
    assert_eq!(driver.slots()[0].fault, TiltFault::None);
}

#[test]
fn a_cycle_sends_the_target_in_counts_and_reads_the_position_back() {
    let config = config(&[("/dev/a", None)]);
    let (mut driver, memory) = rig(&config, 1);
    assert!(driver.start().is_empty());
    clear_log(&memory);
    // A shaft moved from outside, at minus half a revolution.
    memory.with_core(|c| {
        let d = c.drive_mut(0).unwrap();
        d.set_shaft_model(Box::new(ExternalShaft));
        d.set_position_counts(-384_000.0);
    });
    let mut tilt = [0.0; 6];
    tilt[0] = 1.0;
    let outcome = driver.cycle(Some(&tilt));
    assert!(outcome.commanded);
    let counts = (1.0f64 / std::f64::consts::TAU * 768_000.0).round() as i64;
    assert_eq!(
        frames(&memory)[..3],
        [format!("LA{counts}"), "M".into(), "POS".into()]
    );
    let target = memory.with_core(|c| c.drive(0).unwrap().snapshot().target_counts);
    assert_eq!(target, counts);
    let reading = driver.slots()[0].reading.unwrap();
    assert_eq!(reading.counts, -384_000);
    assert!((reading.tilt_rad + std::f64::consts::PI).abs() < 1e-12);
}

#[test]
fn a_shared_line_runs_silent_with_one_broadcast_move() {
    let config = config(&[
        ("/dev/bus", Some(1)),
        ("/dev/bus", Some(2)),
        ("/dev/bus", Some(3)),
    ]);
    let (mut driver, memory) = rig(&config, 2);
    assert!(driver.start().is_empty());
    for i in 0..3 {
        assert_eq!(
            memory.with_core(|c| c.drive(i).unwrap().snapshot().answer_mode),
            0
        );
    }
    clear_log(&memory);
    let tilt = [0.5, 0.5, 0.5, 0.0, 0.0, 0.0];
    assert!(driver.cycle(Some(&tilt)).commanded);
    let c = (0.5f64 / std::f64::consts::TAU * 768_000.0).round() as i64;
    let sent = frames(&memory);
    assert_eq!(
        sent[..7],
        [
            format!("1LA{c}"),
            format!("2LA-{c}"),
            format!("3LA{c}"),
            "M".into(),
            "1POS".into(),
            "2POS".into(),
            "3POS".into()
        ]
    );
    assert!(
        sent.iter()
            .filter(|f| f.ends_with("POS") || f.ends_with("OST") || f.ends_with("TPOS"))
            .all(|f| f.starts_with(['1', '2', '3'])),
        "no broadcast query: their answers would collide"
    );
    assert_eq!(
        memory.with_core(|c| c.drive(1).unwrap().snapshot().target_counts),
        -c
    );
}

#[test]
fn an_out_of_range_target_never_reaches_the_wire() {
    let config = config(&[("/dev/a", None)]);
    let (mut driver, memory) = rig(&config, 1);
    assert!(driver.start().is_empty());
    clear_log(&memory);
    for bad in [3.2, -7.0, f64::NAN, f64::INFINITY] {
        let outcome = driver.cycle(Some(&[bad, 0.0, 0.0, 0.0, 0.0, 0.0]));
        assert!(!outcome.commanded);
        assert_eq!(outcome.refused, 1);
    }
    assert!(frames(&memory)
        .iter()
        .all(|f| !f.starts_with("LA") && f != "M"));
}

#[test]
fn each_fault_is_named_and_the_drive_recovers_when_it_clears() {
    let cases = [
        (Fault::NoReply, TiltFault::Timeout),
        (Fault::Garbage, TiltFault::Garbage),
        (
            Fault::LateReply {
                delay: Duration::from_millis(1),
            },
            TiltFault::Timeout,
        ),
        (Fault::Overtemperature, TiltFault::Overtemperature),
        (Fault::DeviationError, TiltFault::DeviationError),
    ];
    for confirm in [true, false] {
        for (fault, expected) in cases {
            let mut config = config(&[("/dev/a", None)]);
            config.confirm_commands = confirm;
            let (mut driver, memory) = rig(&config, 1);
            assert!(driver.start().is_empty());
            let tilt = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
            assert!(driver.cycle(Some(&tilt)).commanded);
            memory.with_core(|c| c.inject(0, fault));
            assert!(
                cycle_until(&mut driver, &tilt, expected),
                "{fault:?} (confirm {confirm}): {:?}",
                driver.slots()[0]
            );
            assert!(driver.slots()[0].reason.is_some());
            memory.with_core(|c| c.clear(0, fault.kind()));
            assert!(
                cycle_until(&mut driver, &tilt, TiltFault::None),
                "{fault:?} did not recover: {:?}",
                driver.slots()[0]
            );
            assert!(driver.cycle(Some(&tilt)).commanded);
        }
    }
}

#[test]
fn a_dropped_byte_is_caught_and_a_vanished_port_comes_back() {
    let config = config(&[("/dev/a", None)]);
    let (mut driver, memory) = rig(&config, 1);
    assert!(driver.start().is_empty());
    let tilt = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
    memory.with_core(|c| c.inject(0, Fault::DroppedByte));
    let caught = (0..200).any(|_| {
        driver.cycle(Some(&tilt));
        matches!(
            driver.slots()[0].fault,
            TiltFault::Garbage | TiltFault::Timeout
        )
    });
    assert!(caught);
    memory.with_core(|c| c.clear(0, FaultKind::DroppedByte));
    assert!(
        cycle_until(&mut driver, &tilt, TiltFault::None),
        "{:?}",
        driver.slots()[0]
    );

    memory.set_present(false);
    assert!(cycle_until(&mut driver, &tilt, TiltFault::PortLost));
    memory.set_present(true);
    assert!(cycle_until(&mut driver, &tilt, TiltFault::None));
}

#[test]
fn a_drive_that_does_not_come_up_is_named_with_the_reason() {
    let config = config(&[("/dev/bus", Some(1)), ("/dev/bus", Some(2))]);
    let (mut driver, memory) = rig(&config, 1);
    memory.with_core(|c| c.inject(1, Fault::NoReply));
    let failures = driver.start();
    assert_eq!(failures.len(), 1);
    assert_eq!(failures[0].0, "tilt2");
    assert!(
        failures[0].1.contains("/dev/bus") && failures[0].1.contains("GTYP"),
        "{failures:?}"
    );
    memory.with_core(|c| {
        c.drive_mut(0)
            .unwrap()
            .set_identity(voliro_mcbl_emulator::drive::Identity {
                device_type: "MCDC 3006".into(),
                ..Default::default()
            })
    });
    let (mut other, wrong) = rig(&config, 1);
    wrong.with_core(|c| {
        c.drive_mut(0)
            .unwrap()
            .set_identity(voliro_mcbl_emulator::drive::Identity {
                device_type: "MCDC 3006".into(),
                ..Default::default()
            })
    });
    let failures = other.start();
    assert!(failures[0].1.contains("MCDC 3006"), "{failures:?}");
    assert!(
        !wrong.with_core(|c| c.drive(0).unwrap().snapshot().enabled),
        "a wrong type is never enabled"
    );
}

#[test]
fn one_lost_answer_is_resumed_without_a_probe_and_a_silent_drive_is_probed() {
    for confirm in [true, false] {
        let mut config = config(&[("/dev/a", None)]);
        config.confirm_commands = confirm;
        let (mut driver, memory) = rig(&config, 1);
        assert!(driver.start().is_empty());
        let tilt = [0.2, 0.0, 0.0, 0.0, 0.0, 0.0];
        // The in-memory shaft moves a millisecond per write, far faster than the wall clock the
        // driver's jump check uses: let it arrive first.
        let guard = std::time::Instant::now() + Duration::from_secs(2);
        let settled = |d: &LineDriver| {
            let slot = &d.slots()[0];
            slot.is_ready() && slot.reading.map(|r| r.counts) == slot.last_target
        };
        while !settled(&driver) {
            assert!(std::time::Instant::now() < guard);
            driver.cycle(Some(&tilt));
        }

        // One answer lost: the drive is reported, checked with POS, OST and TPOS once a marker
        // has settled the line, and is back with its settings and target (no probe: no ANSW2,
        // no hold at the present position).
        clear_log(&memory);
        memory.with_core(|c| c.inject(0, Fault::NoReply));
        assert!(cycle_until(&mut driver, &tilt, TiltFault::Timeout));
        memory.with_core(|c| c.clear(0, FaultKind::NoReply));
        assert!(cycle_until(&mut driver, &tilt, TiltFault::None));
        let sent = frames(&memory);
        assert!(
            !sent.iter().any(|f| f == "ANSW2" || f == "EN"),
            "{confirm}: {sent:?}"
        );
        assert!(sent.iter().any(|f| f == "OST"), "{sent:?}");

        // A drive that stays silent through every quick check is probed from scratch. Each
        // check begins by settling the line with a marker, which a mute drive leaves unanswered.
        clear_log(&memory);
        memory.with_core(|c| c.inject(0, Fault::NoReply));
        assert!(cycle_until(&mut driver, &tilt, TiltFault::Timeout));
        let guard = std::time::Instant::now() + Duration::from_secs(2);
        while driver.slots()[0].recovery != crate::drive::Recovery::Probe {
            assert!(
                std::time::Instant::now() < guard,
                "never probed: {:?}",
                frames(&memory)
            );
            driver.cycle(Some(&tilt));
        }
        let markers = frames(&memory).iter().filter(|f| *f == "GTYP").count();
        assert!(
            markers >= usize::from(crate::drive::RESUME_ATTEMPTS),
            "{markers} quick checks before the probe"
        );
        clear_log(&memory);
        memory.with_core(|c| c.clear(0, FaultKind::NoReply));
        assert!(cycle_until(&mut driver, &tilt, TiltFault::None));
        assert!(
            frames(&memory).iter().any(|f| f == "ANSW2"),
            "probed from scratch"
        );
    }
}
