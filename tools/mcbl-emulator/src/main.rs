//! `mcbl-emulator`: serves emulated MCBL 300x drives on pseudo-terminals (the emulator itself is
//! the `voliro-mcbl-emulator` library, `crates/mcbl-emulator/`).
//!
//! On start it prints one line per serial line, `LINE <name> <path> <drive>@<node> ...`, then
//! reads control commands (see `voliro_mcbl_emulator::control`) from standard input. At the end
//! of standard input it keeps serving until killed; `quit` stops it and removes the symlinks.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use voliro_mcbl_emulator::config::EmulatorConfig;
use voliro_mcbl_emulator::control::{self, Control};
use voliro_mcbl_emulator::server::Emulator;

#[derive(Parser)]
#[command(about = "Emulated Faulhaber MCBL 300x drives on pseudo-terminals")]
struct Args {
    /// Number of drives, named tilt1, tilt2, …
    #[arg(long, default_value_t = 6)]
    drives: usize,
    /// All drives on one RS232 network (line `bus`, nodes 1…N) instead of one port each.
    #[arg(long)]
    shared: bool,
    /// Baud rate whose byte timing the lines keep.
    #[arg(long, default_value_t = 115_200)]
    baud: u32,
    /// First-order lag of each shaft, s.
    #[arg(long, default_value_t = 0.02)]
    lag_s: f64,
    /// The drives' `ANSW` at power-on.
    #[arg(long, default_value_t = 1)]
    answer_mode: u8,
    /// Directory for stable symlinks `<dir>/<line>` to the pseudo-terminals (created if
    /// missing).
    #[arg(long)]
    link_dir: Option<PathBuf>,
    /// Seed of the garbage and dropped-byte faults.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn run(args: Args) -> anyhow::Result<()> {
    let names: Vec<String> = (1..=args.drives).map(|i| format!("tilt{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut config = if args.shared {
        EmulatorConfig::shared_line("bus", &refs, args.baud)
    } else {
        EmulatorConfig::one_port_per_drive(&refs, args.baud)
    };
    config.shaft_lag_s = args.lag_s;
    config.seed = args.seed;
    for line in &mut config.lines {
        for drive in &mut line.drives {
            drive.answer_mode = args.answer_mode;
        }
    }
    if let Some(dir) = &args.link_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    config.link_dir = args.link_dir.clone();
    let emulator = Emulator::start(&config)?;
    for (line, spec) in emulator.line_paths().iter().zip(&config.lines) {
        let drives: Vec<String> = spec
            .drives
            .iter()
            .map(|d| format!("{}@{}", d.name, d.node))
            .collect();
        let path = line
            .1
            .as_ref()
            .map_or("-".into(), |p| p.display().to_string());
        println!("LINE {} {} {}", line.0, path, drives.join(" "));
    }
    println!("READY baud {} ({})", args.baud, control::HELP);
    for input in std::io::stdin().lock().lines() {
        let input = input.context("reading standard input")?;
        match control::parse(&input) {
            Ok(None) => {}
            Ok(Some(Control::Quit)) => return Ok(()),
            Ok(Some(c)) => match control::apply(&emulator, &c) {
                Ok(text) => println!("{text}"),
                Err(e) => println!("error: {e}"),
            },
            Err(e) => println!("error: {e}"),
        }
    }
    // Standard input closed (started in the background): serve until killed.
    loop {
        std::thread::park();
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    voliro_runtime::logging::init_tracing("mcbl-emulator");
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mcbl-emulator: {e:#}");
            ExitCode::FAILURE
        }
    }
}
