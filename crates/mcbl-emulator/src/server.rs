//! The running emulator: one thread and one pseudo-terminal per line, and the handle through
//! which tests, the binary's control input or a simulator inject faults and read or move shafts.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use crate::config::{ConfigError, EmulatorConfig};
use crate::drive::{Drive, DriveSnapshot};
use crate::fault::{Fault, FaultKind};
use crate::line::LineCore;
use crate::pty::{open_pty, serve, LineShared};
use crate::record::{ReceiveLog, SentAnswer};

/// A failure to start the emulator or to find what a call names.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    /// The configuration is inconsistent.
    #[error("emulator config: {0}")]
    Config(#[from] ConfigError),
    /// A pseudo-terminal or its symlink could not be made.
    #[error("line `{line}`: {reason}")]
    Pty { line: String, reason: String },
    /// No drive of that name.
    #[error("no emulated drive named `{0}`")]
    UnknownDrive(String),
    /// No line of that name.
    #[error("no emulated line named `{0}`")]
    UnknownLine(String),
    /// The line thread could not be started.
    #[error("cannot start the thread of line `{line}`: {source}")]
    Thread {
        line: String,
        source: std::io::Error,
    },
}

/// A running emulator. Dropping it stops every line and removes the symlinks.
pub struct Emulator {
    lines: Vec<Arc<LineShared>>,
    drives: HashMap<String, (usize, usize)>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl Emulator {
    /// Creates every pseudo-terminal (and symlink) before returning, so the paths can be opened
    /// at once.
    pub fn start(config: &EmulatorConfig) -> Result<Self, EmulatorError> {
        config.validate()?;
        let stop = Arc::new(AtomicBool::new(false));
        let mut emulator = Self {
            lines: Vec::new(),
            drives: HashMap::new(),
            stop: stop.clone(),
            threads: Vec::new(),
        };
        for (line_index, spec) in config.lines.iter().enumerate() {
            let drives = spec
                .drives
                .iter()
                .enumerate()
                .map(|(drive_index, d)| {
                    emulator
                        .drives
                        .insert(d.name.clone(), (line_index, drive_index));
                    (
                        d.name.clone(),
                        Drive::new(d.node, d.answer_mode, config.shaft_lag_s),
                    )
                })
                .collect();
            let seed = config.seed.wrapping_add(line_index as u64);
            let shared = Arc::new(LineShared {
                name: spec.name.clone(),
                core: std::sync::Mutex::new(LineCore::new(drives, seed)),
                answers: std::sync::Mutex::new(Vec::new()),
                present: AtomicBool::new(true),
                pty_path: std::sync::Mutex::new(None),
                link: config.link_dir.as_ref().map(|dir| dir.join(&spec.name)),
            });
            let pty = open_pty(&shared).map_err(|reason| EmulatorError::Pty {
                line: spec.name.clone(),
                reason,
            })?;
            let (baud, latency, thread_stop) =
                (config.baud_rate, config.reply_latency, stop.clone());
            let thread_shared = shared.clone();
            let thread = std::thread::Builder::new()
                .name(format!("mcbl-{}", spec.name))
                .spawn(move || serve(thread_shared, Some(pty), baud, latency, thread_stop))
                .map_err(|source| EmulatorError::Thread {
                    line: spec.name.clone(),
                    source,
                })?;
            emulator.lines.push(shared);
            emulator.threads.push(thread);
        }
        Ok(emulator)
    }

    /// Each line's name and the path a host opens: the symlink if configured, else the
    /// pseudo-terminal (`None` while the line has vanished and has no symlink).
    pub fn line_paths(&self) -> Vec<(String, Option<PathBuf>)> {
        self.lines
            .iter()
            .map(|l| (l.name.clone(), l.link.clone().or_else(|| l.pty_path())))
            .collect()
    }

    /// Every drive as a host addresses it, line by line: its name, the path of its line, and
    /// its node number on a shared line (`None` for a drive alone on its port).
    pub fn drive_ports(&self) -> Vec<(String, Option<PathBuf>, Option<u8>)> {
        let mut ports = Vec::new();
        for line in &self.lines {
            let path = line.link.clone().or_else(|| line.pty_path());
            let core = line.core();
            let shared = core.drives().len() > 1;
            for d in core.drives() {
                let node = shared.then(|| d.drive.node());
                ports.push((d.name.clone(), path.clone(), node));
            }
        }
        ports
    }

    /// The path to open for line `line`.
    pub fn path(&self, line: &str) -> Result<Option<PathBuf>, EmulatorError> {
        let l = self.line(line)?;
        Ok(l.link.clone().or_else(|| l.pty_path()))
    }

    /// The current pseudo-terminal of line `line`, if it exists.
    pub fn pty_path(&self, line: &str) -> Result<Option<PathBuf>, EmulatorError> {
        Ok(self.line(line)?.pty_path())
    }

    /// Injects `fault` into drive `drive`. [`Fault::Vanish`] of a drive alone on its line
    /// removes the line's pseudo-terminal.
    pub fn inject(&self, drive: &str, fault: Fault) -> Result<(), EmulatorError> {
        let (line, index) = self.locate(drive)?;
        if fault == Fault::Vanish && self.lines[line].core().drives().len() == 1 {
            self.lines[line].present.store(false, Ordering::Relaxed);
            return Ok(());
        }
        self.lines[line].core().inject(index, fault);
        Ok(())
    }

    /// Clears one fault of drive `drive`.
    pub fn clear(&self, drive: &str, kind: FaultKind) -> Result<(), EmulatorError> {
        let (line, index) = self.locate(drive)?;
        if kind == FaultKind::Vanish && self.lines[line].core().drives().len() == 1 {
            self.lines[line].present.store(true, Ordering::Relaxed);
        }
        self.lines[line].core().clear(index, kind);
        Ok(())
    }

    /// Clears every fault of drive `drive`.
    pub fn clear_all(&self, drive: &str) -> Result<(), EmulatorError> {
        for kind in FaultKind::ALL {
            self.clear(drive, kind)?;
        }
        Ok(())
    }

    /// Removes (`false`) or restores (`true`) a whole line.
    pub fn set_line_present(&self, line: &str, present: bool) -> Result<(), EmulatorError> {
        self.line(line)?.present.store(present, Ordering::Relaxed);
        Ok(())
    }

    /// Runs `f` on drive `drive`: read the commanded target, set the position, replace the
    /// shaft model.
    pub fn with_drive<R>(
        &self,
        drive: &str,
        f: impl FnOnce(&mut Drive) -> R,
    ) -> Result<R, EmulatorError> {
        let (line, index) = self.locate(drive)?;
        let mut core = self.lines[line].core();
        let d = core
            .drive_mut(index)
            .ok_or_else(|| EmulatorError::UnknownDrive(drive.into()))?;
        Ok(f(d))
    }

    pub fn snapshot(&self, drive: &str) -> Result<DriveSnapshot, EmulatorError> {
        self.with_drive(drive, |d| d.snapshot())
    }

    /// Everything the host has sent on line `line` so far.
    pub fn received(&self, line: &str) -> Result<ReceiveLog, EmulatorError> {
        Ok(self.line(line)?.core().log().clone())
    }

    /// Clears the record of what the host sent on line `line` and of the answers.
    pub fn clear_received(&self, line: &str) -> Result<(), EmulatorError> {
        let l = self.line(line)?;
        l.core().clear_log();
        l.answers().clear();
        Ok(())
    }

    /// Every answer written on line `line` so far, with its timing, in order.
    pub fn answers(&self, line: &str) -> Result<Vec<SentAnswer>, EmulatorError> {
        Ok(self.line(line)?.answers().clone())
    }

    /// Whether drive `drive` still has a fault of `kind` (a late answer or a brown-out clears
    /// itself once it has happened).
    pub fn has_fault(&self, drive: &str, kind: FaultKind) -> Result<bool, EmulatorError> {
        let (line, index) = self.locate(drive)?;
        if kind == FaultKind::Vanish && self.lines[line].core().drives().len() == 1 {
            return Ok(!self.lines[line].present.load(Ordering::Relaxed));
        }
        Ok(self.lines[line].core().has(index, kind))
    }

    /// The names of the drives, with their line.
    pub fn drive_names(&self) -> Vec<(String, String)> {
        let mut names: Vec<_> = self
            .drives
            .iter()
            .map(|(d, (l, _))| (d.clone(), self.lines[*l].name.clone()))
            .collect();
        names.sort();
        names
    }

    fn line(&self, name: &str) -> Result<&LineShared, EmulatorError> {
        self.lines
            .iter()
            .find(|l| l.name == name)
            .map(|l| l.as_ref())
            .ok_or_else(|| EmulatorError::UnknownLine(name.into()))
    }

    fn locate(&self, drive: &str) -> Result<(usize, usize), EmulatorError> {
        self.drives
            .get(drive)
            .copied()
            .ok_or_else(|| EmulatorError::UnknownDrive(drive.into()))
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}
