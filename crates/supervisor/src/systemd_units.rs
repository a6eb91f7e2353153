//! `voliro systemd --out DIR`: the stack as systemd units, made from `stack.toml` (no second
//! description of the graph exists): one `voliro-<process>.service` per process and a
//! `voliro.target` that starts them all.
//!
//! - `Type=notify`: the runtime sends READY=1 once the process's ports exist and its loop runs,
//!   and WATCHDOG=1 only while its cycles progress, so systemd restarts a hung loop
//!   (`WatchdogSec=` is the process's `hang_timeout_s`).
//! - `Restart=`, `StartLimitBurst=`/`StartLimitIntervalSec=` come from its restart policy.
//! - `After=`/`Wants=` come from the graph: a process starts after the producers of the topics
//!   it triggers on and reads.
//! - `CPUSchedulingPolicy=fifo` at its `realtime_priority`, and `LimitMEMLOCK=infinity` for the
//!   memory it locks before its first cycle.
//! - It runs as the unprivileged user `voliro`, never root; logs go to the journal.
//! - A swappable process starts with `--resume`, after `voliro-keeper.service`, which keeps
//!   its handover state: a unit systemd restarts resumes from its dead instance's last cycle.
//! - iceoryx2 has no access rights of its own: it creates its files owner-only (0600, unless
//!   built with its `dev_permissions` feature, which this stack does not enable), and
//!   `UMask=0077` makes its directories owner-only too, so no other user can open the stack's
//!   services. Its root path moves from `/tmp/iceoryx2/` (which `PrivateTmp=` would hide) to
//!   the units' shared `RuntimeDirectory=`: the vehicle's `iceoryx2.toml`, written beside the
//!   units, says so.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::{ProcessConfig, RestartPolicy, StackConfig};
use anyhow::Context;

use crate::hardware::HardwareMode;
use crate::stack_plan;

/// What the units are made for.
pub struct UnitOptions {
    /// Where the binaries are installed.
    pub bin_dir: PathBuf,
    /// Where the config is installed (stack.toml, vehicle.toml, ...).
    pub config_dir: PathBuf,
    pub namespace: String,
    /// The unprivileged user (and group) the stack runs as.
    pub user: String,
    pub hardware: HardwareMode,
    /// The commander's mission.
    pub scenario: String,
    /// The optional processes of stack.toml that get a unit too (e.g. `gcs-bridge`).
    pub with: Vec<String>,
}

/// The directory under /run the units share, and iceoryx2's root inside it.
pub const RUNTIME_DIRECTORY: &str = "voliro";
pub const IOX2_ROOT: &str = "/run/voliro/iceoryx2/";

fn unit_name(process: &str) -> String {
    format!("voliro-{process}.service")
}

/// The state keeper's unit (`voliro keeper`): without it a restarted unit starts from zero.
const KEEPER: &str = "voliro-keeper.service";

/// The running processes that produce what `process` triggers on or reads: it wants them,
/// and starts after them. The graph is a loop, closed by the actuator command: a process that
/// takes the command (a driver, the simulated world) starts without waiting for the allocator,
/// so that the ordering has no cycle. An optional process (the ground link) is nobody's
/// prerequisite: the stack flies without it, and it both reads the chain and feeds it (mocap,
/// setpoints), which would close another cycle.
fn producers<'a>(
    stack: &'a StackConfig,
    process: &ProcessConfig,
    running: &[&str],
) -> Vec<&'a str> {
    let wanted: Vec<&String> = std::iter::once(&process.trigger)
        .chain(&process.reads)
        .filter(|t| t.as_str() != voliro_interfaces::ACTUATOR_COMMAND.name)
        .collect();
    let mut names: Vec<&str> = stack
        .processes
        .iter()
        .filter(|p| !p.optional && p.publishes.iter().any(|t| wanted.contains(&t)))
        .map(|p| p.name.as_str())
        .filter(|n| *n != process.name && running.contains(n))
        .collect();
    names.sort_unstable();
    names.dedup();
    names
}

fn service(stack: &StackConfig, p: &ProcessConfig, running: &[&str], o: &UnitOptions) -> String {
    let mut unit = String::new();
    let swappable = crate::config::swappable(&p.name);
    let mut after: Vec<String> = producers(stack, p, running)
        .iter()
        .map(|n| unit_name(n))
        .collect();
    if swappable {
        after.insert(0, KEEPER.to_string());
    }
    let _ = writeln!(
        unit,
        "# Made by `voliro systemd` from stack.toml; edit stack.toml, not this file."
    );
    let _ = writeln!(unit, "[Unit]");
    let _ = writeln!(
        unit,
        "Description=Voliro flight stack: {} (triggered by {})",
        p.name, p.trigger
    );
    let _ = writeln!(unit, "PartOf=voliro.target");
    if !after.is_empty() {
        let _ = writeln!(unit, "After={}", after.join(" "));
        let _ = writeln!(unit, "Wants={}", after.join(" "));
    }
    if let Some(limit) = p.restart_limit {
        let _ = writeln!(unit, "StartLimitIntervalSec={}", seconds(limit.within_s));
        let _ = writeln!(unit, "StartLimitBurst={}", limit.count + 1);
    }
    let _ = writeln!(unit);
    let _ = writeln!(unit, "[Service]");
    let _ = writeln!(unit, "Type=notify");
    let _ = writeln!(unit, "NotifyAccess=main");
    let mut exec = format!(
        "ExecStart={} --config-dir {} --namespace {}",
        o.bin_dir.join(&p.name).display(),
        o.config_dir.display(),
        o.namespace
    );
    if p.name == "commander" {
        // No --scenario-arms: on the vehicle only an operator's command arms.
        let selected: Vec<&ProcessConfig> = stack
            .processes
            .iter()
            .filter(|q| running.contains(&q.name.as_str()))
            .collect();
        let required = stack_plan::required_for_arming(&selected);
        let _ = write!(
            exec,
            " --scenario {} --require {}",
            o.scenario,
            required.join(",")
        );
    }
    if swappable {
        // A restart resumes from the state the keeper kept; on a first start there is none,
        // and the process starts from its initial state after this wait.
        let _ = write!(
            exec,
            " --resume --handover-timeout-s 1 --kept-state-max-age-s {}",
            stack.keeper.max_state_age_s
        );
    }
    let _ = writeln!(unit, "{exec}");
    let _ = writeln!(unit, "Restart={}", p.restart.systemd());
    if p.restart != RestartPolicy::Never {
        // The supervisor restarts at once too: every millisecond without the process is a
        // millisecond the vehicle holds its last command.
        let _ = writeln!(unit, "RestartSec=50ms");
    }
    let _ = writeln!(unit, "WatchdogSec={}", seconds(p.hang_timeout_s));
    let _ = writeln!(unit, "TimeoutStartSec=30s");
    let _ = writeln!(unit, "TimeoutStopSec=5s");
    let _ = writeln!(unit, "User={}", o.user);
    let _ = writeln!(unit, "Group={}", o.user);
    let _ = writeln!(unit, "UMask=0077");
    let _ = writeln!(unit, "RuntimeDirectory={RUNTIME_DIRECTORY}");
    // Shared by every unit: it must outlive each one of them.
    let _ = writeln!(unit, "RuntimeDirectoryPreserve=yes");
    let _ = writeln!(unit, "RuntimeDirectoryMode=0700");
    if let Some(priority) = p.realtime_priority {
        let _ = writeln!(unit, "CPUSchedulingPolicy=fifo");
        let _ = writeln!(unit, "CPUSchedulingPriority={priority}");
        // A real-time process locks its memory before its first cycle (`voliro_runtime::
        // realtime::lock_memory`); as an unprivileged user it needs the limit lifted.
        let _ = writeln!(unit, "LimitMEMLOCK=infinity");
    }
    let _ = writeln!(unit, "StandardOutput=journal");
    let _ = writeln!(unit, "StandardError=journal");
    let _ = writeln!(unit, "SyslogIdentifier=voliro-{}", p.name);
    let _ = writeln!(unit, "NoNewPrivileges=yes");
    let _ = writeln!(unit, "PrivateTmp=yes");
    let _ = writeln!(unit, "ProtectSystem=strict");
    let _ = writeln!(unit, "ProtectHome=yes");
    if p.only_with_hardware {
        // The serial ports of the drives and the flight controller.
        let _ = writeln!(unit, "SupplementaryGroups=dialout");
    }
    let _ = writeln!(unit);
    let _ = writeln!(unit, "[Install]");
    let _ = writeln!(unit, "WantedBy=voliro.target");
    unit
}

fn seconds(s: f64) -> String {
    format!("{}ms", (s * 1e3).round() as u64)
}

fn keeper(o: &UnitOptions, realtime_priority: u8) -> String {
    format!(
        "# Made by `voliro systemd` from stack.toml; edit stack.toml, not this file.\n\
         [Unit]\n\
         Description=Voliro flight stack: the handover state of its processes, for their restarts\n\
         PartOf=voliro.target\n\
         \n\
         [Service]\n\
         Type=notify\n\
         NotifyAccess=main\n\
         ExecStart={} keeper --config-dir {} --namespace {} --state-dir /run/{RUNTIME_DIRECTORY}/kept-{}\n\
         Restart=always\n\
         RestartSec=50ms\n\
         WatchdogSec=1s\n\
         User={user}\n\
         Group={user}\n\
         UMask=0077\n\
         RuntimeDirectory={RUNTIME_DIRECTORY}\n\
         RuntimeDirectoryPreserve=yes\n\
         RuntimeDirectoryMode=0700\n\
         CPUSchedulingPolicy=fifo\n\
         CPUSchedulingPriority={realtime_priority}\n\
         StandardOutput=journal\n\
         StandardError=journal\n\
         SyslogIdentifier=voliro-keeper\n\
         NoNewPrivileges=yes\n\
         PrivateTmp=yes\n\
         ProtectSystem=strict\n\
         ProtectHome=yes\n\
         \n\
         [Install]\n\
         WantedBy=voliro.target\n",
        o.bin_dir.join("voliro").display(),
        o.config_dir.display(),
        o.namespace,
        o.namespace,
        user = o.user,
    )
}

fn target(running: &[&str]) -> String {
    let units: Vec<String> = std::iter::once(KEEPER.to_string())
        .chain(running.iter().map(|n| unit_name(n)))
        .collect();
    format!(
        "# Made by `voliro systemd` from stack.toml; edit stack.toml, not this file.\n\
         [Unit]\n\
         Description=Voliro flight stack\n\
         Wants={}\n\
         After=network.target\n\
         \n\
         [Install]\n\
         WantedBy=multi-user.target\n",
        units.join(" ")
    )
}

/// The vehicle's iceoryx2 settings: the checkout's, with the root path in the units' runtime
/// directory.
fn vehicle_iceoryx2(source: &Path) -> anyhow::Result<String> {
    let path = source.join("iceoryx2.toml");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let from = "root-path = \"/tmp/iceoryx2/\"";
    if !text.contains(from) {
        anyhow::bail!("{}: no `{from}` to move into {IOX2_ROOT}", path.display());
    }
    Ok(text.replace(
        from,
        &format!("# Under systemd: the units' shared RuntimeDirectory (PrivateTmp hides /tmp).\nroot-path = \"{IOX2_ROOT}\""),
    ))
}

/// Writes the units and the vehicle's `iceoryx2.toml` into `out`; `source` is the config
/// directory they are made from. Returns the files written.
pub fn write_units(
    stack: &StackConfig,
    source: &Path,
    options: &UnitOptions,
    out: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    for (what, path) in [
        ("bin dir", &options.bin_dir),
        ("config dir", &options.config_dir),
    ] {
        if !path.is_absolute() {
            anyhow::bail!(
                "the {what} {} must be an absolute path: systemd starts from /",
                path.display()
            );
        }
    }
    if options.namespace.is_empty() || options.namespace.contains(char::is_whitespace) {
        anyhow::bail!("namespace {:?}: must be one word", options.namespace);
    }
    for name in &options.with {
        if !stack
            .processes
            .iter()
            .any(|p| p.optional && &p.name == name)
        {
            anyhow::bail!("--with {name}: stack.toml has no optional process of that name");
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let processes = stack_plan::selected(stack, options.hardware, &options.with);
    let running: Vec<&str> = processes.iter().map(|p| p.name.as_str()).collect();
    let mut written = Vec::new();
    for p in &processes {
        let path = out.join(unit_name(&p.name));
        std::fs::write(&path, service(stack, p, &running, options))
            .with_context(|| format!("cannot write {}", path.display()))?;
        written.push(path);
    }
    let path = out.join(KEEPER);
    std::fs::write(&path, keeper(options, stack.keeper.realtime_priority))
        .with_context(|| format!("cannot write {}", path.display()))?;
    written.push(path);
    let path = out.join("voliro.target");
    std::fs::write(&path, target(&running))
        .with_context(|| format!("cannot write {}", path.display()))?;
    written.push(path);
    let path = out.join("iceoryx2.toml");
    std::fs::write(&path, vehicle_iceoryx2(source)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    written.push(path);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> StackConfig {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let text = std::fs::read_to_string(dir.join("stack.toml")).unwrap();
        let stack: StackConfig = toml::from_str(&text).unwrap();
        stack.validate().unwrap();
        stack
    }

    fn options(hardware: HardwareMode) -> UnitOptions {
        UnitOptions {
            bin_dir: "/opt/voliro/bin".into(),
            config_dir: "/etc/voliro".into(),
            namespace: "vehicle".into(),
            user: "voliro".into(),
            hardware,
            scenario: "hold".into(),
            with: Vec::new(),
        }
    }

    #[test]
    fn an_optional_process_gets_a_unit_only_when_asked_for() {
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let out = std::env::temp_dir().join(format!("voliro-units-with-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let without = write_units(&shipped(), &source, &options(HardwareMode::Real), &out).unwrap();
        assert!(!without
            .iter()
            .any(|p| p.ends_with("voliro-gcs-bridge.service")));
        let mut o = options(HardwareMode::Real);
        o.with = vec!["gcs-bridge".into()];
        let with = write_units(&shipped(), &source, &o, &out).unwrap();
        assert!(with
            .iter()
            .any(|p| p.ends_with("voliro-gcs-bridge.service")));
        let target = std::fs::read_to_string(out.join("voliro.target")).unwrap();
        assert!(target.contains("voliro-gcs-bridge.service"), "{target}");
        o.with = vec!["allocator".into()];
        let e = write_units(&shipped(), &source, &o, &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no optional process"), "{e}");
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn a_unit_says_what_stack_toml_says() {
        let stack = shipped();
        let running: Vec<&str> = stack_plan::selected(&stack, HardwareMode::Real, &[])
            .iter()
            .map(|p| p.name.as_str())
            .collect();
        assert!(!running.contains(&"simulator"));
        let p = stack.process("position-control").unwrap();
        let unit = service(&stack, p, &running, &options(HardwareMode::Real));
        assert!(unit.contains("Type=notify"), "{unit}");
        assert!(unit.contains("Restart=on-failure"), "{unit}");
        assert!(
            unit.contains("StartLimitBurst=6") && unit.contains("StartLimitIntervalSec=10000ms")
        );
        assert!(unit.contains("WatchdogSec=500ms"), "{unit}");
        assert!(
            unit.contains("CPUSchedulingPolicy=fifo") && unit.contains("CPUSchedulingPriority=50")
        );
        assert!(unit.contains("User=voliro") && unit.contains("UMask=0077"));
        // It triggers on the estimate and reads the commander's setpoint.
        assert!(
            unit.contains(
                "After=voliro-keeper.service voliro-commander.service voliro-estimator.service"
            ),
            "{unit}"
        );
        assert!(unit.contains("--resume --handover-timeout-s 1"), "{unit}");
        assert!(unit.contains(
            "ExecStart=/opt/voliro/bin/position-control --config-dir /etc/voliro --namespace vehicle"
        ));
        // With real hardware the estimator's IMU comes from the ESC bridge.
        let e = service(
            &stack,
            stack.process("estimator").unwrap(),
            &running,
            &options(HardwareMode::Real),
        );
        assert!(
            e.contains("After=voliro-keeper.service voliro-esc-bridge.service"),
            "{e}"
        );
        // A driver owns hardware and has no state to resume.
        let driver = service(
            &stack,
            stack.process("tilt-driver").unwrap(),
            &running,
            &options(HardwareMode::Real),
        );
        assert!(
            !driver.contains("--resume") && !driver.contains("keeper"),
            "{driver}"
        );
        assert!(!unit.contains("User=root"));
        // On the vehicle only an operator arms: the commander never gets --scenario-arms, and
        // an arm needs every process the units run, the drivers included.
        let c = service(
            &stack,
            stack.process("commander").unwrap(),
            &running,
            &options(HardwareMode::Real),
        );
        assert!(!c.contains("--scenario-arms"), "{c}");
        assert!(
            c.contains(
                "--require estimator,position-control,attitude-control,allocator,tilt-driver,esc-bridge"
            ),
            "{c}"
        );
        // The keeper is real-time too, below the controllers.
        let k = keeper(&options(HardwareMode::Real), stack.keeper.realtime_priority);
        assert!(
            k.contains("CPUSchedulingPolicy=fifo") && k.contains("CPUSchedulingPriority=45"),
            "{k}"
        );
    }

    #[test]
    fn the_vehicles_iceoryx2_settings_move_the_root_path_only() {
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let text = vehicle_iceoryx2(&source).unwrap();
        assert!(text.contains("root-path = \"/run/voliro/iceoryx2/\""));
        assert!(!text.contains("/tmp/iceoryx2"));
        let original = std::fs::read_to_string(source.join("iceoryx2.toml")).unwrap();
        assert_eq!(text.lines().count(), original.lines().count() + 1);
    }

    #[test]
    fn relative_paths_are_refused() {
        let mut o = options(HardwareMode::Real);
        o.bin_dir = "target/release".into();
        let out = std::env::temp_dir().join(format!("voliro-units-{}", std::process::id()));
        let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let e = write_units(&shipped(), &source, &o, &out)
            .unwrap_err()
            .to_string();
        assert!(e.contains("absolute"), "{e}");
    }
}
