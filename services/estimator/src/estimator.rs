//! The estimator: input checks, initialisation, status, and the latency-compensated update.

use std::collections::VecDeque;

use nalgebra::{Matrix6, Vector3, Vector6};

use crate::buffer::StateBuffer;
use crate::config::{seconds_to_ns, ConfigError, EstimatorConfig};
use crate::imu_trust::{ImuTrust, Trust};
use crate::mocap_noise::MocapNoiseMonitor;
use crate::noise::NoiseMonitor;
use crate::propagation::{propagate, propagate_with, ProcessNoise};
use crate::state::{
    Covariance, FilterState, ImuReading, NominalState, IDX_ATTITUDE, IDX_GYRO_BIAS, IDX_POSITION,
    IDX_VELOCITY,
};
use crate::types::{
    Estimate, EstimatorStatus, FusedPose, ImuError, ImuInput, MocapError, MocapInput, MocapOutcome,
    MocapRejection, ResetError,
};
use crate::update::{MarkerPose, MocapModel, UpdateResult};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Mode {
    /// No state yet.
    Initializing,
    /// A candidate filter runs (in the buffer) until `init_consistent_poses` poses in a row
    /// have passed its gate.
    Acquiring,
    Running,
    /// Diverged or numerically broken: frozen until the next pose starts a candidate.
    Fault,
    /// IMU refused or missing beyond `imu_timeout_s`: frozen until samples are back and a pose
    /// starts a candidate.
    ImuLost,
}

impl Mode {
    /// Whether the buffer's newest state is propagated on every sample.
    fn propagates(self) -> bool {
        matches!(self, Mode::Acquiring | Mode::Running)
    }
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
    /// The mocap measurement noise measured from the innovations (None: the config's).
    pub(crate) mocap_noise: Option<MocapNoiseMonitor>,
    model: MocapModel,
    initial_covariance: Covariance,
    pub(crate) mode: Mode,
    /// Holds the current state (its newest entry) while propagating, or frozen otherwise.
    pub(crate) buffer: StateBuffer,
    /// The accepted readings of the last `buffer_length_s`, in every mode: a candidate filter
    /// starts at a pose's capture instant and is integrated through them. Not handed over.
    pub(crate) imu_history: VecDeque<ImuReading>,
    /// The newest accepted IMU reading, in every mode.
    pub(crate) latest_imu: Option<ImuReading>,
    pub(crate) last_fused_capture_ns: Option<u64>,
    /// Where the mocap timeout counts from: the last fused capture, or a reset.
    pub(crate) timeout_reference_ns: u64,
    pub(crate) consecutive_rejections: u32,
    pub(crate) fused_count: u64,
    pub(crate) rejected_count: u64,
    pub(crate) refused_imu_count: u64,
    /// Whether in-range samples may be integrated after a refusal (see `imu_trust`).
    pub(crate) imu_trust: ImuTrust,
    /// Poses in a row the candidate filter has taken (Acquiring).
    pub(crate) acquired_poses: u32,
    /// While IMU samples are refused or missing: the stamp of the last good one.
    pub(crate) imu_outage_since_ns: Option<u64>,
    /// After an outage was bridged: its end; ImuDegraded until a pose captured then or later
    /// is fused.
    pub(crate) uncorrected_since_ns: Option<u64>,
    /// Published = filter state + this (position m, velocity m/s): the part of a large
    /// correction still being slid in. Decays with `correction_slide_time_constant_s`.
    pub(crate) slide_offset: [Vector3<f64>; 2],
    /// The biases (gyro, accelerometer) and their covariance of the last tracking state
    /// before a fault or an IMU loss: the prior of every candidate until tracking again (a
    /// failed candidate's biases, learnt from two poses, are not to be trusted).
    pub(crate) bias_prior: Option<(Vector6<f64>, Matrix6<f64>)>,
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
            mocap_noise: config.mocap.adaptive_noise.then(|| {
                MocapNoiseMonitor::new(
                    [
                        config.mocap.position_std_m.powi(2),
                        config.mocap.attitude_std_rad.powi(2),
                    ],
                    config.mocap.adaptive_noise_poses,
                )
            }),
            model: MocapModel::from_config(config),
            initial_covariance,
            mode: Mode::Initializing,
            buffer: StateBuffer::new(config.buffer_length_ns(), config.max_buffer_samples),
            imu_history: VecDeque::with_capacity(config.max_buffer_samples + 1),
            latest_imu: None,
            last_fused_capture_ns: None,
            timeout_reference_ns: 0,
            consecutive_rejections: 0,
            fused_count: 0,
            rejected_count: 0,
            refused_imu_count: 0,
            imu_trust: ImuTrust::new(config.imu.trusted_after_samples),
            acquired_poses: 0,
            imu_outage_since_ns: None,
            uncorrected_since_ns: None,
            slide_offset: [Vector3::zeros(); 2],
            bias_prior: None,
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
        self.buffer.restart(FilterState {
            stamp_ns,
            nominal: *state,
            covariance: self.initial_covariance,
            last_imu,
            stand_in_var: [0.0; 3],
        });
        self.mode = Mode::Running;
        self.timeout_reference_ns = stamp_ns;
        self.consecutive_rejections = 0;
        self.last_fused_capture_ns = None;
        self.slide_offset = [Vector3::zeros(); 2];
        Ok(())
    }

    /// The measurement variances in use (position m², attitude rad², per axis).
    fn mocap_variances(&self) -> [f64; 2] {
        match &self.mocap_noise {
            Some(m) => m.variances(),
            None => [
                self.config.mocap.position_std_m.powi(2),
                self.config.mocap.attitude_std_rad.powi(2),
            ],
        }
    }

    /// Propagates on one IMU sample. A refused sample (non-finite, beyond full scale) is
    /// answered with its error, but the state is still carried to its stamp on the stand-in
    /// (see the crate docs). On `Err(Gap)` the sample was used.
    pub fn on_imu(&mut self, input: ImuInput) -> Result<(), ImuError> {
        let off_cycle_ns = input.stamp_ns.abs_diff(input.cycle_stamp_ns);
        let off_cycle = off_cycle_ns > seconds_to_ns(self.config.imu.max_stamp_offset_s);
        // Time is taken from the chain's clock when the sample's own is not to be trusted.
        let stamp_ns = if off_cycle {
            input.cycle_stamp_ns
        } else {
            input.stamp_ns
        };
        let finite = input.gyro_rad_s.iter().all(|c| c.is_finite())
            && input.accel_m_s2.iter().all(|c| c.is_finite());
        let refusal = if off_cycle {
            Some(ImuError::StampOffCycle {
                stamp_ns: input.stamp_ns,
                cycle_stamp_ns: input.cycle_stamp_ns,
                offset_s: (input.stamp_ns as f64 - input.cycle_stamp_ns as f64) * 1e-9,
            })
        } else if !finite {
            Some(ImuError::NonFinite { stamp_ns })
        } else {
            let gyro_max = input.gyro_rad_s.amax();
            let accel_max = input.accel_m_s2.amax();
            (gyro_max > self.config.imu.gyro_range_rad_s
                || accel_max > self.config.imu.accel_range_m_s2)
                .then_some(ImuError::OutOfRange {
                    stamp_ns,
                    gyro_rad_s: gyro_max,
                    accel_m_s2: accel_max,
                })
        };
        let refusal = match refusal {
            Some(error) => {
                self.imu_trust.refused();
                Some(error)
            }
            None => match self.imu_trust.in_range() {
                Trust::Trusted => None,
                Trust::NotYet { in_a_row } => Some(ImuError::NotYetTrusted {
                    stamp_ns,
                    in_a_row,
                    required: self.imu_trust.required(),
                }),
            },
        };
        let previous_ns = self.newest_stamp_ns();
        if let Some(previous_ns) = previous_ns {
            if stamp_ns <= previous_ns {
                return Err(ImuError::NonMonotonicStamp {
                    stamp_ns,
                    previous_ns,
                });
            }
        }
        if let Some(error) = refusal {
            self.refused_imu_count += 1;
            self.carry_over(stamp_ns)?;
            return Err(error);
        }
        let reading = ImuReading {
            stamp_ns,
            gyro_rad_s: input.gyro_rad_s,
            accel_m_s2: input.accel_m_s2,
        };
        let last_good_ns = self.latest_imu.map(|r| r.stamp_ns);
        self.latest_imu = Some(reading);
        self.push_history(reading);
        if let Some(monitor) = &mut self.noise_monitor {
            monitor.push(&reading);
            if let Some(measured) = monitor.measured() {
                self.noise = self.configured_noise.raised_to(&measured);
            }
        }
        let max_gap_ns = seconds_to_ns(self.config.max_imu_gap_s);
        let gap_ns = previous_ns.map_or(0, |p| stamp_ns - p);
        let outage_ns = last_good_ns.map_or(0, |g| stamp_ns.saturating_sub(g));
        let bridged = self.imu_outage_since_ns.is_some() || gap_ns > max_gap_ns;
        self.imu_outage_since_ns = None;
        let mut propagated = false;
        if self.mode.propagates() {
            if outage_ns > seconds_to_ns(self.config.imu_timeout_s) {
                self.lose_imu(outage_ns);
            } else {
                let stand_in_from = if bridged { last_good_ns } else { None };
                self.step(&reading, stand_in_from)?;
                propagated = true;
                if bridged {
                    self.uncorrected_since_ns = Some(stamp_ns);
                }
            }
        }
        // A gap is reported only where it was propagated over; a lost state (frozen until a
        // pose restarts it) bridges nothing.
        if propagated && gap_ns > max_gap_ns {
            return Err(ImuError::Gap {
                gap_s: gap_ns as f64 * 1e-9,
                max_s: self.config.max_imu_gap_s,
            });
        }
        Ok(())
    }

    fn push_history(&mut self, reading: ImuReading) {
        let horizon_ns = reading
            .stamp_ns
            .saturating_sub(self.config.buffer_length_ns());
        self.imu_history.push_back(reading);
        // Keep one reading at or before the horizon, so that a capture exactly
        // buffer_length_s old can still be interpolated.
        while self.imu_history.len() > 1
            && self
                .imu_history
                .get(1)
                .is_some_and(|r| r.stamp_ns <= horizon_ns)
        {
            self.imu_history.pop_front();
        }
        while self.imu_history.len() > self.config.max_buffer_samples {
            self.imu_history.pop_front();
        }
    }

    /// A refused sample at `stamp_ns`: carry the state there on the last good reading.
    fn carry_over(&mut self, stamp_ns: u64) -> Result<(), ImuError> {
        let Some(good) = self.latest_imu else {
            // Nothing to stand in: there is no state to carry either.
            return Ok(());
        };
        self.imu_outage_since_ns.get_or_insert(good.stamp_ns);
        if !self.mode.propagates() {
            return Ok(());
        }
        let newest_ns = self.buffer.newest().map_or(good.stamp_ns, |s| s.stamp_ns);
        if stamp_ns - newest_ns > seconds_to_ns(self.config.max_imu_gap_s) {
            // A refused sample's stamp may be as corrupt as its readings: time is not taken
            // from one that jumps ahead; the next one (or a good one) carries the state.
            tracing::warn!(
                stamp_ns,
                newest_ns,
                "refused IMU sample jumps ahead: its stamp is not used"
            );
            return Ok(());
        }
        // Refused samples come while the chain runs: every cycle is flown on the stand-in, so
        // its budget is the shorter `imu_refused_timeout_s` (missing ones stop the chain too,
        // and are bridged only when samples are back).
        let outage_ns = stamp_ns - good.stamp_ns;
        if outage_ns > seconds_to_ns(self.config.imu_refused_timeout_s) {
            self.lose_imu(outage_ns);
            return Ok(());
        }
        let stand_in = ImuReading { stamp_ns, ..good };
        self.step(&stand_in, Some(good.stamp_ns))
    }

    /// Too many gate rejections in a row mean the filter has diverged: Fault, and a
    /// re-initialisation from the poses with the biases kept.
    fn fault_if_rejected_too_often(&mut self) {
        if self.consecutive_rejections >= self.config.max_consecutive_rejections {
            tracing::warn!(
                rejections = self.consecutive_rejections,
                "gate rejections in a row: filter in Fault, re-initialising from the poses"
            );
            self.keep_bias_prior();
            self.mode = Mode::Fault;
        }
    }

    /// The measured mocap noise over the configured one, the larger of the two blocks (1σ).
    fn mocap_noise_ratio(&self) -> f64 {
        let [p, a] = self.mocap_variances();
        (p.sqrt() / self.config.mocap.position_std_m)
            .max(a.sqrt() / self.config.mocap.attitude_std_rad)
    }

    /// Remembers the biases of a tracking state that is about to be given up.
    fn keep_bias_prior(&mut self) {
        if self.mode != Mode::Running {
            return;
        }
        if let Some(state) = self.buffer.newest().filter(|s| s.is_healthy()) {
            let n = &state.nominal;
            let mut biases = Vector6::zeros();
            biases.fixed_rows_mut::<3>(0).copy_from(&n.gyro_bias_rad_s);
            biases.fixed_rows_mut::<3>(3).copy_from(&n.accel_bias_m_s2);
            let covariance = state
                .covariance
                .fixed_view::<6, 6>(IDX_GYRO_BIAS, IDX_GYRO_BIAS)
                .into_owned();
            self.bias_prior = Some((biases, covariance));
        }
    }

    fn lose_imu(&mut self, outage_ns: u64) {
        tracing::warn!(
            outage_s = outage_ns as f64 * 1e-9,
            timeout_s = self.config.imu_timeout_s,
            refused_timeout_s = self.config.imu_refused_timeout_s,
            "IMU refused or missing beyond the timeout: the state is no longer propagated"
        );
        self.keep_bias_prior();
        self.mode = Mode::ImuLost;
        self.acquired_poses = 0;
        self.slide_offset = [Vector3::zeros(); 2];
    }

    /// What a reading held since `last_good_ns` misses over the step τ0..τ1 (times since the
    /// last good reading): with a constant unknown angular acceleration α, the attitude
    /// error is α τ²/2, so its variance grows by σ_α² (τ1⁴ − τ0⁴)/4; the same for the
    /// velocity with the jerk, and σ_j² (τ1⁶ − τ0⁶)/36 for the position (σ_j τ³/6).
    fn stand_in_variance(&self, tau0_s: f64, tau1_s: f64) -> [f64; 3] {
        let alpha2 = self.config.imu.stand_in_angular_acceleration_rad_s2.powi(2);
        let jerk2 = self.config.imu.stand_in_jerk_m_s3.powi(2);
        let quartic = (tau1_s.powi(4) - tau0_s.powi(4)) / 4.0;
        let sextic = (tau1_s.powi(6) - tau0_s.powi(6)) / 36.0;
        [jerk2 * sextic, jerk2 * quartic, alpha2 * quartic]
    }

    /// Propagates the current state on `reading`; with `stand_in_from` (the last good
    /// reading's stamp), the stand-in's error is added.
    fn step(&mut self, reading: &ImuReading, stand_in_from: Option<u64>) -> Result<(), ImuError> {
        let Some(current) = self.buffer.newest() else {
            return Ok(());
        };
        let stand_in_var = match stand_in_from {
            Some(good_ns) => self.stand_in_variance(
                current.stamp_ns.saturating_sub(good_ns) as f64 * 1e-9,
                reading.stamp_ns.saturating_sub(good_ns) as f64 * 1e-9,
            ),
            None => [0.0; 3],
        };
        let dt_s = reading.stamp_ns.saturating_sub(current.stamp_ns) as f64 * 1e-9;
        let next = propagate_with(current, reading, &self.noise, stand_in_var);
        let healthy = next.is_healthy();
        self.buffer.push(next);
        let decay = (-dt_s / self.config.correction_slide_time_constant_s).exp();
        for offset in &mut self.slide_offset {
            *offset *= decay;
        }
        if !healthy {
            self.mode = Mode::Fault;
            return Err(ImuError::NumericalFault);
        }
        Ok(())
    }

    /// The newest stamp the filter has seen: the current state's, or the newest IMU sample's.
    fn newest_stamp_ns(&self) -> Option<u64> {
        let state = match self.mode {
            Mode::Acquiring | Mode::Running => self.buffer.newest().map(|s| s.stamp_ns),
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
        match self.mode {
            Mode::Acquiring | Mode::Running => self.fuse(capture_ns, &pose),
            Mode::Initializing | Mode::Fault | Mode::ImuLost => {
                Ok(self.start_candidate(capture_ns, &pose))
            }
        }
    }

    /// The reason to reject a capture at `capture_ns` before looking at its content.
    fn admission(&self, capture_ns: u64) -> Option<MocapRejection> {
        let Some(newest_ns) = self.newest_stamp_ns() else {
            return Some(MocapRejection::AwaitingImu);
        };
        if self.imu_outage_since_ns.is_some() && !self.mode.propagates() {
            // No good IMU sample since the loss: a candidate would be carried on stand-ins.
            return Some(MocapRejection::AwaitingImu);
        }
        if self.mode.propagates() {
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
        let oldest_ns = if self.mode.propagates() {
            self.buffer.oldest().map_or(newest_ns, |s| s.stamp_ns)
        } else {
            0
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

    /// Starts a candidate filter from a pose, at its capture instant: p and q through the
    /// marker transform with the measurement's variances (what the pose tells), v = 0 with
    /// `initial_std.velocity_m_s` (unknown), the biases and their covariance kept from a
    /// healthy earlier state (else zero with the initial 1σ). The accepted IMU readings since
    /// the capture are integrated, so the candidate is at the newest sample and the next poses
    /// are fused latency-compensated. If the readings do not reach back to the capture, the
    /// state is placed at the newest sample and the position variance covers the motion since
    /// (δp = δv · age: variance σ_v² age², correlated with δv).
    fn start_candidate(&mut self, capture_ns: u64, pose: &MarkerPose) -> MocapOutcome {
        let (position_m, attitude) = self.model.body_from_marker(pose);
        // A state that was tracking (given up by gate rejections or an IMU loss) leaves its
        // biases; a numerically broken one does not.
        self.keep_bias_prior();
        let [position_var, attitude_var] = self.mocap_variances();
        let velocity_var = self.config.initial_std.velocity_m_s.powi(2);
        let mut covariance = Covariance::zeros();
        for i in 0..3 {
            covariance[(IDX_POSITION + i, IDX_POSITION + i)] = position_var;
            covariance[(IDX_VELOCITY + i, IDX_VELOCITY + i)] = velocity_var;
            covariance[(IDX_ATTITUDE + i, IDX_ATTITUDE + i)] = attitude_var;
        }
        let mut nominal = NominalState {
            position_m,
            attitude,
            ..NominalState::identity()
        };
        match &self.bias_prior {
            Some((biases, bias_covariance)) => {
                nominal.gyro_bias_rad_s = biases.fixed_rows::<3>(0).into_owned();
                nominal.accel_bias_m_s2 = biases.fixed_rows::<3>(3).into_owned();
                covariance
                    .fixed_view_mut::<6, 6>(IDX_GYRO_BIAS, IDX_GYRO_BIAS)
                    .copy_from(bias_covariance);
            }
            None => {
                for i in IDX_GYRO_BIAS..IDX_GYRO_BIAS + 6 {
                    covariance[(i, i)] = self.initial_covariance[(i, i)];
                }
            }
        }
        let before = self
            .imu_history
            .partition_point(|r| r.stamp_ns <= capture_ns);
        let reaches_back = before > 0 && before < self.imu_history.len();
        let state = if reaches_back {
            let (a, b) = (self.imu_history[before - 1], self.imu_history[before]);
            FilterState {
                stamp_ns: capture_ns,
                nominal,
                covariance,
                last_imu: Some(ImuReading::interpolate(&a, &b, capture_ns)),
                stand_in_var: [0.0; 3],
            }
        } else {
            let latest = self.latest_imu;
            let stamp_ns = latest.map_or(capture_ns, |r| r.stamp_ns);
            let age_s = stamp_ns.saturating_sub(capture_ns) as f64 * 1e-9;
            for i in 0..3 {
                let (p, v) = (IDX_POSITION + i, IDX_VELOCITY + i);
                covariance[(p, p)] += velocity_var * age_s * age_s;
                covariance[(p, v)] = velocity_var * age_s;
                covariance[(v, p)] = velocity_var * age_s;
            }
            FilterState {
                stamp_ns,
                nominal,
                covariance,
                last_imu: latest,
                stand_in_var: [0.0; 3],
            }
        };
        self.buffer.restart(state);
        if reaches_back {
            for reading in self.imu_history.range(before..) {
                if let Some(current) = self.buffer.newest() {
                    let next = propagate(current, reading, &self.noise);
                    self.buffer.push(next);
                }
            }
        }
        tracing::info!(
            capture_ns,
            kept_biases = self.bias_prior.is_some(),
            from_capture = reaches_back,
            "candidate filter started from a pose"
        );
        self.mode = Mode::Acquiring;
        self.acquired_poses = 1;
        self.last_fused_capture_ns = Some(capture_ns);
        self.timeout_reference_ns = capture_ns;
        self.consecutive_rejections = 0;
        self.uncorrected_since_ns = None;
        self.slide_offset = [Vector3::zeros(); 2];
        self.fused_count += 1;
        if !self.buffer.newest().is_some_and(FilterState::is_healthy) {
            self.mode = Mode::Fault;
        } else if self.acquired_poses >= self.config.init_consistent_poses {
            self.mode = Mode::Running;
            self.bias_prior = None;
        }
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
            // interpolated there (and the stand-in's share of the step's added variance).
            (true, Some(after)) if base.stamp_ns < capture_ns => match after.last_imu {
                Some(end) => {
                    let start = base.last_imu.unwrap_or(end);
                    let mid = ImuReading::interpolate(&start, &end, capture_ns);
                    propagate_with(base, &mid, &self.noise, after.stand_in_var)
                }
                None => base.clone(),
            },
            // At a buffered stamp, at the newest state (a capture up to max_imu_gap_s after
            // it), or without compensation: update the state as it is.
            _ => base.clone(),
        };
        let newest_before = self
            .buffer
            .newest()
            .map(|s| (s.nominal.position_m, s.nominal.velocity_m_s));
        let variances = self.mocap_variances();
        let robust = self.config.robust_after_rejections;
        let down_weight =
            self.mode == Mode::Running && robust > 0 && self.consecutive_rejections + 1 >= robust;
        match self
            .model
            .update(&mut at_capture, pose, variances, down_weight)
        {
            UpdateResult::Accepted {
                mahalanobis_sq,
                residual,
                stats,
                noise_scale,
            } => {
                let replayed_samples = self.buffer.rewrite_from(index, at_capture, &self.noise);
                if !self.buffer.newest().is_some_and(FilterState::is_healthy) {
                    self.mode = Mode::Fault;
                    return Err(MocapError::NumericalFault);
                }
                self.last_fused_capture_ns = Some(capture_ns);
                self.fused_count += 1;
                if noise_scale > 1.0 {
                    // Beyond the gate, fused down-weighted: still a rejection in the run.
                    self.rejected_count += 1;
                    self.consecutive_rejections += 1;
                    tracing::debug!(
                        capture_ns,
                        mahalanobis_sq,
                        noise_scale,
                        in_a_row = self.consecutive_rejections,
                        "pose beyond the gate fused down-weighted"
                    );
                    self.fault_if_rejected_too_often();
                } else {
                    self.timeout_reference_ns = capture_ns;
                    self.consecutive_rejections = 0;
                    if self.uncorrected_since_ns.is_some_and(|t| capture_ns >= t) {
                        self.uncorrected_since_ns = None;
                    }
                }
                // Acquiring too: a candidate gated on too small a noise would restart forever.
                if let Some(monitor) = &mut self.mocap_noise {
                    monitor.observe(&stats);
                }
                match self.mode {
                    Mode::Acquiring => {
                        self.acquired_poses += 1;
                        if self.acquired_poses >= self.config.init_consistent_poses {
                            tracing::info!(
                                capture_ns,
                                poses = self.acquired_poses,
                                "consistent poses: tracking"
                            );
                            self.mode = Mode::Running;
                            self.bias_prior = None;
                        }
                    }
                    _ => {
                        if let (Some(before), Some(after)) = (newest_before, self.buffer.newest()) {
                            self.slide_in(
                                before,
                                (after.nominal.position_m, after.nominal.velocity_m_s),
                            );
                        }
                    }
                }
                Ok(MocapOutcome::Fused(FusedPose {
                    mahalanobis_sq,
                    position_residual_m: residual.fixed_rows::<3>(0).into_owned(),
                    attitude_residual_rad: residual.fixed_rows::<3>(3).into_owned(),
                    replayed_samples,
                    noise_scale,
                }))
            }
            UpdateResult::Gated {
                mahalanobis_sq,
                stats,
            } => {
                self.rejected_count += 1;
                if let Some(monitor) = &mut self.mocap_noise {
                    monitor.observe(&stats);
                }
                if self.mode == Mode::Acquiring {
                    // Not consistent with the candidate: start again from this pose.
                    tracing::info!(
                        capture_ns,
                        mahalanobis_sq,
                        position_innovation_m = stats.squared[0].sqrt(),
                        position_predicted_m = stats.predicted[0].sqrt(),
                        attitude_innovation_rad = stats.squared[1].sqrt(),
                        attitude_predicted_rad = stats.predicted[1].sqrt(),
                        "pose inconsistent with the candidate filter: restarting from it"
                    );
                    return Ok(self.start_candidate(capture_ns, pose));
                }
                self.consecutive_rejections += 1;
                tracing::debug!(
                    capture_ns,
                    mahalanobis_sq,
                    in_a_row = self.consecutive_rejections,
                    position_innovation_m = stats.squared[0].sqrt(),
                    position_predicted_m = stats.predicted[0].sqrt(),
                    attitude_innovation_rad = stats.squared[1].sqrt(),
                    attitude_predicted_rad = stats.predicted[1].sqrt(),
                    "pose gated"
                );
                self.fault_if_rejected_too_often();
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

    /// Keeps the published estimate continuous across a correction that moved the current
    /// position by more than `correction_step_limit_m`: the excess, and the same share of the
    /// velocity change, go into the slide offset, which decays on the following samples.
    fn slide_in(
        &mut self,
        before: (Vector3<f64>, Vector3<f64>),
        after: (Vector3<f64>, Vector3<f64>),
    ) {
        let dp = after.0 - before.0;
        let step_m = dp.norm();
        let limit_m = self.config.correction_step_limit_m;
        if step_m <= limit_m {
            return;
        }
        let share = 1.0 - limit_m / step_m;
        self.slide_offset[0] -= dp * share;
        self.slide_offset[1] -= (after.1 - before.1) * share;
        tracing::info!(
            step_m,
            slid_m = step_m * share,
            "large correction: slid into the published estimate"
        );
    }

    /// The current status (the timeout is measured on the IMU's stamps).
    pub fn status(&self) -> EstimatorStatus {
        match (self.mode, self.buffer.newest()) {
            (Mode::Fault, _) => EstimatorStatus::Fault,
            (Mode::ImuLost, _) => EstimatorStatus::ImuLost,
            (Mode::Running, Some(current)) => {
                let silence_ns = current.stamp_ns.saturating_sub(self.timeout_reference_ns);
                if self.imu_outage_since_ns.is_some() {
                    EstimatorStatus::ImuDegraded
                } else if silence_ns > seconds_to_ns(self.config.mocap_timeout_s) {
                    EstimatorStatus::MocapTimeout
                } else if self.uncorrected_since_ns.is_some() {
                    EstimatorStatus::ImuDegraded
                } else {
                    EstimatorStatus::Tracking
                }
            }
            _ => EstimatorStatus::Initializing,
        }
    }

    /// Why the estimate is not fully trustworthy, if it is not (for the health report):
    /// the status's reason, else a measured mocap noise beyond `degraded_noise_ratio` times
    /// the configured one. Short: the health report keeps 32 bytes.
    pub fn degraded_reason(&self) -> Option<String> {
        let reason = match self.status() {
            EstimatorStatus::Tracking => None,
            EstimatorStatus::Initializing if self.fused_count == 0 => None,
            EstimatorStatus::Initializing => Some("re-initialising from poses".to_string()),
            EstimatorStatus::MocapTimeout => Some("dead reckoning: no mocap".to_string()),
            EstimatorStatus::ImuDegraded => Some("IMU degraded: stand-in".to_string()),
            EstimatorStatus::ImuLost => Some("IMU lost".to_string()),
            EstimatorStatus::Fault => Some("filter fault".to_string()),
        };
        reason.or_else(|| {
            let ratio = self.mocap_noise_ratio();
            (ratio > self.config.mocap.degraded_noise_ratio)
                .then(|| format!("mocap noise {ratio:.1}x config"))
        })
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
        // The slide's remaining offset is an error of the published state on top of the
        // filter's: its square is added to the variances, so they still cover it.
        let [offset_p, offset_v] = self.slide_offset;
        for i in 0..3 {
            covariance_diagonal[IDX_POSITION + i] += offset_p[i].powi(2);
            covariance_diagonal[IDX_VELOCITY + i] += offset_v[i].powi(2);
        }
        let [position_var, attitude_var] = self.mocap_variances();
        Estimate {
            stamp_ns,
            position_m: nominal.position_m + offset_p,
            velocity_m_s: nominal.velocity_m_s + offset_v,
            attitude: nominal.attitude,
            body_rate_rad_s: gyro - nominal.gyro_bias_rad_s,
            gyro_bias_rad_s: nominal.gyro_bias_rad_s,
            accel_bias_m_s2: nominal.accel_bias_m_s2,
            covariance_diagonal,
            status: self.status(),
            mocap_fused_count: self.fused_count,
            mocap_rejected_count: self.rejected_count,
            imu_refused_count: self.refused_imu_count,
            mocap_position_std_m: position_var.sqrt(),
            mocap_attitude_std_rad: attitude_var.sqrt(),
            last_fused_capture_ns: self.last_fused_capture_ns,
            slide_offset_m: offset_p,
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
