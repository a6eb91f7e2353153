//! The rig of the esc-bridge integration tests: the real `esc-bridge` binary, pymavlink as the
//! flight controller (`fc_emulator.py`, driven over its stdin/stdout), and the real bus, on
//! which this process plays the allocator (publishing ActuatorCommand) and reads what the
//! bridge publishes (EscStatus, ImuSample).
//!
//! Every rig has its own namespace, config directory and UDP port (the FC binds port 0 and
//! reports the one it got), so tests run in parallel. Waits have generous limits that only
//! guard against a hang; no test asserts on how long anything took.

mod fc;
mod processes;

pub use fc::*;
pub use processes::*;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use voliro_runtime::prelude::*;
use voliro_vehicle::VehicleParams;

use interfaces::{EscStatus, ImuSample};

/// Longest any single wait may take before the test fails as hung.
pub const HANG_GUARD: Duration = Duration::from_secs(30);

fn workspace_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// Values the test config sets, for the tests' own independent computations: a command older
/// than the timeout is held, older than the hold it is released (no frames go out).
pub const COMMAND_TIMEOUT_MS: u64 = 500;
pub const COMMAND_HOLD_MS: u64 = 1500;
/// Both timeouts are far above the FC's 50 ms heartbeat and the allocator's 5 ms command
/// period, so that a loaded CI machine does not trip them by accident.
pub const HEARTBEAT_TIMEOUT_MS: u64 = 1000;
/// Control index of each rotor: a permutation with gaps, so a wrong mapping shows.
pub const OUTPUT_CHANNEL: [usize; 6] = [6, 4, 2, 0, 1, 3];
pub const CONTROL_GROUP: u64 = 2;
/// The test curve: throttle 0.5 at 5 N, 1.0 at 13.7 N, linear in between.
pub const CURVE_THRUST_N: [f64; 3] = [0.0, 5.0, 13.7];
pub const CURVE_THROTTLE: [f64; 3] = [0.0, 0.5, 1.0];

fn config_text(fc_port: u16) -> String {
    format!(
        r#"
address = "udpout:127.0.0.1:{fc_port}"
fc_system_id = 1
fc_component_id = 1
own_system_id = 1
own_component_id = 191
imu_id = 0
output_rate_hz = 400.0
heartbeat_rate_hz = 1.0
status_rate_hz = 50.0
timesync_rate_hz = 20.0
timesync_max_rtt_s = 0.05
timesync_window_s = 60.0
heartbeat_timeout_s = {timeout_s}
fc_silence_timeout_s = {timeout_s}
command_timeout_s = {command_timeout_s}
command_hold_s = {command_hold_s}
control_group = {CONTROL_GROUP}
output_channel = {OUTPUT_CHANNEL:?}
curve_thrust_n = {CURVE_THRUST_N:?}
curve_throttle = {CURVE_THROTTLE:?}
"#,
        timeout_s = HEARTBEAT_TIMEOUT_MS as f64 / 1000.0,
        command_timeout_s = COMMAND_TIMEOUT_MS as f64 / 1000.0,
        command_hold_s = COMMAND_HOLD_MS as f64 / 1000.0,
    )
}

/// The whole rig.
pub struct Harness {
    pub fc: Fc,
    pub bridge: Bridge,
    pub vehicle: VehicleParams,
    allocator: Allocator,
    // Declared before the bus: ports go before their node.
    status: Subscriber<EscStatus>,
    imu: Subscriber<ImuSample>,
    _bus: Bus,
    pub statuses: Vec<EscStatus>,
    pub imu_samples: Vec<ImuSample>,
    dir: PathBuf,
    namespace: String,
}

impl Harness {
    pub fn new(name: &str) -> Self {
        let fc = Fc::spawn();
        let namespace = format!("escb-{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("voliro-{namespace}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("creating the test config dir");
        for file in ["iceoryx2.toml", "vehicle.toml"] {
            std::fs::copy(workspace_config().join(file), dir.join(file)).expect("copying config");
        }
        std::fs::write(dir.join("esc-bridge.toml"), config_text(fc.port)).expect("writing config");
        let vehicle: VehicleParams = toml::from_str(
            &std::fs::read_to_string(dir.join("vehicle.toml")).expect("vehicle.toml"),
        )
        .expect("vehicle.toml parses");

        let args = ServiceArgs::new(dir.clone(), namespace.clone());
        // The bus first, so that no sample the bridge publishes is missed.
        let allocator = Allocator::spawn(args.clone());
        let bus = Bus::open("esc-bridge-test", &args).expect("opening the bus");
        let status = bus
            .subscriber(interfaces::ESC_STATUS, 256)
            .expect("status subscriber");
        let imu = bus
            .subscriber(interfaces::IMU, 4096)
            .expect("IMU subscriber");
        let bridge = Bridge::spawn(&dir, &namespace);
        Self {
            fc,
            bridge,
            vehicle,
            allocator,
            status,
            imu,
            _bus: bus,
            statuses: Vec::new(),
            imu_samples: Vec::new(),
            dir,
            namespace,
        }
    }

    /// The rotor speeds this process publishes as the allocator from now on (`None`: silence).
    pub fn set_command(&mut self, rotor_speed_rad_s: Option<[f64; 6]>) {
        *self.allocator.command.lock().expect("command lock") = rotor_speed_rad_s;
    }

    /// Collects what the bridge published.
    pub fn pump(&mut self) {
        let statuses = &mut self.statuses;
        self.status
            .receive_each(|s| statuses.push(*s))
            .expect("receiving EscStatus");
        let samples = &mut self.imu_samples;
        self.imu
            .receive_each(|s| samples.push(*s))
            .expect("receiving IMU");
    }

    /// Pumps until `f` gives a value; fails if that takes longer than the hang guard.
    pub fn wait_for<T>(&mut self, what: &str, mut f: impl FnMut(&mut Self) -> Option<T>) -> T {
        let start = Instant::now();
        loop {
            self.pump();
            if let Some(value) = f(self) {
                return value;
            }
            assert!(
                start.elapsed() < HANG_GUARD,
                "hung waiting for {what}; last status {:?}",
                self.statuses.last()
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Waits for a status published after this call that satisfies `f`.
    pub fn wait_status(&mut self, what: &str, f: impl Fn(&EscStatus) -> bool) -> EscStatus {
        let from = self.statuses.len();
        self.wait_for(what, |h| h.statuses[from..].iter().find(|s| f(s)).copied())
    }

    /// The FC's record of actuator frames from index `since` on, and its whole answer.
    pub fn actuators(&mut self, since: usize) -> (Vec<ActuatorFrame>, Value) {
        let answer = self.fc.request(json!({"cmd": "actuators", "since": since}));
        let frames = answer["frames"]
            .as_array()
            .expect("frames")
            .iter()
            .map(ActuatorFrame::from_json)
            .collect();
        (frames, answer)
    }

    /// Index of the next actuator frame the FC will receive.
    pub fn actuator_count(&mut self) -> usize {
        self.actuators(usize::MAX).1["total"]
            .as_u64()
            .expect("total") as usize
    }

    /// Waits until a frame from index `since` on satisfies `f`; returns all frames since.
    pub fn wait_frame(
        &mut self,
        what: &str,
        since: usize,
        f: impl Fn(&ActuatorFrame) -> bool,
    ) -> Vec<ActuatorFrame> {
        self.wait_for(what, |h| {
            let (frames, _) = h.actuators(since);
            frames.iter().any(&f).then_some(frames)
        })
    }

    /// Rotor speed at which one rotor makes `thrust_n`.
    pub fn speed_for_thrust(&self, thrust_n: f64) -> f64 {
        (thrust_n / self.vehicle.thrust_coefficient_n_s2_per_rad2).sqrt()
    }

    /// The controls a command should produce, computed here from the test curve and the
    /// channel map, independently of the bridge's code: throttle u goes on the wire as 2u − 1
    /// (a PX4 pass-through mixer maps [−1, 1] onto [PWM_MIN, PWM_MAX]), unused controls at −1.
    pub fn expected_controls(&self, rotor_speed_rad_s: &[f64; 6]) -> [f64; 8] {
        let mut controls = [STOPPED; 8];
        for (rotor, &n) in rotor_speed_rad_s.iter().enumerate() {
            let thrust = self.vehicle.thrust_coefficient_n_s2_per_rad2 * n * n;
            let u = if thrust <= CURVE_THRUST_N[1] {
                CURVE_THROTTLE[1] * thrust / CURVE_THRUST_N[1]
            } else {
                CURVE_THROTTLE[1]
                    + (CURVE_THROTTLE[2] - CURVE_THROTTLE[1]) * (thrust - CURVE_THRUST_N[1])
                        / (CURVE_THRUST_N[2] - CURVE_THRUST_N[1])
            };
            controls[OUTPUT_CHANNEL[rotor]] = 2.0 * u - 1.0;
        }
        controls
    }

    /// Waits until the bridge has the FC's clock (its first TIMESYNC answer): IMU samples are
    /// published from then on.
    pub fn wait_clock_synced(&mut self) {
        self.wait_for("the FC clock synced", |h| {
            h.bridge.log().contains("FC clock synced").then_some(())
        });
    }

    /// Stops the bridge and starts a new one on the same bus and link (a supervisor's restart).
    pub fn restart_bridge(&mut self) {
        let exit = self.bridge.stop();
        assert!(exit.success(), "{exit:?}");
        self.bridge = Bridge::spawn(&self.dir, &self.namespace);
    }
}

/// `a` and `b` agree to float32 precision.
pub fn close(a: &[f64; 8], b: &[f64; 8]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-6)
}

/// Every control of a frame that stops all motors.
pub const STOPPED: f64 = -1.0;

/// The per-rotor throttles of a frame, in rotor order: u = (c + 1)/2.
pub fn rotor_throttles(frame: &ActuatorFrame) -> [f64; 6] {
    OUTPUT_CHANNEL.map(|c| (frame.controls[c] + 1.0) / 2.0)
}

impl Drop for Harness {
    fn drop(&mut self) {
        if self.bridge.child.is_some() {
            let _ = self.bridge.stop();
        }
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}
