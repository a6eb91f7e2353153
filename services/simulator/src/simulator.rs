//! The simulator: the physics of [`crate::model`] stepped in lockstep with the IMU, the sensors
//! sampled on the way, and the command checked at the door.

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use voliro_vehicle::{ParamError, VehicleParams};

use crate::actuators::{check_command, ActuatorInput, ActuatorReading, CommandError};
use crate::body::RigidBodyState;
use crate::faults::FaultSet;
use crate::ground::Touchdown;
use crate::model::{substep_in, Disturbance, Model, VehicleState};
use crate::rotor_aero::RotorAero;
use crate::sensor_errors::SensorErrors;
use crate::sensors::{ImuBias, ImuModel, ImuReading, MocapModel, MocapReading};
use crate::wind::RunWind;
use crate::{SimConfig, SimConfigError};

/// Why a simulator could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The vehicle's parameters fail their validation.
    #[error(transparent)]
    Vehicle(#[from] ParamError),
    /// The simulator's config fails its validation.
    #[error(transparent)]
    Config(#[from] SimConfigError),
}

/// The true state, for scoring and logging only.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthState {
    pub time_ns: u64,
    /// The vehicle's centre of gravity (the body frame's origin) in W (NED), m. A payload moves
    /// the composite CoG, not this.
    pub position_m: Vector3<f64>,
    /// Of the same point, in W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// `q_wb`.
    pub attitude: UnitQuaternion<f64>,
    /// In B, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
    /// On the ground (resting, or lying there crashed).
    pub on_ground: bool,
    /// Touched down too fast or too tilted; sticky.
    pub crashed: bool,
}

/// Voliro and its sensors, advanced one IMU period per [`Simulator::step`].
#[derive(Debug, Clone)]
pub struct Simulator {
    model: Model,
    state: VehicleState,
    command: ActuatorInput,
    refused_commands: u64,
    time_ns: u64,
    imu_period_ns: u64,
    substeps: u32,
    substep_s: f64,
    imu_model: ImuModel,
    imu: ImuReading,
    mocap: MocapModel,
    last_touchdown: Option<Touchdown>,
    /// The last period's touchdown impulse as a mean acceleration, in W, m/s² (zero without).
    impact_accel_w_m_s2: Vector3<f64>,
    rng: ChaCha8Rng,
    faults: FaultSet,
    /// What the faults and the run's wind do to the physics over the present step
    /// (recomputed at each step's start and whenever a fault starts or ends).
    disturbance: Disturbance,
    /// `[wind]`: the wind of the whole run, if one blows.
    run_wind: Option<RunWind>,
    /// `[sensor_errors]`, if any.
    sensor_errors: Option<SensorErrors>,
    /// `[plant] cog_offset_m`: from the body frame's origin (where vehicle.toml puts the CoG)
    /// to the true CoG, in B, if it is not zero.
    plant_cog_shift_b: Option<Vector3<f64>>,
}

impl Simulator {
    /// Validates both inputs, then starts at t = 0 with the rotors stopped and the tilts at
    /// neutral, at the configured position and heading (resting on the ground if its height is
    /// the gear height). The t = 0 IMU sample and mocap capture are taken here.
    pub fn new(vehicle: &VehicleParams, config: &SimConfig, seed: u64) -> Result<Self, SimError> {
        vehicle.validate()?;
        config.validate()?;
        // The physics is the plant's; vehicle.toml is what the controllers believe.
        let plant = config.plant.apply(vehicle);
        plant.validate()?;
        if config.rotor_aero.active() {
            RotorAero::new(&plant, &config.rotor_aero, config.aero.air_density_kg_m3)?;
        }
        let model = Model::new(&plant, config);
        let plant_cog_shift_b = config.plant.cog_offset();
        let attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, config.initial_yaw_rad);
        // The configured position is the body frame's; the physics' state is the true CoG's.
        let mut position_m = Vector3::from(config.initial_position_m);
        if let Some(c) = plant_cog_shift_b {
            position_m += attitude * c;
        }
        let on_ground = config.starts_on_ground();
        if on_ground {
            position_m.z = model.ground.rest_height_z_m();
        }
        let state = VehicleState {
            body: RigidBodyState::at_rest(position_m, attitude),
            actuators: ActuatorReading::idle(),
            on_ground,
            crashed: false,
        };
        let imu_period_ns = config.imu_period_ns();
        let mut sim = Self {
            model,
            state,
            command: ActuatorInput::idle(),
            refused_commands: 0,
            time_ns: 0,
            imu_period_ns,
            substeps: config.physics_substeps,
            substep_s: imu_period_ns as f64 * 1e-9 / f64::from(config.physics_substeps),
            imu_model: ImuModel::new(config),
            imu: ImuReading {
                sample_stamp_ns: 0,
                gyro_rad_s: Vector3::zeros(),
                accel_m_s2: Vector3::zeros(),
            },
            mocap: MocapModel::new(config),
            last_touchdown: None,
            impact_accel_w_m_s2: Vector3::zeros(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            faults: FaultSet::new(seed),
            disturbance: Disturbance::default(),
            run_wind: RunWind::new(&config.wind, seed),
            sensor_errors: SensorErrors::new(&config.sensor_errors, config.imu_rate_hz, seed),
            plant_cog_shift_b,
        };
        sim.disturbance = sim.current_disturbance();
        sim.sample_sensors();
        Ok(sim)
    }

    /// Sets the setpoints the actuators track from the next step on. A command with a
    /// non-finite value, a rotor speed outside [0, n_max] or a tilt beyond ±tilt_travel is
    /// refused whole (the error names the first bad rotor and value), counted, and the previous
    /// command stays in force.
    pub fn set_command(&mut self, cmd: &ActuatorInput) -> Result<(), CommandError> {
        match check_command(cmd, &self.model.actuators) {
            Ok(()) => {
                self.command = *cmd;
                Ok(())
            }
            Err(e) => {
                self.refused_commands += 1;
                Err(e)
            }
        }
    }

    /// The command in force.
    pub fn command(&self) -> &ActuatorInput {
        &self.command
    }

    /// How many commands [`Self::set_command`] has refused.
    pub fn refused_command_count(&self) -> u64 {
        self.refused_commands
    }

    /// Advances one IMU period in `physics_substeps` substeps, then samples the IMU (after one
    /// period of bias random walk) and, at capture instants, the mocap. With faults in force,
    /// their turbulence first moves on one period, and it and the faults hold over the period.
    pub fn step(&mut self) {
        if !self.faults.is_empty() || self.run_wind.is_some() {
            let period_s = self.imu_period_ns as f64 * 1e-9;
            if !self.faults.is_empty() {
                self.faults.advance_wind(&self.state.body, period_s);
            }
            if let Some(wind) = &mut self.run_wind {
                wind.advance(&self.state.body, period_s);
            }
            self.disturbance = self.current_disturbance();
        }
        let model = self.faults.payload().map_or(&self.model, |p| &p.model);
        let mut impact_dv_w = Vector3::zeros();
        for _ in 0..self.substeps {
            let (next, touchdown) = substep_in(
                &self.state,
                &self.command,
                model,
                &self.disturbance,
                self.substep_s,
            );
            self.state = next;
            if let Some(t) = touchdown {
                impact_dv_w += t.velocity_change_w_m_s;
                self.last_touchdown = touchdown;
            }
        }
        // The touchdown is an impulse inside one substep. An accelerometer does not sample
        // instantaneously: it integrates its input over the period (its anti-alias filter,
        // its delta-velocity output), so the impact's velocity change shows in the period's
        // sample as Δv / T. Without it the estimator would go on descending through the ground.
        self.impact_accel_w_m_s2 = impact_dv_w / (self.imu_period_ns as f64 * 1e-9);
        self.time_ns = self.time_ns.saturating_add(self.imu_period_ns);
        self.imu_model.walk_bias(&mut self.rng);
        if let Some(errors) = &mut self.sensor_errors {
            errors.walk_bias();
        }
        self.sample_sensors();
    }

    /// What the faults and the run's wind do to the physics now.
    fn current_disturbance(&self) -> Disturbance {
        let mut d = if self.faults.is_empty() {
            Disturbance::default()
        } else {
            self.faults.disturbance(&self.state.body)
        };
        if let Some(wind) = &self.run_wind {
            let run = wind.velocity_w(&self.state.body);
            d.wind_w_m_s = Some(d.wind_w_m_s.map_or(run, |faults| faults + run));
        }
        d
    }

    /// Whether the sensors need the general path (the faults', which also handles a CoG away
    /// from the body frame, a disturbance and the sensor errors) rather than the plain one.
    fn sensors_need_general_path(&self) -> bool {
        !self.faults.is_empty()
            || self.run_wind.is_some()
            || self.sensor_errors.is_some()
            || self.plant_cog_shift_b.is_some()
    }

    /// From the body frame's origin to the physics' CoG, in B: the plant's CoG error plus the
    /// payloads' shift, if either.
    pub(crate) fn cog_shift_b(&self) -> Option<Vector3<f64>> {
        match (self.plant_cog_shift_b, self.faults.cog_shift_b()) {
            (None, payload) => payload,
            (plant, None) => plant,
            (Some(plant), Some(payload)) => Some(plant + payload),
        }
    }

    /// IMU samples and mocap captures made outliers by `[sensor_errors]` so far.
    pub fn sensor_outlier_counts(&self) -> (u64, u64) {
        self.sensor_errors
            .as_ref()
            .map_or((0, 0), |e| (e.imu_outliers, e.mocap_outliers))
    }

    fn sample_sensors(&mut self) {
        if self.sensors_need_general_path() {
            return self.sample_faulty_sensors();
        }
        let accel_w = self.model.acceleration_w(&self.state) + self.impact_accel_w_m_s2;
        self.imu = self
            .imu_model
            .sample(self.time_ns, &self.state.body, &accel_w, &mut self.rng);
        self.mocap
            .capture_if_due(self.time_ns, &self.state.body, &mut self.rng);
    }

    /// Simulated time, ns: whole IMU periods since the start.
    pub fn time_ns(&self) -> u64 {
        self.time_ns
    }

    /// One IMU period, ns.
    pub fn imu_period_ns(&self) -> u64 {
        self.imu_period_ns
    }

    /// The IMU sample taken at [`Self::time_ns`].
    pub fn imu(&self) -> ImuReading {
        self.imu
    }

    /// The oldest mocap pose that has arrived by now (capture + latency ≤ time), if any. Call
    /// it until it returns `None` to drain the poses in order.
    pub fn take_mocap(&mut self) -> Option<MocapReading> {
        if self.faults.mocap().is_some_and(|m| m.dropout) {
            return None;
        }
        self.mocap.take(self.time_ns)
    }

    /// Mocap poses lost because they were not taken in time (the queue holds 256).
    pub fn mocap_dropped_count(&self) -> u64 {
        self.mocap.dropped_count()
    }

    pub fn truth(&self) -> TruthState {
        let b = &self.body_frame();
        TruthState {
            time_ns: self.time_ns,
            position_m: b.position_m,
            velocity_m_s: b.velocity_m_s,
            attitude: b.attitude,
            body_rate_rad_s: b.body_rate_rad_s,
            on_ground: self.state.on_ground,
            crashed: self.state.crashed,
        }
    }

    /// The actuators' present state.
    pub fn actuators(&self) -> ActuatorReading {
        self.state.actuators
    }

    /// The IMU's true biases now: the configured ones after their random walk, plus the
    /// bias steps of [`crate::VehicleFault::ImuBias`] faults.
    pub fn imu_bias(&self) -> ImuBias {
        let mut walking = self.imu_model.bias();
        if let Some((gyro, accel)) = self.sensor_errors.as_ref().map(SensorErrors::bias) {
            walking.gyro_rad_s += gyro;
            walking.accel_m_s2 += accel;
        }
        match self.faults.bias_step() {
            None => walking,
            Some((gyro, accel)) => ImuBias {
                gyro_rad_s: walking.gyro_rad_s + gyro,
                accel_m_s2: walking.accel_m_s2 + accel,
            },
        }
    }

    /// The last touchdown (speed, tilt, whether it crashed), if the gear ever reached the
    /// ground from the air.
    pub fn last_touchdown(&self) -> Option<Touchdown> {
        self.last_touchdown
    }

    /// The full physical state. With a payload, the body state is the composite CoG's.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The constant physics of the vehicle without payloads.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Puts a wall in the world from now on (`None`: none). Call before the first step: the
    /// t = 0 IMU sample was taken without it.
    pub fn set_contact(&mut self, wall: Option<crate::contact::ContactModel>) {
        self.model.contact = wall;
    }

    /// The wall's push on the vehicle now, if it touches one.
    pub fn contact_force(&self) -> Option<crate::contact::ContactForce> {
        self.model.contact.as_ref()?.force(&self.state.body)
    }
}

mod fault_api;

#[cfg(test)]
mod tests_faults_actuators;
#[cfg(test)]
mod tests_faults_body;
#[cfg(test)]
mod tests_faults_sensors;
#[cfg(test)]
mod tests_flight;
#[cfg(test)]
mod tests_sensors;
#[cfg(test)]
mod tests_world;
