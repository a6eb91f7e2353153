//! The rig of the integration tests: an emulator on pseudo-terminals (with stable links, so a
//! vanished port comes back at the same path) and the real driver, threads and all, on them.

#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use voliro_mcbl_emulator::prelude::*;
use voliro_tilt_driver::prelude::*;

/// Tilt limits of every test drive, rad.
pub const LIMIT_RAD: f64 = 3.0;
/// Counts per output revolution with the test gear (256:1, 3000 Hall counts).
pub const COUNTS_PER_REV: f64 = 768_000.0;

pub fn limit_counts() -> i64 {
    (LIMIT_RAD / std::f64::consts::TAU * COUNTS_PER_REV).round() as i64
}

/// A driver config for `drives` (name, port, node).
pub fn driver_config(baud: u32, drives: &[(String, PathBuf, Option<u8>)]) -> TiltDriverConfig {
    let mut text = format!(
        "baud_rate = {baud}\ngear_ratio = 256.0\nmax_tilt_rate_rad_s = 7.85\n\
         max_tilt_acceleration_rad_s2 = 390.0\nexpected_type = \"MCBL\"\nreply_margin_s = 0.05\n\
         resync_quiet_s = 0.005\nreprobe_period_s = 0.05\ncommand_max_age_s = 0.05\n\
         idle_poll_period_s = 0.002\nstatus_poll_every_cycles = 2\nconfirm_commands = true\n\
         home_at_startup = false\nxon_xoff = false\n"
    );
    for (i, (name, port, node)) in drives.iter().enumerate() {
        text.push_str(&format!(
            "[[drive]]\nname = \"{name}\"\nrotor = {}\nport = \"{}\"\n{}zero_offset_rad = 0.0\n\
             direction = 1\nmin_rad = -{LIMIT_RAD}\nmax_rad = {LIMIT_RAD}\n",
            i + 1,
            port.display(),
            node.map_or(String::new(), |n| format!("node = {n}\n")),
        ));
    }
    let config: TiltDriverConfig = toml::from_str(&text).expect("test config parses");
    config.validate().expect("test config is valid");
    config
}

pub struct Rig {
    pub emulator: Emulator,
    pub config: TiltDriverConfig,
    pub dir: PathBuf,
    pub lines: Vec<String>,
    /// The drivers' clock is the time since this, ns, plus 1 (0 means "never read").
    pub t0: Instant,
}

fn link_dir(tag: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("tilt-{tag}-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

impl Rig {
    /// `n` drives, one pseudo-terminal each (`shared == false`) or all on one (`true`).
    pub fn new(n: usize, baud: u32, shared: bool) -> Self {
        let names: Vec<String> = (1..=n).map(|i| format!("tilt{i}")).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        let dir = link_dir(if shared { "shared" } else { "ports" });
        let mut emu = if shared {
            EmulatorConfig::shared_line("bus", &refs, baud)
        } else {
            EmulatorConfig::one_port_per_drive(&refs, baud)
        };
        emu.link_dir = Some(dir.clone());
        emu.shaft_lag_s = 0.005;
        let emulator = Emulator::start(&emu).expect("emulator starts");
        let drives: Vec<(String, PathBuf, Option<u8>)> = emulator
            .drive_ports()
            .into_iter()
            .map(|(name, path, node)| (name, path.expect("linked lines have a path"), node))
            .collect();
        let lines = emu.lines.iter().map(|l| l.name.clone()).collect();
        Self {
            emulator,
            config: driver_config(baud, &drives),
            dir,
            lines,
            t0: Instant::now(),
        }
    }

    pub fn start_driver(&self) -> Result<TiltDriver, StartError> {
        self.start_driver_homing(&Homing::default())
    }

    pub fn start_driver_homing(&self, homing: &Homing) -> Result<TiltDriver, StartError> {
        let t0 = self.t0;
        let clock: Clock = Arc::new(move || t0.elapsed().as_nanos() as u64 + 1);
        TiltDriver::start_homing(&self.config, std::f64::consts::TAU, clock, homing)
    }

    /// An instant on the drivers' clock, ns.
    pub fn clock_ns(&self, at: Instant) -> u64 {
        at.saturating_duration_since(self.t0).as_nanos() as u64 + 1
    }

    /// Every `LA` argument the emulator ever received is within the drives' limits.
    pub fn assert_no_out_of_range_target_on_the_wire(&self) {
        let limit = limit_counts();
        for line in &self.lines {
            let log = self.emulator.received(line).expect("line exists");
            for frame in log.frames.iter().filter(|f| f.command == "LA") {
                let counts = frame.argument.expect("LA has an argument");
                assert!(counts.abs() <= limit, "{line}: LA {counts} beyond ±{limit}");
            }
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Streams commands (with an out-of-range one every tenth, which must be refused) until
/// `done(snapshot)`; the 10 s guard only keeps a broken build from hanging.
pub fn stream_until(
    driver: &TiltDriver,
    tilt: f64,
    mut done: impl FnMut(&TiltSnapshot) -> bool,
) -> Option<TiltSnapshot> {
    let guard = Instant::now() + Duration::from_secs(10);
    let mut i = 0u64;
    while Instant::now() < guard {
        i += 1;
        if i % 10 == 1 {
            let bad = [LIMIT_RAD + 0.5, f64::NAN, -7.0][(i / 10 % 3) as usize];
            assert!(driver.submit(&[bad; 6]).is_err(), "{bad} must be refused");
        } else {
            driver
                .submit(&[tilt; 6])
                .expect("in-range command accepted");
        }
        std::thread::sleep(Duration::from_millis(1));
        let s = driver.snapshot();
        if done(&s) {
            return Some(s);
        }
    }
    None
}

pub fn counts(tilt_rad: f64) -> i64 {
    (tilt_rad / std::f64::consts::TAU * COUNTS_PER_REV).round() as i64
}

/// Injects `fault` into drive `victim` (0-based), waits for one of `expected` on its rotor,
/// checks the others are not disturbed, clears the fault, waits for the recovery, and checks
/// that a new command then reaches the drive. Ends by checking the wire for out-of-range targets.
pub fn round_trip(rig: &Rig, victim: usize, fault: Fault, expected: &[TiltFault]) {
    let driver = rig.start_driver().expect("every drive comes up");
    let n = rig.config.drives.len();
    let name = format!("tilt{}", victim + 1);
    let healthy = stream_until(&driver, 0.3, |s| {
        s.fault[..n].iter().all(|f| *f == TiltFault::None)
    });
    assert!(healthy.is_some(), "not healthy before the fault");

    rig.emulator.inject(&name, fault).expect("the drive exists");
    let seen = stream_until(&driver, 0.4, |s| expected.contains(&s.fault[victim]))
        .unwrap_or_else(|| panic!("{fault:?}: {name} never reported as {expected:?}"));
    for other in (0..n).filter(|&i| i != victim) {
        assert_eq!(
            seen.fault[other],
            TiltFault::None,
            "{fault:?} on {name} disturbed tilt{}",
            other + 1
        );
    }

    rig.emulator
        .clear(&name, fault.kind())
        .expect("the drive exists");
    let back = stream_until(&driver, 0.5, |s| {
        s.fault[..n].iter().all(|f| *f == TiltFault::None)
    });
    assert!(
        back.is_some(),
        "{fault:?}: {name} did not recover: {:?}",
        driver.snapshot().fault
    );
    let target = counts(-0.7);
    let reached = stream_until(&driver, -0.7, |_| {
        rig.emulator.snapshot(&name).ok().map(|d| d.target_counts) == Some(target)
    });
    assert!(
        reached.is_some(),
        "{fault:?}: commands do not reach {name} after recovery"
    );
    assert!(
        driver.snapshot().refused_commands > 0,
        "the out-of-range commands were counted"
    );
    drop(driver);
    rig.assert_no_out_of_range_target_on_the_wire();
}
