//! What `voliro sim` and `voliro launch` start: the processes of `stack.toml` for the chosen
//! hardware, each with its command line, log and priority, and the order they start in (with
//! emulated hardware the simulator first, whose devices the drivers need).

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::{CpuClaim, Ended, Placement, ProcessConfig, ProcessSpec, StackConfig, Supervisor};

use crate::hardware::{self, HardwareMode, RunDirs};

/// How long the simulator may take to bring up the emulated hardware.
const ENDPOINT_TIMEOUT: Duration = Duration::from_secs(30);

/// Everything the plan depends on.
pub struct PlanOptions<'a> {
    pub scenario: &'a str,
    pub seed: Option<u64>,
    pub bin_dir: &'a Path,
    /// The checkout's (or the vehicle's) config directory.
    pub config_dir: &'a Path,
    /// Where the process logs (and, with emulated hardware, the run's config) go.
    pub work_dir: &'a Path,
    pub namespace: &'a str,
    /// None: real time.
    pub lockstep_timeout_s: Option<f64>,
    pub hardware: HardwareMode,
    /// Simulated time to fly, s; None: until stopped.
    pub duration_s: Option<f64>,
    /// Where the simulator writes its report.
    pub report: Option<&'a Path>,
    /// Lockstep pauses for the supervisor, s.
    pub pauses: &'a [f64],
    /// Extra processes the simulator waits for before its first step (the recorder).
    pub extra_peers: &'a [&'a str],
    /// Extra arguments per process (a scenario's faults).
    pub extra_args: &'a std::collections::BTreeMap<String, Vec<String>>,
    /// The optional processes to start (`--with`).
    pub with: &'a [String],
    /// The one CPU every process runs on (`claim_cpu`); None: any.
    pub cpu: Option<usize>,
    /// The scenario arms the vehicle at its `arm_at_s` (`voliro sim`, whose simulated
    /// operator that is); otherwise only an operator's command does (`voliro launch`).
    pub scenario_arms: bool,
    /// The run ends at the first disarm on the ground after a flight (`voliro sim
    /// --operator-arms`: the operator's flight ends there, though the vehicle could arm again).
    pub end_after_landing: bool,
}

/// The processes to run and where their config is.
pub struct StackPlan {
    pub specs: Vec<(ProcessSpec, ProcessConfig)>,
    /// Emulated hardware: the run's own config (ports rewritten) and device directory.
    pub run_dirs: Option<RunDirs>,
    /// The config directory the processes read.
    pub config_dir: PathBuf,
}

impl StackPlan {
    pub fn names(&self) -> Vec<&str> {
        self.specs.iter().map(|(s, _)| s.name.as_str()).collect()
    }
}

/// The processes of `stack` that run with `hardware`: the drivers only with hardware, the
/// simulator only without real hardware, the optional ones only when named in `with`.
pub fn selected<'s>(
    stack: &'s StackConfig,
    hardware: HardwareMode,
    with: &[String],
) -> Vec<&'s ProcessConfig> {
    stack
        .processes
        .iter()
        .filter(|p| !p.optional || with.contains(&p.name))
        .filter(|p| match hardware {
            HardwareMode::Simulated => !p.only_with_hardware,
            HardwareMode::Emulated => true,
            HardwareMode::Real => p.name != "simulator",
        })
        .collect()
}

/// The processes an arm needs Running (the commander's `--require`): every one that runs
/// besides the simulated world, the commander itself and the optional ones (the ground link),
/// so with hardware the drivers too.
pub fn required_for_arming(processes: &[&ProcessConfig]) -> Vec<String> {
    processes
        .iter()
        .filter(|p| !p.optional && p.name != "simulator" && p.name != "commander")
        .map(|p| p.name.clone())
        .collect()
}

pub fn plan(stack: &StackConfig, options: &PlanOptions) -> anyhow::Result<StackPlan> {
    for name in options.with {
        if !stack
            .processes
            .iter()
            .any(|p| p.optional && &p.name == name)
        {
            anyhow::bail!("--with {name}: stack.toml has no optional process of that name");
        }
    }
    let processes = selected(stack, options.hardware, options.with);
    let run_dirs = match options.hardware {
        HardwareMode::Emulated => Some(hardware::prepare(options.config_dir, options.work_dir)?),
        _ => None,
    };
    let config_dir = run_dirs
        .as_ref()
        .map_or(options.config_dir.to_path_buf(), |d| d.config_dir.clone());
    let mut common = vec!["--namespace".to_string(), options.namespace.to_string()];
    if let Some(timeout) = options.lockstep_timeout_s {
        common.extend([
            "--lockstep".into(),
            "--lockstep-timeout-s".into(),
            timeout.to_string(),
        ]);
    }
    let peers: Vec<&str> = processes
        .iter()
        .map(|p| p.name.as_str())
        .filter(|n| *n != "simulator")
        .chain(options.extra_peers.iter().copied())
        .collect();
    let required = required_for_arming(&processes);
    let args_of = |name: &str| {
        let mut args = common.clone();
        args.extend(options.extra_args.get(name).into_iter().flatten().cloned());
        if voliro_interfaces::SWAPPABLE_PROCESSES
            .iter()
            .any(|(n, _)| *n == name)
        {
            args.extend([
                "--kept-state-max-age-s".into(),
                stack.keeper.max_state_age_s.to_string(),
            ]);
        }
        match name {
            "commander" => {
                args.extend(["--scenario".into(), options.scenario.to_string()]);
                args.extend(["--require".into(), required.join(",")]);
                if options.scenario_arms {
                    args.push("--scenario-arms".into());
                }
            }
            "simulator" => {
                args.extend(["--wait-for".into(), peers.join(",")]);
                // The scenario's `[contact]` table (a wall) is the simulator's to read.
                args.extend(["--scenario".into(), options.scenario.to_string()]);
                if let Some(duration_s) = options.duration_s {
                    args.extend(["--duration-s".into(), duration_s.to_string()]);
                }
                if options.end_after_landing {
                    args.push("--end-after-landing".into());
                }
                if let Some(report) = options.report {
                    args.extend(["--report".into(), report.display().to_string()]);
                }
                if let Some(seed) = options.seed {
                    args.extend(["--seed".into(), seed.to_string()]);
                }
                if !options.pauses.is_empty() {
                    let list: Vec<String> = options.pauses.iter().map(f64::to_string).collect();
                    args.extend(["--pause-at-s".into(), list.join(",")]);
                }
                if let Some(dirs) = &run_dirs {
                    args.extend([
                        "--hardware".into(),
                        "emulated".into(),
                        "--hardware-dir".into(),
                        dirs.hardware_dir.display().to_string(),
                    ]);
                }
            }
            _ => {}
        }
        args
    };
    let realtime = options.lockstep_timeout_s.is_none();
    let specs = processes
        .into_iter()
        .map(|p| {
            let spec = ProcessSpec {
                name: p.name.clone(),
                binary: options.bin_dir.join(&p.name),
                config_dir: config_dir.clone(),
                args: args_of(&p.name),
                log_file: options.work_dir.join(format!("{}.log", p.name)),
                // Real time only: in lockstep the machine's load changes the speed, never the
                // result.
                realtime_priority: p.realtime_priority.filter(|_| realtime),
                cpu: options.cpu,
            };
            (spec, p.clone())
        })
        .collect();
    Ok(StackPlan {
        specs,
        run_dirs,
        config_dir,
    })
}

/// The CPU a run with `placement` holds for its processes, if one (`crate::
/// placement`). Where no CPU can be claimed (every slot taken by dozens of runs, or the claims'
/// directory not writable for this user) the run goes unplaced, and says so: where the
/// processes run changes how fast a run is, never what it computes.
pub fn claim_cpu(placement: Placement) -> Option<CpuClaim> {
    if placement == Placement::Any {
        return None;
    }
    match CpuClaim::least_held() {
        Ok(Some(claim)) => {
            tracing::info!(
                cpu = claim.cpu(),
                other_stacks_on_it = claim.others_on_cpu(),
                "the stack's processes run on one CPU"
            );
            Some(claim)
        }
        Ok(None) => {
            tracing::warn!("every CPU slot is claimed: the stack's processes run anywhere");
            None
        }
        Err(e) => {
            tracing::warn!(
                dir = %crate::placement::claims_dir().display(),
                error = %e,
                "cannot claim a CPU: the stack's processes run anywhere"
            );
            None
        }
    }
}

/// Starts every process of the plan. With emulated hardware the simulator goes first: it owns
/// the emulated devices, and the drivers start once it has said where its flight controller
/// listens. `on_failure` turns a process that ends meanwhile into the caller's error.
pub fn start(
    plan: &StackPlan,
    supervisor: &mut Supervisor,
    on_failure: impl Fn(&Ended) -> anyhow::Error,
) -> anyhow::Result<()> {
    if let Some(dirs) = &plan.run_dirs {
        supervisor.start("simulator")?;
        let fc =
            hardware::wait_for_endpoint(&dirs.hardware_dir, ENDPOINT_TIMEOUT, || match supervisor
                .poll()?
                .first()
            {
                Some(e) => Err(on_failure(e)),
                None => Ok(()),
            })?;
        hardware::point_bridge_at(&dirs.config_dir, fc)?;
    }
    for name in plan.names() {
        if plan.run_dirs.is_some() && name == "simulator" {
            continue;
        }
        supervisor.start(name)?;
    }
    Ok(())
}
