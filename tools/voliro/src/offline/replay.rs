//! The replay driver: feeds the estimator (the very `voliro_estimator::Estimator` the
//! `estimator` service runs) the IMU samples and the mocap poses of two files in arrival
//! order, and writes one estimate row per IMU sample.
//!
//! Order, as in the service: for each IMU sample at t_k, `on_imu`, then every pose that has
//! arrived in (t_{k−1}, t_k] (in arrival order), then the row for t_k. The row is thus the
//! estimate at t_k given everything that had arrived by t_k. Poses arriving before the first
//! sample are handed over after it; poses arriving after the last sample are counted as unused.
//!
//! Bad input: a malformed, non-finite or out-of-order row is an error naming its file and
//! line (see `table`). An IMU reading beyond the configured full scale is an error too. An IMU
//! gap longer than `max_imu_gap_s` is an error unless gaps are allowed, in which case the
//! estimator propagates across it (its documented behaviour) and the gap is counted. Poses
//! the estimator rejects (gate, too old, ...) are counted by reason in the summary. The output
//! is written to `<out>.partial` and renamed only when the run succeeds, so a failed run never
//! leaves a plausible-looking estimate file behind.

use std::path::{Path, PathBuf};

use serde::Serialize;
use voliro_estimator::{
    ConfigError, Estimator, EstimatorConfig, EstimatorStatus, ImuError, MocapError, MocapOutcome,
    MocapRejection,
};

use super::files::{
    state_writer, write_state, ImuReader, MocapReader, MocapRow, StateRow, TextWriter, WriteError,
};
use super::kalibr::{KalibrError, KalibrImu};
use super::table::CsvError;

/// The mean IMU period must match `rate_hz` within this fraction: a mismatch means wrong
/// timestamp units or the wrong sensor file, and would scale every integration step.
pub const RATE_TOLERANCE: f64 = 0.1;

/// Inputs of one offline run.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// EuRoC IMU CSV.
    pub imu_path: PathBuf,
    /// Mocap CSV.
    pub mocap_path: PathBuf,
    /// Output CSV.
    pub out_path: PathBuf,
    /// Propagate across IMU gaps longer than `max_imu_gap_s` (counted) instead of failing.
    pub allow_imu_gaps: bool,
}

/// Why an offline run failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// An input CSV file is malformed.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// The sensor YAML is malformed.
    #[error(transparent)]
    Kalibr(#[from] KalibrError),
    /// The estimator configuration file could not be read.
    #[error("{path}: cannot read: {error}")]
    ConfigRead {
        /// The config file.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The estimator configuration (with the sensor.yaml and command-line overrides) is invalid.
    #[error("{path}: {error}")]
    Config {
        /// The config file.
        path: PathBuf,
        /// What is wrong, naming the key.
        error: ConfigError,
    },
    /// The config handed to [`replay`] is invalid.
    #[error("estimator config: {0}")]
    InvalidConfig(ConfigError),
    /// The output could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The output could not be moved into place.
    #[error("{path}: cannot rename the finished output: {error}")]
    Rename {
        /// The final path.
        path: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The estimator refused an IMU sample (beyond full scale, …).
    #[error("{path}: line {line}: {error}")]
    ImuRefused {
        /// The IMU file.
        path: PathBuf,
        /// The sample's line.
        line: u64,
        /// The estimator's reason.
        error: ImuError,
    },
    /// An IMU gap longer than `max_imu_gap_s`, with gaps not allowed.
    #[error("{path}: line {line}: IMU gap of {gap_s} s before this sample exceeds max_imu_gap_s = {max_s} s (pass --allow-imu-gaps to propagate across gaps and count them)")]
    ImuGap {
        /// The IMU file.
        path: PathBuf,
        /// The first sample after the gap.
        line: u64,
        /// The gap, s.
        gap_s: f64,
        /// The configured limit, s.
        max_s: f64,
    },
    /// The estimator refused a pose as input (not a rejection).
    #[error("{path}: line {line}: {error}")]
    MocapRefused {
        /// The mocap file.
        path: PathBuf,
        /// The pose's line.
        line: u64,
        /// The estimator's reason.
        error: MocapError,
    },
    /// The IMU file's mean rate disagrees with the sensor file's `rate_hz`.
    #[error("{imu}: mean sample rate {measured_hz:.3} Hz over {samples} samples disagrees with rate_hz = {rate_hz} in {yaml} by more than {:.0} % (timestamps not in ns, or the wrong sensor file?)", RATE_TOLERANCE * 100.0)]
    RateMismatch {
        /// The IMU file.
        imu: PathBuf,
        /// The sensor file.
        yaml: PathBuf,
        /// Measured mean rate, Hz.
        measured_hz: f64,
        /// Declared rate, Hz.
        rate_hz: f64,
        /// Samples read.
        samples: u64,
    },
}

/// Poses the estimator did not fuse, by reason.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RejectionCounts {
    /// Failed the Mahalanobis gate.
    pub gate: u64,
    /// Older than the state buffer.
    pub too_old: u64,
    /// Capture not after the last fused one.
    pub out_of_order: u64,
    /// Capture too far ahead of the newest IMU sample.
    pub ahead_of_imu: u64,
    /// Arrived before any IMU sample.
    pub awaiting_imu: u64,
}

/// What an offline run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplaySummary {
    /// IMU samples read (= output rows).
    pub imu_samples: u64,
    /// Mocap poses read.
    pub mocap_poses: u64,
    /// Poses that initialised the filter.
    pub mocap_initialisations: u64,
    /// Poses fused.
    pub mocap_fused: u64,
    /// Poses not fused, by reason.
    pub mocap_rejected: RejectionCounts,
    /// Poses that arrived after the last IMU sample (never handed over).
    pub mocap_after_imu_end: u64,
    /// IMU gaps over `max_imu_gap_s` propagated across (only with gaps allowed).
    pub imu_gaps: u64,
    /// The longest IMU interval, s.
    pub longest_imu_interval_s: f64,
    /// Numerical faults of the estimator (it re-initialises from the next pose).
    pub numerical_faults: u64,
    /// Output rows by status.
    pub rows_initializing: u64,
    /// Output rows tracking.
    pub rows_tracking: u64,
    /// Output rows in mocap timeout.
    pub rows_mocap_timeout: u64,
    /// Output rows in fault.
    pub rows_fault: u64,
    /// Output rows carried on a stand-in IMU sample.
    pub rows_imu_degraded: u64,
    /// Output rows with the IMU lost.
    pub rows_imu_lost: u64,
    /// The mocap noise the filter ended with, 1σ: position m, attitude rad.
    pub final_mocap_position_std_m: f64,
    pub final_mocap_attitude_std_rad: f64,
    /// Whether the latency compensation was on.
    pub latency_compensation: bool,
}

/// The name of a status in the output file.
pub fn status_name(status: EstimatorStatus) -> &'static str {
    match status {
        EstimatorStatus::Initializing => "initializing",
        EstimatorStatus::Tracking => "tracking",
        EstimatorStatus::MocapTimeout => "mocap_timeout",
        EstimatorStatus::Fault => "fault",
        EstimatorStatus::ImuDegraded => "imu_degraded",
        EstimatorStatus::ImuLost => "imu_lost",
    }
}

struct Run<'a> {
    estimator: Estimator,
    mocap: MocapReader,
    pending: Option<MocapRow>,
    summary: ReplaySummary,
    options: &'a ReplayOptions,
}

impl Run<'_> {
    fn next_pose(&mut self) -> Result<Option<MocapRow>, ReplayError> {
        if let Some(row) = self.pending.take() {
            return Ok(Some(row));
        }
        match self.mocap.next_row() {
            None => Ok(None),
            Some(row) => {
                self.summary.mocap_poses += 1;
                Ok(Some(row?))
            }
        }
    }

    /// Hands over every pose that arrived by `stamp_ns`.
    fn poses_until(&mut self, stamp_ns: u64) -> Result<(), ReplayError> {
        while let Some(row) = self.next_pose()? {
            if row.arrival_ns > stamp_ns {
                self.pending = Some(row);
                break;
            }
            let counts = &mut self.summary.mocap_rejected;
            match self.estimator.on_mocap(row.input) {
                Ok(MocapOutcome::Initialized) => self.summary.mocap_initialisations += 1,
                Ok(MocapOutcome::Fused(_)) => self.summary.mocap_fused += 1,
                Ok(MocapOutcome::Rejected(reason)) => {
                    tracing::debug!(line = row.line, ?reason, "mocap pose rejected");
                    match reason {
                        MocapRejection::Gate { .. } => counts.gate += 1,
                        MocapRejection::TooOld { .. } => counts.too_old += 1,
                        MocapRejection::OutOfOrder { .. } => counts.out_of_order += 1,
                        MocapRejection::AheadOfImu { .. } => counts.ahead_of_imu += 1,
                        MocapRejection::AwaitingImu => counts.awaiting_imu += 1,
                    }
                }
                Err(MocapError::NumericalFault) => {
                    tracing::warn!(
                        line = row.line,
                        "estimator numerical fault on a mocap update"
                    );
                    self.summary.numerical_faults += 1;
                }
                Err(error) => {
                    return Err(ReplayError::MocapRefused {
                        path: self.options.mocap_path.clone(),
                        line: row.line,
                        error,
                    })
                }
            }
        }
        Ok(())
    }

    /// The row for the IMU sample at `stamp_ns` (a frozen estimate in Fault keeps its old
    /// stamp; the row is still the output at this sample).
    fn write_row(&mut self, out: &mut TextWriter, stamp_ns: u64) -> Result<(), ReplayError> {
        let e = self.estimator.estimate();
        match e.status {
            EstimatorStatus::Initializing => self.summary.rows_initializing += 1,
            EstimatorStatus::Tracking => self.summary.rows_tracking += 1,
            EstimatorStatus::MocapTimeout => self.summary.rows_mocap_timeout += 1,
            EstimatorStatus::Fault => self.summary.rows_fault += 1,
            EstimatorStatus::ImuDegraded => self.summary.rows_imu_degraded += 1,
            EstimatorStatus::ImuLost => self.summary.rows_imu_lost += 1,
        }
        self.summary.final_mocap_position_std_m = e.mocap_position_std_m;
        self.summary.final_mocap_attitude_std_rad = e.mocap_attitude_std_rad;
        let row = StateRow {
            stamp_ns,
            position_m: e.position_m,
            attitude: e.attitude,
            velocity_m_s: e.velocity_m_s,
            gyro_bias_rad_s: e.gyro_bias_rad_s,
            accel_bias_m_s2: e.accel_bias_m_s2,
            status: Some(status_name(e.status).to_string()),
        };
        write_state(out, &row)?;
        Ok(())
    }
}

fn partial_path(out: &Path) -> PathBuf {
    let mut name = out.as_os_str().to_os_string();
    name.push(".partial");
    PathBuf::from(name)
}

/// Runs the estimator over the files. `config` is used as is (apply the sensor file with
/// [`apply_kalibr`] first); `sensor` gives the rate check and `sensor_path` names it.
pub fn replay(
    config: &EstimatorConfig,
    sensor: &KalibrImu,
    sensor_path: &Path,
    options: &ReplayOptions,
) -> Result<ReplaySummary, ReplayError> {
    let partial = partial_path(&options.out_path);
    let result = replay_into(config, sensor, sensor_path, options, &partial);
    match result {
        Ok(summary) => {
            std::fs::rename(&partial, &options.out_path).map_err(|error| ReplayError::Rename {
                path: options.out_path.clone(),
                error,
            })?;
            Ok(summary)
        }
        Err(e) => {
            // Best effort: the error that stopped the run is the one to report.
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

fn replay_into(
    config: &EstimatorConfig,
    sensor: &KalibrImu,
    sensor_path: &Path,
    options: &ReplayOptions,
    partial: &Path,
) -> Result<ReplaySummary, ReplayError> {
    let mut imu = ImuReader::open(&options.imu_path)?;
    let mut run = Run {
        estimator: Estimator::new(config).map_err(ReplayError::InvalidConfig)?,
        mocap: MocapReader::open(&options.mocap_path)?,
        pending: None,
        summary: ReplaySummary {
            latency_compensation: config.latency_compensation,
            ..ReplaySummary::default()
        },
        options,
    };
    let mut out = state_writer(partial, true)?;
    let (mut first_ns, mut last_ns) = (None, 0u64);
    while let Some(row) = imu.next_row() {
        let row = row?;
        let stamp_ns = row.input.stamp_ns;
        if first_ns.is_some() {
            let interval_s = (stamp_ns - last_ns) as f64 * 1e-9;
            run.summary.longest_imu_interval_s = run.summary.longest_imu_interval_s.max(interval_s);
        }
        first_ns.get_or_insert(stamp_ns);
        last_ns = stamp_ns;
        run.summary.imu_samples += 1;
        match run.estimator.on_imu(row.input) {
            Ok(()) => {}
            Err(ImuError::Gap { gap_s, max_s }) if !options.allow_imu_gaps => {
                return Err(ReplayError::ImuGap {
                    path: options.imu_path.clone(),
                    line: row.line,
                    gap_s,
                    max_s,
                })
            }
            Err(ImuError::Gap { gap_s, .. }) => {
                tracing::warn!(line = row.line, gap_s, "IMU gap propagated across");
                run.summary.imu_gaps += 1;
            }
            Err(ImuError::NumericalFault) => {
                tracing::warn!(line = row.line, "estimator numerical fault on an IMU step");
                run.summary.numerical_faults += 1;
            }
            Err(error) => {
                return Err(ReplayError::ImuRefused {
                    path: options.imu_path.clone(),
                    line: row.line,
                    error,
                })
            }
        }
        run.poses_until(stamp_ns)?;
        run.write_row(&mut out, stamp_ns)?;
    }
    out.finish()?;
    let samples = run.summary.imu_samples;
    if let Some(first_ns) = first_ns.filter(|_| samples >= 2) {
        let measured_hz = (samples - 1) as f64 / ((last_ns - first_ns) as f64 * 1e-9);
        if (measured_hz / sensor.rate_hz - 1.0).abs() > RATE_TOLERANCE {
            return Err(ReplayError::RateMismatch {
                imu: options.imu_path.clone(),
                yaml: sensor_path.to_path_buf(),
                measured_hz,
                rate_hz: sensor.rate_hz,
                samples,
            });
        }
    }
    while run.next_pose()?.is_some() {
        run.summary.mocap_after_imu_end += 1;
    }
    Ok(run.summary)
}
