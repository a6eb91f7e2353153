//! Starting and stopping the stack's processes: one OS process per service, each its own binary.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// `config/stack.toml`: the process graph.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StackConfig {
    #[serde(rename = "process")]
    pub processes: Vec<ProcessConfig>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// The binary's name, which is also the node's and the process's name.
    pub name: String,
    pub trigger: String,
    #[serde(default)]
    pub reads: Vec<String>,
    pub publishes: Vec<String>,
    /// A hardware driver: started only when there is hardware to drive (`voliro sim
    /// --hardware emulated`, or the vehicle), never in plain simulation.
    #[serde(default)]
    pub only_with_hardware: bool,
    /// `SCHED_FIFO` priority (1–99) in real-time runs, passed as `VOLIRO_REALTIME_PRIORITY`
    /// (see `voliro_runtime::realtime`); none: normal scheduling. Lockstep runs ignore it.
    #[serde(default)]
    pub realtime_priority: Option<u8>,
}

impl StackConfig {
    /// The `SCHED_FIFO` priority of process `name`, if the graph gives it one.
    pub fn realtime_priority(&self, name: &str) -> Option<u8> {
        self.processes
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.realtime_priority)
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.processes.is_empty() {
            return Err("`process`: the stack has no processes".into());
        }
        for (i, p) in self.processes.iter().enumerate() {
            if self.processes[..i].iter().any(|q| q.name == p.name) {
                return Err(format!("`process[{i}].name` = {:?}: listed twice", p.name));
            }
            if let Some(priority) = p.realtime_priority.filter(|r| !(1..=99).contains(r)) {
                return Err(format!(
                    "`process[{i}].realtime_priority` = {priority}: must be 1..=99 (SCHED_FIFO)"
                ));
            }
        }
        Ok(())
    }
}

/// A started process, for the JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessInfo {
    pub name: String,
    pub pid: u32,
}

struct Managed {
    name: String,
    child: Child,
    exit: Option<ExitStatus>,
}

/// The running processes. Dropping it stops them all, so no run leaves orphans behind.
pub struct Stack {
    bin_dir: PathBuf,
    processes: Vec<Managed>,
}

impl Stack {
    pub fn new(bin_dir: &Path) -> Self {
        Self {
            bin_dir: bin_dir.to_path_buf(),
            processes: Vec::new(),
        }
    }

    /// Starts `name` with `args`, at `realtime_priority` if given; its stderr (its tracing log)
    /// goes to `log_file`.
    pub fn spawn(
        &mut self,
        name: &str,
        args: &[String],
        log_file: &Path,
        realtime_priority: Option<u8>,
    ) -> anyhow::Result<u32> {
        let binary = self.bin_dir.join(name);
        let log = std::fs::File::create(log_file)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", log_file.display()))?;
        let mut command = Command::new(&binary);
        command.env_remove(voliro_runtime::realtime::PRIORITY_ENV);
        if let Some(priority) = realtime_priority {
            command.env(voliro_runtime::realtime::PRIORITY_ENV, priority.to_string());
        }
        // If `voliro` itself dies (even by SIGKILL), the kernel sends each child SIGTERM, so a
        // killed run never leaves a stack flying on its own.
        // SAFETY: prctl is async-signal-safe and touches only the child being started.
        unsafe {
            use std::os::unix::process::CommandExt;
            command.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let child = command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", binary.display()))?;
        let pid = child.id();
        self.processes.push(Managed {
            name: name.into(),
            child,
            exit: None,
        });
        Ok(pid)
    }

    pub fn processes(&self) -> Vec<ProcessInfo> {
        self.processes
            .iter()
            .map(|p| ProcessInfo {
                name: p.name.clone(),
                pid: p.child.id(),
            })
            .collect()
    }

    /// Processes that have exited since the last call, with their status.
    pub fn newly_exited(&mut self) -> Vec<(String, ExitStatus)> {
        let mut exited = Vec::new();
        for p in &mut self.processes {
            if p.exit.is_none() {
                if let Ok(Some(status)) = p.child.try_wait() {
                    p.exit = Some(status);
                    exited.push((p.name.clone(), status));
                }
            }
        }
        exited
    }

    /// Sends SIGTERM to every running process (`last` only once the others have exited), waits
    /// up to `grace` in all, then SIGKILLs the rest.
    /// Returns each process's exit status (None if it had to be killed).
    pub fn stop_all(
        &mut self,
        grace: Duration,
        last: Option<&str>,
    ) -> Vec<(String, Option<ExitStatus>)> {
        let start = Instant::now();
        let is_last = |p: &Managed| Some(p.name.as_str()) == last;
        // The others first, each group given the rest of the grace period to exit.
        for stop_last in [false, true] {
            for p in self.processes.iter().filter(|p| is_last(p) == stop_last) {
                if p.exit.is_none() {
                    // SAFETY: kill(2) on a pid we spawned and have not reaped.
                    unsafe { libc::kill(p.child.id() as i32, libc::SIGTERM) };
                }
            }
            while start.elapsed() < grace {
                self.newly_exited();
                let group_done = self
                    .processes
                    .iter()
                    .filter(|p| is_last(p) == stop_last)
                    .all(|p| p.exit.is_some());
                if group_done {
                    break;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        self.processes
            .iter_mut()
            .map(|p| {
                if p.exit.is_none() {
                    tracing::warn!(process = %p.name, "did not stop on SIGTERM: killing it");
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                    (p.name.clone(), None)
                } else {
                    (p.name.clone(), p.exit)
                }
            })
            .collect()
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        if self.processes.iter().any(|p| p.exit.is_none()) {
            self.stop_all(Duration::from_secs(3), None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stack(extra: &str) -> Result<StackConfig, String> {
        let text = format!(
            "[[process]]\nname = \"estimator\"\ntrigger = \"sensors/imu\"\npublishes = []\n{extra}"
        );
        let config: StackConfig = toml::from_str(&text).map_err(|e| e.to_string())?;
        config.validate().map(|()| config)
    }

    #[test]
    fn a_realtime_priority_outside_sched_fifo_is_refused_by_name() {
        assert_eq!(stack("").unwrap().processes[0].realtime_priority, None);
        assert_eq!(
            stack("realtime_priority = 60").unwrap().processes[0].realtime_priority,
            Some(60)
        );
        for bad in ["0", "100"] {
            let e = stack(&format!("realtime_priority = {bad}")).unwrap_err();
            assert!(e.contains("process[0].realtime_priority"), "{e}");
        }
        // Not a u8 at all: the TOML parse names the key.
        assert!(stack("realtime_priority = -1")
            .unwrap_err()
            .contains("realtime_priority"));
    }

    #[test]
    fn the_shipped_stack_gives_every_process_a_priority_and_the_world_the_highest() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let text = std::fs::read_to_string(dir.join("stack.toml")).unwrap();
        let config: StackConfig = toml::from_str(&text).unwrap();
        config.validate().unwrap();
        let priority = |name: &str| {
            config
                .realtime_priority(name)
                .unwrap_or_else(|| panic!("{name} has no realtime_priority"))
        };
        for p in &config.processes {
            priority(&p.name);
        }
        assert!(priority("simulator") > priority("tilt-driver"));
        assert!(priority("tilt-driver") > priority("estimator"));
        assert!(priority("estimator") > priority("attitude-control"));
    }
}
