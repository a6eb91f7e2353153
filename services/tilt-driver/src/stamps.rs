//! Read stamps from the driver's clock onto the stack clock, once per reading.
//!
//! The line threads stamp a reading on this process's monotonic clock when its `POS` had gone
//! out. The bus wants the stack clock, whose offset from ours is learnt from each actuator
//! command (its header stamp against our clock at its arrival), and that offset jitters with
//! every command's delivery. Converting every reading again at every publish would move a
//! reading's stamp with each later command: the same sample would appear to have been taken at
//! a different instant in every `TiltState`. So a reading is converted once, with the offset
//! known when it is first published, and keeps that stamp for as long as it is the newest.

use crate::config::ROTOR_COUNT;

/// Per rotor, the newest reading's process stamp and the stack stamp fixed for it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct StackStamps {
    /// Stack clock minus process clock, ns, from the newest command.
    offset_ns: i128,
    fixed: [(u64, u64); ROTOR_COUNT],
}

impl StackStamps {
    /// A command stamped `stack_stamp_ns` arrived at `process_now_ns` on our clock.
    pub fn command_arrived(&mut self, stack_stamp_ns: u64, process_now_ns: u64) {
        self.offset_ns = i128::from(stack_stamp_ns) - i128::from(process_now_ns);
    }

    /// An instant of our clock on the stack clock, with the newest offset; 0 stays 0 ("never").
    pub fn to_stack(&self, process_ns: u64) -> u64 {
        if process_ns == 0 {
            return 0;
        }
        u64::try_from((i128::from(process_ns) + self.offset_ns).max(0)).unwrap_or(0)
    }

    /// The stack stamps of the readings stamped `process` (0: never read): a reading seen
    /// before keeps the stamp it was first given, a new one is converted now.
    pub fn readings(&mut self, process: [u64; ROTOR_COUNT]) -> [u64; ROTOR_COUNT] {
        for (i, &p) in process.iter().enumerate() {
            if self.fixed[i].0 != p {
                self.fixed[i] = (p, self.to_stack(p));
            }
        }
        self.fixed.map(|(_, stack)| stack)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_keeps_its_stamp_when_later_commands_bring_another_offset() {
        let mut s = StackStamps::default();
        let arrival_ns = 5_000_000;
        s.command_arrived(arrival_ns + 1_000_000_000, arrival_ns);
        let mut read = [0; ROTOR_COUNT];
        read[2] = arrival_ns - 300_000;
        let first = s.readings(read);
        assert_eq!(first[2], s.to_stack(read[2]));
        assert_eq!(first[0], 0, "never read stays 0");
        // The next command was delivered 400 µs later than the first: the offset moves.
        let later_ns = arrival_ns + 1_000_000;
        s.command_arrived(later_ns + 1_000_000_000 - 400_000, later_ns);
        assert_ne!(s.to_stack(read[2]), first[2], "the offset did change");
        assert_eq!(s.readings(read), first, "the same reading, the same stamp");
        // A new reading is converted with the offset of its time.
        read[2] = later_ns - 200_000;
        let second = s.readings(read);
        assert_eq!(second[2], s.to_stack(read[2]));
        assert_ne!(second[2], first[2]);
    }
}
