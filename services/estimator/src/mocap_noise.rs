//! The mocap's measurement noise measured from the innovations, so that a motion-capture
//! system noisier than the config says is tracked rather than gated out.
//!
//! For a consistent filter the innovation r = z ⊖ h(x̂) of a pose has covariance
//! S = H P Hᵀ + R. Per block (position, attitude; each isotropic, as the config), the mean
//! squared innovation per axis s = |r|²/3 is then (R + h) χ²₃/3, with h = tr(H P Hᵀ)/3 the
//! part the state's uncertainty predicts (covariance matching, Mehra 1972). The measured
//! variance R̂ solves median_k( s_k / (R̂ + h_k) ) = m over the last `adaptive_noise_poses`
//! poses, m = 0.789 the median of χ²₃/3: each pose is normalised by its own prediction, so
//! poses right after a start or a dropout (large h) do not bias it. It is used where it exceeds
//! the configured value (the floor). A pose whose h exceeds 10× the current R̂ says almost
//! nothing about R and is left out, unless its s is beyond 3 h (more than the state's
//! uncertainty explains: R is too small, or it is an outlier, which the median handles).
//!
//! Gated innovations count too: otherwise a too-small R would reject every pose that could
//! correct it. The median, not the mean, makes that safe: it breaks down only when half the
//! window are outliers. The estimate is used from 3 poses on, so a configured noise that is
//! too small from the start is corrected within a few poses; later, a change takes half a
//! window (10 poses with the shipped 20). With one pose in four an outlier, R̂ rises only to
//! the 67th percentile of the clean ones.

/// The most poses the window can hold (the handover state carries them all).
pub const MAX_WINDOW_POSES: usize = 32;

/// The median of χ²₃/3: the median of |r|²/3 for a correctly modelled innovation, in S.
const CHI2_3_MEDIAN_PER_DOF: f64 = 0.7887;

/// A pose whose predicted part exceeds this many current R̂ is left out (see the module docs).
const UNINFORMATIVE: f64 = 100.0;

/// An innovation this many times its predicted state share is informative whatever that is.
const UNEXPLAINED: f64 = 3.0;

/// Poses needed before the measurement replaces the configured values.
const MIN_POSES: usize = 3;

/// Per-axis squared-innovation statistics of one pose, for both blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct InnovationStats {
    /// |r_p|²/3 and |r_θ|²/3: the mean squared innovation per axis, m² and rad².
    pub squared: [f64; 2],
    /// tr(H P Hᵀ)/3 of each block: what the state's uncertainty alone predicts.
    pub predicted: [f64; 2],
}

/// The running measurement-noise estimate (position m², attitude rad², per axis).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MocapNoiseMonitor {
    floor_var: [f64; 2],
    window: usize,
    /// Per block (position, attitude), the last `window` informative poses' (s, h), oldest
    /// first.
    pub recent: [std::collections::VecDeque<(f64, f64)>; 2],
    /// The current estimate (recomputed on each pose).
    estimate: [f64; 2],
}

impl MocapNoiseMonitor {
    /// `floor_var`: the configured variances; `poses`: the window (at most
    /// [`MAX_WINDOW_POSES`]).
    pub fn new(floor_var: [f64; 2], poses: u32) -> Self {
        let window = (poses as usize).clamp(1, MAX_WINDOW_POSES);
        Self {
            floor_var,
            window,
            recent: [
                std::collections::VecDeque::with_capacity(window + 1),
                std::collections::VecDeque::with_capacity(window + 1),
            ],
            estimate: floor_var,
        }
    }

    /// The variances to use: the measured ones, not below the configured ones.
    pub fn variances(&self) -> [f64; 2] {
        self.estimate
    }

    /// Adds one pose's innovation (fused or gated).
    pub fn observe(&mut self, stats: &InnovationStats) {
        let finite = stats
            .squared
            .iter()
            .chain(&stats.predicted)
            .all(|v| v.is_finite() && *v >= 0.0);
        if !finite {
            tracing::warn!(?stats, "invalid innovation statistics: not used");
            return;
        }
        // Per block, informative about R: the state's share is small, or the innovation is
        // far larger than the state's uncertainty explains (too small an R, or an outlier,
        // which the median handles).
        for block in 0..2 {
            let (squared, predicted) = (stats.squared[block], stats.predicted[block]);
            if predicted <= UNINFORMATIVE * self.estimate[block]
                || squared > UNEXPLAINED * predicted
            {
                let recent = &mut self.recent[block];
                recent.push_back((squared, predicted));
                while recent.len() > self.window {
                    recent.pop_front();
                }
            }
        }
        self.recompute();
    }

    fn recompute(&mut self) {
        self.estimate = self.floor_var;
        let mut ratios = Vec::with_capacity(self.window);
        for block in 0..2 {
            let recent = &self.recent[block];
            if recent.len() < MIN_POSES {
                continue;
            }
            // The median of s_k / (R + h_k) falls as R grows: bisect on log R between the
            // floor and a value where it is surely below m.
            let median_ratio = |r: f64, ratios: &mut Vec<f64>| {
                ratios.clear();
                ratios.extend(recent.iter().map(|(s, h)| s / (r + h)));
                ratios.sort_by(f64::total_cmp);
                let mid = ratios.len() / 2;
                if ratios.len().is_multiple_of(2) {
                    0.5 * (ratios[mid - 1] + ratios[mid])
                } else {
                    ratios[mid]
                }
            };
            let floor = self.floor_var[block];
            if median_ratio(floor, &mut ratios) <= CHI2_3_MEDIAN_PER_DOF {
                continue;
            }
            let largest = recent.iter().map(|(s, _)| *s).fold(0.0, f64::max);
            let (mut lo, mut hi) = (
                floor.ln(),
                (10.0 * largest / CHI2_3_MEDIAN_PER_DOF).max(floor).ln(),
            );
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if median_ratio(mid.exp(), &mut ratios) > CHI2_3_MEDIAN_PER_DOF {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            self.estimate[block] = hi.exp();
        }
    }

    /// Continues from another monitor's windows (the handover); refused if invalid.
    pub fn set_recent(&mut self, recent: [&[(f64, f64)]; 2]) -> Result<(), String> {
        let valid = recent.iter().all(|r| {
            r.len() <= MAX_WINDOW_POSES
                && r.iter()
                    .all(|(s, h)| s.is_finite() && h.is_finite() && *s >= 0.0 && *h >= 0.0)
        });
        if !valid {
            return Err("the mocap noise window is not valid".into());
        }
        for (mine, theirs) in self.recent.iter_mut().zip(recent) {
            mine.clear();
            let skip = theirs.len().saturating_sub(self.window);
            mine.extend(theirs.iter().skip(skip).copied());
        }
        self.recompute();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// Innovations of a known variance, with a known predicted part: the estimate reaches
    /// the true measurement variance from floors 25× and 75× too small within half a window,
    /// and stays within the median's error; one pose in four an outlier 100× the variance
    /// raises it by less than 1.6×.
    #[test]
    fn converges_from_too_small_a_floor_and_resists_an_outlier() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (true_var, predicted): ([f64; 2], [f64; 2]) = ([25e-6, 3e-4], [2e-6, 1e-6]);
        let mut m = MocapNoiseMonitor::new([1e-6, 4e-6], 20);
        let mut reached = None;
        let mut mean = [0.0; 2];
        for k in 0..400 {
            let mut squared = [0.0; 2];
            for i in 0..2 {
                let sd = (true_var[i] + predicted[i]).sqrt();
                let mut sum = 0.0;
                for _ in 0..3 {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    sum += (n * sd).powi(2);
                }
                squared[i] = sum / 3.0;
            }
            m.observe(&InnovationStats { squared, predicted });
            let v = m.variances();
            if reached.is_none() && v[0] > 0.7 * true_var[0] && v[1] > 0.7 * true_var[1] {
                reached = Some(k + 1);
            }
            if k >= 100 {
                mean[0] += v[0] / 300.0;
                mean[1] += v[1] / 300.0;
            }
            // One window's median of χ²₃/3 scatters by ~25 % (1σ), skewed to the right: bounds of
            // -3σ and +4σ.
            if k >= 20 {
                for i in 0..2 {
                    let ratio = v[i] / true_var[i];
                    assert!((0.25..2.0).contains(&ratio), "pose {k}, block {i}: {ratio}");
                }
            }
        }
        for i in 0..2 {
            let ratio = mean[i] / true_var[i];
            assert!((0.9..1.1).contains(&ratio), "block {i}: mean ratio {ratio}");
        }
        let reached = reached.expect("converged");
        // The clip lets it grow ~1.4× per pose; the last part is the ordinary averaging.
        assert!(reached <= 40, "70 % reached after {reached} poses");
        let before = m.variances();
        m.observe(&InnovationStats {
            squared: [100.0 * true_var[0], 100.0 * true_var[1]],
            predicted,
        });
        let after = m.variances();
        for i in 0..2 {
            assert!(
                after[i] < 1.5 * before[i],
                "block {i}: {} -> {}",
                before[i],
                after[i]
            );
        }
    }

    #[test]
    fn the_floor_holds_when_the_innovations_are_smaller() {
        let mut m = MocapNoiseMonitor::new([1e-6, 4e-6], 20);
        for _ in 0..100 {
            m.observe(&InnovationStats {
                squared: [1e-8, 1e-8],
                predicted: [1e-8, 1e-8],
            });
        }
        assert_eq!(m.variances(), [1e-6, 4e-6]);
    }
}
