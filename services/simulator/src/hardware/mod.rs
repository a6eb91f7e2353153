//! Emulated hardware (`simulator --hardware emulated`): the devices the real drivers talk to,
//! played by the simulator, so that the tilt-driver and the esc-bridge run in the loop unchanged.
//!
//! - [`fc`]: the flight controller's MAVLink endpoint over UDP. It takes the bridge's
//!   SET_ACTUATOR_CONTROL_TARGET (the ESC outputs, through [`px4`]: PX4 v1.13's mixer and PWM
//!   arithmetic), answers TIMESYNC from a drifting crystal, and streams HEARTBEAT (armed) and the
//!   simulator's IMU as HIGHRES_IMU and the rotors' true speeds as ESC_STATUS (ESC telemetry);
//!   the `fc-link` faults (silence, deafness, garbage) act there.
//! - [`esc`]: the ESCs and motors: normalised throttle → thrust (the thrust curve of
//!   esc-bridge.toml) → rotor speed.
//! - [`drives`]: six MCBL 300x drives on pseudo-terminals (the `voliro-mcbl-emulator`), each
//!   shaft moved by the simulator's tilt dynamics.
//! - [`clock`]: simulated time ↔ the stack clock, and the residual of the bridge's FC clock
//!   mapping measured against it.
//! - [`truth`]: each step's ground truth held until the bridge's stamp of its IMU sample is
//!   seen, then published in that cycle (what the scorer joins on).
//! - [`rig`]: the per-step glue the simulator binary calls.
//! - [`config`]: the settings file `config/emulated-hardware.toml`.
//!
//! Real time only: serial byte timing and UDP cannot be stepped in lockstep. No iceoryx2 here;
//! the binary publishes on the bus. The lockstep and plain real-time modes never create any of
//! this.

pub mod clock;
pub mod config;
pub mod drives;
pub mod esc;
pub mod fc;
pub mod px4;
pub mod rig;
pub mod truth;

pub use clock::{ClockMatcher, Observation};
pub use config::{EmulatedHardwareConfig, HardwareConfigError};
pub use drives::{DriveMap, DriveTarget, DrivesError, EmulatedDrives};
pub use esc::{EscModel, EscModelError, ThrottleError};
pub use fc::{FcCounters, FcCrystal, FcEndpoint, FcError, FcSettings, LinkFault, Sent};
pub use px4::{parse_mixer_file, PwmLimits, Px4Outputs, SimpleMixer};
pub use rig::{EmulatedHardware, EmulatedVehicle, HardwareError, HardwareReport, HardwareSetup};
pub use truth::{TruthAwaitingCycle, TruthInCycle};
