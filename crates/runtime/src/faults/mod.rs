//! Faults injected into a running process, for the tests and tools that prove the stack
//! survives them: in the ports of the process (what it receives or sends on a topic) and in
//! its loop (added compute). They act on cycle stamps, so a lockstep run with faults is as
//! repeatable as one without; no proxy sits between processes.
//!
//! - [`catalog`]: everything that can be broken, and who applies it.
//! - [`spec`]: one checked fault (from the command line, a scenario, or a request).
//! - [`client`]: the requester's side: send a request, wait for the applier's answer.
//! - [`desk`]: a process's answer to live requests (`voliro fault`) and its reports of when
//!   each fault takes effect and ends.
//!
//! In lockstep every cycle must be answered: a sample that a fault drops, or that the port
//! refuses as corrupt, is replaced by the last sample that passed, stamped as the dropped one
//! (the consumer sees its input stop changing). In real time it is simply not delivered.

pub mod catalog;
pub mod client;
pub mod desk;
pub mod spec;

use std::cell::RefCell;

pub use catalog::{Applier, Kind, CATALOG};
pub use spec::FaultSpec;

/// The faults of one process, shared by its ports and its loop.
#[derive(Debug, Default)]
pub struct FaultTable {
    faults: RefCell<Vec<FaultSpec>>,
}

/// What the active faults of a topic do to one sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Effects {
    pub wrong: bool,
    pub garbage: bool,
    pub off: bool,
    pub stuck: bool,
    pub duplicate: bool,
    /// Pass one in this many (slow).
    pub keep_every: Option<u64>,
    pub delay_cycles: Option<usize>,
    pub drop_probability: Option<f64>,
    pub skew_ns: Option<i64>,
}

impl Effects {
    pub fn any(&self) -> bool {
        *self != Self::default()
    }
}

impl FaultTable {
    pub fn new(faults: Vec<FaultSpec>) -> Self {
        Self {
            faults: RefCell::new(faults),
        }
    }

    pub fn add(&self, fault: FaultSpec) {
        let mut faults = self.faults.borrow_mut();
        faults.retain(|f| f.id != fault.id || fault.id == 0);
        faults.push(fault);
    }

    /// Ends fault `id` at `cycle_ns` (it acts on no later cycle); false if there is none.
    pub fn end(&self, id: u64, cycle_ns: u64) -> bool {
        let mut faults = self.faults.borrow_mut();
        match faults.iter_mut().find(|f| f.id == id) {
            Some(f) => {
                f.until_ns = f.until_ns.min(cycle_ns.max(f.from_ns + 1));
                true
            }
            None => false,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.faults.borrow().is_empty()
    }

    /// Runs `f` on every fault (for the desk's reports).
    pub fn each(&self, mut f: impl FnMut(&FaultSpec)) {
        self.faults.borrow().iter().for_each(&mut f);
    }

    /// The effects on `topic`'s sample of cycle `cycle_ns`.
    pub fn effects(&self, topic: &str, cycle_ns: u64) -> Effects {
        let faults = self.faults.borrow();
        let mut e = Effects::default();
        for f in faults.iter().filter(|f| f.applies(topic, cycle_ns)) {
            match f.kind.name {
                "wrong" => e.wrong = true,
                "garbage" => e.garbage = true,
                "off" => e.off = true,
                "stuck" => e.stuck = true,
                "duplicate" => e.duplicate = true,
                "slow" => e.keep_every = Some(f.param("keep_every") as u64),
                "delayed" => e.delay_cycles = Some(f.param("cycles") as usize),
                "intermittent" => e.drop_probability = Some(f.param("drop_probability")),
                "skew" => e.skew_ns = Some((f.param("skew_s") * 1e9).round() as i64),
                _ => {}
            }
        }
        e
    }

    /// Added compute per cycle at `cycle_ns` (process fault `slow`), s.
    pub fn extra_compute_s(&self, cycle_ns: u64) -> f64 {
        self.faults
            .borrow()
            .iter()
            .filter(|f| f.topic.is_empty() && f.kind.name == "slow" && f.active_at(cycle_ns))
            .map(|f| f.param("extra_s"))
            .sum()
    }
}

/// A well-mixed 64-bit hash (splitmix64): the faults' randomness, seeded on the cycle stamp, so
/// that a run with faults is a function of its seed without drawing from any other stream.
pub fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A uniform number in [0, 1) from `mix(seed)`.
pub fn unit(seed: u64) -> f64 {
    (mix(seed) >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effects_follow_the_windows_and_the_kinds() {
        let table = FaultTable::new(vec![
            "off:sensors/imu@1..2".parse().unwrap(),
            "delayed:sensors/imu@1.5..3,cycles=4".parse().unwrap(),
        ]);
        let s = 1_000_000_000u64;
        assert!(!table.effects("sensors/imu", s / 2).any());
        assert!(table.effects("sensors/imu", s).off);
        let both = table.effects("sensors/imu", 3 * s / 2);
        assert!(both.off && both.delay_cycles == Some(4));
        assert!(!table.effects("sensors/mocap", 3 * s / 2).any());
        assert!(!table.effects("sensors/imu", 3 * s).any());
    }

    #[test]
    fn the_randomness_is_a_function_of_the_seed_alone_and_uniform() {
        assert_eq!(mix(42), mix(42));
        let n = 100_000;
        let mean: f64 = (0..n).map(unit).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
    }
}
