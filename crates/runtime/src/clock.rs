//! The stack's wall clock: `CLOCK_MONOTONIC`, so stamps taken in different processes of one
//! machine compare. It is used for stamps outside simulation, deadlines and latency, never for
//! a control `dt` (that comes from sample stamps).

/// `CLOCK_MONOTONIC` in ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec we pass; CLOCK_MONOTONIC always exists
    // on Linux, so the call cannot fail.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// An id for a request (a fault, an operator's command) that no other sender picks: the
/// process id and the low half of the clock.
pub fn unique_request_id() -> u64 {
    (std::process::id() as u64) << 32 | (monotonic_ns() & 0xffff_ffff)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_clock_never_goes_back() {
        let a = super::monotonic_ns();
        let b = super::monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
