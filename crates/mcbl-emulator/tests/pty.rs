//! The emulator over real pseudo-terminals: a host opens the path with `serialport`, the answers
//! keep the byte timing, a vanished line fails the host's port and comes back at the same path.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::TTYPort;
use voliro_mcbl_emulator::prelude::*;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mcbl-emu-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn open(path: &Path, baud: u32) -> TTYPort {
    serialport::new(path.to_string_lossy(), baud)
        .timeout(Duration::from_millis(500))
        .open_native()
        .unwrap()
}

/// Reads until `lines` CR LF-terminated lines arrived (or a generous guard expires).
fn read_lines(port: &mut TTYPort, lines: usize) -> Vec<String> {
    let mut text = Vec::new();
    let guard = Instant::now() + Duration::from_secs(5);
    let mut buf = [0u8; 64];
    while text.windows(2).filter(|w| w == b"\r\n").count() < lines && Instant::now() < guard {
        if let Ok(n) = port.read(&mut buf) {
            text.extend_from_slice(&buf[..n]);
        }
    }
    String::from_utf8_lossy(&text)
        .split("\r\n")
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

#[test]
fn a_host_talks_to_each_drive_on_its_own_pty() {
    let baud = 9600;
    let config = EmulatorConfig::one_port_per_drive(&["a", "b"], baud);
    let emulator = Emulator::start(&config).unwrap();
    let path = emulator.path("b").unwrap().unwrap();
    let mut port = open(&path, baud);
    port.write_all(b"ANSW2\rEN\rLA 3000\rM\rTPOS\r").unwrap();
    let answers = read_lines(&mut port, 5);
    assert_eq!(answers, vec!["OK", "OK", "OK", "OK", "3000"]);
    let log = emulator.received("b").unwrap();
    assert_eq!(log.frames.len(), 5);
    assert_eq!(emulator.received("a").unwrap().bytes, Vec::<u8>::new());
    assert!(emulator.snapshot("b").unwrap().enabled);
}

#[test]
fn a_shared_line_serves_every_node_on_one_pty() {
    let config = EmulatorConfig::shared_line("bus", &["x", "y", "z"], 115_200);
    let emulator = Emulator::start(&config).unwrap();
    let mut port = open(&emulator.path("bus").unwrap().unwrap(), 115_200);
    port.write_all(b"3HO 77\r2HO 55\r3POS\r2POS\r1GNODEADR\r")
        .unwrap();
    assert_eq!(read_lines(&mut port, 3), vec!["77", "55", "1"]);
}

#[test]
fn a_vanished_line_fails_the_open_port_and_returns_at_the_same_link() {
    let dir = temp_dir("vanish");
    let mut config = EmulatorConfig::one_port_per_drive(&["solo"], 115_200);
    config.link_dir = Some(dir.clone());
    let emulator = Emulator::start(&config).unwrap();
    let link = emulator.path("solo").unwrap().unwrap();
    assert_eq!(link, dir.join("solo"));
    let first_pty = emulator.pty_path("solo").unwrap().unwrap();
    let mut port = open(&link, 115_200);
    port.write_all(b"POS\r").unwrap();
    assert_eq!(read_lines(&mut port, 1), vec!["0"]);

    emulator.inject("solo", Fault::Vanish).unwrap();
    let guard = Instant::now() + Duration::from_secs(5);
    let mut failed = false;
    let mut buf = [0u8; 8];
    while Instant::now() < guard && !failed {
        failed = match port.read(&mut buf) {
            Err(e) => e.kind() != std::io::ErrorKind::TimedOut,
            Ok(_) => false,
        };
    }
    assert!(failed, "reading a vanished pty must fail, not time out");
    while Instant::now() < guard && link.symlink_metadata().is_ok() {
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(link.symlink_metadata().is_err(), "the device path is gone");

    emulator.clear("solo", FaultKind::Vanish).unwrap();
    while Instant::now() < guard && link.symlink_metadata().is_err() {
        std::thread::sleep(Duration::from_millis(1));
    }
    let second_pty = emulator.pty_path("solo").unwrap().unwrap();
    assert_ne!(
        first_pty, second_pty,
        "a new pseudo-terminal behind the same link"
    );
    let mut port = open(&link, 115_200);
    port.write_all(b"GTYP\r").unwrap();
    assert_eq!(read_lines(&mut port, 1), vec!["MCBL 3002 S RS"]);
    drop(emulator);
    assert!(
        link.symlink_metadata().is_err(),
        "stopping removes the link"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_late_answer_holds_the_line_and_every_answer_is_recorded_with_its_timing() {
    let config = EmulatorConfig::one_port_per_drive(&["solo"], 115_200);
    let emulator = Emulator::start(&config).unwrap();
    let mut port = open(&emulator.path("solo").unwrap().unwrap(), 115_200);
    let delay = Duration::from_millis(45);
    emulator
        .inject("solo", Fault::LateAnswer { delay })
        .unwrap();
    port.write_all(b"POS\rGTYP\r").unwrap();
    assert_eq!(read_lines(&mut port, 2), vec!["0", "MCBL 3002 S RS"]);
    assert!(!emulator.has_fault("solo", FaultKind::LateAnswer).unwrap());
    // The emulator records an answer once it has written it: the host may read the bytes
    // before the record is in. Wait for it (a condition, not a time).
    let start = Instant::now();
    let answers = loop {
        let answers = emulator.answers("solo").unwrap();
        if answers.len() >= 2 || start.elapsed() > Duration::from_secs(10) {
            break answers;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let requests: Vec<_> = answers
        .iter()
        .map(|a| a.request.as_ref().map(|f| f.command.clone()))
        .collect();
    assert_eq!(requests, vec![Some("POS".into()), Some("GTYP".into())]);
    assert_eq!(answers[0].text(), "0");
    // Lower bounds only: the emulator never writes early, however loaded the machine.
    assert!(answers[0].written_at >= answers[0].request_at + delay);
    assert!(answers[1].written_at >= answers[0].written_at, "in order");
    assert!(
        answers[1].request_at <= answers[0].written_at,
        "it waited behind the first"
    );
}
