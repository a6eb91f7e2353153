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
        "each sample arrives twice: on a chain topic the copy is refused as an answered cycle and counted (duplicate_inputs), on a stream it is delivered",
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

const ROTOR_KINDS: &[Kind] = &[
    kind(
        "off",
        Some("OFF"),
        "the motor stops; its thrust and drag torque decay with its time constant",
        &[],
    ),
    kind(
        "weak",
        Some("WRONG"),
        "thrust and drag torque scaled (a chipped prop, a weak ESC)",
        &[param("thrust_scale", "0..1", 0.0, 1.0, None)],
    ),
];

const TILT_KINDS: &[Kind] = &[
    kind("stuck", Some("STUCK"), "the tilt stays where it is, whatever is commanded", &[]),
    kind(
        "slow",
        Some("SLOW"),
        "the drive moves at a fraction of its speed",
        &[param("rate_scale", "fraction of the normal speed", 0.01, 0.99, None)],
    ),
    kind(
        "wrong",
        Some("WRONG"),
        "the true tilt is off the drive's by an offset its reading does not show (a slipped coupling)",
        &[param("offset_rad", "offset, rad", -std::f64::consts::PI, std::f64::consts::PI, None)],
    ),
];

const MOCAP_KINDS: &[Kind] = &[
    kind("off", Some("OFF"), "no poses at all (dropout)", &[]),
    kind(
        "wrong",
        Some("WRONG"),
        "every pose captured from now on is shifted in W (a jump)",
        &[
            param("north_m", "shift north, m", -100.0, 100.0, Some(0.0)),
            param("east_m", "shift east, m", -100.0, 100.0, Some(0.0)),
            param("down_m", "shift down, m", -100.0, 100.0, Some(0.0)),
        ],
    ),
    kind(
        "delayed",
        Some("DELAYED"),
        "poses arrive later, still in order",
        &[param("extra_s", "added latency, s", 0.0, 10.0, None)],
    ),
];

const IMU_KINDS: &[Kind] = &[
    kind(
        "drift",
        Some("DRIFT"),
        "a bias step on top of the configured bias, in B",
        &[
            param(
                "gyro_x_rad_s",
                "gyro bias step, rad/s",
                -100.0,
                100.0,
                Some(0.0),
            ),
            param(
                "gyro_y_rad_s",
                "gyro bias step, rad/s",
                -100.0,
                100.0,
                Some(0.0),
            ),
            param(
                "gyro_z_rad_s",
                "gyro bias step, rad/s",
                -100.0,
                100.0,
                Some(0.0),
            ),
            param(
                "accel_x_m_s2",
                "accel bias step, m/s²",
                -100.0,
                100.0,
                Some(0.0),
            ),
            param(
                "accel_y_m_s2",
                "accel bias step, m/s²",
                -100.0,
                100.0,
                Some(0.0),
            ),
            param(
                "accel_z_m_s2",
                "accel bias step, m/s²",
                -100.0,
                100.0,
                Some(0.0),
            ),
        ],
    ),
    kind(
        "noise",
        None,
        "extra white noise per sample",
        &[
            param(
                "gyro_std_rad_s",
                "standard deviation, rad/s",
                0.0,
                10.0,
                Some(0.0),
            ),
            param(
                "accel_std_m_s2",
                "standard deviation, m/s²",
                0.0,
                100.0,
                Some(0.0),
            ),
        ],
    ),
    kind(
        "vibration",
        None,
        "a sinusoid on the accelerometer (rotor vibration, aliased as sampled)",
        &[
            param("accel_amplitude_m_s2", "amplitude, m/s²", 0.0, 100.0, None),
            param("frequency_hz", "frequency, Hz", 0.0, 10_000.0, None),
        ],
    ),
    kind(
        "stuck",
        Some("STUCK"),
        "one axis repeats its value (0..2 gyro x, y, z; 3..5 accel x, y, z)",
        &[param("axis", "0..5", 0.0, 5.0, None)],
    ),
    kind(
        "clip",
        None,
        "readings saturate at a full scale too small",
        &[
            param(
                "gyro_range_rad_s",
                "full scale, rad/s",
                0.01,
                100.0,
                Some(100.0),
            ),
            param(
                "accel_range_m_s2",
                "full scale, m/s²",
                0.01,
                1000.0,
                Some(1000.0),
            ),
        ],
    ),
];

const WIND_KINDS: &[Kind] = &[kind(
    "on",
    None,
    "a mean wind in W with Dryden turbulence, and the body drag it causes",
    &[
        param(
            "north_m_s",
            "mean wind toward north, m/s",
            -100.0,
            100.0,
            Some(0.0),
        ),
        param(
            "east_m_s",
            "mean wind toward east, m/s",
            -100.0,
            100.0,
            Some(0.0),
        ),
        param(
            "down_m_s",
            "mean wind downwards, m/s",
            -100.0,
            100.0,
            Some(0.0),
        ),
        param(
            "turbulence_std_m_s",
            "turbulence intensity, m/s",
            0.0,
            20.0,
            Some(0.0),
        ),
    ],
)];

const PAYLOAD_KINDS: &[Kind] = &[kind(
    "on",
    None,
    "a mass attached at an offset from the centre of gravity, in B (dropped when it ends)",
    &[
        param("mass_kg", "mass, kg", 0.0, 100.0, None),
        param("x_m", "offset forward, m", -1.0, 1.0, Some(0.0)),
        param("y_m", "offset right, m", -1.0, 1.0, Some(0.0)),
        param("z_m", "offset down, m", -1.0, 1.0, Some(0.0)),
    ],
)];

const FC_LINK_KINDS: &[Kind] = &[
    kind(
        "off",
        Some("OFF"),
        "the flight controller goes silent (sends nothing) and/or deaf (hears nothing): a broken wire, a hung FC",
        &[
            param("to_bridge", "1: nothing reaches the bridge; 0: the FC still sends", 0.0, 1.0, Some(1.0)),
            param("to_fc", "1: nothing reaches the FC; 0: it still hears the bridge", 0.0, 1.0, Some(1.0)),
        ],
    ),
    kind(
        "garbage",
        Some("GARBAGE"),
        "line noise: random bytes before every datagram and frames with one byte changed (seeded on the fault id)",
        &[
            param("noise_bytes", "random bytes before each datagram", 0.0, 4096.0, Some(16.0)),
            param(
                "corrupt_probability",
                "chance that a frame has one byte changed, 0..1",
                0.0,
                1.0,
                Some(0.5),
            ),
            param("to_bridge", "1: on what the FC sends; 0: not", 0.0, 1.0, Some(1.0)),
            param("to_fc", "1: on what the FC receives; 0: not", 0.0, 1.0, Some(1.0)),
        ],
    ),
];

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
    TargetClass {
        pattern: "rotor-<1..6>",
        doc: "a rotor of the simulated vehicle",
        applier: Applier::Simulator,
        kinds: ROTOR_KINDS,
    },
    TargetClass {
        pattern: "tilt-<1..6>",
        doc: "a tilt drive of the simulated vehicle",
        applier: Applier::Simulator,
        kinds: TILT_KINDS,
    },
    TargetClass {
        pattern: "mocap",
        doc: "the motion capture of the simulated world",
        applier: Applier::Simulator,
        kinds: MOCAP_KINDS,
    },
    TargetClass {
        pattern: "imu",
        doc: "the simulated IMU",
        applier: Applier::Simulator,
        kinds: IMU_KINDS,
    },
    TargetClass {
        pattern: "wind",
        doc: "the air of the simulated world",
        applier: Applier::Simulator,
        kinds: WIND_KINDS,
    },
    TargetClass {
        pattern: "payload",
        doc: "a load on the simulated vehicle",
        applier: Applier::Simulator,
        kinds: PAYLOAD_KINDS,
    },
    TargetClass {
        pattern: "fc-link",
        doc: "the MAVLink link of the emulated flight controller (`--hardware emulated` only; refused otherwise)",
        applier: Applier::Simulator,
        kinds: FC_LINK_KINDS,
    },
];

/// The class of a vehicle target (`rotor-3`, `mocap`, ...) and its part number, if it is one.
pub fn vehicle_target(target: &str) -> Option<(&'static TargetClass, Option<usize>)> {
    let (name, number) = match target.rsplit_once('-') {
        Some((name, n)) if n.chars().all(|c| c.is_ascii_digit()) && !n.is_empty() => {
            (name, n.parse::<usize>().ok())
        }
        _ => (target, None),
    };
    let class = CATALOG.iter().find(|c| {
        c.applier == Applier::Simulator
            && match number {
                Some(_) => c.pattern == format!("{name}-<1..6>"),
                None => c.pattern == name,
            }
    })?;
    if number.is_some_and(|n| !(1..=6).contains(&n)) {
        return None;
    }
    Some((class, number))
}

/// The kind `kind` of vehicle target `target`, if something implements it.
pub fn vehicle_kind(target: &str, kind: &str) -> Option<(&'static Kind, Option<usize>)> {
    let (class, number) = vehicle_target(target)?;
    class
        .kinds
        .iter()
        .find(|k| k.name == kind)
        .map(|k| (k, number))
}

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
