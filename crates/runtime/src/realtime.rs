//! Real-time scheduling of a service: `SCHED_FIFO` at the priority its launcher asks for, as
//! PX4 runs its modules on Linux. A flight stack that shares the computer with anything else
//! (a logger, a compiler, a camera pipeline) must not wait behind it: under `SCHED_OTHER` a
//! busy neighbour delays a wake-up by tens of milliseconds, longer than a drive's reply margin.
//!
//! The priority comes from the environment (`VOLIRO_REALTIME_PRIORITY`, 1–99), which `voliro sim`
//! sets from `config/stack.toml` in real-time runs only (lockstep needs no priority: load changes
//! its speed, never its result), and which a systemd unit would replace with
//! `CPUSchedulingPolicy=fifo`. It is applied before the service starts any thread, so every
//! thread inherits it. Without the right (CAP_SYS_NICE or RLIMIT_RTPRIO) the service warns and
//! runs at normal priority.

/// The variable a launcher sets.
pub const PRIORITY_ENV: &str = "VOLIRO_REALTIME_PRIORITY";

/// Whether this process runs `SCHED_FIFO`, by [`apply_from_env`] or by its systemd unit's
/// `CPUSchedulingPolicy=fifo`: a real-time process also locks its memory before its loop
/// ([`lock_memory`]).
pub fn granted() -> bool {
    // SAFETY: a plain system call on the calling thread.
    unsafe { libc::sched_getscheduler(0) == libc::SCHED_FIFO }
}

/// How much of the stack a real-time loop touches up front, so that its first deep call does
/// not page-fault mid-cycle.
const PREFAULT_STACK_BYTES: usize = 256 * 1024;

/// A real-time process, once its ports are open and before its first cycle: every page it has
/// mapped (code, heap, the iceoryx2 segments of its ports) is made resident and locked
/// (`mlockall(MCL_CURRENT)`), and the first 256 KiB of its stack is touched. A page fault in
/// the loop is a disk read or a zeroing at the worst moment; under memory pressure a page
/// of the loop's code can be evicted. MCL_FUTURE is not asked for: a mapping made later (a
/// port opened late, a peer's segment) would then fail outright under RLIMIT_MEMLOCK instead
/// of only faulting once. Returns the resident size locked, bytes; an error is the kernel's
/// refusal (RLIMIT_MEMLOCK, no CAP_IPC_LOCK), which the caller reports and survives.
pub fn lock_memory() -> std::io::Result<u64> {
    prefault_stack();
    // SAFETY: mlockall has no memory-safety preconditions.
    if unsafe { libc::mlockall(libc::MCL_CURRENT) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let status = std::fs::read_to_string("/proc/self/status")?;
    let locked_kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmLck:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .unwrap_or(0);
    Ok(locked_kb * 1024)
}

#[inline(never)]
fn prefault_stack() {
    let mut touched = [0u8; PREFAULT_STACK_BYTES];
    for page in touched.chunks_mut(4096) {
        page[0] = 1;
    }
    std::hint::black_box(&touched);
}

/// What [`apply_from_env`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Scheduling {
    /// No priority asked for.
    Normal,
    /// `SCHED_FIFO` at this priority.
    Fifo(i32),
    /// Asked for, not granted: running at normal priority, for this reason.
    Refused(String),
}

/// Applies the priority in [`PRIORITY_ENV`] to the calling thread (call it first in `main`).
pub fn apply_from_env() -> Scheduling {
    match std::env::var(PRIORITY_ENV) {
        Err(_) => Scheduling::Normal,
        Ok(text) => apply(&text),
    }
}

/// Applies `text` (a priority 1–99) as `SCHED_FIFO` to the calling thread.
pub fn apply(text: &str) -> Scheduling {
    let priority = match text.trim().parse::<i32>() {
        Ok(p) if (1..=99).contains(&p) => p,
        _ => {
            return Scheduling::Refused(format!("{PRIORITY_ENV}={text:?} is not a priority 1..=99"))
        }
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a plain system call on the calling thread (pid 0) with a valid parameter.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Scheduling::Fifo(priority)
    } else {
        Scheduling::Refused(format!(
            "SCHED_FIFO {priority}: {}",
            std::io::Error::last_os_error()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calling thread's scheduling policy and priority.
    fn current() -> (i32, i32) {
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: plain system calls on the calling thread with a valid out-pointer.
        let policy = unsafe { libc::sched_getscheduler(0) };
        unsafe { libc::sched_getparam(0, &mut param) };
        (policy, param.sched_priority)
    }

    #[test]
    fn a_malformed_priority_is_refused_with_the_reason_and_changes_nothing() {
        let before = current();
        for bad in ["", "high", "0", "100", "-5", "50.5"] {
            match apply(bad) {
                Scheduling::Refused(reason) => assert!(reason.contains(PRIORITY_ENV), "{reason}"),
                other => panic!("{bad:?}: {other:?}"),
            }
            assert_eq!(current(), before);
        }
    }

    #[test]
    fn a_valid_priority_is_granted_or_refused_by_the_kernel_never_ignored() {
        // On a thread of its own, so that the test harness keeps its scheduling.
        std::thread::spawn(|| match apply("10") {
            Scheduling::Fifo(10) => assert_eq!(current(), (libc::SCHED_FIFO, 10)),
            Scheduling::Refused(reason) => {
                assert!(reason.contains("SCHED_FIFO 10"), "{reason}");
                assert_eq!(current().0, libc::SCHED_OTHER);
            }
            other => panic!("{other:?}"),
        })
        .join()
        .unwrap();
    }
}
