//! Measures how long a `POS` query takes to come back from an emulated drive on a
//! pseudo-terminal, as a host sees it: the bytes' time at the baud rate plus everything the
//! operating system adds (waking the emulator's line thread, the pty, waking the reader). The
//! tail of this distribution is what the tilt-driver's `reply_margin_s` must cover.
//!
//! `cargo run --release -p voliro-mcbl-emulator --example round_trip [queries] [drives]`
//!
//! With several drives, each on its own line and all queried in turn from one thread, the
//! emulator runs one line thread per drive, as in the emulated-hardware mode.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use voliro_mcbl_emulator::prelude::*;

const BAUD: u32 = 115_200;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let queries: usize = args.next().map_or(Ok(5000), |a| a.parse())?;
    let drives: usize = args.next().map_or(Ok(6), |a| a.parse())?;
    let names: Vec<String> = (1..=drives).map(|i| format!("tilt{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let emulator = Emulator::start(&EmulatorConfig::one_port_per_drive(&refs, BAUD))?;
    let mut ports = Vec::new();
    for (line, path) in emulator.line_paths() {
        let path = path.ok_or_else(|| anyhow::anyhow!("line {line} has no pty"))?;
        let port = serialport::new(path.to_string_lossy(), BAUD)
            .timeout(Duration::from_millis(200))
            .open_native()?;
        ports.push(port);
    }
    let mut rtt_ms = Vec::with_capacity(queries);
    let mut lost = 0;
    let mut buf = [0u8; 64];
    for i in 0..queries {
        let port = &mut ports[i % drives];
        let asked = Instant::now();
        port.write_all(b"POS\r")?;
        let mut answer = Vec::new();
        while !answer.ends_with(b"\r\n") {
            match port.read(&mut buf) {
                Ok(n) => answer.extend_from_slice(&buf[..n]),
                Err(_) => break,
            }
        }
        if answer.ends_with(b"\r\n") {
            rtt_ms.push(asked.elapsed().as_secs_f64() * 1e3);
        } else {
            lost += 1;
        }
        // A host that asks again at once never lets the line threads sleep; the driver does.
        std::thread::sleep(Duration::from_micros(500));
    }
    rtt_ms.sort_by(f64::total_cmp);
    let q = |p: f64| rtt_ms[((rtt_ms.len() - 1) as f64 * p).round() as usize];
    // POS<CR> out and a short number back, at 10 bits a byte: the floor.
    let wire_ms = 10.0 * (4.0 + 4.0) / f64::from(BAUD) * 1e3;
    println!(
        "POS round trip, {drives} line(s) at {BAUD} baud, {} answers ({lost} lost); bytes alone {wire_ms:.2} ms",
        rtt_ms.len()
    );
    println!(
        "p50 {:.2} ms  p90 {:.2}  p99 {:.2}  p99.9 {:.2}  max {:.2}",
        q(0.5),
        q(0.9),
        q(0.99),
        q(0.999),
        rtt_ms.last().copied().unwrap_or(0.0)
    );
    Ok(())
}
