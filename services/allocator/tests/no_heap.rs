//! The hot path must not touch the heap: a counting global allocator checks every path.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::*;
use nalgebra::Vector3;
use voliro_allocator::prelude::*;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn allocate_does_not_allocate_on_any_solver_path() {
    let w = weight_n();
    let cases = [
        (
            Vector3::new(0.0, 0.0, -w),
            Vector3::zeros(),
            SolveOutcome::PseudoInverse,
        ),
        (
            Vector3::new(45.0, 0.0, -w),
            Vector3::zeros(),
            SolveOutcome::Redistributed,
        ),
        (
            Vector3::new(0.0, 0.0, -100.0),
            Vector3::zeros(),
            SolveOutcome::ForceReduced { force_scale: 0.0 },
        ),
        (
            Vector3::new(0.0, 0.0, -w),
            Vector3::new(0.0, 0.0, 200.0),
            SolveOutcome::WrenchScaled { wrench_scale: 0.0 },
        ),
    ];
    for config in [plain_config(), shipped_config()] {
        let a = allocator(&config);
        for (force, moment, expected) in cases {
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            let out = a.allocate(force, moment, &[0.1; N]);
            let after = ALLOCATIONS.load(Ordering::SeqCst);
            let out = out.expect("finite");
            assert_eq!(
                std::mem::discriminant(&out.outcome),
                std::mem::discriminant(&expected)
            );
            assert_eq!(after, before, "{:?} allocated", out.outcome);
        }
        // The differential allocation, from no command and from the last one.
        let mut previous = None;
        for (force, moment, _) in cases {
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            let out = a.allocate_differential(force, moment, &[0.1; N], previous.as_ref());
            assert_eq!(
                ALLOCATIONS.load(Ordering::SeqCst),
                before,
                "differential allocated"
            );
            let out = out.expect("finite");
            previous = Some((out.rotor_speed_rad_s, out.tilt_rad));
        }
        // The refusal path too.
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let refused = a.allocate(
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros(),
            &[0.0; N],
        );
        assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), before);
        assert!(refused.is_err());
    }
}
