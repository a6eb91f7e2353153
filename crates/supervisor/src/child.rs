//! Starting one instance of a process: its binary, its arguments, its log file, its
//! scheduling; and naming how it ended.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

/// How to start a process: everything but the per-instance arguments, which the supervisor
/// adds (`--instance-id`, and `--resume` or `--standby`).
#[derive(Debug, Clone)]
pub struct ProcessSpec {
    pub name: String,
    pub binary: PathBuf,
    /// Passed as `--config-dir`; a hot-swap may give the new instance another one.
    pub config_dir: PathBuf,
    /// Every other argument (namespace, lockstep, the process's own).
    pub args: Vec<String>,
    /// Where its log (stderr: its tracing output) goes; later instances get
    /// `<stem>-<instance>.log` beside it.
    pub log_file: PathBuf,
    /// `SCHED_FIFO` priority in real time; None in lockstep.
    pub realtime_priority: Option<u8>,
    /// The one CPU it runs on (`crate::placement`); None: any.
    pub cpu: Option<usize>,
}

/// The per-instance part of the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// The first instance: from the initial state.
    Fresh,
    /// A restart: from the state the supervisor kept.
    Resume,
    /// A hot-swap replacement.
    Standby,
}

impl ProcessSpec {
    /// The log of instance `instance_id` (`first`: the first instance's).
    pub fn log_of(&self, instance_id: u32, first: bool) -> PathBuf {
        if first {
            return self.log_file.clone();
        }
        let stem = self
            .log_file
            .file_stem()
            .map_or_else(|| self.name.clone(), |s| s.to_string_lossy().into_owned());
        self.log_file
            .with_file_name(format!("{stem}-{instance_id}.log"))
    }

    /// Starts instance `instance_id`. The child gets SIGTERM if the supervisor dies (even by
    /// SIGKILL): a stack never flies on without its supervisor; on the vehicle, systemd is
    /// the supervisor and nothing ties the units to a launcher.
    pub fn spawn(
        &self,
        instance_id: u32,
        start: Start,
        first: bool,
    ) -> anyhow::Result<(Child, PathBuf)> {
        let log_path = self.log_of(instance_id, first);
        let log = std::fs::File::create(&log_path)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", log_path.display()))?;
        let mut command = Command::new(&self.binary);
        command.env_remove(voliro_runtime::realtime::PRIORITY_ENV);
        if let Some(priority) = self.realtime_priority {
            command.env(voliro_runtime::realtime::PRIORITY_ENV, priority.to_string());
        }
        // SAFETY: prctl is async-signal-safe and touches only the child being started.
        unsafe {
            use std::os::unix::process::CommandExt;
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        if let Some(cpu) = self.cpu {
            crate::placement::pin_to_cpu(&mut command, cpu);
        }
        command
            .arg("--config-dir")
            .arg(&self.config_dir)
            .args(&self.args)
            .args(["--instance-id", &instance_id.to_string()]);
        match start {
            Start::Fresh => {}
            Start::Resume => {
                command.arg("--resume");
            }
            Start::Standby => {
                command.arg("--standby");
            }
        }
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", self.binary.display()))?;
        Ok((child, log_path))
    }
}

/// A binary that can be started: it exists, is a file, and may be executed.
pub fn check_binary(path: &Path) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).map_err(|e| format!("binary {}: {e}", path.display()))?;
    if !meta.is_file() {
        return Err(format!("binary {}: not a file", path.display()));
    }
    if meta.permissions().mode() & 0o111 == 0 {
        return Err(format!("binary {}: not executable", path.display()));
    }
    Ok(())
}

/// How a process ended, for events and logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ending {
    /// Exit code, if it exited.
    pub code: Option<i32>,
    /// The signal that killed it, if one did.
    pub signal: Option<i32>,
}

impl Ending {
    pub fn of(status: &ExitStatus) -> Self {
        use std::os::unix::process::ExitStatusExt;
        Self {
            code: status.code(),
            signal: status.signal(),
        }
    }

    pub fn success(&self) -> bool {
        self.code == Some(0)
    }

    pub fn describe(&self) -> String {
        match (self.code, self.signal) {
            (Some(code), _) => format!("exit code {code}"),
            (None, Some(signal)) => format!("killed by signal {signal} ({})", signal_name(signal)),
            (None, None) => "ended".into(),
        }
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGINT => "SIGINT",
        libc::SIGBUS => "SIGBUS",
        _ => "other",
    }
}

/// Sends `signal` to `pid` (a child of ours that has not been reaped).
pub fn signal(pid: u32, signal: i32) {
    // SAFETY: kill(2) on a pid we spawned and have not reaped.
    unsafe { libc::kill(pid as i32, signal) };
}
