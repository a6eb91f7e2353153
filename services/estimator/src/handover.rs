//! The estimator's state for a hot-swap or a restart (`voliro_interfaces::EstimatorState`):
//! the newest filter state with its full covariance, the measured IMU noise and the
//! bookkeeping. The older states of the latency buffer are not handed over (see the message's
//! docs); a successor's buffer starts at the handed-over state.

use nalgebra::{UnitQuaternion, Vector3};
use voliro_interfaces::{EstimatorState, ImuReadingState};

use crate::estimator::{Estimator, Mode};
use crate::mocap_noise::MAX_WINDOW_POSES;
use crate::state::{FilterState, ImuReading, NominalState};

fn reading_out(reading: Option<ImuReading>) -> ImuReadingState {
    match reading {
        Some(r) => ImuReadingState {
            stamp_ns: r.stamp_ns,
            gyro_rad_s: [r.gyro_rad_s.x, r.gyro_rad_s.y, r.gyro_rad_s.z],
            accel_m_s2: [r.accel_m_s2.x, r.accel_m_s2.y, r.accel_m_s2.z],
            valid: 1,
            reserved: 0,
        },
        None => ImuReadingState::default(),
    }
}

fn reading_in(state: &ImuReadingState) -> Result<Option<ImuReading>, String> {
    if state.valid == 0 {
        return Ok(None);
    }
    let finite = state
        .gyro_rad_s
        .iter()
        .chain(&state.accel_m_s2)
        .all(|v| v.is_finite());
    if !finite {
        return Err("an IMU reading in the state is not finite".into());
    }
    Ok(Some(ImuReading {
        stamp_ns: state.stamp_ns,
        gyro_rad_s: Vector3::from(state.gyro_rad_s),
        accel_m_s2: Vector3::from(state.accel_m_s2),
    }))
}

impl Estimator {
    /// The state to hand over after the current IMU sample.
    pub fn snapshot(&self) -> EstimatorState {
        let mut out = EstimatorState {
            mode: match self.mode {
                Mode::Initializing => 0,
                Mode::Running => 1,
                Mode::Fault => 2,
                Mode::Acquiring => 3,
                Mode::ImuLost => 4,
            },
            consecutive_rejections: self.consecutive_rejections,
            latest_imu: reading_out(self.latest_imu),
            last_fused_capture_ns: self.last_fused_capture_ns.unwrap_or(0),
            has_last_fused_capture: self.last_fused_capture_ns.is_some() as u32,
            imu_trust_count: self.imu_trust.since_refusal().map_or(0, |n| n + 1),
            timeout_reference_ns: self.timeout_reference_ns,
            fused_count: self.fused_count,
            rejected_count: self.rejected_count,
            refused_imu_count: self.refused_imu_count,
            acquired_poses: self.acquired_poses,
            imu_outage_flags: u32::from(self.imu_outage_since_ns.is_some())
                | (u32::from(self.uncorrected_since_ns.is_some()) << 1),
            imu_outage_since_ns: self.imu_outage_since_ns.unwrap_or(0),
            uncorrected_since_ns: self.uncorrected_since_ns.unwrap_or(0),
            ..Default::default()
        };
        let [p, v] = self.slide_offset;
        out.slide_offset = [p.x, p.y, p.z, v.x, v.y, v.z];
        if let Some(m) = &self.mocap_noise {
            let blocks = [
                &mut out.mocap_position_innovations,
                &mut out.mocap_attitude_innovations,
            ];
            for (slots, recent) in blocks.into_iter().zip(&m.recent) {
                for (slot, (s, h)) in slots.chunks_exact_mut(2).zip(recent) {
                    slot.copy_from_slice(&[*s, *h]);
                }
            }
            out.mocap_position_innovation_count = m.recent[0].len() as u32;
            out.mocap_attitude_innovation_count = m.recent[1].len() as u32;
        }
        if let Some((biases, covariance)) = &self.bias_prior {
            out.bias_prior.copy_from_slice(biases.as_slice());
            for (i, slot) in out.bias_prior_covariance.iter_mut().enumerate() {
                *slot = covariance[(i / 6, i % 6)];
            }
            out.has_bias_prior = 1;
        }
        if let Some(current) = self.buffer.newest() {
            let n = &current.nominal;
            out.stamp_ns = current.stamp_ns;
            let q = n.attitude.quaternion();
            let parts = [
                n.position_m.as_slice(),
                n.velocity_m_s.as_slice(),
                &[q.w, q.i, q.j, q.k],
                n.gyro_bias_rad_s.as_slice(),
                n.accel_bias_m_s2.as_slice(),
            ];
            for (slot, value) in out.nominal.iter_mut().zip(parts.into_iter().flatten()) {
                *slot = *value;
            }
            for (i, slot) in out.covariance.iter_mut().enumerate() {
                *slot = current.covariance[(i / 15, i % 15)];
            }
            out.state_last_imu = reading_out(current.last_imu);
        }
        if let Some(monitor) = &self.noise_monitor {
            let (previous, gyro, accel, weight) = monitor.parts();
            out.noise_previous = [reading_out(previous[0]), reading_out(previous[1])];
            out.noise_gyro_psd = [gyro.x, gyro.y, gyro.z];
            out.noise_accel_psd = [accel.x, accel.y, accel.z];
            out.noise_weight = weight;
        }
        out
    }

    /// Continues from `state`. Everything is checked before anything changes: a state that
    /// cannot be used leaves this estimator as it was.
    pub fn restore(&mut self, state: &EstimatorState) -> Result<(), String> {
        let mode = match state.mode {
            0 => Mode::Initializing,
            1 => Mode::Running,
            2 => Mode::Fault,
            3 => Mode::Acquiring,
            4 => Mode::ImuLost,
            other => return Err(format!("unknown filter mode {other}")),
        };
        let finite = state
            .nominal
            .iter()
            .chain(&state.covariance)
            .chain(&state.noise_gyro_psd)
            .chain(&state.noise_accel_psd)
            .chain(&state.slide_offset)
            .chain(&state.bias_prior)
            .chain(&state.bias_prior_covariance)
            .all(|v| v.is_finite())
            && state.noise_weight.is_finite();
        if !finite {
            return Err("the state is not finite".into());
        }
        let v = &state.nominal;
        let nominal = NominalState {
            position_m: Vector3::new(v[0], v[1], v[2]),
            velocity_m_s: Vector3::new(v[3], v[4], v[5]),
            attitude: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                v[6], v[7], v[8], v[9],
            )),
            gyro_bias_rad_s: Vector3::new(v[10], v[11], v[12]),
            accel_bias_m_s2: Vector3::new(v[13], v[14], v[15]),
        };
        let mut covariance = crate::state::Covariance::zeros();
        for (i, value) in state.covariance.iter().enumerate() {
            covariance[(i / 15, i % 15)] = *value;
        }
        let filter = FilterState {
            stamp_ns: state.stamp_ns,
            nominal,
            covariance,
            last_imu: reading_in(&state.state_last_imu)?,
            // The newest state's own stand-in share matters only for re-propagating it,
            // which never happens to the newest state.
            stand_in_var: [0.0; 3],
        };
        if mode != Mode::Initializing && !filter.is_healthy() {
            return Err("the filter state is not healthy".into());
        }
        let latest_imu = reading_in(&state.latest_imu)?;
        let previous = [
            reading_in(&state.noise_previous[0])?,
            reading_in(&state.noise_previous[1])?,
        ];
        if let Some(monitor) = &mut self.mocap_noise {
            // Checked before anything changes (an empty window: the configured values).
            let window = |values: &[f64; 64], count: u32| -> Vec<(f64, f64)> {
                values
                    .chunks_exact(2)
                    .take((count as usize).min(MAX_WINDOW_POSES))
                    .map(|c| (c[0], c[1]))
                    .collect()
            };
            let position = window(
                &state.mocap_position_innovations,
                state.mocap_position_innovation_count,
            );
            let attitude = window(
                &state.mocap_attitude_innovations,
                state.mocap_attitude_innovation_count,
            );
            let mut probe = monitor.clone();
            probe.set_recent([&position, &attitude])?;
            *monitor = probe;
        }
        if let Some(monitor) = &mut self.noise_monitor {
            monitor.set_parts(
                previous,
                Vector3::from(state.noise_gyro_psd),
                Vector3::from(state.noise_accel_psd),
                state.noise_weight,
            );
            if let Some(measured) = monitor.measured() {
                self.noise = self.configured_noise.raised_to(&measured);
            }
        }
        self.mode = mode;
        if mode == Mode::Initializing {
            self.buffer.clear();
        } else {
            self.buffer.restart(filter);
        }
        self.latest_imu = latest_imu;
        self.last_fused_capture_ns =
            (state.has_last_fused_capture != 0).then_some(state.last_fused_capture_ns);
        self.timeout_reference_ns = state.timeout_reference_ns;
        self.consecutive_rejections = state.consecutive_rejections;
        self.fused_count = state.fused_count;
        self.rejected_count = state.rejected_count;
        self.refused_imu_count = state.refused_imu_count;
        self.imu_trust.resume(state.imu_trust_count.checked_sub(1));
        self.acquired_poses = state.acquired_poses;
        self.imu_outage_since_ns =
            (state.imu_outage_flags & 1 != 0).then_some(state.imu_outage_since_ns);
        self.uncorrected_since_ns =
            (state.imu_outage_flags & 2 != 0).then_some(state.uncorrected_since_ns);
        self.bias_prior = (state.has_bias_prior != 0).then(|| {
            (
                nalgebra::Vector6::from_column_slice(&state.bias_prior),
                nalgebra::Matrix6::from_fn(|r, c| state.bias_prior_covariance[r * 6 + c]),
            )
        });
        let o = state.slide_offset;
        self.slide_offset = [
            Vector3::new(o[0], o[1], o[2]),
            Vector3::new(o[3], o[4], o[5]),
        ];
        Ok(())
    }
}
