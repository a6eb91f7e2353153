//! Every fault that something in the stack implements: its target, its kind (after MAVLink's
//! FAILURE_TYPE where one fits), its parameters with their units, and who applies it. A
//! request for anything not listed here is refused before it is sent.

/// Who applies a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applier {
    /// The target process's own runtime, in its ports or its loop.
    Process,
    /// The supervisor (it owns the processes).
    Supervisor,
    /// The simulator (a part of the simulated vehicle).
    Simulator,
}

/// One parameter: its key names its unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    pub key: &'static str,
    pub doc: &'static str,
    /// Accepted values, inclusive.
    pub min: f64,
    pub max: f64,
    /// None: it must be given.
    pub default: Option<f64>,
}

/// One kind of fault of a target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kind {
    pub name: &'static str,
    /// The MAVLink FAILURE_TYPE it follows, if one fits.
    pub failure_type: Option<&'static str>,
    pub doc: &'static str,
    pub params: &'static [Param],
}

/// The targets of one shape and their kinds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetClass {
    /// How the target is written: `<process>:<topic>`, `<process>`, `rotor-<1..6>`, ...
    pub pattern: &'static str,
    pub doc: &'static str,
    pub applier: Applier,
    pub kinds: &'static [Kind],
}

const fn param(
    key: &'static str,
    doc: &'static str,
    min: f64,
    max: f64,
    default: Option<f64>,
) -> Param {
    Param {
        key,
        doc,
        min,
        max,
        default,
    }
}

const fn kind(
    name: &'static str,
    failure_type: Option<&'static str>,
    doc: &'static str,
    params: &'static [Param],
) -> Kind {
    Kind {
        name,
        failure_type,
        doc,
        params,
    }
}

/// What a process's ports can do to the samples of one of its topics.
pub const MESSAGE_KINDS: &[Kind] = &[
    kind("off", Some("OFF"), "no sample passes (dropped)", &[]),
    kind(
        "stuck",
        Some("STUCK"),
        "the sample of the fault's first cycle is passed on every later cycle (frozen content, current stamps)",
        &[],
    ),
    kind(
        "garbage",
        Some("GARBAGE"),
        "random bytes in every value of each sample (seeded on the cycle stamp)",
        &[],
    ),
    kind("wrong", Some("WRONG"), "a NaN in each sample's first value", &[]),
    kind(
        "slow",
        Some("SLOW"),
        "a reduced rate: only every n-th sample passes",
        &[param("keep_every", "pass one sample in this many", 2.0, 1e6, Some(10.0))],
    ),
    kind(
        "delayed",
        Some("DELAYED"),
        "each sample carries the content of the one `cycles` cycles before (current stamps)",
        &[param("cycles", "samples of delay", 1.0, 1e4, Some(20.0))],
    ),
    kind(
        "intermittent",
        Some("INTERMITTENT"),
        "each sample is dropped with a probability (seeded on the cycle stamp)",
        &[param("drop_probability", "0..1", 0.0, 1.0, Some(0.5))],
    ),
    kind(
        "duplicate",
        None,
        "each sample arrives twice (the second must be refused as an answered cycle)",
        &[],
    ),
    kind(
        "skew",
        Some("DRIFT"),
        "the samples' stamps are shifted (publication and sampling stamps, not the cycle stamp)",
        &[param("skew_s", "shift of the stamps, s", -10.0, 10.0, None)],
    ),
];

const PROCESS_KINDS_SUPERVISOR: &[Kind] = &[
    kind("crash", Some("OFF"), "SIGKILL; the supervisor restarts it per its policy", &[]),
    kind(
        "hang",
        Some("STUCK"),
        "SIGSTOP for the fault's duration, then SIGCONT (the supervisor finds it hung first, in real time)",
        &[],
    ),
];

const PROCESS_KINDS_RUNTIME: &[Kind] = &[kind(
    "slow",
    Some("SLOW"),
    "added compute per cycle (a busy wait)",
    &[param(
        "extra_s",
        "added compute per cycle, s",
        0.0,
        1.0,
        None,
    )],
)];

/// Everything that can be broken.
pub const CATALOG: &[TargetClass] = &[
    TargetClass {
        pattern: "<process>:<topic>",
        doc: "the samples of <topic> in the ports of <process> (its input, or its output)",
        applier: Applier::Process,
        kinds: MESSAGE_KINDS,
    },
    TargetClass {
        pattern: "<process>",
        doc: "the process itself",
        applier: Applier::Supervisor,
        kinds: PROCESS_KINDS_SUPERVISOR,
    },
    TargetClass {
        pattern: "<process>",
        doc: "the process's loop",
        applier: Applier::Process,
        kinds: PROCESS_KINDS_RUNTIME,
    },
];

/// The kind `name` that a process's own runtime applies to its loop, if there is one.
pub fn loop_kind(name: &str) -> Option<&'static Kind> {
    PROCESS_KINDS_RUNTIME.iter().find(|k| k.name == name)
}

/// The kind `name` of a process's messages, if there is one.
pub fn message_kind(name: &str) -> Option<&'static Kind> {
    MESSAGE_KINDS.iter().find(|k| k.name == name)
}

/// The catalog as text, for `voliro fault --list`.
pub fn describe() -> String {
    let mut out = String::new();
    for class in CATALOG {
        out.push_str(&format!(
            "{}  ({}; applied by the {})\n",
            class.pattern,
            class.doc,
            match class.applier {
                Applier::Process => "process",
                Applier::Supervisor => "supervisor",
                Applier::Simulator => "simulator",
            }
        ));
        for k in class.kinds {
            let failure = k.failure_type.map_or(String::new(), |f| format!(" [{f}]"));
            out.push_str(&format!("  {:<13}{failure} {}\n", k.name, k.doc));
            for p in k.params {
                let default = p
                    .default
                    .map_or("required".into(), |d| format!("default {d}"));
                out.push_str(&format!(
                    "      --param {}=<{}..{}>  {} ({default})\n",
                    p.key, p.min, p.max, p.doc
                ));
            }
        }
    }
    out
}
