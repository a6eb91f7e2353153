//! BENCHMARKS.md from one run: every figure beside the baselines of the same run.

use std::fmt::Write;

use voliro_supervisor::Placement;

use super::ring::Transport;
use super::{BenchReport, RingResult};

fn placed(placement: Placement) -> &'static str {
    match placement {
        Placement::Any => "any CPU",
        Placement::OneCpu => "one CPU",
    }
}

fn ratio(value: f64, base: Option<f64>) -> String {
    match base {
        Some(b) if b > 0.0 && value.is_finite() => format!("{:.2}×", value / b),
        _ => "–".into(),
    }
}

fn ring_name(r: &RingResult) -> String {
    match r.transport {
        Transport::Futex => "raw futex on shared memory".into(),
        Transport::Uds => "Unix datagram sockets".into(),
        Transport::Stack => format!("iceoryx2, the stack's ports, wake-up `{}`", r.wakeup),
        Transport::Slice => format!("iceoryx2 slices, {} B, doorbell", r.message_bytes),
    }
}

pub fn markdown(report: &BenchReport) -> String {
    let mut md = String::new();
    let futex = report
        .baseline(Transport::Futex, "futex")
        .map(|r| r.cycle_us.p50);
    let futex_p999 = report
        .baseline(Transport::Futex, "futex")
        .map(|r| r.cycle_us.p999);
    let futex_on = |placement| {
        report
            .baseline_on(Transport::Futex, "futex", placement)
            .map(|r| r.cycle_us.p50)
    };
    let futex_paced_on = |placement| report.paced_on(Transport::Futex, "futex", placement);
    let uds_paced_cpu_on = |placement| {
        report
            .paced_on(Transport::Uds, "uds", placement)
            .map(|r| r.cpu_cores)
    };
    let _ = writeln!(md, "# Benchmarks\n");
    let _ = writeln!(
        md,
        "Written by `voliro bench` (`tools/voliro/src/bench/`): one run, every figure beside the \
         baselines measured in that same run. This machine is shared and noisy: only figures \
         of one run compare.{}\n",
        if report.quick {
            " **This is a `--quick` run (a smoke test): its figures are not worth quoting.**"
        } else {
            ""
        }
    );
    let _ = writeln!(md, "- Command: `{}`", report.command);
    let _ = writeln!(
        md,
        "- Started: {}, took {:.0} s",
        report.started_utc, report.duration_s
    );
    let _ = writeln!(
        md,
        "- Machine: {}, {} cores, Linux {}; load average at the start: {}\n",
        report.machine.cpu,
        report.machine.cores,
        report.machine.kernel,
        report.machine.load_average_at_start
    );

    if !report.rings.is_empty() {
        let _ = writeln!(
            md,
            "## Baselines: a ring of five processes, 136-byte messages\n"
        );
        let _ = writeln!(
            md,
            "Each stage sleeps until its input comes and passes it on (`voliro bench-stage`); \
             stage 0 times each cycle of the five hops. Each ring runs twice: where the \
             scheduler puts its stages (any CPU: the floor the targets name), and with every \
             stage on one CPU (as a lockstep stack runs, `[placement]` in stack.toml), where a \
             wake-up never has to wake an idle CPU. Back to back:\n"
        );
        let _ = writeln!(
            md,
            "| transport | placement | cycles/s | cycle p50 | p99 | p99.9 | max | p50 ÷ futex ring, same placement |\n|---|---|---|---|---|---|---|---|"
        );
        for r in report.rings.iter().filter(|r| r.rate_hz == 0.0) {
            let _ = writeln!(
                md,
                "| {} | {} | {:.0} | {:.1} µs | {:.1} µs | {:.1} µs | {:.0} µs | {} |",
                ring_name(r),
                placed(r.placement),
                r.cycles_per_s,
                r.cycle_us.p50,
                r.cycle_us.p99,
                r.cycle_us.p999,
                r.cycle_us.max,
                ratio(r.cycle_us.p50, futex_on(r.placement))
            );
        }
        let _ = writeln!(md, "\nPaced at 1 kHz (each stage idle between cycles):\n");
        let _ = writeln!(
            md,
            "| transport | placement | cycle p50 | p99 | p99.9 | CPU, whole ring | CPU ÷ Unix-socket ring, same placement |\n|---|---|---|---|---|---|---|"
        );
        for r in report.rings.iter().filter(|r| r.rate_hz > 0.0) {
            let _ = writeln!(
                md,
                "| {} | {} | {:.1} µs | {:.1} µs | {:.1} µs | {:.1} % of a core | {} |",
                ring_name(r),
                placed(r.placement),
                r.cycle_us.p50,
                r.cycle_us.p99,
                r.cycle_us.p999,
                r.cpu_cores * 100.0,
                ratio(r.cpu_cores, uds_paced_cpu_on(r.placement))
            );
        }
        md.push('\n');
    }

    if !report.lockstep.is_empty() {
        let _ = writeln!(md, "## The stack in lockstep\n");
        let _ = writeln!(
            md,
            "`voliro sim {}` (lockstep, default seed) with each wake-up mechanism \
             (`VOLIRO_WAKEUP`): `futex` is the stack's doorbell (the default), `iceoryx2` its \
             event service with a listener only where a port has waited, `iceoryx2-eager` a \
             listener on every waking port (the stack before the doorbell); each on one CPU \
             (`--placement one-cpu`, the default) and where the scheduler puts them \
             (`--placement any`, the stack before). Each variant flies {} times, the \
             variants interleaved; the row is the median flight, the last column every \
             flight's wall time per step. Target: a step ≤ 1.5× the futex ring's cycle p50.\n",
            report.lockstep[0].scenario,
            report.lockstep[0].flights_wall_per_step_us.len()
        );
        let _ = writeln!(
            md,
            "| wake-up | placement | steps | wall per step | ÷ futex ring p50 (any CPU) | ÷ futex ring p50, same placement | real-time factor | chain p50 | chain p99 | every flight, per step |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for l in &report.lockstep {
            let flights: Vec<String> = l
                .flights_wall_per_step_us
                .iter()
                .map(|us| format!("{us:.1}"))
                .collect();
            let _ = writeln!(
                md,
                "| `{}` | {} | {} | {:.1} µs | {} | {} | {:.2} | {:.1} µs | {:.1} µs | {} µs |",
                l.wakeup,
                placed(l.placement),
                l.steps,
                l.wall_per_step_us,
                ratio(l.wall_per_step_us, futex),
                ratio(l.wall_per_step_us, futex_on(l.placement)),
                l.real_time_factor,
                l.chain_latency_us.p50,
                l.chain_latency_us.p99,
                flights.join(" / ")
            );
        }
        let _ = writeln!(
            md,
            "\nWake-ups per simulated step, summed over the stack's processes (counted by the \
             runtime, `voliro_runtime::wakeups`): notifications sent, listeners they reached, \
             kernel calls they made, waits, waits that slept in the kernel, waits a \
             notification ended, wake-ups that found nothing new, timeouts.\n"
        );
        let _ = writeln!(
            md,
            "| wake-up | placement | notifications | listeners reached | wake syscalls | waits | slept | woken | empty wake-ups | timeouts |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for l in &report.lockstep {
            let w = &l.wakeups_per_step;
            let _ = writeln!(
                md,
                "| `{}` | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} |",
                l.wakeup,
                placed(l.placement),
                w.notifications,
                w.listeners_notified,
                w.wake_syscalls,
                w.waits,
                w.sleeps,
                w.woken,
                w.empty_wakes,
                w.timeouts
            );
        }
        let _ = writeln!(
            md,
            "\nPer process (the runs on one CPU; placement changes no count):\n"
        );
        let _ = writeln!(
            md,
            "| wake-up | process | notifications | listeners reached | waits | slept | empty wake-ups |\n|---|---|---|---|---|---|---|"
        );
        for l in report
            .lockstep
            .iter()
            .filter(|l| l.placement == Placement::OneCpu)
        {
            for (process, w) in &l.wakeups_per_step_by_process {
                let _ = writeln!(
                    md,
                    "| `{}` | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
                    l.wakeup,
                    process,
                    w.notifications,
                    w.listeners_notified,
                    w.waits,
                    w.sleeps,
                    w.empty_wakes
                );
            }
        }
        md.push('\n');
    }

    if !report.realtime.is_empty() {
        let _ = writeln!(md, "## The stack in real time at 1 kHz\n");
        let _ = writeln!(
            md,
            "`voliro sim` with `--realtime` on a generated hover of the given length (take-off, \
             hold, landing). The chain latency runs from the IMU sample's publication to the \
             arrival of the actuator command answering it, stamped by the simulator when it \
             arrives (it sleeps on the command topic between ticks). A deadline miss is a cycle \
             answered later than 1 ms, or not at all. CPU from `/proc/<pid>/stat` over the \
             flight. Targets: p50 ≤ 1.5× and p99.9 ≤ 3× the futex ring's cycle (at 1 kHz), the \
             stack's CPU ≤ the Unix-socket ring's at 1 kHz; each ratio against the ring of the \
             same placement. The stack's CPU is given with the simulator and without it (the \
             simulated vehicle and sensors, which on the vehicle are not a process of the stack: \
             the drivers are).\n"
        );
        let _ = writeln!(
            md,
            "| run | s | chain p50 | p99 | p99.9 | max | p50 ÷ futex ring (1 kHz) | p99.9 ÷ futex ring (1 kHz) | deadline misses | SCHED_FIFO | stack CPU | ÷ Unix-socket ring CPU | without the simulator | ÷ Unix-socket ring CPU |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        );
        for r in &report.realtime {
            let futex_paced_p50 = futex_paced_on(r.placement).map(|r| r.cycle_us.p50);
            let futex_paced_p999 = futex_paced_on(r.placement).map(|r| r.cycle_us.p999);
            let _ = writeln!(
                md,
                "| {} | {:.1} | {:.1} µs | {:.1} µs | {:.1} µs | {:.0} µs | {} | {} | {} of {} | {} of {} processes | {:.1} % of a core | {} | {:.1} % | {} |",
                r.label,
                r.duration_s,
                r.chain_latency_us.p50,
                r.chain_latency_us.p99,
                r.chain_latency_us.p999,
                r.chain_latency_us.max,
                ratio(r.chain_latency_us.p50, futex_paced_p50),
                ratio(r.chain_latency_us.p999, futex_paced_p999),
                r.deadline_misses,
                r.steps,
                r.fifo_processes,
                r.watched_processes,
                r.stack_cpu_cores * 100.0,
                ratio(r.stack_cpu_cores, uds_paced_cpu_on(r.placement)),
                (r.stack_cpu_cores - r.simulator_cpu_cores) * 100.0,
                ratio(
                    r.stack_cpu_cores - r.simulator_cpu_cores,
                    uds_paced_cpu_on(r.placement)
                )
            );
        }
        let _ = writeln!(
            md,
            "\n(The back-to-back futex ring, for comparison: p50 {}, p99.9 {}.)\n",
            futex.map_or("–".into(), |v| format!("{v:.1} µs")),
            futex_p999.map_or("–".into(), |v| format!("{v:.1} µs"))
        );
        let _ = writeln!(
            md,
            "CPU (% of one core) and peak resident memory per process:\n"
        );
        let _ = writeln!(md, "| run | process | CPU | RSS |\n|---|---|---|---|");
        for r in &report.realtime {
            for p in &r.processes {
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.2} % | {:.1} MB |",
                    r.label,
                    p.name,
                    p.cpu_fraction * 100.0,
                    p.rss_kb as f64 / 1024.0
                );
            }
        }
        md.push('\n');
    }

    if !report.compute.is_empty() {
        let _ = writeln!(md, "## Compute per cycle\n");
        let _ = writeln!(
            md,
            "Each stage's library call in one process, the stack's config, batches of 100 calls \
             (the median batch; `tools/voliro/src/bench/compute.rs`). Targets: allocation \
             unconstrained ≤ 1 µs, EKF propagation ≤ 2 µs.\n"
        );
        let _ = writeln!(
            md,
            "| call | median | fastest batch | ÷ futex ring p50 | calls | note |\n|---|---|---|---|---|---|"
        );
        for c in &report.compute {
            let _ = writeln!(
                md,
                "| {} | {:.2} µs | {:.2} µs | {} | {} | {} |",
                c.name,
                c.ns_per_call * 1e-3,
                c.min_ns_per_call * 1e-3,
                ratio(c.ns_per_call * 1e-3, futex),
                c.calls,
                c.note
            );
        }
        md.push('\n');
    }

    if !report.scale.is_empty() {
        let _ = writeln!(md, "## Several simulations at once\n");
        let _ = writeln!(
            md,
            "N lockstep `voliro sim` runs started together, each its own stack of processes; \
             on one CPU each (the CPU the fewest running stacks hold), or anywhere.\n"
        );
        let _ = writeln!(
            md,
            "| simulations | placement | steps/s, all together | ÷ one simulation | wall per step, each | ÷ futex ring p50 (any CPU) |\n|---|---|---|---|---|---|"
        );
        for s in &report.scale {
            let one = report
                .scale
                .iter()
                .find(|o| o.placement == s.placement && o.simulations == 1)
                .map(|o| o.steps_per_s);
            let _ = writeln!(
                md,
                "| {} | {} | {:.0} | {} | {:.1} µs | {} |",
                s.simulations,
                placed(s.placement),
                s.steps_per_s,
                ratio(s.steps_per_s, one),
                s.wall_per_step_us,
                ratio(s.wall_per_step_us, futex)
            );
        }
        md.push('\n');
    }

    if !report.sizes.is_empty() {
        let _ = writeln!(md, "## Message size over iceoryx2\n");
        let _ = writeln!(
            md,
            "The five-process ring over iceoryx2 `[u8]` slices of each size, woken by the \
             doorbell; each producer writes its 136-byte message in place and the transport \
             copies nothing, so the cycle should not grow with the size.\n"
        );
        let smallest = report.sizes.first().map(|r| r.cycle_us.p50);
        let _ = writeln!(
            md,
            "| message | cycle p50 | p99 | ÷ smallest | ÷ futex ring p50 |\n|---|---|---|---|---|"
        );
        for r in &report.sizes {
            let _ = writeln!(
                md,
                "| {} B | {:.1} µs | {:.1} µs | {} | {} |",
                r.message_bytes,
                r.cycle_us.p50,
                r.cycle_us.p99,
                ratio(r.cycle_us.p50, smallest),
                ratio(r.cycle_us.p50, futex)
            );
        }
        md.push('\n');
    }
    md
}
