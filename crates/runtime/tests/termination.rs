//! SIGTERM stops a process even when SIGCONT follows it at once, as a supervisor's stop and
//! systemd's both send it (so that a stopped process can run its handler). In a binary of its
//! own: the request is latched for the rest of the process.

use voliro_runtime::task::{latch_termination_signals, shutdown_requested};

#[test]
fn sigterm_followed_by_sigcont_is_still_a_termination_request() {
    latch_termination_signals();
    assert!(!shutdown_requested(), "no signal yet");
    // raise() runs each handler before it returns: SIGTERM's, then SIGCONT's. iceoryx2 keeps
    // only the last signal it captured, and SIGCONT is one it captures.
    // SAFETY: raising signals this process handles.
    unsafe {
        libc::raise(libc::SIGTERM);
        libc::raise(libc::SIGCONT);
    }
    assert!(
        shutdown_requested(),
        "the SIGTERM was lost to the SIGCONT after it"
    );
    // Latched: asked again, the answer stays.
    assert!(shutdown_requested());
}
