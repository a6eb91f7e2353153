//! The sensors: an IMU with white noise and random-walk biases, and a motion-capture system that
//! sees the truth at fixed instants and delivers it late. Every random number comes from the
//! caller's generator, so one seed fixes a whole run.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::body::{exp_rotation, gravity_w, RigidBodyState};
use crate::faults::MocapFaults;
use crate::SimConfig;

/// One IMU sample, in B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    /// When the sensor sampled, ns.
    pub sample_stamp_ns: u64,
    /// Angular rate, rad/s: ω + b_g + noise.
    pub gyro_rad_s: Vector3<f64>,
    /// Specific force, m/s²: Rᵀ(a_W − g_W) + b_a + noise. Level and at rest: (0, 0, −g).
    pub accel_m_s2: Vector3<f64>,
}

/// The IMU's true biases, in B (for scoring the estimator; no controller may read them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuBias {
    pub gyro_rad_s: Vector3<f64>,
    pub accel_m_s2: Vector3<f64>,
}

/// One mocap pose of the body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapReading {
    /// When the cameras saw it, ns: a multiple of the mocap period.
    pub capture_stamp_ns: u64,
    /// When it reaches the stack, ns: capture + latency.
    pub arrival_stamp_ns: u64,
    /// Centre of gravity in W (NED), m, with noise.
    pub position_m: Vector3<f64>,
    /// `q_wb` with noise.
    pub attitude: UnitQuaternion<f64>,
}

fn normal3<R: Rng>(rng: &mut R) -> Vector3<f64> {
    // Drawn one at a time, x then y then z, so the order is fixed.
    let x: f64 = rng.sample(StandardNormal);
    let y: f64 = rng.sample(StandardNormal);
    let z: f64 = rng.sample(StandardNormal);
    Vector3::new(x, y, z)
}

/// The IMU's noise model, discretised at its sample rate.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuModel {
    gyro_white_std_rad_s: f64,
    accel_white_std_m_s2: f64,
    gyro_walk_std_rad_s: f64,
    accel_walk_std_m_s2: f64,
    bias: ImuBias,
}

impl ImuModel {
    pub fn new(config: &SimConfig) -> Self {
        // A density σ_c sampled at rate f gives σ_d = σ_c √f; a random walk σ_w over Δt
        // moves by σ_w √Δt.
        let sqrt_rate = config.imu_rate_hz.sqrt();
        let sqrt_dt = (1.0 / config.imu_rate_hz).sqrt();
        Self {
            gyro_white_std_rad_s: config.gyro_noise_density_rad_s_sqrt_hz * sqrt_rate,
            accel_white_std_m_s2: config.accel_noise_density_m_s2_sqrt_hz * sqrt_rate,
            gyro_walk_std_rad_s: config.gyro_random_walk_rad_s2_sqrt_hz * sqrt_dt,
            accel_walk_std_m_s2: config.accel_random_walk_m_s3_sqrt_hz * sqrt_dt,
            bias: ImuBias {
                gyro_rad_s: Vector3::from(config.initial_gyro_bias_rad_s),
                accel_m_s2: Vector3::from(config.initial_accel_bias_m_s2),
            },
        }
    }

    pub fn bias(&self) -> ImuBias {
        self.bias
    }

    /// Discrete white-noise standard deviations per sample: (gyro rad/s, accel m/s²).
    pub fn white_noise_std(&self) -> (f64, f64) {
        (self.gyro_white_std_rad_s, self.accel_white_std_m_s2)
    }

    /// Moves the biases by one sample period of random walk.
    pub fn walk_bias<R: Rng>(&mut self, rng: &mut R) {
        self.bias.gyro_rad_s += normal3(rng) * self.gyro_walk_std_rad_s;
        self.bias.accel_m_s2 += normal3(rng) * self.accel_walk_std_m_s2;
    }

    /// Samples the IMU on a body in `body` with true acceleration `accel_w` (W, m/s²).
    pub fn sample<R: Rng>(
        &self,
        stamp_ns: u64,
        body: &RigidBodyState,
        accel_w: &Vector3<f64>,
        rng: &mut R,
    ) -> ImuReading {
        let specific_force_b = body.attitude.inverse() * (accel_w - gravity_w());
        let gyro_noise = normal3(rng) * self.gyro_white_std_rad_s;
        let accel_noise = normal3(rng) * self.accel_white_std_m_s2;
        ImuReading {
            sample_stamp_ns: stamp_ns,
            gyro_rad_s: body.body_rate_rad_s + self.bias.gyro_rad_s + gyro_noise,
            accel_m_s2: specific_force_b + self.bias.accel_m_s2 + accel_noise,
        }
    }
}

/// Poses are kept at most this many: a caller that never takes them cannot grow memory.
const MOCAP_QUEUE_CAPACITY: usize = 256;

/// Mocap: captures on a fixed grid, each delivered `latency` later, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapModel {
    period_ns: u64,
    latency_ns: u64,
    position_std_m: f64,
    attitude_std_rad: f64,
    next_capture_ns: u64,
    in_flight: VecDeque<MocapReading>,
    dropped: u64,
}

impl MocapModel {
    pub fn new(config: &SimConfig) -> Self {
        Self {
            period_ns: config.mocap_period_ns(),
            latency_ns: config.mocap_latency_ns(),
            position_std_m: config.mocap_position_noise_std_m,
            attitude_std_rad: config.mocap_attitude_noise_std_rad,
            next_capture_ns: 0,
            in_flight: VecDeque::new(),
            dropped: 0,
        }
    }

    /// Captures the body if a capture instant is due at `now_ns` (the simulator calls this at
    /// every step; capture instants are whole multiples of its step). Position noise is
    /// Gaussian per axis; attitude noise is a small body-frame rotation vector.
    pub fn capture_if_due<R: Rng>(&mut self, now_ns: u64, body: &RigidBodyState, rng: &mut R) {
        self.capture_if_due_with(now_ns, body, rng, None);
    }

    /// [`Self::capture_if_due`] under mocap faults. A capture lost to a dropout still draws
    /// its noise, so that the generator's sequence does not depend on the faults.
    pub fn capture_if_due_with<R: Rng>(
        &mut self,
        now_ns: u64,
        body: &RigidBodyState,
        rng: &mut R,
        faults: Option<&MocapFaults>,
    ) {
        if faults.is_some_and(|f| f.dropout) {
            // The link is down too: what would arrive now is lost.
            while self
                .in_flight
                .front()
                .is_some_and(|p| p.arrival_stamp_ns <= now_ns)
            {
                self.in_flight.pop_front();
            }
        }
        if now_ns < self.next_capture_ns {
            return;
        }
        let position_noise = normal3(rng) * self.position_std_m;
        let attitude_noise = normal3(rng) * self.attitude_std_rad;
        self.next_capture_ns = now_ns.saturating_add(self.period_ns);
        let mut position_m = body.position_m + position_noise;
        let mut arrival_stamp_ns = now_ns.saturating_add(self.latency_ns);
        if let Some(f) = faults {
            if f.dropout {
                return;
            }
            position_m += f.offset_w_m;
            arrival_stamp_ns = arrival_stamp_ns.saturating_add(f.extra_latency_ns);
        }
        // One link, in order: a pose never overtakes an earlier one when the latency shrinks
        // (with a constant latency the arrivals increase anyway).
        if let Some(last) = self.in_flight.back() {
            arrival_stamp_ns = arrival_stamp_ns.max(last.arrival_stamp_ns);
        }
        if self.in_flight.len() >= MOCAP_QUEUE_CAPACITY {
            self.in_flight.pop_front();
            self.dropped += 1;
        }
        self.in_flight.push_back(MocapReading {
            capture_stamp_ns: now_ns,
            arrival_stamp_ns,
            position_m,
            attitude: body.attitude * exp_rotation(&attitude_noise),
        });
    }

    /// Whether a capture is due at `now_ns` (the next [`Self::capture_if_due_with`] makes one).
    pub fn capture_due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_capture_ns
    }

    /// The oldest pose that has arrived by `now_ns`, if any.
    pub fn take(&mut self, now_ns: u64) -> Option<MocapReading> {
        match self.in_flight.front() {
            Some(p) if p.arrival_stamp_ns <= now_ns => self.in_flight.pop_front(),
            _ => None,
        }
    }

    /// Poses discarded because nobody took them and the queue was full.
    pub fn dropped_count(&self) -> u64 {
        self.dropped
    }
}
