//! CPU time and resident memory of running processes, from `/proc`.

use std::collections::BTreeMap;

use serde::Serialize;

/// Clock ticks per second of `/proc/<pid>/stat`'s times.
fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 {
        ticks as f64
    } else {
        100.0
    }
}

/// One reading of one process.
#[derive(Debug, Clone, Copy)]
pub struct Reading {
    /// User + system CPU time so far, s.
    pub cpu_s: f64,
    pub rss_kb: u64,
}

/// The command name (`comm`) and parent of `pid`, and its reading; None once it is gone.
pub fn read(pid: u32) -> Option<(String, u32, Reading)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // `pid (comm) state ppid …`: comm may hold spaces, so split at the last ')'.
    let open = stat.find('(')?;
    let close = stat.rfind(')')?;
    let comm = stat[open + 1..close].to_string();
    let fields: Vec<&str> = stat[close + 2..].split_whitespace().collect();
    // After comm: state(0) ppid(1) … utime(11) stime(12).
    let ppid = fields.get(1)?.parse().ok()?;
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss_kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    Some((
        comm,
        ppid,
        Reading {
            cpu_s: (utime + stime) / ticks_per_s(),
            rss_kb,
        },
    ))
}

/// The scheduling policy of `pid` (`SCHED_FIFO` is 1).
pub fn policy(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let close = stat.rfind(')')?;
    // After comm, field 41 of the file (policy) is the 39th.
    stat[close + 2..].split_whitespace().nth(38)?.parse().ok()
}

/// Every process whose parent is `parent`.
pub fn children(parent: u32) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| read(pid).is_some_and(|(_, ppid, _)| ppid == parent))
        .collect()
}

/// What one process used over a watched span.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessUsage {
    pub name: String,
    /// CPU time over the span / the span: 1.0 is one core busy.
    pub cpu_fraction: f64,
    /// The largest resident set read over the span.
    pub rss_kb: u64,
}

/// Watches the children of a process (and the process itself) between two instants.
#[derive(Default)]
pub struct Watch {
    first: BTreeMap<u32, (String, Reading, std::time::Instant)>,
    last: BTreeMap<u32, (Reading, std::time::Instant)>,
}

impl Watch {
    /// Reads `root` and its children (and theirs, one level down: the supervisor's). Call it
    /// periodically; the first reading of each process starts its span.
    pub fn sample(&mut self, root: u32) {
        let mut pids = vec![root];
        for child in children(root) {
            pids.push(child);
            pids.extend(children(child));
        }
        let now = std::time::Instant::now();
        for pid in pids {
            if let Some((name, _, mut reading)) = read(pid) {
                self.first.entry(pid).or_insert((name, reading, now));
                // The peak resident set: a process that has exited but is not yet reaped
                // (a zombie) reads as none.
                if let Some((previous, _)) = self.last.get(&pid) {
                    reading.rss_kb = reading.rss_kb.max(previous.rss_kb);
                }
                self.last.insert(pid, (reading, now));
            }
        }
    }

    /// Each process's use from its first to its last reading (spans under 0.2 s are left out).
    pub fn usage(&self) -> Vec<ProcessUsage> {
        let mut usage: Vec<ProcessUsage> = self
            .first
            .iter()
            .filter_map(|(pid, (name, first, since))| {
                let (last, at) = self.last.get(pid)?;
                let span_s = at.duration_since(*since).as_secs_f64();
                (span_s >= 0.2).then(|| ProcessUsage {
                    name: name.clone(),
                    cpu_fraction: (last.cpu_s - first.cpu_s) / span_s,
                    rss_kb: last.rss_kb,
                })
            })
            .collect();
        usage.sort_by(|a, b| a.name.cmp(&b.name));
        usage
    }
}
