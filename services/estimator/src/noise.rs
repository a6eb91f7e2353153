//! The IMU's white-noise level measured in flight, so that vibration does not make the filter
//! overconfident.
//!
//! A datasheet or Kalibr density is measured at rest; on a flying airframe the rotors add
//! vibration that the IMU samples (aliased) as extra broadband noise. On the EuRoC
//! recording (ADIS16448 on a hexacopter) it is ~50× the accelerometer's and ~20× the gyro's
//! static density. A filter that keeps the static values believes its predictions far too much
//! and then gates out the mocap.
//!
//! The level is taken from the second divided difference of consecutive readings: it cancels
//! any reading that is linear in time (the motion, at IMU rates), and for white noise of
//! per-sample variance σ² with sample spacings h₁, h₂,
//! d = x₂/h₂ − x₁ (1/h₁ + 1/h₂) + x₀/h₁ has variance σ² (1/h₂² + (1/h₁ + 1/h₂)² + 1/h₁²).
//! σ² is averaged per axis with an exponential window of `adaptive_noise_window_s` and
//! turned into a density, σ² · h (h the mean spacing). Motion curvature only adds to d, so
//! the measurement errs towards more noise; coloured (low-passed) noise is under-measured, so
//! the configured density stays the floor: the filter uses max(configured, measured) per axis.

use nalgebra::Vector3;

use crate::state::ImuReading;

/// Running per-axis estimate of the IMU white-noise PSDs.
#[derive(Debug, Clone)]
pub(crate) struct NoiseMonitor {
    window_s: f64,
    max_spacing_ns: u64,
    previous: [Option<ImuReading>; 2],
    /// Exponentially weighted sums of the PSD samples and of the weights (so that the first
    /// seconds are an unbiased average rather than pulled towards zero).
    gyro_sum: Vector3<f64>,
    accel_sum: Vector3<f64>,
    weight: f64,
}

/// Measured PSDs, (rad/s)²/Hz and (m/s²)²/Hz per body axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MeasuredNoise {
    pub gyro_psd: Vector3<f64>,
    pub accel_psd: Vector3<f64>,
}

impl NoiseMonitor {
    /// `max_spacing_ns`: a longer sample spacing is a gap; the difference is not taken across it.
    pub fn new(window_s: f64, max_spacing_ns: u64) -> Self {
        Self {
            window_s,
            max_spacing_ns,
            previous: [None, None],
            gyro_sum: Vector3::zeros(),
            accel_sum: Vector3::zeros(),
            weight: 0.0,
        }
    }

    /// Adds an accepted reading (stamps strictly increasing).
    pub fn push(&mut self, reading: &ImuReading) {
        let [older, newer] = self.previous;
        self.previous = [newer, Some(*reading)];
        let (Some(x0), Some(x1)) = (older, newer) else {
            return;
        };
        let h1_ns = x1.stamp_ns.saturating_sub(x0.stamp_ns);
        let h2_ns = reading.stamp_ns.saturating_sub(x1.stamp_ns);
        if h1_ns == 0 || h2_ns == 0 || h1_ns > self.max_spacing_ns || h2_ns > self.max_spacing_ns {
            return;
        }
        let (h1, h2) = (h1_ns as f64 * 1e-9, h2_ns as f64 * 1e-9);
        let (c0, c1, c2) = (1.0 / h1, 1.0 / h1 + 1.0 / h2, 1.0 / h2);
        let gain = c0 * c0 + c1 * c1 + c2 * c2;
        let spacing_s = 0.5 * (h1 + h2);
        let psd = |a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>| {
            let d = c * c2 - b * c1 + a * c0;
            d.component_mul(&d) * (spacing_s / gain)
        };
        let gyro = psd(&x0.gyro_rad_s, &x1.gyro_rad_s, &reading.gyro_rad_s);
        let accel = psd(&x0.accel_m_s2, &x1.accel_m_s2, &reading.accel_m_s2);
        let alpha = (spacing_s / self.window_s).min(1.0);
        self.gyro_sum = self.gyro_sum * (1.0 - alpha) + gyro * alpha;
        self.accel_sum = self.accel_sum * (1.0 - alpha) + accel * alpha;
        self.weight = self.weight * (1.0 - alpha) + alpha;
    }

    /// Its running state: the last two readings, the weighted PSD sums and their weight.
    pub fn parts(&self) -> ([Option<ImuReading>; 2], Vector3<f64>, Vector3<f64>, f64) {
        (self.previous, self.gyro_sum, self.accel_sum, self.weight)
    }

    /// Continues from another monitor's [`Self::parts`].
    pub fn set_parts(
        &mut self,
        previous: [Option<ImuReading>; 2],
        gyro_sum: Vector3<f64>,
        accel_sum: Vector3<f64>,
        weight: f64,
    ) {
        self.previous = previous;
        self.gyro_sum = gyro_sum;
        self.accel_sum = accel_sum;
        self.weight = weight;
    }

    /// The measured PSDs, once there is at least one difference.
    pub fn measured(&self) -> Option<MeasuredNoise> {
        (self.weight > 0.0).then(|| MeasuredNoise {
            gyro_psd: self.gyro_sum / self.weight,
            accel_psd: self.accel_sum / self.weight,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn reading(stamp_ns: u64, gyro: Vector3<f64>, accel: Vector3<f64>) -> ImuReading {
        ImuReading {
            stamp_ns,
            gyro_rad_s: gyro,
            accel_m_s2: accel,
        }
    }

    /// White noise of a known density on top of a fast, smooth motion, on a jittered clock:
    /// the measured density is the true one within the averaging error, per axis.
    #[test]
    fn measures_white_noise_density_under_motion() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
        let density_gyro = Vector3::new(1e-3, 4e-3, 2e-3);
        let density_accel = Vector3::new(0.1, 0.03, 0.07);
        let mut monitor = NoiseMonitor::new(1000.0, 50_000_000);
        let mut t_ns = 0u64;
        for k in 0..40_000u64 {
            // 200 Hz with ±20 µs jitter.
            t_ns += 5_000_000 + (k % 5) * 10_000 - 20_000;
            let dt: f64 = 5e-3;
            let t = t_ns as f64 * 1e-9;
            let motion = Vector3::new((3.0 * t).sin(), (2.0 * t).cos() * 2.0, 9.8);
            let gyro =
                motion * 0.5 + Vector3::new(n(), n(), n()).component_mul(&density_gyro) / dt.sqrt();
            let accel = motion * 4.0
                + Vector3::new(n(), n(), n()).component_mul(&density_accel) / dt.sqrt();
            monitor.push(&reading(t_ns, gyro, accel));
        }
        let m = monitor.measured().expect("measured");
        for i in 0..3 {
            let g = m.gyro_psd[i].sqrt() / density_gyro[i];
            let a = m.accel_psd[i].sqrt() / density_accel[i];
            assert!((g - 1.0).abs() < 0.03, "gyro axis {i}: ratio {g}");
            assert!((a - 1.0).abs() < 0.03, "accel axis {i}: ratio {a}");
        }
    }

    /// A straight-line (linear in time) reading is not noise; a gap is not differenced across.
    #[test]
    fn ignores_linear_motion_and_gaps() {
        let mut monitor = NoiseMonitor::new(1.0, 10_000_000);
        for k in 0..100u64 {
            let t = k as f64 * 1e-3;
            let v = Vector3::new(t, -2.0 * t, 3.0 * t + 1.0);
            monitor.push(&reading(k * 1_000_000, v, v));
        }
        let m = monitor.measured().expect("measured");
        assert!(m.gyro_psd.amax() < 1e-18 && m.accel_psd.amax() < 1e-18);
        let mut gapped = NoiseMonitor::new(1.0, 10_000_000);
        gapped.push(&reading(0, Vector3::zeros(), Vector3::zeros()));
        gapped.push(&reading(1_000_000, Vector3::zeros(), Vector3::zeros()));
        gapped.push(&reading(
            500_000_000,
            Vector3::repeat(5.0),
            Vector3::repeat(5.0),
        ));
        assert!(gapped.measured().is_none());
    }
}
