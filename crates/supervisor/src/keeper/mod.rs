//! The supervisor keeps each swappable process's newest handover state, so that a process
//! that dies resumes in its next instance from where it stopped.
//!
//! The state topic's subscriber holds one sample (the newest; older ones are overwritten), so
//! keeping costs the running stack nothing. When the process dies, the supervisor takes that
//! sample out before any dead-node cleanup removes the dead publisher's memory, and sends it
//! once more itself before the next instance starts: iceoryx2 delivers it to the new
//! subscriber from the supervisor's history at the supervisor's next `update_connections`.

mod file;
pub mod service;

use voliro_interfaces::{self as ifc, Topic};
use voliro_runtime::prelude::*;

trait Slot {
    /// Takes the newest state out of the subscriber; returns its cycle.
    fn capture(&mut self) -> Result<Option<u64>, BusError>;
    /// Sends the captured state again, for the next instance; false if there is none.
    fn republish(&mut self) -> Result<bool, BusError>;
    fn update_connections(&self) -> Result<(), BusError>;
    /// The captured state as it lies in memory, for its file.
    fn captured_bytes(&self) -> Option<Vec<u8>>;
    /// Takes a state read back from its file; its cycle.
    fn load_bytes(&mut self, bytes: &[u8]) -> Result<u64, String>;
}

struct TypedSlot<S: Message + Default> {
    subscriber: Subscriber<S>,
    publisher: Publisher<S>,
    captured: Option<S>,
}

impl<S: Message + Default> TypedSlot<S> {
    fn open(bus: &Bus, topic: Topic<S>) -> Result<Self, BusError> {
        Ok(Self {
            subscriber: bus.subscriber(topic, 1)?,
            publisher: bus.quiet_publisher(topic)?,
            captured: None,
        })
    }
}

impl<S: Message + Default> Slot for TypedSlot<S> {
    fn capture(&mut self) -> Result<Option<u64>, BusError> {
        self.subscriber.receive()?;
        if let Some(newest) = self.subscriber.latest() {
            let newer = self
                .captured
                .is_none_or(|c| newest.header().cycle_stamp_ns > c.header().cycle_stamp_ns);
            if newer {
                self.captured = Some(*newest);
            }
        }
        Ok(self.captured.map(|s| s.header().cycle_stamp_ns))
    }

    fn republish(&mut self) -> Result<bool, BusError> {
        let Some(state) = self.captured else {
            return Ok(false);
        };
        let cycle = state.header().cycle_stamp_ns;
        self.publisher.publish(state, cycle, cycle)?;
        Ok(true)
    }

    fn update_connections(&self) -> Result<(), BusError> {
        self.publisher.update_connections()
    }

    fn captured_bytes(&self) -> Option<Vec<u8>> {
        self.captured.as_ref().map(file::bytes_of)
    }

    fn load_bytes(&mut self, bytes: &[u8]) -> Result<u64, String> {
        let state: S = file::from_bytes(bytes)?;
        let cycle = state.header().cycle_stamp_ns;
        if self
            .captured
            .is_none_or(|c| cycle > c.header().cycle_stamp_ns)
        {
            self.captured = Some(state);
        }
        Ok(cycle)
    }
}

/// The kept states, one per swappable process of the stack.
pub struct StateKeeper {
    slots: Vec<(&'static str, Box<dyn Slot>)>,
}

impl StateKeeper {
    /// Subscribes to the state of each of `processes` that can hand its state over. Call
    /// before the processes start, so that not even their first state is missed.
    pub fn open(bus: &Bus, processes: &[&str]) -> Result<Self, BusError> {
        let mut slots: Vec<(&'static str, Box<dyn Slot>)> = Vec::new();
        for &(name, _) in &ifc::SWAPPABLE_PROCESSES {
            if !processes.contains(&name) {
                continue;
            }
            let slot: Box<dyn Slot> = match name {
                "position-control" => Box::new(TypedSlot::open(bus, ifc::POSITION_CONTROL_STATE)?),
                "attitude-control" => Box::new(TypedSlot::open(bus, ifc::ATTITUDE_CONTROL_STATE)?),
                "allocator" => Box::new(TypedSlot::open(bus, ifc::ALLOCATOR_STATE)?),
                "commander" => Box::new(TypedSlot::open(bus, ifc::COMMANDER_STATE)?),
                "estimator" => Box::new(TypedSlot::open(bus, ifc::ESTIMATOR_STATE)?),
                _ => continue,
            };
            slots.push((name, slot));
        }
        Ok(Self { slots })
    }

    fn slot(&mut self, process: &str) -> Option<&mut Box<dyn Slot>> {
        self.slots
            .iter_mut()
            .find(|(name, _)| *name == process)
            .map(|(_, slot)| slot)
    }

    /// Takes `process`'s newest state; returns the cycle it follows, if there is one.
    pub fn capture(&mut self, process: &str) -> Result<Option<u64>, BusError> {
        match self.slot(process) {
            Some(slot) => slot.capture(),
            None => Ok(None),
        }
    }

    /// Takes every process's newest state: done every round and before any dead-node cleanup,
    /// so that no death (two at once, one during another's restart) loses its last state to
    /// the cleanup of the other's.
    pub fn capture_all(&mut self) -> Result<(), BusError> {
        for (_, slot) in &mut self.slots {
            slot.capture()?;
        }
        Ok(())
    }

    /// Offers the captured state to the next instance; false if there is none to offer.
    pub fn offer(&mut self, process: &str) -> Result<bool, BusError> {
        match self.slot(process) {
            Some(slot) => slot.republish(),
            None => Ok(false),
        }
    }

    /// Delivers offered states to instances that subscribed since.
    pub fn deliver(&self) -> Result<(), BusError> {
        for (_, slot) in &self.slots {
            slot.update_connections()?;
        }
        Ok(())
    }

    pub fn keeps(&self, process: &str) -> bool {
        self.slots.iter().any(|(name, _)| *name == process)
    }

    /// Writes `process`'s captured state to `dir`, so that a keeper that dies and is started
    /// again can still offer it.
    pub fn save(&self, process: &str, dir: &std::path::Path) -> std::io::Result<bool> {
        let Some(bytes) = self
            .slots
            .iter()
            .find(|(name, _)| *name == process)
            .and_then(|(_, slot)| slot.captured_bytes())
        else {
            return Ok(false);
        };
        file::write(dir, process, &bytes)?;
        Ok(true)
    }

    /// Reads `process`'s state back from `dir`, if a previous keeper saved one: its cycle and
    /// how long ago it was saved. A file that does not check out is reported and left alone.
    pub fn load(
        &mut self,
        process: &str,
        dir: &std::path::Path,
    ) -> Option<(u64, std::time::Duration)> {
        let (bytes, age) = match file::read(dir, process) {
            Ok(Some(read)) => read,
            Ok(None) => return None,
            Err(e) => {
                tracing::error!(process, dir = %dir.display(), error = %e, "cannot read a kept state back");
                return None;
            }
        };
        let slot = self.slot(process)?;
        match slot.load_bytes(&bytes) {
            Ok(cycle) => Some((cycle, age)),
            Err(e) => {
                tracing::error!(process, dir = %dir.display(), error = %e, "a kept state's file does not check out: not offered");
                None
            }
        }
    }
}
