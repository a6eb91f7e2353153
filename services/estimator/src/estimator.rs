//! The estimator: input checks, initialisation, status, and the latency-compensated update.

use nalgebra::Vector3;

use crate::buffer::StateBuffer;
use crate::config::{seconds_to_ns, ConfigError, EstimatorConfig};
use crate::noise::NoiseMonitor;
use crate::propagation::{propagate, ProcessNoise};
use crate::state::{Covariance, FilterState, ImuReading, NominalState};
use crate::types::{
    Estimate, EstimatorStatus, FusedPose, ImuError, ImuInput, MocapError, MocapInput, MocapOutcome,
    MocapRejection, ResetError,
};
use crate::update::{MarkerPose, MocapModel, UpdateResult};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mode {
    Initializing,
    Running,
    Fault,
}

/// The error-state EKF. Time comes only from the sample stamps.
#[derive(Debug, Clone)]
pub struct Estimator {
    config: EstimatorConfig,
    /// The configured densities (the floor).
    pub(crate) configured_noise: ProcessNoise,
    /// What propagation uses: the configured densities, raised to the measured ones.
    pub(crate) noise: ProcessNoise,
    pub(crate) noise_monitor: Option<NoiseMonitor>,
    model: MocapModel,
    initial_covariance: Covariance,
    pub(crate) mode: Mode,
    /// Holds the current state (its newest entry) while Running or frozen in Fault.
    pub(crate) buffer: StateBuffer,
    /// The newest accepted IMU reading, in every mode.
    pub(crate) latest_imu: Option<ImuReading>,
    pub(crate) last_fused_capture_ns: Option<u64>,
    /// Where the mocap timeout counts from: the last fused capture, or a reset.
    pub(crate) timeout_reference_ns: u64,
    pub(crate) consecutive_rejections: u32,
    pub(crate) fused_count: u64,
    pub(crate) rejected_count: u64,
}

impl Estimator {
    /// A filter in Initializing, after validating `config`.
    pub fn new(config: &EstimatorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut initial_covariance = Covariance::zeros();
        for (i, v) in config.initial_std.covariance_diagonal().iter().enumerate() {
            initial_covariance[(i, i)] = *v;
        }
        Ok(Self {
            config: config.clone(),
            configured_noise: ProcessNoise::from_config(&config.imu),
            noise: ProcessNoise::from_config(&config.imu),
            noise_monitor: config.imu.adaptive_noise.then(|| {
                NoiseMonitor::new(
                    config.imu.adaptive_noise_window_s,
                    seconds_to_ns(config.max_imu_gap_s),
                )
            }),
            model: MocapModel::from_config(config),
            initial_covariance,
            mode: Mode::Initializing,
            buffer: StateBuffer::new(config.buffer_length_ns(), config.max_buffer_samples),
            latest_imu: None,
            last_fused_capture_ns: None,
            timeout_reference_ns: 0,
            consecutive_rejections: 0,
            fused_count: 0,
            rejected_count: 0,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// Starts tracking from `state` at `stamp_ns`, with the configured initial covariance
    /// and an empty buffer (for tests and offline tools). If the newest IMU sample has this
    /// very stamp, the next step integrates from it; otherwise the next sample is held.
    pub fn reset_to(&mut self, stamp_ns: u64, state: &NominalState) -> Result<(), ResetError> {
        if !state.is_finite() {
            return Err(ResetError::NonFinite);
        }
        let last_imu = self.latest_imu.filter(|r| r.stamp_ns == stamp_ns);
        self.start(stamp_ns, *state, last_imu);
        self.last_fused_capture_ns = None;
        Ok(())
    }

    fn start(&mut self, stamp_ns: u64, nominal: NominalState, last_imu: Option<ImuReading>) {
        self.buffer.restart(FilterState {
            stamp_ns,
            nominal,
            covariance: self.initial_covariance,
            last_imu,
        });
        self.mode = Mode::Running;
        self.timeout_reference_ns = stamp_ns;
        self.consecutive_rejections = 0;
    }

    /// Propagates on one IMU sample. On `Err(Gap)` the sample was still used; on every
    /// other error the state is unchanged.
    pub fn on_imu(&mut self, input: ImuInput) -> Result<(), ImuError> {
        let stamp_ns = input.stamp_ns;
        let finite = input.gyro_rad_s.iter().all(|c| c.is_finite())
            && input.accel_m_s2.iter().all(|c| c.is_finite());
        if !finite {
            return Err(ImuError::NonFinite { stamp_ns });
        }
        let gyro_max = input.gyro_rad_s.amax();
        let accel_max = input.accel_m_s2.amax();
        if gyro_max > self.config.imu.gyro_range_rad_s
            || accel_max > self.config.imu.accel_range_m_s2
        {
            return Err(ImuError::OutOfRange {
                stamp_ns,
                gyro_rad_s: gyro_max,
                accel_m_s2: accel_max,
            });
        }
        let previous_ns = self.newest_stamp_ns();
        if let Some(previous_ns) = previous_ns {
            if stamp_ns <= previous_ns {
                return Err(ImuError::NonMonotonicStamp {
                    stamp_ns,
                    previous_ns,
                });
            }
        }
        let reading = ImuReading {
            stamp_ns,
            gyro_rad_s: input.gyro_rad_s,
            accel_m_s2: input.accel_m_s2,
        };
        self.latest_imu = Some(reading);
        if let Some(monitor) = &mut self.noise_monitor {
            monitor.push(&reading);
            if let Some(measured) = monitor.measured() {
                self.noise = self.configured_noise.raised_to(&measured);
            }
        }
        if self.mode == Mode::Running {
            if let Some(current) = self.buffer.newest() {
                let next = propagate(current, &reading, &self.noise);
                let healthy = next.is_healthy();
                self.buffer.push(next);
                if !healthy {
                    self.mode = Mode::Fault;
                    return Err(ImuError::NumericalFault);
                }
            }
        }
        let gap_s = previous_ns.map_or(0.0, |p| (stamp_ns - p) as f64 * 1e-9);
        if gap_s > self.config.max_imu_gap_s {
            return Err(ImuError::Gap {
                gap_s,
                max_s: self.config.max_imu_gap_s,
            });
        }
        Ok(())
    }

    /// The newest stamp the filter has seen: the current state's, or the newest IMU sample's.
    fn newest_stamp_ns(&self) -> Option<u64> {
        let state = match self.mode {
            Mode::Running => self.buffer.newest().map(|s| s.stamp_ns),
            _ => None,
        };
        match (state, self.latest_imu.map(|r| r.stamp_ns)) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// Fuses one pose, compensating its latency (see the crate docs).
    pub fn on_mocap(&mut self, input: MocapInput) -> Result<MocapOutcome, MocapError> {
        let capture_ns = input.capture_stamp_ns;
        let finite = input.position_m.iter().all(|c| c.is_finite())
            && input.attitude.coords.iter().all(|c| c.is_finite());
        if !finite {
            return Err(MocapError::NonFinite {
                capture_stamp_ns: capture_ns,
            });
        }
        let norm = input.attitude.coords.norm();
        if (norm - 1.0).abs() > 1e-6 {
            return Err(MocapError::NotUnitQuaternion {
                capture_stamp_ns: capture_ns,
                norm,
            });
        }
        let pose = MarkerPose {
            position_m: input.position_m,
            attitude: input.attitude,
        };
        if let Some(rejection) = self.admission(capture_ns) {
            self.rejected_count += 1;
            return Ok(MocapOutcome::Rejected(rejection));
        }
        if self.mode != Mode::Running {
            return Ok(self.initialise(capture_ns, &pose));
        }
        self.fuse(capture_ns, &pose)
    }

    /// The reason to reject a capture at `capture_ns` before looking at its content.
    fn admission(&self, capture_ns: u64) -> Option<MocapRejection> {
        let Some(newest_ns) = self.newest_stamp_ns() else {
            return Some(MocapRejection::AwaitingImu);
        };
        if self.mode == Mode::Running {
            if let Some(last_fused_ns) = self.last_fused_capture_ns {
                if capture_ns <= last_fused_ns {
                    return Some(MocapRejection::OutOfOrder {
                        capture_stamp_ns: capture_ns,
                        last_fused_ns,
                    });
                }
            }
        }
        let lead_ns = capture_ns.saturating_sub(newest_ns);
        if lead_ns > seconds_to_ns(self.config.max_imu_gap_s) {
            return Some(MocapRejection::AheadOfImu {
                lead_s: lead_ns as f64 * 1e-9,
            });
        }
        let age_ns = newest_ns.saturating_sub(capture_ns);
        let oldest_ns = match self.mode {
            Mode::Running => self.buffer.oldest().map_or(newest_ns, |s| s.stamp_ns),
            _ => 0,
        };
        if age_ns > self.config.buffer_length_ns() || capture_ns < oldest_ns {
            return Some(MocapRejection::TooOld {
                age_s: age_ns as f64 * 1e-9,
                buffer_s: newest_ns
                    .saturating_sub(oldest_ns)
                    .min(self.config.buffer_length_ns()) as f64
                    * 1e-9,
            });
        }
        None
    }

    /// Initialises from a pose: p and q through the marker transform, v = 0, zero biases.
    /// The state is placed at the newest IMU sample, not at the capture: with v = 0 assumed
    /// the latency error (speed × latency) is small next to the initial covariance, and the
    /// following latency-compensated updates remove it.
    fn initialise(&mut self, capture_ns: u64, pose: &MarkerPose) -> MocapOutcome {
        let (position_m, attitude) = self.model.body_from_marker(pose);
        let nominal = NominalState {
            position_m,
            attitude,
            ..NominalState::identity()
        };
        let latest = self.latest_imu;
        let stamp_ns = latest.map_or(capture_ns, |r| r.stamp_ns);
        self.start(stamp_ns, nominal, latest);
        self.last_fused_capture_ns = Some(capture_ns);
        self.fused_count += 1;
        MocapOutcome::Initialized
    }

    /// The gate and the update at the capture instant, then the re-propagation.
    fn fuse(&mut self, capture_ns: u64, pose: &MarkerPose) -> Result<MocapOutcome, MocapError> {
        let last = self.buffer.len().saturating_sub(1);
        let index = if self.config.latency_compensation {
            self.buffer.index_at_or_before(capture_ns).unwrap_or(last)
        } else {
            last
        };
        let Some(base) = self.buffer.get(index) else {
            return Err(MocapError::NumericalFault);
        };
        let mut at_capture = match (self.config.latency_compensation, self.buffer.get(index + 1)) {
            // Split the step that contains the capture: propagate to it with the reading
            // interpolated there.
            (true, Some(after)) if base.stamp_ns < capture_ns => match after.last_imu {
                Some(end) => {
                    let start = base.last_imu.unwrap_or(end);
                    let mid = ImuReading::interpolate(&start, &end, capture_ns);
                    propagate(base, &mid, &self.noise)
                }
                None => base.clone(),
            },
            // At a buffered stamp, at the newest state (a capture up to max_imu_gap_s after
            // it), or without compensation: update the state as it is.
            _ => base.clone(),
        };
        match self.model.update(&mut at_capture, pose) {
            UpdateResult::Accepted {
                mahalanobis_sq,
                residual,
            } => {
                let replayed_samples = self.buffer.rewrite_from(index, at_capture, &self.noise);
                if !self.buffer.newest().is_some_and(FilterState::is_healthy) {
                    self.mode = Mode::Fault;
                    return Err(MocapError::NumericalFault);
                }
                self.last_fused_capture_ns = Some(capture_ns);
                self.timeout_reference_ns = capture_ns;
                self.consecutive_rejections = 0;
                self.fused_count += 1;
                Ok(MocapOutcome::Fused(FusedPose {
                    mahalanobis_sq,
                    position_residual_m: residual.fixed_rows::<3>(0).into_owned(),
                    attitude_residual_rad: residual.fixed_rows::<3>(3).into_owned(),
                    replayed_samples,
                }))
            }
            UpdateResult::Gated { mahalanobis_sq } => {
                self.rejected_count += 1;
                self.consecutive_rejections += 1;
                if self.consecutive_rejections >= self.config.max_consecutive_rejections {
                    self.mode = Mode::Fault;
                }
                Ok(MocapOutcome::Rejected(MocapRejection::Gate {
                    mahalanobis_sq,
                    threshold: self.config.mocap_gate_chi2,
                }))
            }
            UpdateResult::Singular => {
                self.mode = Mode::Fault;
                Err(MocapError::NumericalFault)
            }
        }
    }

    /// The current status (the timeout is measured on the IMU's stamps).
    pub fn status(&self) -> EstimatorStatus {
        match (self.mode, self.buffer.newest()) {
            (Mode::Fault, _) => EstimatorStatus::Fault,
            (Mode::Running, Some(current)) => {
                let silence_ns = current.stamp_ns.saturating_sub(self.timeout_reference_ns);
                if silence_ns > seconds_to_ns(self.config.mocap_timeout_s) {
                    EstimatorStatus::MocapTimeout
                } else {
                    EstimatorStatus::Tracking
                }
            }
            _ => EstimatorStatus::Initializing,
        }
    }

    /// The newest estimate. Before initialisation: identity pose, the initial covariance.
    pub fn estimate(&self) -> Estimate {
        let current = match self.mode {
            Mode::Initializing => None,
            _ => self.buffer.newest(),
        };
        let (stamp_ns, nominal, covariance) = match current {
            Some(s) => (s.stamp_ns, s.nominal, s.covariance),
            None => (
                self.latest_imu.map_or(0, |r| r.stamp_ns),
                NominalState::identity(),
                self.initial_covariance,
            ),
        };
        let gyro = self.latest_imu.map_or(Vector3::zeros(), |r| r.gyro_rad_s);
        let mut covariance_diagonal = [0.0; 15];
        for (i, d) in covariance_diagonal.iter_mut().enumerate() {
            *d = covariance[(i, i)];
        }
        Estimate {
            stamp_ns,
            position_m: nominal.position_m,
            velocity_m_s: nominal.velocity_m_s,
            attitude: nominal.attitude,
            body_rate_rad_s: gyro - nominal.gyro_bias_rad_s,
            gyro_bias_rad_s: nominal.gyro_bias_rad_s,
            accel_bias_m_s2: nominal.accel_bias_m_s2,
            covariance_diagonal,
            status: self.status(),
            mocap_fused_count: self.fused_count,
            mocap_rejected_count: self.rejected_count,
        }
    }

    /// The full error-state covariance of the current state (for consistency checks).
    pub fn covariance(&self) -> Option<Covariance> {
        match self.mode {
            Mode::Initializing => None,
            _ => self.buffer.newest().map(|s| s.covariance),
        }
    }
}
