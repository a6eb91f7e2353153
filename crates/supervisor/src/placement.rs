//! Which CPUs a stack's processes run on.
//!
//! A lockstep step is one strictly sequential chain: the simulator wakes the estimator, which
//! wakes position control, and so on back to the simulator; no two stages ever have work at
//! the same time (the commander's parallel cycle is a few microseconds). On two CPUs the
//! scheduler still puts each woken stage on the idle one, and waking an idle CPU is what costs:
//! on the development VM a wake-up across CPUs took 20–40 µs (the halted vCPU's exit), one on
//! the waker's own CPU a few. So a lockstep stack runs all its processes on one CPU
//! (`[placement] lockstep = "one-cpu"` in stack.toml), and the CPU is the one that the fewest
//! other running stacks hold, so that simultaneous runs (tests, Monte-Carlo jobs) spread over
//! the machine. Where a process runs never changes what it computes: lockstep stays
//! bit-identical. BENCHMARKS.md has the figures.
//!
//! A claim is an exclusive `flock` on a slot file (`<dir>/cpu<N>.<slot>`); the kernel drops it
//! when its holder ends, however it ends, so a killed run never leaves a CPU claimed. Slots are
//! tried slot-major (slot 0 of every CPU, then slot 1, ...), which gives the least-held CPU.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

/// Where the processes of one kind of run may be placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// All on one CPU, claimed for the run (see the module's documentation).
    OneCpu,
    /// Wherever the scheduler puts them.
    Any,
}

impl Placement {
    /// As stack.toml and `--placement` spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::OneCpu => "one-cpu",
            Self::Any => "any",
        }
    }

    pub fn parse(text: &str) -> Result<Self, String> {
        match text {
            "one-cpu" => Ok(Self::OneCpu),
            "any" => Ok(Self::Any),
            other => Err(format!("placement `{other}`: must be `one-cpu` or `any`")),
        }
    }
}

/// `[placement]` of stack.toml.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacementConfig {
    /// Lockstep simulation: the chain is sequential, one CPU serves it best.
    #[serde(default = "one_cpu")]
    pub lockstep: Placement,
    /// Real time (`--realtime`, emulated hardware, the vehicle).
    #[serde(default = "any")]
    pub realtime: Placement,
}

fn one_cpu() -> Placement {
    Placement::OneCpu
}

fn any() -> Placement {
    Placement::Any
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            lockstep: one_cpu(),
            realtime: any(),
        }
    }
}

/// Slots per CPU: more simultaneous stacks than this per CPU run unplaced.
const SLOTS_PER_CPU: usize = 64;

/// A CPU held for one run; released when dropped (or when its holder dies).
#[derive(Debug)]
pub struct CpuClaim {
    cpu: usize,
    slot: usize,
    _lock: File,
}

impl CpuClaim {
    /// Claims the CPU, of those this process may run on, that the fewest running stacks hold.
    /// None when every slot is taken.
    pub fn least_held() -> std::io::Result<Option<Self>> {
        Self::least_held_in(&claims_dir(), &allowed_cpus()?)
    }

    pub fn least_held_in(dir: &Path, allowed: &[usize]) -> std::io::Result<Option<Self>> {
        std::fs::create_dir_all(dir)?;
        for slot in 0..SLOTS_PER_CPU {
            for &cpu in allowed {
                let file = std::fs::OpenOptions::new()
                    .create(true)
                    .truncate(false)
                    .write(true)
                    .open(dir.join(format!("cpu{cpu}.{slot}")))?;
                // SAFETY: flock on a descriptor this function owns.
                if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
                    return Ok(Some(Self {
                        cpu,
                        slot,
                        _lock: file,
                    }));
                }
                let error = std::io::Error::last_os_error();
                if error.raw_os_error() != Some(libc::EWOULDBLOCK) {
                    return Err(error);
                }
            }
        }
        Ok(None)
    }

    pub fn cpu(&self) -> usize {
        self.cpu
    }

    /// How many runs held this CPU before this one did.
    pub fn others_on_cpu(&self) -> usize {
        self.slot
    }
}

/// The claims' directory: on tmpfs, shared by every run on the machine.
pub fn claims_dir() -> PathBuf {
    PathBuf::from("/dev/shm/voliro_cpu_claims")
}

/// The CPUs this process may run on (its affinity mask: taskset, a cgroup's cpuset).
pub fn allowed_cpus() -> std::io::Result<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity fills it.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0
    {
        return Err(std::io::Error::last_os_error());
    }
    Ok((0..libc::CPU_SETSIZE as usize)
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect())
}

/// Makes the process that `command` starts run on `cpu` only (and every thread it starts).
pub fn pin_to_cpu(command: &mut Command, cpu: usize) {
    use std::os::unix::process::CommandExt;
    // SAFETY: sched_setaffinity is a plain system call, async-signal-safe, on the child only.
    unsafe {
        command.pre_exec(move || {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("voliro-placement-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn runs_spread_over_the_cpus_and_a_released_cpu_is_taken_again() {
        let dir = scratch("spread");
        let a = CpuClaim::least_held_in(&dir, &[2, 5]).unwrap().unwrap();
        let b = CpuClaim::least_held_in(&dir, &[2, 5]).unwrap().unwrap();
        let c = CpuClaim::least_held_in(&dir, &[2, 5]).unwrap().unwrap();
        assert_eq!((a.cpu(), b.cpu(), c.cpu()), (2, 5, 2));
        assert_eq!(
            (a.others_on_cpu(), b.others_on_cpu(), c.others_on_cpu()),
            (0, 0, 1)
        );
        drop(b);
        let d = CpuClaim::least_held_in(&dir, &[2, 5]).unwrap().unwrap();
        assert_eq!((d.cpu(), d.others_on_cpu()), (5, 0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_claim_ends_with_the_process_that_holds_it() {
        use std::io::BufRead;
        let dir = scratch("death");
        std::fs::create_dir_all(&dir).unwrap();
        // Another process (one we did not write) holds slot 0 of CPU 0 ...
        let mut holder = Command::new("python3")
            .arg("-c")
            .arg(
                "import fcntl, sys, time\n\
                 f = open(sys.argv[1], 'a')\n\
                 fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\n\
                 print('held', flush=True)\n\
                 time.sleep(60)",
            )
            .arg(dir.join("cpu0.0"))
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("python3");
        let mut line = String::new();
        std::io::BufReader::new(holder.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(line.trim(), "held");
        let second = CpuClaim::least_held_in(&dir, &[0]).unwrap().unwrap();
        assert_eq!(second.others_on_cpu(), 1);
        // ... and is killed: the kernel drops its lock, the slot is free again.
        holder.kill().unwrap();
        holder.wait().unwrap();
        let third = CpuClaim::least_held_in(&dir, &[0]).unwrap().unwrap();
        assert_eq!((third.cpu(), third.others_on_cpu()), (0, 0));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_pinned_child_runs_on_its_cpu_only() {
        let cpu = *allowed_cpus().unwrap().last().unwrap();
        let mut command = Command::new("sh");
        command.args(["-c", "grep Cpus_allowed_list /proc/self/status"]);
        pin_to_cpu(&mut command, cpu);
        let out = command.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            text.split_whitespace().last(),
            Some(cpu.to_string().as_str()),
            "{text}"
        );
    }

    #[test]
    fn placements_parse_by_name() {
        assert_eq!(Placement::parse("one-cpu"), Ok(Placement::OneCpu));
        assert_eq!(Placement::parse("any"), Ok(Placement::Any));
        assert!(Placement::parse("fast").unwrap_err().contains("`fast`"));
    }
}
