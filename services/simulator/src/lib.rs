//! The simulator: Voliro's rigid-body, rotor and tilt dynamics, body drag and wind, the ground,
//! seeded IMU and mocap, and the vehicle's faults (broken rotors and tilts, sensor failures,
//! wind with Dryden turbulence, a payload) started and ended at simulated instants, and a wall to
//! touch ([`contact`]).
//!
//! A pure library (no messaging): [`Simulator::step`] advances one IMU period in fixed RK4
//! substeps, in lockstep with whoever calls it. The state is plain data ([`VehicleState`]) and
//! one substep is a pure function ([`model::substep`]), so every piece of physics is testable on
//! its own. Frames: W is NED, B is FRD, `q_wb` maps B into W. Times are integer nanoseconds.
//! Everything random comes from `ChaCha8Rng` streams of the seed the caller gives: the sensors'
//! from stream 0, the faults' from streams of their own ([`faults`]), the run's wind and the
//! sensor errors from theirs, so that a run without them is the same with or without their
//! code, and any run repeats bit for bit. The harder world (`[wind]`, `[rotor_aero]`,
//! `[sensor_errors]`, the CoG and tilt errors of `[plant]`) is off by default.

pub mod actuators;
pub mod aero;
pub mod body;
pub mod config;
pub mod contact;
pub mod fault_desk;
pub mod faults;
pub mod ground;
pub mod hardware;
pub mod latency;
pub mod model;
pub mod rotor_aero;
pub mod sensor_errors;
pub mod sensors;
pub mod simulator;
pub mod wind;

pub use actuators::{ActuatorInput, ActuatorReading, CommandError};
pub use aero::AeroConfig;
pub use body::{derivatives, rk4_step, BodyWrench, RigidBodyDerivative, RigidBodyState};
pub use config::{PlantMismatch, SimConfig, SimConfigError, WindConfig};
pub use faults::{FaultError, VehicleFault};
pub use ground::Touchdown;
pub use model::{Disturbance, Model, VehicleState};
pub use sensors::{ImuBias, ImuReading, MocapReading};
pub use simulator::{SimError, Simulator, TruthState};

/// The names a caller needs.
pub mod prelude {
    pub use crate::{
        ActuatorInput, ActuatorReading, CommandError, FaultError, ImuReading, MocapReading,
        SimConfig, SimConfigError, SimError, Simulator, TruthState, VehicleFault,
    };
}
