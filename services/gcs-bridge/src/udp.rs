//! The ground link's socket side, apart from the paced loop: a receive thread that queues
//! datagrams with their arrival (bounded: the excess is dropped and counted, never parsed),
//! the kernel's own drops on the socket, and the stack clock read off the IMU stream.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use voliro_runtime::prelude::monotonic_ns;

/// The longest datagram the bridge reads, bytes: a ground station or a relay sends one frame a
/// datagram (a MAVLink 2 frame is at most 280 bytes). A longer one is dropped and counted
/// unread, so that one cycle's work is bounded by `max_datagrams_per_cycle` × this.
pub const MAX_DATAGRAM_BYTES: usize = 1024;

/// How often the kernel's drops on the socket are read, Hz.
pub const SOCKET_DROPS_HZ: f64 = 4.0;

/// The receive thread reads at most this many cycles' worth of datagrams a cycle period and then
/// sleeps out the period: its work is bounded, so that at its real-time priority a flood cannot
/// take a core (it would starve the bridge's own loop, at the same priority, and every process
/// below it). The rest waits in the socket's buffer, and what the kernel drops there is counted
/// too (`socket_drops`).
pub const RECEIVE_BUDGET_CYCLES: usize = 4;

#[derive(Debug, Clone, Copy)]
pub struct ReadBudget {
    pub datagrams: usize,
    pub period: Duration,
}

/// What the receive thread dropped, for the loop to report.
#[derive(Default)]
pub struct LinkDrops {
    pub queue_full: AtomicU64,
    pub oversized: AtomicU64,
}

/// The socket's inode, to find its line in /proc/net/udp (0: unknown).
pub fn socket_inode(socket: &UdpSocket) -> u64 {
    use std::os::fd::AsRawFd;
    let mut stat: libc::stat = unsafe { std::mem::zeroed() };
    // SAFETY: fstat on an open descriptor writes only into `stat`.
    if unsafe { libc::fstat(socket.as_raw_fd(), &mut stat) } == 0 {
        stat.st_ino
    } else {
        0
    }
}

/// Datagrams the kernel dropped on the socket with `inode` (its receive buffer full): the
/// `drops` column of /proc/net/udp or udp6. None if it cannot be read.
pub fn socket_drops(inode: u64) -> Option<u64> {
    if inode == 0 {
        return None;
    }
    ["/proc/net/udp", "/proc/net/udp6"].iter().find_map(|path| {
        let table = std::fs::read_to_string(path).ok()?;
        table.lines().skip(1).find_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            (fields.get(9)?.parse::<u64>().ok()? == inode)
                .then(|| fields.last()?.parse::<u64>().ok())
                .flatten()
        })
    })
}

/// Reads datagrams until `stop` and queues them with their arrival; a full queue drops and
/// counts. Nothing here parses: the bounded work is the paced loop's.
pub fn receive_loop(
    socket: UdpSocket,
    queue: &mpsc::SyncSender<(u64, Vec<u8>)>,
    stop: &AtomicBool,
    dropped: &LinkDrops,
    budget: ReadBudget,
) {
    let mut buf = vec![0u8; 65_536];
    let mut period_start = std::time::Instant::now();
    let mut read_this_period = 0usize;
    while !stop.load(Ordering::Relaxed) {
        if read_this_period >= budget.datagrams {
            let elapsed = period_start.elapsed();
            if elapsed < budget.period {
                std::thread::sleep(budget.period - elapsed);
            }
            period_start = std::time::Instant::now();
            read_this_period = 0;
        }
        let received = socket.recv_from(&mut buf);
        if received.is_ok() {
            read_this_period += 1;
        }
        match received {
            Ok((len, _from)) if len > MAX_DATAGRAM_BYTES => {
                dropped.oversized.fetch_add(1, Ordering::Relaxed);
            }
            Ok((len, _from)) => {
                let item = (monotonic_ns(), buf[..len].to_vec());
                if let Err(mpsc::TrySendError::Full(_)) = queue.try_send(item) {
                    dropped.queue_full.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => {
                tracing::warn!(error = %e, "reading the ground link failed");
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

/// The stack clock from the wall clock: the offset of the IMU samples' publication stamps
/// from CLOCK_MONOTONIC when the bridge reads them. The least delayed sample of each cycle
/// gives the largest (stamp − now); the bridge reads several per 4 ms cycle, so the offset is
/// within a few ms (0 on the vehicle, where the stack clock is CLOCK_MONOTONIC).
#[derive(Debug, Default, Clone, Copy)]
pub struct StackClock {
    offset_ns: i64,
    cycle_best_ns: Option<i64>,
}

impl StackClock {
    pub fn observe(&mut self, stamp_ns: u64, monotonic_ns: u64) {
        let offset = stamp_ns as i64 - monotonic_ns as i64;
        self.cycle_best_ns = Some(self.cycle_best_ns.map_or(offset, |b| b.max(offset)));
    }

    /// `monotonic_ns` on the stack clock, with the newest cycle's samples taken into account.
    pub fn stack_time(&mut self, monotonic_ns: u64) -> u64 {
        if let Some(best) = self.cycle_best_ns.take() {
            self.offset_ns = best;
        }
        (monotonic_ns as i64 + self.offset_ns).max(0) as u64
    }
}
