//! The mocap pose update: measurement model, Jacobian, Mahalanobis gate, Joseph-form update
//! and the error-state reset.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::config::EstimatorConfig;
use crate::mocap_noise::InnovationStats;
use crate::state::{
    skew, Covariance, FilterState, NominalState, ERROR_STATE_DIM, IDX_ATTITUDE, IDX_POSITION,
};

/// A 6-dim pose residual: position in W (m), then the marker-frame rotation vector (rad).
pub type PoseResidual = SVector<f64, 6>;
type Jacobian = SMatrix<f64, 6, ERROR_STATE_DIM>;

/// The pose of the marker frame M in W, as the mocap reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct MarkerPose {
    pub position_m: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// p_meas = p + R(q_wb) p_bm, q_meas = q_wb ⊗ q_bm, with white noise on both (its
/// variances are given to each update: the configured or the measured ones).
#[derive(Debug, Clone)]
pub(crate) struct MocapModel {
    q_bm: UnitQuaternion<f64>,
    p_bm_m: Vector3<f64>,
    gate_chi2: f64,
}

/// What one update did.
#[derive(Debug, Clone)]
pub(crate) enum UpdateResult {
    /// The pose passed the gate; the state was corrected in place.
    Accepted {
        mahalanobis_sq: f64,
        residual: PoseResidual,
        stats: InnovationStats,
        /// λ ≥ 1: 1 for a pose inside the gate, else the down-weighting's scale.
        noise_scale: f64,
    },
    /// The innovation failed the gate; the state is unchanged.
    Gated {
        mahalanobis_sq: f64,
        stats: InnovationStats,
    },
    /// The innovation covariance is not positive definite (a broken covariance).
    Singular,
}

impl MocapModel {
    pub fn from_config(config: &EstimatorConfig) -> Self {
        Self {
            q_bm: config.marker.rotation(),
            p_bm_m: config.marker.lever_arm(),
            gate_chi2: config.mocap_gate_chi2,
        }
    }

    /// The marker pose that a body in state `x` would produce without noise.
    pub fn predict(&self, x: &NominalState) -> MarkerPose {
        MarkerPose {
            position_m: x.position_m + x.attitude * self.p_bm_m,
            attitude: x.attitude * self.q_bm,
        }
    }

    /// The body pose that would produce `marker` (for initialisation): the inverse of
    /// `predict`.
    pub fn body_from_marker(&self, marker: &MarkerPose) -> (Vector3<f64>, UnitQuaternion<f64>) {
        let attitude = marker.attitude * self.q_bm.inverse();
        (marker.position_m - attitude * self.p_bm_m, attitude)
    }

    /// Residual z ⊖ h(x): the position difference in W and Log(q_pred⁻¹ ⊗ q_meas).
    pub fn residual(&self, x: &NominalState, measured: &MarkerPose) -> PoseResidual {
        let predicted = self.predict(x);
        let mut r = PoseResidual::zeros();
        r.fixed_rows_mut::<3>(0)
            .copy_from(&(measured.position_m - predicted.position_m));
        r.fixed_rows_mut::<3>(3)
            .copy_from(&(predicted.attitude.inverse() * measured.attitude).scaled_axis());
        r
    }

    /// ∂h/∂δx at x. With R = R̂ (I + [δθ]×): ∂p_meas/∂δθ = −R̂ [p_bm]× (the lever arm), and
    /// q̂ Exp(δθ) q_bm = q̂ q_bm Exp(R_bm^T δθ) gives ∂(attitude residual)/∂δθ = R_bm^T.
    pub fn jacobian(&self, x: &NominalState) -> Jacobian {
        let mut h = Jacobian::zeros();
        h.fixed_view_mut::<3, 3>(0, IDX_POSITION)
            .copy_from(&Matrix3::identity());
        let rot = x.attitude.to_rotation_matrix().into_inner();
        h.fixed_view_mut::<3, 3>(0, IDX_ATTITUDE)
            .copy_from(&(-rot * skew(&self.p_bm_m)));
        let r_bm = self.q_bm.to_rotation_matrix().into_inner();
        h.fixed_view_mut::<3, 3>(3, IDX_ATTITUDE)
            .copy_from(&r_bm.transpose());
        h
    }

    /// Gates one pose measured at `state.stamp_ns` with the measurement `variances`
    /// (position m², attitude rad², per axis) and, if it passes, corrects `state`. With
    /// `down_weight`, a pose beyond the gate is not refused but fused with its innovation
    /// covariance scaled by λ = d²/gate, which puts it on the gate: R' = λ R + (λ − 1) H P Hᵀ,
    /// so S' = λ S and the gain is K/λ (a Huber-type down-weighting; the covariance update
    /// uses R', so it claims no more than such a measurement gives).
    ///
    /// `variances`: position (m²) and attitude (rad²) per axis.
    fn noise(variances: [f64; 2]) -> SMatrix<f64, 6, 6> {
        let mut r = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..3 {
            r[(i, i)] = variances[0];
            r[(i + 3, i + 3)] = variances[1];
        }
        r
    }

    pub fn update(
        &self,
        state: &mut FilterState,
        measured: &MarkerPose,
        variances: [f64; 2],
        down_weight: bool,
    ) -> UpdateResult {
        let x = state.nominal;
        let residual = self.residual(&x, measured);
        let h = self.jacobian(&x);
        let p = &state.covariance;
        let noise = Self::noise(variances);
        let pht = p * h.transpose();
        let hpht = h * pht;
        let stats = InnovationStats {
            squared: [
                residual.fixed_rows::<3>(0).norm_squared() / 3.0,
                residual.fixed_rows::<3>(3).norm_squared() / 3.0,
            ],
            predicted: [
                hpht.fixed_view::<3, 3>(0, 0).trace() / 3.0,
                hpht.fixed_view::<3, 3>(3, 3).trace() / 3.0,
            ],
        };
        let s = hpht + noise;
        let Some(chol) = s.cholesky() else {
            return UpdateResult::Singular;
        };
        let mahalanobis_sq = residual.dot(&chol.solve(&residual));
        if !mahalanobis_sq.is_finite() {
            return UpdateResult::Singular;
        }
        let mut noise_scale = 1.0;
        let (noise, chol) = if mahalanobis_sq <= self.gate_chi2 {
            (noise, chol)
        } else if down_weight {
            noise_scale = mahalanobis_sq / self.gate_chi2;
            let scaled = noise * noise_scale + hpht * (noise_scale - 1.0);
            let Some(chol) = (hpht + scaled).cholesky() else {
                return UpdateResult::Singular;
            };
            (scaled, chol)
        } else {
            return UpdateResult::Gated {
                mahalanobis_sq,
                stats,
            };
        };
        // K = P H^T S^-1, via S K^T = H P.
        let gain = chol.solve(&pht.transpose()).transpose();
        let dx = gain * residual;
        // Joseph form: stays symmetric positive semi-definite despite round-off.
        let i_kh = Covariance::identity() - gain * h;
        let joseph = i_kh * p * i_kh.transpose() + gain * noise * gain.transpose();
        // Reset: the error is re-expressed about the corrected attitude, δθ⁺ ≈ (I − [δθ/2]×) δθ.
        let mut g = Covariance::identity();
        let dtheta = dx.fixed_rows::<3>(IDX_ATTITUDE).into_owned();
        g.fixed_view_mut::<3, 3>(IDX_ATTITUDE, IDX_ATTITUDE)
            .copy_from(&(Matrix3::identity() - 0.5 * skew(&dtheta)));
        let covariance = g * joseph * g.transpose();
        state.nominal = x.inject(&dx);
        state.covariance = 0.5 * (covariance + covariance.transpose());
        UpdateResult::Accepted {
            mahalanobis_sq,
            residual,
            stats,
            noise_scale,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::ErrorVector;

    fn model_with_marker() -> MocapModel {
        let mut config = EstimatorConfig::default();
        let q = UnitQuaternion::from_euler_angles(0.3, -1.2, 2.0);
        config.marker.rotation_wxyz = [q.w, q.i, q.j, q.k];
        config.marker.lever_arm_m = [0.12, -0.05, -0.2];
        MocapModel::from_config(&config)
    }

    fn state() -> NominalState {
        NominalState {
            position_m: Vector3::new(1.0, 2.0, -3.0),
            velocity_m_s: Vector3::new(0.1, 0.2, 0.3),
            attitude: UnitQuaternion::from_euler_angles(-0.7, 0.4, 2.5),
            gyro_bias_rad_s: Vector3::zeros(),
            accel_bias_m_s2: Vector3::zeros(),
        }
    }

    /// H against central differences of the residual (the residual of the perturbed
    /// prediction against the unperturbed one is −h(x ⊞ δx) ⊖ h(x)).
    #[test]
    fn jacobian_matches_numerical_including_lever_arm() {
        let model = model_with_marker();
        let x = state();
        let reference = model.predict(&x);
        let h = model.jacobian(&x);
        let eps = 1e-6;
        for j in 0..ERROR_STATE_DIM {
            let mut dx = ErrorVector::zeros();
            dx[j] = eps;
            // residual(x', z = h(x)) = h(x) ⊖ h(x') ≈ −H δx.
            let plus = model.residual(&x.inject(&dx), &reference);
            let minus = model.residual(&x.inject(&(-dx)), &reference);
            let numerical = -(plus - minus) / (2.0 * eps);
            for i in 0..6 {
                assert!(
                    (numerical[i] - h[(i, j)]).abs() < 1e-6,
                    "H[{i},{j}] = {} but numerically {}",
                    h[(i, j)],
                    numerical[i]
                );
            }
        }
        // The lever-arm block is not zero for this marker, so the check above covered it.
        assert!(h.fixed_view::<3, 3>(0, IDX_ATTITUDE).norm() > 0.1);
    }

    #[test]
    fn body_from_marker_inverts_predict() {
        let model = model_with_marker();
        let x = state();
        let (p, q) = model.body_from_marker(&model.predict(&x));
        assert!((p - x.position_m).norm() < 1e-12);
        assert!(q.angle_to(&x.attitude) < 1e-12);
    }
}
