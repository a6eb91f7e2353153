//! The wake-up of a topic: a futex in shared memory beside iceoryx2's data.
//!
//! iceoryx2 0.10 wakes a listener through its event service, which in the `ipc` service type is
//! a Unix datagram socket per listener (`UnixDatagramShmCountingBitSet`, not configurable
//! through the public API): one `sendto` per listener per notification, and a timed wait of
//! about seven syscalls. Every listener gets a token whether it sleeps or not, so a listener
//! that is rarely waited on holds stale tokens. The doorbell is the floor instead: one 64-byte
//! shared page per topic, holding a sequence number (the futex word) and the number of
//! processes sleeping on it.
//! - Ringing increments the sequence and, only if someone sleeps, makes one `FUTEX_WAKE`: no
//!   syscall at all while nobody waits, one for all sleepers otherwise.
//! - Waiting is one `FUTEX_WAIT` on the sequence the sleeper last saw: if the topic rang since,
//!   the kernel returns at once. There are no tokens to go stale.
//!
//! The message data stays on iceoryx2; only the wake-up moves. `VOLIRO_WAKEUP=iceoryx2`
//! selects iceoryx2's event service instead, `iceoryx2-eager` the stack's wake-up before the
//! doorbell (the whole stack must agree: the supervisor's children inherit it), for
//! comparison.
//!
//! Correctness (no lost wake-up): the ringer does `seq += 1` then reads `sleepers`; the sleeper
//! does `sleepers += 1` then `FUTEX_WAIT(seq == seen)`, both sequentially consistent. Either the
//! ringer's read sees the sleeper (and wakes it), or the sleeper's futex sees the new sequence
//! (and does not sleep). A process killed while asleep leaves `sleepers` one too high: its
//! ringers then make a needless `FUTEX_WAKE`, nothing worse.
//!
//! Files: `/dev/shm/voliro_bell_<service name, '/' → '_'>`, owner-only like iceoryx2's. The
//! last process to close a bell removes it; a process killed leaves it for the next run of the
//! same namespace to reuse.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::Duration;

/// The environment variable selecting the wake-up mechanism.
pub const MECHANISM_ENV: &str = "VOLIRO_WAKEUP";

/// How the ports wake a sleeping subscriber.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mechanism {
    /// The futex doorbell (the default).
    Futex,
    /// iceoryx2's event service (Unix datagram sockets underneath), a listener created at a
    /// port's first wait.
    Iceoryx2Event,
    /// iceoryx2's event service with a listener on every waking subscriber from the start:
    /// the stack's wake-up before the doorbell, kept to measure against.
    Iceoryx2Eager,
}

impl Mechanism {
    pub fn name(self) -> &'static str {
        match self {
            Mechanism::Futex => "futex",
            Mechanism::Iceoryx2Event => "iceoryx2",
            Mechanism::Iceoryx2Eager => "iceoryx2-eager",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "futex" => Some(Mechanism::Futex),
            "iceoryx2" => Some(Mechanism::Iceoryx2Event),
            "iceoryx2-eager" => Some(Mechanism::Iceoryx2Eager),
            _ => None,
        }
    }
}

/// The mechanism of this process, from `VOLIRO_WAKEUP` (read once).
pub fn mechanism() -> Mechanism {
    static CHOSEN: OnceLock<Mechanism> = OnceLock::new();
    *CHOSEN.get_or_init(|| match std::env::var(MECHANISM_ENV) {
        Err(_) => Mechanism::Futex,
        Ok(text) => Mechanism::parse(&text).unwrap_or_else(|| {
            tracing::error!(
                value = %text,
                "{MECHANISM_ENV} must be `futex`, `iceoryx2` or `iceoryx2-eager`; using futex"
            );
            Mechanism::Futex
        }),
    })
}

/// The shared part of a bell.
#[repr(C, align(64))]
struct Shared {
    /// The futex word: incremented by every ring.
    seq: AtomicU32,
    /// Processes (threads) sleeping on `seq` right now.
    sleepers: AtomicU32,
    /// Processes that have the bell open (the last one out removes the file).
    users: AtomicU32,
    /// Used only on a process's fence page (`crate::fence`): who holds control, and in which
    /// epoch. A page of shared memory that outlives any one instance is what a fence needs too,
    /// so it shares the bell's mapping, locking and clean-up.
    fence: AtomicU64,
    /// Fence page: the holder's process (pid, and its start time since boot in clock ticks,
    /// so that a reused pid is not taken for it).
    fence_pid: AtomicU32,
    fence_pid_start: AtomicU64,
}

const SIZE: usize = std::mem::size_of::<Shared>();

/// One topic's doorbell, mapped into this process.
pub struct Doorbell {
    shared: *const Shared,
    file: File,
    path: std::path::PathBuf,
    /// A page whose content must outlive every user (a fence): never removed on close, only
    /// with its namespace.
    persistent: bool,
}

// The mapping is shared memory used only through atomics.
unsafe impl Send for Doorbell {}

/// What a wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woke {
    /// The bell rang since `seen` (before or during the wait).
    Rang { slept: bool },
    /// The timeout ran out, or a signal interrupted the wait.
    TimedOut,
}

/// The bell file's name for a service name (or the prefix of a namespace's).
pub(crate) fn file_name(service: &str) -> String {
    let name: String = service
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("voliro_bell_{name}")
}

/// Removes every bell of bus namespace `namespace`, once no process of it runs any more: a
/// process killed cannot remove the bells it was the last to hold. Returns how many went.
pub fn remove_namespace_bells(namespace: &str) -> usize {
    let prefix = file_name(&format!(
        "voliro/v{}/{namespace}/",
        voliro_interfaces::INTERFACE_VERSION
    ));
    let Ok(entries) = std::fs::read_dir("/dev/shm") else {
        return 0;
    };
    entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .filter(|e| std::fs::remove_file(e.path()).is_ok())
        .count()
}

impl Doorbell {
    /// Opens (or creates) the bell of iceoryx2 service `service`.
    pub fn open(service: &str) -> std::io::Result<Self> {
        Self::open_page(service, false)
    }

    /// Opens (or creates) a page that stays when its last user closes it (`crate::fence`).
    pub(crate) fn open_persistent(service: &str) -> std::io::Result<Self> {
        Self::open_page(service, true)
    }

    fn open_page(service: &str, persistent: bool) -> std::io::Result<Self> {
        let path = std::path::PathBuf::from(format!("/dev/shm/{}", file_name(service)));
        loop {
            use std::os::unix::fs::OpenOptionsExt;
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .open(&path)?;
            lock(&file)?;
            // A closer may have removed the file between our open and our lock: start over on
            // the file that is (or will be) at the path.
            let still_linked = std::fs::metadata(&path).is_ok_and(|linked| {
                use std::os::unix::fs::MetadataExt;
                file.metadata().is_ok_and(|ours| ours.ino() == linked.ino())
            });
            if !still_linked {
                continue;
            }
            if file.metadata()?.len() < SIZE as u64 {
                // Extending zero-fills: a new bell starts at sequence 0 with no sleepers.
                file.set_len(SIZE as u64)?;
            }
            // SAFETY: a shared mapping of SIZE bytes of a file that is at least that long.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    SIZE,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    file.as_raw_fd(),
                    0,
                )
            };
            if ptr == libc::MAP_FAILED {
                let error = std::io::Error::last_os_error();
                unlock(&file);
                return Err(error);
            }
            let bell = Self {
                shared: ptr as *const Shared,
                file,
                path,
                persistent,
            };
            bell.shared().users.fetch_add(1, Ordering::SeqCst);
            unlock(&bell.file);
            return Ok(bell);
        }
    }

    fn shared(&self) -> &Shared {
        // SAFETY: mapped for the life of self; only atomics are accessed.
        unsafe { &*self.shared }
    }

    /// The fence word of a fence page (`crate::fence`).
    pub(crate) fn fence_word(&self) -> &AtomicU64 {
        &self.shared().fence
    }

    /// The holder's process on a fence page: its pid and start time.
    pub(crate) fn fence_process(&self) -> (&AtomicU32, &AtomicU64) {
        let shared = self.shared();
        (&shared.fence_pid, &shared.fence_pid_start)
    }

    /// The sequence now: read it before looking for data, wait on it after finding none.
    pub fn seq(&self) -> u32 {
        self.shared().seq.load(Ordering::SeqCst)
    }

    /// Rings: returns how many processes were asleep on it (0: no syscall was made).
    pub fn ring(&self) -> u32 {
        let shared = self.shared();
        shared.seq.fetch_add(1, Ordering::SeqCst);
        let sleepers = shared.sleepers.load(Ordering::SeqCst);
        if sleepers > 0 {
            // SAFETY: a futex word in shared memory; FUTEX_WAKE touches nothing else.
            unsafe {
                libc::syscall(
                    libc::SYS_futex,
                    &shared.seq as *const AtomicU32,
                    libc::FUTEX_WAKE,
                    i32::MAX,
                    std::ptr::null::<libc::timespec>(),
                );
            }
        }
        sleepers
    }

    /// Sleeps until the bell rings after `seen` (at once if it has already) or `timeout`.
    pub fn wait(&self, seen: u32, timeout: Duration) -> Woke {
        let shared = self.shared();
        if shared.seq.load(Ordering::SeqCst) != seen {
            return Woke::Rang { slept: false };
        }
        shared.sleepers.fetch_add(1, Ordering::SeqCst);
        let timespec = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: a futex word in shared memory, a relative timeout. Not FUTEX_PRIVATE: the
        // ringers are other processes.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                &shared.seq as *const AtomicU32,
                libc::FUTEX_WAIT,
                seen,
                &timespec as *const libc::timespec,
            );
        }
        shared.sleepers.fetch_sub(1, Ordering::SeqCst);
        if shared.seq.load(Ordering::SeqCst) != seen {
            Woke::Rang { slept: true }
        } else {
            Woke::TimedOut
        }
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        let locked = lock(&self.file).is_ok();
        let last = self.shared().users.fetch_sub(1, Ordering::SeqCst) == 1;
        if locked && last && !self.persistent {
            let _ = std::fs::remove_file(&self.path);
        }
        // SAFETY: the mapping made in `open`, unused from here on.
        unsafe {
            libc::munmap(self.shared as *mut libc::c_void, SIZE);
        }
        if locked {
            unlock(&self.file);
        }
    }
}

fn lock(file: &File) -> std::io::Result<()> {
    // SAFETY: flock on an open descriptor.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn unlock(file: &File) {
    // SAFETY: flock on an open descriptor.
    unsafe {
        libc::flock(file.as_raw_fd(), libc::LOCK_UN);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn unique(name: &str) -> String {
        format!("test/{}/{name}/{:?}", std::process::id(), Instant::now())
    }

    /// A process killed holding a bell leaves its file; the run's end removes its namespace's
    /// bells, and only those.
    #[test]
    fn the_bells_a_killed_process_left_are_removed_with_its_namespace_only() {
        let version = voliro_interfaces::INTERFACE_VERSION;
        let namespace = format!("belltest{}", std::process::id());
        let ours = format!("voliro/v{version}/{namespace}/sensors/imu");
        let other = format!("voliro/v{version}/{namespace}x/sensors/imu");
        let killed = Doorbell::open(&ours).unwrap();
        let path = killed.path.clone();
        // As a SIGKILL would: nothing runs Drop.
        std::mem::forget(killed);
        let alive = Doorbell::open(&other).unwrap();
        assert!(path.exists());
        assert_eq!(remove_namespace_bells(&namespace), 1);
        assert!(!path.exists());
        assert!(alive.path.exists(), "another namespace's bell stays");
    }

    #[test]
    fn a_ring_before_the_wait_returns_at_once_without_sleeping() {
        let bell = Doorbell::open(&unique("before")).unwrap();
        let seen = bell.seq();
        assert_eq!(bell.ring(), 0, "nobody sleeps: no wake-up call");
        assert_eq!(
            bell.wait(seen, Duration::from_secs(5)),
            Woke::Rang { slept: false }
        );
    }

    #[test]
    fn a_ring_from_another_handle_wakes_a_sleeper() {
        let name = unique("sleeper");
        let sleeper = Doorbell::open(&name).unwrap();
        let seen = sleeper.seq();
        let ringer = std::thread::spawn(move || {
            let bell = Doorbell::open(&name).unwrap();
            // Ring until someone was asleep to hear it.
            while bell.ring() == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        let mut woke = sleeper.wait(seen, Duration::from_secs(10));
        while woke == (Woke::Rang { slept: false }) {
            woke = sleeper.wait(sleeper.seq(), Duration::from_secs(10));
        }
        ringer.join().unwrap();
        assert_eq!(woke, Woke::Rang { slept: true });
    }

    #[test]
    fn a_wait_without_a_ring_times_out() {
        let bell = Doorbell::open(&unique("silent")).unwrap();
        assert_eq!(
            bell.wait(bell.seq(), Duration::from_millis(5)),
            Woke::TimedOut
        );
    }

    #[test]
    fn the_last_handle_removes_the_file_and_a_shared_one_keeps_it() {
        let name = unique("files");
        let first = Doorbell::open(&name).unwrap();
        let second = Doorbell::open(&name).unwrap();
        let path = first.path.clone();
        first.ring();
        assert_eq!(second.seq(), 1, "both handles map the same word");
        drop(first);
        assert!(path.exists(), "still open by the second handle");
        drop(second);
        assert!(!path.exists(), "the last one out removes it");
    }
}
