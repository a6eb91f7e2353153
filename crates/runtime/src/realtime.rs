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
