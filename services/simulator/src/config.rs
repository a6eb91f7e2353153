//! The simulator's configuration (`config/simulator.toml`): rates, sensor noise, the ground,
//! the starting pose, the plant's mismatch and the air. Declared once with units, validated on
//! load.

use serde::Deserialize;
use voliro_vehicle::VehicleParams;

use crate::aero::AeroConfig;
use crate::rotor_aero::RotorAeroConfig;
use crate::sensor_errors::SensorErrorConfig;

/// Nanoseconds per second, for turning rates and durations into integer stamps.
const NS_PER_S: f64 = 1e9;

/// Everything the simulator needs besides the vehicle's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// IMU sample rate, Hz. One [`crate::Simulator::step`] is one IMU period; its period must be
    /// a whole number of nanoseconds.
    pub imu_rate_hz: f64,
    /// Integration substeps per IMU period (≥ 1).
    pub physics_substeps: u32,
    /// Gyro white-noise density (Kalibr `gyroscope_noise_density`), rad/s/√Hz.
    pub gyro_noise_density_rad_s_sqrt_hz: f64,
    /// Gyro bias random walk (Kalibr `gyroscope_random_walk`), rad/s²/√Hz.
    pub gyro_random_walk_rad_s2_sqrt_hz: f64,
    /// Accelerometer white-noise density (Kalibr `accelerometer_noise_density`), m/s²/√Hz.
    pub accel_noise_density_m_s2_sqrt_hz: f64,
    /// Accelerometer bias random walk (Kalibr `accelerometer_random_walk`), m/s³/√Hz.
    pub accel_random_walk_m_s3_sqrt_hz: f64,
    /// Gyro bias at t = 0, in B, rad/s.
    pub initial_gyro_bias_rad_s: [f64; 3],
    /// Accelerometer bias at t = 0, in B, m/s².
    pub initial_accel_bias_m_s2: [f64; 3],
    /// Mocap capture rate, Hz. Its period must be a whole number of IMU periods, so that each
    /// capture falls on a simulation step.
    pub mocap_rate_hz: f64,
    /// From capture to arrival, s (rounded to the nanosecond).
    pub mocap_latency_s: f64,
    /// Standard deviation of the mocap position noise, per axis, m.
    pub mocap_position_noise_std_m: f64,
    /// Standard deviation of each component of the mocap attitude noise (a small body-frame
    /// rotation vector), rad.
    pub mocap_attitude_noise_std_rad: f64,
    /// The mocap comes from outside (a relay through the gcs-bridge): the simulator computes
    /// its own poses as before (the same random draws) but does not publish them. Off by
    /// default.
    #[serde(default)]
    pub external_mocap: bool,
    /// Position of the centre of gravity at t = 0, in W (NED), m. With z = −landing_gear_height_m
    /// the vehicle starts resting on the ground; higher up (more negative z) it starts falling.
    pub initial_position_m: [f64; 3],
    /// Heading at t = 0 (rotation about z_W), rad. Roll and pitch start at zero.
    pub initial_yaw_rad: f64,
    /// Height of the centre of gravity above the ground when the vehicle rests on its gear, m.
    pub landing_gear_height_m: f64,
    /// A touchdown faster than this (speed of the centre of gravity) is a crash, m/s.
    pub crash_speed_m_s: f64,
    /// A touchdown with the body z axis further than this from the vertical is a crash, rad.
    pub max_ground_tilt_rad: f64,
    /// Time constant with which ground friction stops the horizontal velocity and body rates
    /// of a vehicle resting on the ground, s.
    pub ground_friction_time_constant_s: f64,
    /// Default seed of the sensor-noise generator (a run can override it).
    pub seed: u64,
    /// How the simulated vehicle differs from vehicle.toml, which the controllers use.
    #[serde(default)]
    pub plant: PlantMismatch,
    /// The body's drag and the air (`[aero]`).
    #[serde(default)]
    pub aero: AeroConfig,
    /// A wind that blows for the whole run (`[wind]`); none by default.
    #[serde(default)]
    pub wind: WindConfig,
    /// The rotors' own aerodynamics and inertia (`[rotor_aero]`); all off by default.
    #[serde(default)]
    pub rotor_aero: RotorAeroConfig,
    /// Sensor errors the estimator does not assume (`[sensor_errors]`); none by default.
    #[serde(default)]
    pub sensor_errors: SensorErrorConfig,
}

/// `[wind]`: a wind for the whole run, the very model of the `wind` vehicle fault (a mean plus
/// Dryden turbulence, [`crate::faults::DrydenTurbulence`]); its turbulence draws from a
/// generator stream of its own. All zero (the default): still air, and the physics is bit for
/// bit that of a run without the section.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Mean wind in W (NED: the velocity the air moves with), m/s.
    pub mean_m_s: [f64; 3],
    /// Horizontal turbulence intensity σ_u, m/s (0: a steady wind).
    pub turbulence_std_m_s: f64,
}

impl WindConfig {
    /// Whether any wind blows.
    pub fn blows(&self) -> bool {
        self.mean_m_s != [0.0; 3] || self.turbulence_std_m_s != 0.0
    }

    pub fn validate(&self) -> Result<(), SimConfigError> {
        let max = crate::faults::MAX_WIND_M_S;
        if !self
            .mean_m_s
            .iter()
            .all(|v| v.is_finite() && v.abs() <= max)
        {
            return Err(refuse(
                "wind.mean_m_s",
                self.mean_m_s,
                "every component must be finite and within ±100 m/s",
            ));
        }
        let sigma = self.turbulence_std_m_s;
        if !(sigma.is_finite() && (0.0..=crate::faults::MAX_TURBULENCE_STD_M_S).contains(&sigma)) {
            return Err(refuse(
                "wind.turbulence_std_m_s",
                sigma,
                "must be finite and within 0..=20 m/s",
            ));
        }
        Ok(())
    }
}

/// The simulated vehicle against the one the controllers are tuned for (`[plant]`): each factor
/// scales a vehicle.toml value for the simulator only. All 1: the plant is the model. A real
/// vehicle is never weighed, measured and calibrated exactly; a flight with factors other than 1
/// shows what the controllers do with what they do not know.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantMismatch {
    pub mass_scale: f64,
    /// Per body axis.
    pub inertia_scale: [f64; 3],
    /// μ. The rotors' top speed is the motors' and stays: the top thrust scales with μ.
    pub thrust_coefficient_scale: f64,
    /// κ/μ, the rotor drag torque per thrust.
    pub drag_to_thrust_scale: f64,
    /// The rotors' time constants τ_up and τ_down (an ESC and motor slower or faster than
    /// vehicle.toml says).
    pub rotor_time_constant_scale: f64,
    /// The tilt drives' velocity-loop time constant.
    pub tilt_time_constant_scale: f64,
    /// Where the true centre of gravity is, from where vehicle.toml puts it, in B, m (each
    /// component within ±0.1 m). The body frame (where the IMU sits, what the mocap tracks, the
    /// point the controllers fly) stays where vehicle.toml puts the CoG; the physics runs about
    /// the true one, so the rotors' moments about it are not those the allocation assumes.
    /// The inertia (vehicle.toml's, scaled) is taken about the true CoG.
    pub cog_offset_m: [f64; 3],
    /// Each tilt drive's zero error: the true tilt minus the drive's reading, rad (each within
    /// ±0.2 rad), per rotor 1..=6. The reading does not show it (the `tilt_offset` fault is the
    /// same error, started in flight).
    pub tilt_zero_offset_rad: [f64; 6],
}

impl Default for PlantMismatch {
    fn default() -> Self {
        Self {
            mass_scale: 1.0,
            inertia_scale: [1.0; 3],
            thrust_coefficient_scale: 1.0,
            drag_to_thrust_scale: 1.0,
            rotor_time_constant_scale: 1.0,
            tilt_time_constant_scale: 1.0,
            cog_offset_m: [0.0; 3],
            tilt_zero_offset_rad: [0.0; 6],
        }
    }
}

/// The largest CoG error `[plant]` accepts per component, m: beyond it the vehicle is another.
pub const MAX_PLANT_COG_OFFSET_M: f64 = 0.1;
/// The largest tilt zero error `[plant]` accepts, rad (11°).
pub const MAX_PLANT_TILT_ZERO_OFFSET_RAD: f64 = 0.2;

/// Factors outside this range describe another vehicle, not a miscalibrated one.
const PLANT_SCALE_RANGE: std::ops::RangeInclusive<f64> = 0.5..=2.0;

impl PlantMismatch {
    pub fn validate(&self) -> Result<(), SimConfigError> {
        let factors = [
            ("plant.mass_scale", self.mass_scale),
            ("plant.inertia_scale", self.inertia_scale[0]),
            ("plant.inertia_scale", self.inertia_scale[1]),
            ("plant.inertia_scale", self.inertia_scale[2]),
            (
                "plant.thrust_coefficient_scale",
                self.thrust_coefficient_scale,
            ),
            ("plant.drag_to_thrust_scale", self.drag_to_thrust_scale),
            (
                "plant.rotor_time_constant_scale",
                self.rotor_time_constant_scale,
            ),
            (
                "plant.tilt_time_constant_scale",
                self.tilt_time_constant_scale,
            ),
        ];
        for (key, value) in factors {
            if !PLANT_SCALE_RANGE.contains(&value) {
                return Err(refuse(key, value, "must be within 0.5..=2.0"));
            }
        }
        if !self
            .cog_offset_m
            .iter()
            .all(|c| c.is_finite() && c.abs() <= MAX_PLANT_COG_OFFSET_M)
        {
            return Err(refuse(
                "plant.cog_offset_m",
                self.cog_offset_m,
                "every component must be finite and within ±0.1 m",
            ));
        }
        if !self
            .tilt_zero_offset_rad
            .iter()
            .all(|a| a.is_finite() && a.abs() <= MAX_PLANT_TILT_ZERO_OFFSET_RAD)
        {
            return Err(refuse(
                "plant.tilt_zero_offset_rad",
                self.tilt_zero_offset_rad,
                "every rotor's must be finite and within ±0.2 rad",
            ));
        }
        Ok(())
    }

    /// The CoG error, if there is one.
    pub fn cog_offset(&self) -> Option<nalgebra::Vector3<f64>> {
        (self.cog_offset_m != [0.0; 3]).then(|| nalgebra::Vector3::from(self.cog_offset_m))
    }

    /// The tilt zero errors, if there are any.
    pub fn tilt_zero_offsets(&self) -> Option<[f64; 6]> {
        (self.tilt_zero_offset_rad != [0.0; 6]).then_some(self.tilt_zero_offset_rad)
    }

    /// The simulated vehicle: `vehicle` with these factors applied.
    pub fn apply(&self, vehicle: &VehicleParams) -> VehicleParams {
        let mut plant = vehicle.clone();
        plant.mass_kg *= self.mass_scale;
        for (j, s) in plant.inertia_diag_kg_m2.iter_mut().zip(self.inertia_scale) {
            *j *= s;
        }
        plant.thrust_coefficient_n_s2_per_rad2 *= self.thrust_coefficient_scale;
        plant.max_thrust_per_rotor_n *= self.thrust_coefficient_scale;
        plant.drag_to_thrust_ratio_m *= self.drag_to_thrust_scale;
        plant.rotor_time_constant_up_s *= self.rotor_time_constant_scale;
        plant.rotor_time_constant_down_s *= self.rotor_time_constant_scale;
        plant.tilt_time_constant_s *= self.tilt_time_constant_scale;
        plant
    }
}

/// A configuration value the simulator cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("simulator config `{key}` = {value}: {reason}")]
pub struct SimConfigError {
    /// The offending key, as spelled in the TOML file.
    pub key: &'static str,
    /// The value that was given.
    pub value: String,
    /// Why it is refused.
    pub reason: &'static str,
}

pub(crate) fn refuse(
    key: &'static str,
    value: impl std::fmt::Debug,
    reason: &'static str,
) -> SimConfigError {
    SimConfigError {
        key,
        value: format!("{value:?}"),
        reason,
    }
}

fn positive(key: &'static str, v: f64) -> Result<(), SimConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(refuse(key, v, "must be finite and > 0"))
    }
}

fn non_negative(key: &'static str, v: f64) -> Result<(), SimConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(refuse(key, v, "must be finite and >= 0"))
    }
}

fn finite3(key: &'static str, v: [f64; 3]) -> Result<(), SimConfigError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(refuse(key, v, "every component must be finite"))
    }
}

/// The period of `rate_hz` in whole nanoseconds, if it is one.
fn whole_period_ns(rate_hz: f64) -> Option<u64> {
    let period = NS_PER_S / rate_hz;
    let rounded = period.round();
    // Rates such as 1000 Hz or 400 Hz give exact periods; 300 Hz does not, and its stamps
    // would drift against the capture grid.
    ((period - rounded).abs() < 1e-6 && rounded >= 1.0).then_some(rounded as u64)
}

impl SimConfig {
    /// Checks every value, naming the first key that fails.
    pub fn validate(&self) -> Result<(), SimConfigError> {
        positive("imu_rate_hz", self.imu_rate_hz)?;
        let imu_period_ns = whole_period_ns(self.imu_rate_hz).ok_or_else(|| {
            refuse(
                "imu_rate_hz",
                self.imu_rate_hz,
                "its period must be a whole number of nanoseconds",
            )
        })?;
        if self.physics_substeps == 0 {
            return Err(refuse(
                "physics_substeps",
                self.physics_substeps,
                "must be >= 1",
            ));
        }
        non_negative(
            "gyro_noise_density_rad_s_sqrt_hz",
            self.gyro_noise_density_rad_s_sqrt_hz,
        )?;
        non_negative(
            "gyro_random_walk_rad_s2_sqrt_hz",
            self.gyro_random_walk_rad_s2_sqrt_hz,
        )?;
        non_negative(
            "accel_noise_density_m_s2_sqrt_hz",
            self.accel_noise_density_m_s2_sqrt_hz,
        )?;
        non_negative(
            "accel_random_walk_m_s3_sqrt_hz",
            self.accel_random_walk_m_s3_sqrt_hz,
        )?;
        finite3("initial_gyro_bias_rad_s", self.initial_gyro_bias_rad_s)?;
        finite3("initial_accel_bias_m_s2", self.initial_accel_bias_m_s2)?;
        positive("mocap_rate_hz", self.mocap_rate_hz)?;
        let mocap_period_ns = whole_period_ns(self.mocap_rate_hz).ok_or_else(|| {
            refuse(
                "mocap_rate_hz",
                self.mocap_rate_hz,
                "its period must be a whole number of nanoseconds",
            )
        })?;
        if mocap_period_ns % imu_period_ns != 0 {
            return Err(refuse(
                "mocap_rate_hz",
                self.mocap_rate_hz,
                "its period must be a whole number of IMU periods",
            ));
        }
        non_negative("mocap_latency_s", self.mocap_latency_s)?;
        if self.mocap_latency_s > 10.0 {
            return Err(refuse(
                "mocap_latency_s",
                self.mocap_latency_s,
                "must be <= 10 s",
            ));
        }
        non_negative(
            "mocap_position_noise_std_m",
            self.mocap_position_noise_std_m,
        )?;
        non_negative(
            "mocap_attitude_noise_std_rad",
            self.mocap_attitude_noise_std_rad,
        )?;
        finite3("initial_position_m", self.initial_position_m)?;
        if !self.initial_yaw_rad.is_finite() {
            return Err(refuse(
                "initial_yaw_rad",
                self.initial_yaw_rad,
                "must be finite",
            ));
        }
        positive("landing_gear_height_m", self.landing_gear_height_m)?;
        if self.initial_position_m[2] > -self.landing_gear_height_m + GROUND_SNAP_M {
            return Err(refuse(
                "initial_position_m",
                self.initial_position_m,
                "z is below the ground (z must be <= -landing_gear_height_m in NED)",
            ));
        }
        positive("crash_speed_m_s", self.crash_speed_m_s)?;
        positive("max_ground_tilt_rad", self.max_ground_tilt_rad)?;
        if self.max_ground_tilt_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(refuse(
                "max_ground_tilt_rad",
                self.max_ground_tilt_rad,
                "must be < pi/2",
            ));
        }
        positive(
            "ground_friction_time_constant_s",
            self.ground_friction_time_constant_s,
        )?;
        self.plant.validate()?;
        self.aero.validate()?;
        self.wind.validate()?;
        self.rotor_aero.validate()?;
        self.sensor_errors.validate()
    }

    /// One IMU period, ns. Meaningful once [`Self::validate`] has passed.
    pub fn imu_period_ns(&self) -> u64 {
        (NS_PER_S / self.imu_rate_hz).round() as u64
    }

    /// One mocap period, ns. Meaningful once [`Self::validate`] has passed.
    pub fn mocap_period_ns(&self) -> u64 {
        (NS_PER_S / self.mocap_rate_hz).round() as u64
    }

    /// The mocap latency, ns.
    pub fn mocap_latency_ns(&self) -> u64 {
        (self.mocap_latency_s * NS_PER_S).round() as u64
    }

    /// Whether the configured start is resting on the ground (rather than in the air).
    pub fn starts_on_ground(&self) -> bool {
        (self.initial_position_m[2] + self.landing_gear_height_m).abs() <= GROUND_SNAP_M
    }
}

/// A start this close to the ground counts as resting on it, m.
const GROUND_SNAP_M: f64 = 1e-6;

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> SimConfig {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .expect("config/simulator.toml is readable");
        toml::from_str(&text).expect("config/simulator.toml parses")
    }

    #[test]
    fn shipped_config_parses_and_validates() {
        let c = shipped();
        c.validate().unwrap();
        assert_eq!(c.imu_period_ns(), 1_000_000);
        assert_eq!(c.mocap_period_ns(), 100_000_000);
        assert_eq!(c.mocap_latency_ns(), 30_000_000);
        assert!(c.starts_on_ground());
        // A config without `[aero]` gets the shipped one; drag in still air stays off, so that
        // the figures from before drag existed are reproduced.
        assert_eq!(c.aero, crate::AeroConfig::default());
        assert!(!c.aero.still_air_drag);
        // The harder world is off as shipped: every earlier figure is reproduced bit for bit.
        assert_eq!(c.plant, PlantMismatch::default());
        assert!(c.plant.cog_offset().is_none() && c.plant.tilt_zero_offsets().is_none());
        assert!(!c.wind.blows());
        assert!(!c.rotor_aero.active());
        assert!(!c.sensor_errors.any());
        // Each section as written equals the code's default, so a config without it is the same.
        assert_eq!(c.rotor_aero, crate::rotor_aero::RotorAeroConfig::default());
        // The estimator must have something to estimate.
        assert!(c.initial_gyro_bias_rad_s.iter().all(|&b| b != 0.0));
        assert!(c.initial_accel_bias_m_s2.iter().all(|&b| b != 0.0));
    }

    #[test]
    fn unknown_keys_are_refused() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .unwrap();
        let with_typo = format!("{text}\nimu_rate_hzz = 10.0\n");
        assert!(toml::from_str::<SimConfig>(&with_typo).is_err());
    }

    #[test]
    fn validation_names_the_bad_key() {
        let key = |edit: fn(&mut SimConfig)| {
            let mut c = shipped();
            edit(&mut c);
            c.validate().unwrap_err().key
        };
        assert_eq!(key(|c| c.imu_rate_hz = f64::NAN), "imu_rate_hz");
        assert_eq!(key(|c| c.imu_rate_hz = 300.0), "imu_rate_hz");
        assert_eq!(key(|c| c.physics_substeps = 0), "physics_substeps");
        assert_eq!(
            key(|c| c.accel_random_walk_m_s3_sqrt_hz = -1.0),
            "accel_random_walk_m_s3_sqrt_hz"
        );
        assert_eq!(
            key(|c| c.initial_gyro_bias_rad_s[1] = f64::INFINITY),
            "initial_gyro_bias_rad_s"
        );
        assert_eq!(key(|c| c.mocap_rate_hz = 3000.0), "mocap_rate_hz");
        assert_eq!(key(|c| c.mocap_rate_hz = 400.0 / 3.0), "mocap_rate_hz");
        assert_eq!(key(|c| c.mocap_latency_s = -0.01), "mocap_latency_s");
        assert_eq!(key(|c| c.initial_position_m[2] = 0.0), "initial_position_m");
        assert_eq!(
            key(|c| c.landing_gear_height_m = 0.0),
            "landing_gear_height_m"
        );
        assert_eq!(key(|c| c.crash_speed_m_s = 0.0), "crash_speed_m_s");
        assert_eq!(key(|c| c.max_ground_tilt_rad = 2.0), "max_ground_tilt_rad");
        assert_eq!(
            key(|c| c.ground_friction_time_constant_s = f64::NAN),
            "ground_friction_time_constant_s"
        );
    }

    #[test]
    fn the_plant_scales_what_it_names_and_keeps_the_motors_top_speed() {
        let vehicle = VehicleParams::voliro_2018();
        assert_eq!(PlantMismatch::default().apply(&vehicle), vehicle);
        let mismatch = PlantMismatch {
            mass_scale: 1.1,
            inertia_scale: [1.2, 0.9, 1.0],
            thrust_coefficient_scale: 0.95,
            drag_to_thrust_scale: 1.3,
            rotor_time_constant_scale: 1.4,
            tilt_time_constant_scale: 0.8,
            ..PlantMismatch::default()
        };
        let plant = mismatch.apply(&vehicle);
        assert!(
            (plant.rotor_time_constant_up_s - 1.4 * vehicle.rotor_time_constant_up_s).abs() < 1e-15
        );
        assert!(
            (plant.rotor_time_constant_down_s - 1.4 * vehicle.rotor_time_constant_down_s).abs()
                < 1e-15
        );
        assert!((plant.tilt_time_constant_s - 0.8 * vehicle.tilt_time_constant_s).abs() < 1e-15);
        assert!((plant.mass_kg - 1.1 * vehicle.mass_kg).abs() < 1e-12);
        assert!((plant.inertia_diag_kg_m2[0] - 1.2 * vehicle.inertia_diag_kg_m2[0]).abs() < 1e-15);
        assert!((plant.inertia_diag_kg_m2[1] - 0.9 * vehicle.inertia_diag_kg_m2[1]).abs() < 1e-15);
        let mu = vehicle.thrust_coefficient_n_s2_per_rad2;
        assert!((plant.thrust_coefficient_n_s2_per_rad2 - 0.95 * mu).abs() < 1e-18);
        assert!((plant.max_rotor_speed_rad_s() - vehicle.max_rotor_speed_rad_s()).abs() < 1e-9);
        let kappa = vehicle.drag_coefficient_n_m_s2_per_rad2();
        assert!((plant.drag_coefficient_n_m_s2_per_rad2() - 0.95 * 1.3 * kappa).abs() < 1e-15);
        assert_eq!(plant.arm_length_m, vehicle.arm_length_m);
    }

    #[test]
    fn a_plant_factor_out_of_range_is_refused_by_key() {
        let mut config = shipped();
        config.validate().unwrap();
        config.plant.inertia_scale[2] = 2.5;
        assert_eq!(config.validate().unwrap_err().key, "plant.inertia_scale");
        config.plant = PlantMismatch {
            mass_scale: f64::NAN,
            ..PlantMismatch::default()
        };
        assert_eq!(config.validate().unwrap_err().key, "plant.mass_scale");
        config.plant = PlantMismatch {
            cog_offset_m: [0.0, 0.2, 0.0],
            ..PlantMismatch::default()
        };
        assert_eq!(config.validate().unwrap_err().key, "plant.cog_offset_m");
        config.plant = PlantMismatch {
            tilt_zero_offset_rad: [0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0],
            ..PlantMismatch::default()
        };
        assert_eq!(
            config.validate().unwrap_err().key,
            "plant.tilt_zero_offset_rad"
        );
        config.plant = PlantMismatch::default();
        config.wind.turbulence_std_m_s = -1.0;
        assert_eq!(
            config.validate().unwrap_err().key,
            "wind.turbulence_std_m_s"
        );
        config.wind = WindConfig {
            mean_m_s: [150.0, 0.0, 0.0],
            turbulence_std_m_s: 0.0,
        };
        assert_eq!(config.validate().unwrap_err().key, "wind.mean_m_s");
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .unwrap();
        let typo = text.replace("mass_scale = 1.0", "mass_scal = 1.1");
        assert_ne!(typo, text);
        assert!(toml::from_str::<SimConfig>(&typo)
            .unwrap_err()
            .to_string()
            .contains("mass_scal"));
    }
}
