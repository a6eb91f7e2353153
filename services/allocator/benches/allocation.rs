//! `cargo bench -p voliro-allocator --bench allocation`: the solve time per 1 kHz cycle of
//! both allocation methods (p50, p99, max over 20 000 scripted cycles; `bench::solve_times`),
//! for the reference vehicle and one 1.35 times as heavy. A plain harness: criterion reports
//! means, and the figure that matters at 1 kHz is the worst cycle.

use voliro_allocator::bench::solve_times;
use voliro_allocator::{AllocationMethod, AllocatorConfig};

fn shipped() -> AllocatorConfig {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/allocator.toml"
    ))
    .expect("config/allocator.toml is readable");
    AllocatorConfig::from_toml_str(&text).expect("shipped config is valid")
}

fn main() {
    // `cargo test --benches` passes no `--bench`: a short run, so the bench is exercised.
    let cycles = if std::env::args().any(|a| a == "--bench") {
        20_000
    } else {
        200
    };
    for method in [
        AllocationMethod::Differential,
        AllocationMethod::PseudoInverse,
    ] {
        for mass_scale in [1.0, 1.35] {
            let config = AllocatorConfig {
                method,
                ..shipped()
            };
            let t = solve_times(&config, cycles, mass_scale).expect("the scripted run allocates");
            println!(
                "{method:?} mass x{mass_scale}: {} cycles, solve p50 {:.1} us, p99 {:.1} us, max {:.1} us; best of {} p50 {:.1} us, max {:.1} us; largest tilt step {:.4} rad",
                t.cycles, t.p50_us, t.p99_us, t.max_us, voliro_allocator::bench::REPEATS,
                t.best_of_repeats_p50_us, t.best_of_repeats_max_us, t.max_tilt_step_rad
            );
        }
    }
}
