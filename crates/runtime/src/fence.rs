//! The fence of a swappable process: which of its instances holds control, and in which epoch.
//!
//! A hot-swap has two instances of one process, and both can believe they hold control: the old
//! one takes control back when the replacement is late to take over, and the replacement, late,
//! takes over anyway. The handover messages cannot settle that; one word of shared memory can.
//! The word holds `(epoch << 32) | instance id` of the holder, and every change is one
//! compare-and-swap that raises the epoch:
//! - a start or restart claims control outright (the instance before it is dead, or a stray one
//!   that must stop);
//! - a takeover succeeds only from the instance that released control;
//! - a reclaim succeeds only while the releasing instance still holds it.
//!
//! So a reclaim and a takeover can never both win. A start does not displace a holder whose
//! process still runs (a second instance started by hand beside a flying one): it waits a
//! second for that process to end (a restart right after a kill), then refuses to start. The winner stamps its epoch on every output
//! (`Header::epoch`); consumers take the newest epoch only (`ports::Subscriber`); the loser sees
//! the word move and stops. The page is `/dev/shm/voliro_bell_<state service>_fence`, cleaned
//! up with the namespace's bells; it outlives every instance, so epochs only grow within a run.

use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crate::doorbell::Doorbell;

/// Who holds control: the epoch, and the instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Holder {
    pub epoch: u32,
    pub instance_id: u32,
}

impl Holder {
    fn word(self) -> u64 {
        (self.epoch as u64) << 32 | self.instance_id as u64
    }

    fn of(word: u64) -> Self {
        Self {
            epoch: (word >> 32) as u32,
            instance_id: word as u32,
        }
    }
}

/// A holder that still runs, which a start does not displace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LiveHolder {
    pub holder: Holder,
    pub pid: u32,
}

/// How long a start waits for a live holder to end (a restart right after a kill) before it
/// refuses.
const LIVE_HOLDER_WAIT: Duration = Duration::from_secs(1);

/// The start time of process `pid` since boot, in clock ticks (`/proc/<pid>/stat` field 22),
/// if it runs; a zombie, dead but not yet reaped, does not run.
fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The fields after the parenthesised command name: state is the first (field 3).
    let (_, rest) = stat.rsplit_once(')')?;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    if matches!(fields.first(), Some(&"Z") | Some(&"X")) {
        return None;
    }
    fields.get(19)?.parse().ok()
}

/// Whether process `pid` still runs (a zombie does not).
pub(crate) fn process_alive(pid: u32) -> bool {
    start_time(pid).is_some()
}

/// One process's fence, as one of its instances sees it.
pub struct Fence {
    page: Doorbell,
    me: u32,
}

impl Fence {
    /// The fence of the process whose handover state goes to iceoryx2 service `state_service`.
    pub fn open(state_service: &str, instance_id: u32) -> std::io::Result<Self> {
        Ok(Self {
            page: Doorbell::open_persistent(&format!("{state_service}/fence"))?,
            me: instance_id,
        })
    }

    pub fn holder(&self) -> Holder {
        Holder::of(self.page.fence_word().load(Ordering::SeqCst))
    }

    /// Whether this instance holds control in `epoch`.
    pub fn holds(&self, epoch: u32) -> bool {
        self.holder()
            == Holder {
                epoch,
                instance_id: self.me,
            }
    }

    /// Moves control to this instance in the next epoch, if `allowed` says so of the holder now.
    fn advance(&self, allowed: impl Fn(Holder) -> bool) -> Result<u32, Holder> {
        let word = self.page.fence_word();
        let mut current = word.load(Ordering::SeqCst);
        loop {
            let holder = Holder::of(current);
            if !allowed(holder) {
                return Err(holder);
            }
            let next = Holder {
                epoch: holder.epoch.wrapping_add(1),
                instance_id: self.me,
            };
            match word.compare_exchange(current, next.word(), Ordering::SeqCst, Ordering::SeqCst) {
                Ok(_) => {
                    let me = std::process::id();
                    let (pid, start) = self.page.fence_process();
                    start.store(start_time(me).unwrap_or(0), Ordering::SeqCst);
                    pid.store(me, Ordering::SeqCst);
                    return Ok(next.epoch);
                }
                Err(now) => current = now,
            }
        }
    }

    /// The holder's process, if it is another one and still runs.
    fn live_holder(&self) -> Option<LiveHolder> {
        let (pid, start) = self.page.fence_process();
        let (pid, start) = (pid.load(Ordering::SeqCst), start.load(Ordering::SeqCst));
        let holder = self.holder();
        let other = pid != 0 && pid != std::process::id() && holder.instance_id != self.me;
        (other && start_time(pid) == Some(start)).then_some(LiveHolder { holder, pid })
    }

    /// A start or restart: control, unless another process holds it and still runs after
    /// [`LIVE_HOLDER_WAIT`]. Returns this instance's epoch.
    pub fn claim(&self) -> Result<u32, LiveHolder> {
        let started = Instant::now();
        while let Some(live) = self.live_holder() {
            if started.elapsed() >= LIVE_HOLDER_WAIT {
                return Err(live);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(self.advance(|_| true).expect("a claim is always allowed"))
    }

    /// A takeover: control from `from`, only if it still holds it (in the epoch it released).
    pub fn take_from(&self, from: Holder) -> Result<u32, Holder> {
        self.advance(|h| h == from && from.instance_id != self.me)
    }

    /// A reclaim: control kept in a new epoch, only if this instance still holds `epoch`.
    pub fn reclaim(&self, epoch: u32) -> Result<u32, Holder> {
        let me = self.me;
        self.advance(|h| h.epoch == epoch && h.instance_id == me)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn remove(name: &str) {
        let file = crate::doorbell::file_name(&format!("{name}/fence"));
        let _ = std::fs::remove_file(format!("/dev/shm/{file}"));
    }

    fn service(tag: &str) -> String {
        format!("voliro/test/fence-{tag}-{}/state", std::process::id())
    }

    #[test]
    fn a_reclaim_and_a_takeover_never_both_win() {
        let name = service("race");
        let old = Fence::open(&name, 1).unwrap();
        let new = Fence::open(&name, 2).unwrap();
        let epoch = old.claim().unwrap();
        assert!(old.holds(epoch));
        // The replacement takes over first: the old instance's reclaim fails, and it sees why.
        let released = old.holder();
        let taken = new.take_from(released).unwrap();
        assert!(taken > epoch && new.holds(taken) && !old.holds(epoch));
        assert_eq!(
            old.reclaim(epoch),
            Err(Holder {
                epoch: taken,
                instance_id: 2
            })
        );
        // The other order: the old instance reclaims first; the takeover from it then fails.
        let third = Fence::open(&name, 3).unwrap();
        let back = new.reclaim(taken).unwrap();
        assert!(back > taken);
        let kept = new.reclaim(back).unwrap();
        let stale = Holder {
            epoch: taken,
            instance_id: 2,
        };
        assert_eq!(third.take_from(stale), Err(new.holder()));
        assert!(new.holds(kept));
        drop((old, new, third));
        remove(&name);
    }

    #[test]
    fn racing_threads_agree_on_one_winner() {
        for round in 0..200 {
            let name = service(&format!("threads{round}"));
            let old = Fence::open(&name, 10).unwrap();
            let epoch = old.claim().unwrap();
            let new = Fence::open(&name, 11).unwrap();
            let released = old.holder();
            let taker = std::thread::spawn(move || new.take_from(released).is_ok());
            let reclaimed = old.reclaim(epoch).is_ok();
            let took = taker.join().unwrap();
            assert!(
                reclaimed ^ took,
                "round {round}: reclaim {reclaimed}, takeover {took}"
            );
            remove(&name);
        }
    }

    #[test]
    fn a_start_does_not_displace_a_holder_whose_process_runs() {
        let name = service("live");
        let ours = Fence::open(&name, 1).unwrap();
        let epoch = ours.claim().unwrap();
        // Another process holds control: this test's parent (it runs), then a pid that does
        // not exist (a holder that died).
        let parent = std::os::unix::process::parent_id();
        let (pid, start) = ours.page.fence_process();
        pid.store(parent, Ordering::SeqCst);
        start.store(start_time(parent).unwrap(), Ordering::SeqCst);
        let second = Fence::open(&name, 2).unwrap();
        let refused = second.claim().unwrap_err();
        assert_eq!((refused.pid, refused.holder.epoch), (parent, epoch));
        // The same pid with another start time is a reused pid: not the holder.
        start.store(1, Ordering::SeqCst);
        assert!(second.claim().is_ok());
        drop((ours, second));
        remove(&name);
    }

    #[test]
    fn a_restart_claims_a_newer_epoch_than_any_before() {
        let name = service("restart");
        let first = Fence::open(&name, 5).unwrap();
        let a = first.claim().unwrap();
        drop(first);
        let second = Fence::open(&name, 6).unwrap();
        let b = second.claim().unwrap();
        assert!(b > a, "epoch {b} after {a}");
        drop(second);
        remove(&name);
    }
}
