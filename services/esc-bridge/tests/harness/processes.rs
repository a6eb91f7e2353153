//! The processes and threads of the rig besides the FC: the bridge itself, and the allocator
//! this test plays on the bus.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use voliro_runtime::prelude::*;

use interfaces::ActuatorCommand;

use super::HANG_GUARD;

/// The esc-bridge process, its log going to a file that is shown if the test fails.
pub struct Bridge {
    pub(super) child: Option<Child>,
    log: PathBuf,
}

impl Bridge {
    pub fn spawn(config_dir: &Path, namespace: &str) -> Self {
        let log = config_dir.join("esc-bridge.log");
        let file = std::fs::File::create(&log).expect("creating the bridge log");
        let child = Command::new(env!("CARGO_BIN_EXE_esc-bridge"))
            .arg("--config-dir")
            .arg(config_dir)
            .arg("--namespace")
            .arg(namespace)
            .env("RUST_LOG", "info")
            .stdout(file.try_clone().expect("log handle"))
            .stderr(file)
            .spawn()
            .expect("starting esc-bridge");
        Self {
            child: Some(child),
            log,
        }
    }

    /// SIGTERM, then the exit status (SIGKILL after the hang guard).
    pub fn stop(&mut self) -> ExitStatus {
        let mut child = self.child.take().expect("the bridge is running");
        // SAFETY: kill(2) on the pid of a child we own and have not yet reaped.
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + HANG_GUARD;
        loop {
            if let Some(status) = child.try_wait().expect("waiting for esc-bridge") {
                return status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!("esc-bridge did not stop on SIGTERM within {HANG_GUARD:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        if self.child.is_some() {
            let _ = self.stop();
        }
        if std::thread::panicking() {
            eprintln!("---- esc-bridge log ----\n{}", self.log());
        }
    }
}

/// Plays the allocator: publishes the current command at about 200 Hz on a thread (and bus
/// node) of its own, so that it keeps going while the test waits on the FC.
pub struct Allocator {
    pub command: Arc<Mutex<Option<[f64; 6]>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Allocator {
    pub fn spawn(args: ServiceArgs) -> Self {
        let command = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = std::thread::spawn({
            let (command, stop) = (command.clone(), stop.clone());
            move || {
                let bus = Bus::open("esc-bridge-test-allocator", &args).expect("opening the bus");
                let mut publisher = bus
                    .publisher(interfaces::ACTUATOR_COMMAND)
                    .expect("command publisher");
                let _ = ready_tx.send(());
                while !stop.load(Ordering::Relaxed) {
                    let speeds = *command.lock().expect("command lock");
                    if let Some(rotor_speed_rad_s) = speeds {
                        let message = ActuatorCommand {
                            rotor_speed_rad_s,
                            ..Default::default()
                        };
                        let now = monotonic_ns();
                        publisher
                            .publish(message, now, now)
                            .expect("publishing a command");
                    } else {
                        // A silent publisher still hands its history (the last command) to a
                        // subscriber that connects later, as iceoryx2 does on a publisher's
                        // next send or connection update: what a restarted bridge is given.
                        publisher
                            .update_connections()
                            .expect("updating the connections");
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        });
        ready_rx
            .recv_timeout(HANG_GUARD)
            .expect("the allocator thread started");
        Self {
            command,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Allocator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
