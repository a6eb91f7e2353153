//! Faults injected into a process's own output ports, for tests that prove the rest of the
//! stack survives them. They are applied inside the publisher, keyed on the cycle stamp, so a
//! lockstep run with faults is as repeatable as one without. No proxy sits between processes.
//!
//! `--fault <kind>:<topic>[@<from_s>..<until_s>]` on a service's command line, e.g.
//! `--fault nan:control/force_setpoint@10..12`: from cycle stamp 10 s until 12 s (exclusive),
//! every `control/force_setpoint` this process publishes carries a NaN. Without a window the
//! fault lasts the whole run.

use std::str::FromStr;

/// What happens to a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageFault {
    /// A NaN in its first value: a consumer must refuse it.
    Nan,
    /// Not sent at all.
    Drop,
}

/// One fault on one topic.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub kind: MessageFault,
    /// The topic below the namespace, e.g. `control/force_setpoint`.
    pub topic: String,
    /// Cycle stamps in [from, until) are affected, ns.
    pub from_ns: u64,
    pub until_ns: u64,
}

impl FaultSpec {
    pub fn applies(&self, topic: &str, cycle_stamp_ns: u64) -> bool {
        self.topic == topic && (self.from_ns..self.until_ns).contains(&cycle_stamp_ns)
    }
}

impl FromStr for FaultSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let usage = "expected <kind>:<topic>[@<from_s>..<until_s>], kinds: nan, drop";
        let (kind, rest) = text
            .split_once(':')
            .ok_or_else(|| format!("fault {text:?}: {usage}"))?;
        let kind = match kind {
            "nan" => MessageFault::Nan,
            "drop" => MessageFault::Drop,
            other => return Err(format!("fault {text:?}: no kind {other:?}; {usage}")),
        };
        let (topic, window) = match rest.split_once('@') {
            Some((topic, window)) => (topic, Some(window)),
            None => (rest, None),
        };
        if !voliro_interfaces::ALL_TOPIC_NAMES.contains(&topic) {
            return Err(format!(
                "fault {text:?}: no topic {topic:?}; the topics are {}",
                voliro_interfaces::ALL_TOPIC_NAMES.join(", ")
            ));
        }
        let (from_ns, until_ns) = match window {
            None => (0, u64::MAX),
            Some(window) => {
                let seconds = |s: &str| -> Result<u64, String> {
                    let v: f64 = s
                        .parse()
                        .map_err(|_| format!("fault {text:?}: {s:?} is not a time in seconds"))?;
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(format!("fault {text:?}: {s:?} must be a time >= 0"));
                    }
                    Ok((v * 1e9).round() as u64)
                };
                let (from, until) = window
                    .split_once("..")
                    .ok_or_else(|| format!("fault {text:?}: {usage}"))?;
                let (from, until) = (seconds(from)?, seconds(until)?);
                if until <= from {
                    return Err(format!("fault {text:?}: the window ends before it starts"));
                }
                (from, until)
            }
        };
        Ok(Self {
            kind,
            topic: topic.into(),
            from_ns,
            until_ns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_and_without_a_window_and_bad_ones_are_named() {
        let f: FaultSpec = "nan:control/force_setpoint@10..12.5".parse().unwrap();
        assert_eq!(f.kind, MessageFault::Nan);
        assert!(f.applies("control/force_setpoint", 10_000_000_000));
        assert!(!f.applies("control/force_setpoint", 12_500_000_000));
        assert!(!f.applies("control/wrench_setpoint", 11_000_000_000));
        let f: FaultSpec = "drop:actuators/command".parse().unwrap();
        assert!(f.applies("actuators/command", 0) && f.applies("actuators/command", u64::MAX - 1));
        for (bad, named) in [
            ("nan", "expected"),
            ("melt:actuators/command", "melt"),
            ("nan:nowhere", "nowhere"),
            ("nan:actuators/command@5", "expected"),
            ("nan:actuators/command@5..2", "ends before"),
            ("nan:actuators/command@x..2", "\"x\""),
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.contains(named), "{bad}: {e}");
        }
    }
}
