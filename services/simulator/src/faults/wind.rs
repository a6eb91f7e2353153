//! Dryden turbulence, low-altitude form (MIL-F-8785C; MIL-HDBK-1797 the same after its L/2
//! convention), as white noise through the Dryden forming filters, discretised exactly at the
//! IMU step.
//!
//! Axes: u along the mean wind's horizontal direction (x_W if it has none), w down (z_W), v to
//! complete them (w × u). With h the height above the ground in feet, clamped to the model's
//! range 10..=1000 ft:
//!
//! - length scales: L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2;
//! - intensities: σ_u = σ_v = `turbulence_std_m_s`, σ_w = σ_u (0.177 + 0.000823 h)^0.4;
//! - time scales T = L / V (Taylor's frozen field carried past at V, the speed of the mean wind
//!   relative to the vehicle, at least 1 m/s: the model has no meaning in a dead calm);
//! - H_u(s) = σ_u √(2T_u/π) / (1 + T_u s),
//!   H_{v,w}(s) = σ √(T/π) (1 + √3 T s) / (1 + T s)²,
//!
//! whose autocorrelations are R_u(τ) = σ² e^{−τ/T} and R_{v,w}(τ) = σ² (1 − τ/2T) e^{−τ/T}.
//! Each filter is kept in states normalised to the time scale (unit stationary variance of the
//! output), so that a time scale changing with the height or the speed never changes the
//! intensity; the states start drawn from the stationary distribution.

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;

const FT_PER_M: f64 = 1.0 / 0.3048;
const MIN_HEIGHT_FT: f64 = 10.0;
const MAX_HEIGHT_FT: f64 = 1000.0;
/// The slowest the frozen field is carried past the vehicle, m/s.
pub const MIN_ADVECTION_SPEED_M_S: f64 = 1.0;

/// One Wind fault's turbulence.
#[derive(Debug, Clone, PartialEq)]
pub struct DrydenTurbulence {
    sigma_u_m_s: f64,
    /// u's direction in W (horizontal).
    u_axis_w: Vector3<f64>,
    /// The first-order u filter's state; the output is σ_u·u.
    u: f64,
    /// The second-order v and w filters' states (z1, z2); the output is σ·((1 − √3) z1 + √3 z2).
    v: [f64; 2],
    w: [f64; 2],
}

fn normal<R: Rng>(rng: &mut R) -> f64 {
    rng.sample(StandardNormal)
}

/// The regularised lower incomplete gamma function P(n, x) = 1 − e^{−x} Σ_{k<n} x^k/k!, summed
/// as e^{−x} Σ_{k≥n} x^k/k! where the closed form would cancel (small x, every step here).
fn gamma_p(n: u32, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x > 30.0 {
        let mut term = 1.0;
        let mut head = 1.0;
        for k in 1..n {
            term *= x / f64::from(k);
            head += term;
        }
        return 1.0 - (-x).exp() * head;
    }
    let mut term = (1..=n).fold(1.0, |t, k| t * x / f64::from(k));
    let mut tail = 0.0;
    for k in n + 1..n + 400 {
        tail += term;
        if term < 1e-18 * tail {
            break;
        }
        term *= x / f64::from(k);
    }
    (-x).exp() * tail
}

/// Height for the model, ft.
fn height_ft(height_m: f64) -> f64 {
    (height_m * FT_PER_M).clamp(MIN_HEIGHT_FT, MAX_HEIGHT_FT)
}

impl DrydenTurbulence {
    /// Length scales (L_u, L_v, L_w) at `height_m` above the ground, m.
    pub fn length_scales_m(height_m: f64) -> [f64; 3] {
        let h = height_ft(height_m);
        let l_uv = h / (0.177 + 0.000823 * h).powf(1.2);
        [l_uv / FT_PER_M, l_uv / FT_PER_M, h / FT_PER_M]
    }

    /// Intensities (σ_u, σ_v, σ_w) at `height_m` for a horizontal intensity `sigma_u_m_s`.
    pub fn intensities_m_s(sigma_u_m_s: f64, height_m: f64) -> [f64; 3] {
        let h = height_ft(height_m);
        let sigma_w = sigma_u_m_s * (0.177 + 0.000823 * h).powf(0.4);
        [sigma_u_m_s, sigma_u_m_s, sigma_w]
    }

    /// Time scales (T_u, T_v, T_w) at `height_m` with the field carried past at `speed_m_s`, s.
    pub fn time_scales_s(height_m: f64, speed_m_s: f64) -> [f64; 3] {
        let v = speed_m_s.max(MIN_ADVECTION_SPEED_M_S);
        Self::length_scales_m(height_m).map(|l| l / v)
    }

    /// Turbulence of horizontal intensity `sigma_u_m_s` in a mean wind `mean_wind_w`, its
    /// states drawn from their stationary distribution.
    pub fn new<R: Rng>(sigma_u_m_s: f64, mean_wind_w: &Vector3<f64>, rng: &mut R) -> Self {
        let horizontal = Vector3::new(mean_wind_w.x, mean_wind_w.y, 0.0);
        let u_axis_w = horizontal.try_normalize(1e-9).unwrap_or_else(Vector3::x);
        // Stationary covariance of (z1, z2): [[1/4, 1/4], [1/4, 1/2]], Cholesky factor
        // [[1/2, 0], [1/2, 1/2]].
        let second_order = |rng: &mut R| {
            let (a, b) = (normal(rng), normal(rng));
            [0.5 * a, 0.5 * a + 0.5 * b]
        };
        let u = normal(rng);
        let v = second_order(rng);
        let w = second_order(rng);
        Self {
            sigma_u_m_s,
            u_axis_w,
            u,
            v,
            w,
        }
    }

    /// Advances the filters by `dt_s` at `height_m`, with the field carried past at
    /// `speed_m_s`: five standard normals, u then v then w.
    pub fn step<R: Rng>(&mut self, height_m: f64, speed_m_s: f64, dt_s: f64, rng: &mut R) {
        let [t_u, t_v, t_w] = Self::time_scales_s(height_m, speed_m_s);
        let r = dt_s / t_u;
        self.u = (-r).exp() * self.u + gamma_p(1, 2.0 * r).sqrt() * normal(rng);
        self.v = step_second_order(self.v, dt_s / t_v, rng);
        self.w = step_second_order(self.w, dt_s / t_w, rng);
    }

    /// The turbulence velocity now, in W, m/s.
    pub fn velocity_w(&self, height_m: f64) -> Vector3<f64> {
        let [s_u, s_v, s_w] = Self::intensities_m_s(self.sigma_u_m_s, height_m);
        let out = |z: [f64; 2]| (1.0 - 3f64.sqrt()) * z[0] + 3f64.sqrt() * z[1];
        let w_axis = Vector3::z();
        let v_axis = w_axis.cross(&self.u_axis_w);
        self.u_axis_w * (s_u * self.u) + v_axis * (s_v * out(self.v)) + w_axis * (s_w * out(self.w))
    }
}

/// One exact step of ż1 = (z2 − z1)/T, ż2 = −z2/T + (unit white noise)/√T, of length
/// r = Δt/T: z ← Φ z + L η with Φ = e^{−r} [[1, r], [0, 1]] and L the Cholesky factor of the
/// step's noise covariance Q = [[P(3, 2r)/4, P(2, 2r)/4], [P(2, 2r)/4, P(1, 2r)/2]], which is
/// Φ's stationary covariance [[1/4, 1/4], [1/4, 1/2]] minus what it keeps of it.
fn step_second_order<R: Rng>(z: [f64; 2], r: f64, rng: &mut R) -> [f64; 2] {
    let x = 2.0 * r;
    let (q11, q12, q22) = (
        gamma_p(3, x) / 4.0,
        gamma_p(2, x) / 4.0,
        gamma_p(1, x) / 2.0,
    );
    let l11 = q11.sqrt();
    let l21 = if l11 > 0.0 { q12 / l11 } else { 0.0 };
    let l22 = (q22 - l21 * l21).max(0.0).sqrt();
    let (a, b) = (normal(rng), normal(rng));
    let decay = (-r).exp();
    [
        decay * (z[0] + r * z[1]) + l11 * a,
        decay * z[1] + l21 * a + l22 * b,
    ]
}

#[cfg(test)]
mod tests;
