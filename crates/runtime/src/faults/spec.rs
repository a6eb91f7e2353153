//! One fault, as a scenario schedules it or `voliro fault` asks for it, checked against the
//! catalog. On a service's command line:
//! `--fault <kind>:<topic>[@<from_s>..<until_s>][,<key>=<value>...]`, e.g.
//! `--fault off:control/force_setpoint@10..10.5` (the process is the one given the argument),
//! or `--fault slow:process@10..12,extra_s=0.002` for its loop. A window is in cycle stamps, so a
//! lockstep run with faults stays a function of its seed. Without a window the fault lasts the
//! whole run.

use std::str::FromStr;

use super::catalog::{self, Kind};

/// A checked fault of one process's ports.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    /// Chosen by whoever asked; answers carry it.
    pub id: u64,
    pub kind: &'static Kind,
    /// The topic below the namespace, e.g. `control/force_setpoint`; empty for a fault of the
    /// process's loop.
    pub topic: String,
    /// Cycle stamps in [from, until) are affected, ns.
    pub from_ns: u64,
    pub until_ns: u64,
    /// Every parameter of the kind, given or defaulted.
    pub params: Vec<(&'static str, f64)>,
}

impl FaultSpec {
    pub fn applies(&self, topic: &str, cycle_stamp_ns: u64) -> bool {
        self.topic == topic && self.active_at(cycle_stamp_ns)
    }

    pub fn active_at(&self, cycle_stamp_ns: u64) -> bool {
        (self.from_ns..self.until_ns).contains(&cycle_stamp_ns)
    }

    /// Parameter `key` (it exists: the kind was checked).
    pub fn param(&self, key: &str) -> f64 {
        self.params
            .iter()
            .find(|(k, _)| *k == key)
            .map_or(0.0, |(_, v)| *v)
    }
}

/// Checks `given` against the kind's parameters: every key known, every value finite and in
/// range, every required one present; the rest defaulted.
pub fn check_params(
    kind: &'static Kind,
    given: &[(String, f64)],
) -> Result<Vec<(&'static str, f64)>, String> {
    for (key, _) in given {
        if !kind.params.iter().any(|p| p.key == key) {
            let known: Vec<&str> = kind.params.iter().map(|p| p.key).collect();
            return Err(format!(
                "`{}` takes no parameter `{key}` (it takes: {})",
                kind.name,
                if known.is_empty() {
                    "none".into()
                } else {
                    known.join(", ")
                }
            ));
        }
    }
    kind.params
        .iter()
        .map(|p| {
            let value = given
                .iter()
                .find(|(k, _)| k == p.key)
                .map(|(_, v)| *v)
                .or(p.default)
                .ok_or_else(|| format!("`{}` needs `{}` ({})", kind.name, p.key, p.doc))?;
            if !(value.is_finite() && value >= p.min && value <= p.max) {
                return Err(format!(
                    "`{}` = {value}: must be within {}..={} ({})",
                    p.key, p.min, p.max, p.doc
                ));
            }
            Ok((p.key, value))
        })
        .collect()
}

/// `key=value`.
pub fn parse_param(text: &str) -> Result<(String, f64), String> {
    let (key, value) = text
        .split_once('=')
        .ok_or_else(|| format!("parameter {text:?}: expected <key>=<number>"))?;
    let value: f64 = value
        .parse()
        .map_err(|_| format!("parameter {text:?}: {value:?} is not a number"))?;
    Ok((key.trim().to_string(), value))
}

/// The parts of `<kind>:<target>[@<from_s>..<until_s>][,<key>=<value>...]`, unchecked
/// against the catalog. `id=<n>` among the parameters is the fault's id in the run's report.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecParts {
    pub id: u64,
    pub kind: String,
    pub target: String,
    pub from_ns: u64,
    pub until_ns: u64,
    pub params: Vec<(String, f64)>,
}

pub fn parse_parts(text: &str) -> Result<SpecParts, String> {
    let usage = "expected <kind>:<target>[@<from_s>..<until_s>][,<key>=<value>...]";
    let mut parts = text.split(',');
    let head = parts.next().unwrap_or_default();
    let mut params: Vec<(String, f64)> = parts
        .map(parse_param)
        .collect::<Result<_, _>>()
        .map_err(|e| format!("fault {text:?}: {e}"))?;
    let id = match params.iter().position(|(k, _)| k == "id") {
        Some(i) => {
            let (_, v) = params.remove(i);
            if !(v.is_finite() && v >= 0.0 && v.fract() == 0.0) {
                return Err(format!("fault {text:?}: `id` must be a whole number"));
            }
            v as u64
        }
        None => 0,
    };
    let (kind, rest) = head
        .split_once(':')
        .ok_or_else(|| format!("fault {text:?}: {usage}"))?;
    let (target, window) = match rest.split_once('@') {
        Some((target, window)) => (target, Some(window)),
        None => (rest, None),
    };
    let (from_ns, until_ns) = match window {
        None => (0, u64::MAX),
        Some(window) => parse_window(window).map_err(|e| format!("fault {text:?}: {e}"))?,
    };
    Ok(SpecParts {
        id,
        kind: kind.into(),
        target: target.into(),
        from_ns,
        until_ns,
        params,
    })
}

impl FromStr for FaultSpec {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let parts = parse_parts(text)?;
        let topic = parts.target.as_str();
        let kind_name = parts.kind.as_str();
        let of_loop = topic == "process";
        let kind = if of_loop {
            catalog::loop_kind(kind_name)
        } else {
            catalog::message_kind(kind_name)
        };
        let kind = kind.ok_or_else(|| {
            let kinds: Vec<&str> = catalog::MESSAGE_KINDS.iter().map(|k| k.name).collect();
            format!(
                "fault {text:?}: no kind {kind_name:?} of {}; the kinds of a message: {}",
                if of_loop {
                    "a process's loop"
                } else {
                    "a message"
                },
                kinds.join(", ")
            )
        })?;
        if !of_loop && !voliro_interfaces::ALL_TOPIC_NAMES.contains(&topic) {
            return Err(format!(
                "fault {text:?}: no topic {topic:?}; the topics are {}",
                voliro_interfaces::ALL_TOPIC_NAMES.join(", ")
            ));
        }
        let params =
            check_params(kind, &parts.params).map_err(|e| format!("fault {text:?}: {e}"))?;
        Ok(Self {
            id: parts.id,
            kind,
            topic: if of_loop { String::new() } else { topic.into() },
            from_ns: parts.from_ns,
            until_ns: parts.until_ns,
            params,
        })
    }
}

/// `<from_s>..<until_s>` (`inf` for no end) as cycle stamps, ns.
fn parse_window(window: &str) -> Result<(u64, u64), String> {
    let seconds = |s: &str| -> Result<u64, String> {
        if s == "inf" {
            return Ok(u64::MAX);
        }
        let v: f64 = s
            .parse()
            .map_err(|_| format!("{s:?} is not a time in seconds"))?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{s:?} must be a time >= 0"));
        }
        Ok((v * 1e9).round() as u64)
    };
    let (from, until) = window
        .split_once("..")
        .ok_or_else(|| "the window must be <from_s>..<until_s>".to_string())?;
    let (from, until) = (seconds(from)?, seconds(until)?);
    if until <= from {
        return Err("the window ends before it starts".into());
    }
    Ok((from, until))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_and_without_a_window_and_bad_ones_are_named() {
        let f: FaultSpec = "wrong:control/force_setpoint@10..12.5".parse().unwrap();
        assert_eq!(f.kind.name, "wrong");
        assert!(f.applies("control/force_setpoint", 10_000_000_000));
        assert!(!f.applies("control/force_setpoint", 12_500_000_000));
        assert!(!f.applies("control/wrench_setpoint", 11_000_000_000));
        let f: FaultSpec = "off:actuators/command".parse().unwrap();
        assert!(f.applies("actuators/command", 0) && f.applies("actuators/command", u64::MAX - 1));
        let f: FaultSpec = "delayed:sensors/imu@1..inf,cycles=5".parse().unwrap();
        assert_eq!(f.param("cycles"), 5.0);
        assert_eq!(f.until_ns, u64::MAX);
        let f: FaultSpec = "slow:sensors/imu".parse().unwrap();
        assert_eq!(f.param("keep_every"), 10.0, "the default");
        let f: FaultSpec = "slow:process@2..3,extra_s=0.001".parse().unwrap();
        assert!(f.topic.is_empty() && f.param("extra_s") == 0.001);
        for (bad, named) in [
            ("wrong", "expected"),
            ("melt:actuators/command", "melt"),
            ("wrong:nowhere", "nowhere"),
            ("wrong:actuators/command@5", "<from_s>..<until_s>"),
            ("wrong:actuators/command@5..2", "ends before"),
            ("wrong:actuators/command@x..2", "\"x\""),
            ("skew:actuators/command", "needs `skew_s`"),
            ("skew:actuators/command,skew_s=99", "within"),
            ("off:actuators/command,speed=1", "no parameter `speed`"),
            ("off:actuators/command,speed", "<key>=<number>"),
        ] {
            let e = bad.parse::<FaultSpec>().unwrap_err();
            assert!(e.contains(named), "{bad}: {e}");
        }
    }
}
