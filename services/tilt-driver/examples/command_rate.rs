//! Measures the tilt command rate the driver achieves against the emulator, for each baud rate
//! and topology: six drives on one port each, or on one RS232 network.
//!
//! `cargo run --release -p voliro-tilt-driver --example command_rate [seconds] [drives]`
//!
//! Commands are offered far faster than any line can take them (a new one every 0.2 ms), so the
//! lines run flat out. Two figures per case: the driver's own report (`achieved_command_rate_hz`,
//! over its last second) and the emulator's count of `LA` frames per drive over the window.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use voliro_mcbl_emulator::prelude::*;
use voliro_tilt_driver::prelude::*;

#[derive(Clone, Copy)]
enum Topology {
    PortPerDrive { confirm: bool },
    SharedLine,
}

impl Topology {
    fn label(self) -> &'static str {
        match self {
            Topology::PortPerDrive { confirm: true } => "one port per drive, ANSW2",
            Topology::PortPerDrive { confirm: false } => "one port per drive, ANSW0",
            Topology::SharedLine => "one shared line, ANSW0",
        }
    }
}

fn config_text(baud: u32, drives: &[(String, PathBuf, Option<u8>)], confirm: bool) -> String {
    let mut text = format!(
        "baud_rate = {baud}\ngear_ratio = 256.0\nmax_tilt_rate_rad_s = 7.85\n\
         max_tilt_acceleration_rad_s2 = 390.0\nexpected_type = \"MCBL\"\nreply_margin_s = 0.02\n\
         resync_quiet_s = 0.01\nreprobe_period_s = 0.5\ncommand_max_age_s = 0.05\n\
         idle_poll_period_s = 0.01\nstatus_poll_every_cycles = 10\nconfirm_commands = {confirm}\n\
         home_at_startup = false\nxon_xoff = false\n"
    );
    for (i, (name, port, node)) in drives.iter().enumerate() {
        text.push_str(&format!(
            "[[drive]]\nname = \"{name}\"\nrotor = {}\nport = \"{}\"\n{}zero_offset_rad = 0.0\n\
             direction = 1\nmin_rad = -6.18\nmax_rad = 6.18\n",
            i + 1,
            port.display(),
            node.map_or(String::new(), |n| format!("node = {n}\n"))
        ));
    }
    text
}

struct Result {
    budget_hz: f64,
    reported_hz: f64,
    wire_hz: f64,
}

fn measure(baud: u32, topology: Topology, seconds: f64, count: usize) -> anyhow::Result<Result> {
    let names: Vec<String> = (1..=count).map(|i| format!("tilt{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let dir = std::env::temp_dir().join(format!("tilt-bench-{}-{baud}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let shared = matches!(topology, Topology::SharedLine);
    let mut emu = if shared {
        EmulatorConfig::shared_line("bus", &refs, baud)
    } else {
        EmulatorConfig::one_port_per_drive(&refs, baud)
    };
    emu.link_dir = Some(dir.clone());
    let emulator = Emulator::start(&emu)?;
    let drives: Vec<(String, PathBuf, Option<u8>)> = emulator
        .drive_ports()
        .into_iter()
        .map(|(name, path, node)| (name, path.expect("linked lines have a path"), node))
        .collect();
    let confirm = matches!(topology, Topology::PortPerDrive { confirm: true });
    let config: TiltDriverConfig = toml::from_str(&config_text(baud, &drives, confirm))?;
    config.validate()?;
    let t0 = Instant::now();
    let clock: Clock = Arc::new(move || t0.elapsed().as_nanos() as u64);
    let driver = TiltDriver::start(&config, std::f64::consts::TAU, clock)?;
    // Fault episodes seen during the run: (drive, fault) -> times it was entered.
    let faults = std::cell::RefCell::new(std::collections::BTreeMap::<(usize, String), u32>::new());
    let previous = std::cell::RefCell::new(vec![TiltFault::None; count]);
    let offer = |until: Instant| {
        let mut k = 0u64;
        while Instant::now() < until {
            k += 1;
            // A new value each time: every command is a fresh one.
            let tilt = 0.5 * ((k % 1000) as f64 / 1000.0);
            let _ = driver.submit(&[tilt; 6]);
            std::thread::sleep(Duration::from_micros(200));
            let s = driver.snapshot();
            for (i, f) in s.fault[..count].iter().enumerate() {
                let mut previous = previous.borrow_mut();
                if *f != TiltFault::None && *f != previous[i] {
                    *faults
                        .borrow_mut()
                        .entry((i + 1, format!("{f:?}")))
                        .or_default() += 1;
                }
                previous[i] = *f;
            }
        }
    };
    offer(Instant::now() + Duration::from_millis(1200));
    let lines: Vec<String> = emu.lines.iter().map(|l| l.name.clone()).collect();
    for line in &lines {
        emulator.clear_received(line)?;
    }
    let start = Instant::now();
    offer(start + Duration::from_secs_f64(seconds));
    let elapsed = start.elapsed().as_secs_f64();
    let snapshot = driver.snapshot();
    let mut la_per_drive = f64::INFINITY;
    for line in &lines {
        let log = emulator.received(line)?;
        let on_line = emu
            .lines
            .iter()
            .find(|l| &l.name == line)
            .map_or(1, |l| l.drives.len());
        let la = log.frames.iter().filter(|f| f.command == "LA").count() as f64;
        la_per_drive = la_per_drive.min(la / on_line as f64);
    }
    let faults = faults.into_inner();
    if !faults.is_empty() {
        eprintln!(
            "  fault episodes at {baud} baud, {} ((tilt, fault): count): {faults:?}",
            topology.label()
        );
    }
    drop(driver);
    drop(emulator);
    let _ = std::fs::remove_dir_all(&dir);
    Ok(Result {
        budget_hz: snapshot.budget_command_rate_hz,
        reported_hz: snapshot.achieved_command_rate_hz,
        wire_hz: la_per_drive / elapsed,
    })
}

fn main() -> anyhow::Result<()> {
    // Fault transitions are logged at `warn`; RUST_LOG=info shows the start-ups too.
    voliro_runtime::logging::init_tracing_at("command_rate", "warn");
    let seconds: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(3.0);
    let count: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(6);
    println!("tilt command rate per drive, {count} drives, {seconds} s windows");
    println!(
        "{:>7}  {:<28} {:>10} {:>10} {:>10}",
        "baud", "topology", "budget", "reported", "on wire"
    );
    for baud in [9600, 57_600, 115_200] {
        for topology in [
            Topology::PortPerDrive { confirm: true },
            Topology::PortPerDrive { confirm: false },
            Topology::SharedLine,
        ] {
            let r = measure(baud, topology, seconds, count)?;
            println!(
                "{baud:>7}  {:<28} {:>8.1}Hz {:>8.1}Hz {:>8.1}Hz",
                topology.label(),
                r.budget_hz,
                r.reported_hz,
                r.wire_hz
            );
        }
    }
    Ok(())
}
