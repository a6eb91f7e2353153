//! Real time: the hang watch. A process is hung when its health stops (its loop no longer
//! runs), or when its cycles stop while its trigger's producer publishes cycles it has not
//! answered (its loop runs, but takes nothing of what comes). It is then killed, and restarted
//! as any death.
//!
//! The producer's cycle is the one its health is as of: a triggered task's last cycle, a
//! source's newest trigger sample sent (`PacedReport::last_cycle_ns`). So a source that ticks
//! on without publishing (the ESC bridge while the flight controller is silent) leaves its
//! consumers waiting, not hung: they are the estimator's IMU timeout's business, a designed
//! failsafe, and killing them would only lose their state.

use std::time::{Duration, Instant};

use voliro_interfaces::{Health, SupervisorEvent, SupervisorEventKind};
use voliro_runtime::text::fixed;

use super::Supervisor;
use crate::child::signal;
use crate::member::Instance;

/// What the watch remembers of an instance between rounds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct StallWatch {
    /// Its progress (cycles and skipped triggers) when last seen to move.
    progress: u64,
    /// Since when it has not moved while its producer was ahead of it.
    stalled_since: Option<Instant>,
}

impl StallWatch {
    /// Why the instance counts as hung at `now`, if it does. `last_health` is its newest
    /// report and when it came; `producer_cycle_ns` the cycle its trigger's producer is at.
    pub(crate) fn judge(
        &mut self,
        now: Instant,
        timeout: Duration,
        last_health: Option<&(Instant, Health)>,
        producer_cycle_ns: Option<u64>,
    ) -> Option<String> {
        let Some((seen, health)) = last_health else {
            return Some("it never reported health".to_string());
        };
        let silent = now.duration_since(*seen);
        if silent > timeout {
            return Some(format!(
                "its health has been silent for {:.2} s",
                silent.as_secs_f64()
            ));
        }
        let own = health.cycles + health.skipped_triggers;
        let unanswered = producer_cycle_ns.is_some_and(|p| p > health.header.cycle_stamp_ns);
        if own != self.progress || !unanswered {
            self.progress = own;
            self.stalled_since = None;
            return None;
        }
        let since = *self.stalled_since.get_or_insert(now);
        let stalled = now.duration_since(since);
        (stalled > timeout).then(|| {
            format!(
                "no cycle for {:.2} s while its trigger kept coming",
                stalled.as_secs_f64()
            )
        })
    }
}

impl Supervisor {
    /// Kills every instance the watch finds hung (see the module docs), and reports it.
    pub(super) fn watch_hangs(&mut self) {
        let now = Instant::now();
        let producers: Vec<Option<u64>> = self
            .members
            .iter()
            .map(|m| {
                // The IMU has two producers in the config (the simulator, or the ESC bridge
                // with hardware): the one that sends it is ahead.
                self.members
                    .iter()
                    .filter(|p| p.config.publishes.contains(&m.config.trigger))
                    .filter_map(|p| p.active.as_ref().and_then(Instance::health))
                    .map(|h| h.header.cycle_stamp_ns)
                    .max()
            })
            .collect();
        for (index, producer_cycle_ns) in producers.into_iter().enumerate() {
            let member = &mut self.members[index];
            let timeout = Duration::from_secs_f64(member.config.hang_timeout_s);
            let Some(instance) = member.active.as_mut() else {
                continue;
            };
            if instance.ended.is_some() || instance.started.elapsed() < timeout {
                continue;
            }
            let last_health = instance.last_health.as_ref();
            let Some(reason) = instance
                .stall
                .judge(now, timeout, last_health, producer_cycle_ns)
            else {
                continue;
            };
            let (pid, id) = (instance.pid, instance.instance_id);
            tracing::error!(process = %member.spec.name, pid, %reason, "hung: killing it");
            signal(pid, libc::SIGKILL);
            // Not reported again until it is reaped and restarted.
            instance.started = now + Duration::from_secs(3600);
            let event = SupervisorEvent {
                kind: SupervisorEventKind::Hung,
                process: fixed(&member.spec.name),
                pid,
                instance_id: id,
                detail: fixed(&reason),
                ..Default::default()
            };
            self.publish_event(event);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIMEOUT: Duration = Duration::from_millis(500);

    fn health(cycles: u64, cycle_stamp_ns: u64) -> Health {
        let mut h = Health {
            cycles,
            ..Default::default()
        };
        h.header.cycle_stamp_ns = cycle_stamp_ns;
        h
    }

    /// Rounds every 20 ms over `duration`, the instance's health fresh each round, with
    /// `cycles` and the producer's cycle given per round; the first reason, if any.
    fn watch(
        duration: Duration,
        mut state: impl FnMut(u32) -> (Health, Option<u64>),
    ) -> Option<String> {
        let start = Instant::now();
        let mut w = StallWatch::default();
        for round in 0..duration.as_millis() as u32 / 20 {
            let now = start + Duration::from_millis(20 * round as u64);
            let (h, producer) = state(round);
            if let Some(reason) = w.judge(now, TIMEOUT, Some(&(now, h)), producer) {
                return Some(reason);
            }
        }
        None
    }

    #[test]
    fn a_consumer_waiting_on_a_silent_source_is_not_hung() {
        // The source ticks on (its health is fresh) but has sent nothing newer than what the
        // consumer answered: a second of it is waiting, not a hang.
        let reason = watch(Duration::from_secs(1), |_| {
            (health(100, 7_000), Some(7_000))
        });
        assert_eq!(reason, None);
    }

    #[test]
    fn a_consumer_that_stops_while_its_trigger_comes_is_hung_after_the_timeout() {
        let reason = watch(Duration::from_secs(1), |round| {
            (health(100, 7_000), Some(7_000 + 1_000_000 * round as u64))
        })
        .expect("hung");
        assert!(reason.contains("while its trigger kept coming"), "{reason}");
        assert!(reason.contains("0.5"), "{reason}");
    }

    #[test]
    fn a_consumer_that_keeps_answering_is_never_hung() {
        let reason = watch(Duration::from_secs(2), |round| {
            let cycle = 1_000_000 * round as u64;
            (health(round as u64, cycle), Some(cycle + 1_000_000))
        });
        assert_eq!(reason, None);
    }

    #[test]
    fn silent_health_is_a_hang_whatever_the_producer() {
        let start = Instant::now();
        let mut w = StallWatch::default();
        let seen = (start, health(5, 5));
        let later = start + Duration::from_millis(600);
        let reason = w.judge(later, TIMEOUT, Some(&seen), None).expect("hung");
        assert!(reason.contains("silent for 0.60 s"), "{reason}");
        assert_eq!(
            w.judge(later, TIMEOUT, None, None).as_deref(),
            Some("it never reported health")
        );
    }
}
