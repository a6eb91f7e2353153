//! The turbulence against the Dryden model's own statistics, over a long seeded run.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;

const DT_S: f64 = 1e-3;
/// Below the model's 10 ft floor, where Voliro flies: L_u = L_v ≈ 23.0 m, L_w = 3.048 m.
const HEIGHT_M: f64 = 2.0;
/// Fast enough that an hour holds thousands of correlation times: T_u ≈ 0.58 s, T_w ≈ 0.076 s.
const SPEED_M_S: f64 = 40.0;
const SIGMA_U_M_S: f64 = 1.5;

/// `seconds` of turbulence in a mean wind along x_W, as (u, v, w) = (x_W, y_W, z_W) series.
fn series(seconds: f64, seed: u64) -> [Vec<f64>; 3] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut t = DrydenTurbulence::new(SIGMA_U_M_S, &Vector3::new(5.0, 0.0, 0.0), &mut rng);
    let n = (seconds / DT_S) as usize;
    let mut out = [
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    ];
    for _ in 0..n {
        t.step(HEIGHT_M, SPEED_M_S, DT_S, &mut rng);
        let g = t.velocity_w(HEIGHT_M);
        for (axis, series) in out.iter_mut().enumerate() {
            series.push(g[axis]);
        }
    }
    out
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn std(x: &[f64]) -> f64 {
    let m = mean(x);
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

/// The sample autocorrelation at `lag` samples.
fn rho(x: &[f64], lag: usize) -> f64 {
    let m = mean(x);
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64;
    let n = x.len() - lag;
    let cov = (0..n).map(|i| (x[i] - m) * (x[i + lag] - m)).sum::<f64>() / n as f64;
    cov / var
}

/// The first lag at which the sample autocorrelation falls below 1/e, s (bisection: the
/// correlation decreases monotonically up to there in both Dryden forms).
fn correlation_time_s(x: &[f64], upper_s: f64) -> f64 {
    let (mut lo, mut hi) = (0usize, (upper_s / DT_S) as usize);
    let level = (-1.0f64).exp();
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if rho(x, mid) > level {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi as f64 * DT_S
}

/// Where (1 − x/2) e^(−x) = 1/e: the second-order form's 1/e time in units of T (≈ 0.625).
fn second_order_crossing() -> f64 {
    let f = |x: f64| (1.0 - 0.5 * x) * (-x).exp() - (-1.0f64).exp();
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

#[test]
fn the_turbulence_has_the_dryden_intensities_and_correlation_times() {
    let total_s = 3000.0;
    let [u, v, w] = series(total_s, 2018);
    // The model, from MIL-F-8785C's low-altitude formulas written out here once more.
    let h_ft: f64 = 10.0; // 2 m is below the 10 ft floor.
    let l_uv = h_ft / (0.177 + 0.000823 * h_ft).powf(1.2) * 0.3048;
    let l_w = h_ft * 0.3048;
    let sigma_w = SIGMA_U_M_S * (0.177 + 0.000823 * h_ft).powf(0.4);
    let (t_uv, t_w) = (l_uv / SPEED_M_S, l_w / SPEED_M_S);
    let x2 = second_order_crossing();
    let expected = [
        (SIGMA_U_M_S, t_uv, t_uv),
        (SIGMA_U_M_S, x2 * t_uv, t_uv),
        (sigma_w, x2 * t_w, t_w),
    ];
    for (axis, (x, (sigma, crossing, t))) in [&u, &v, &w].into_iter().zip(expected).enumerate() {
        let s = std(x);
        let tau = correlation_time_s(x, 3.0 * t);
        // One standard error of the variance from correlated samples is about
        // sqrt(2 T / total) (≈ 2 % for u and v, < 1 % for w); of the 1/e time about 3 %.
        println!(
            "axis {axis}: std {s:.4} (model {sigma:.4}), 1/e time {tau:.4} s (model {crossing:.4} s), mean {:.4}",
            mean(x)
        );
        assert!(
            (s / sigma - 1.0).abs() < 0.04,
            "axis {axis}: std {s} vs {sigma}"
        );
        assert!(
            (tau / crossing - 1.0).abs() < 0.08,
            "axis {axis}: 1/e time {tau} vs {crossing}"
        );
        assert!(mean(x).abs() < 0.1 * sigma, "axis {axis}: mean {}", mean(x));
    }
    // The shape beyond 1/e: the lateral and vertical correlations cross zero at 2T and are
    // slightly negative after, (1 − x/2) e^(−x); the longitudinal one stays positive.
    let lag = |t: f64| (t / DT_S).round() as usize;
    for (x, t) in [(&v, t_uv), (&w, t_w)] {
        assert!(
            rho(x, lag(2.0 * t)).abs() < 0.05,
            "{}",
            rho(x, lag(2.0 * t))
        );
        let at_t = rho(x, lag(t));
        assert!((at_t - 0.5 * (-1.0f64).exp()).abs() < 0.05, "{at_t}");
    }
    let u_at_2t = rho(&u, lag(2.0 * t_uv));
    assert!((u_at_2t - (-2.0f64).exp()).abs() < 0.05, "{u_at_2t}");
}

#[test]
fn the_incomplete_gamma_series_matches_the_closed_form_where_both_are_exact() {
    for x in [1e-6f64, 1e-3, 0.1, 1.0, 5.0, 29.0, 31.0, 80.0] {
        let closed1 = -(-x).exp_m1();
        assert!((gamma_p(1, x) - closed1).abs() <= 1e-15 * closed1.max(1e-300) + 1e-300);
        let closed3 = 1.0 - (-x).exp() * (1.0 + x + 0.5 * x * x);
        if x > 0.5 {
            assert!((gamma_p(3, x) - closed3).abs() < 1e-14, "{x}");
        }
    }
    // Where the closed form has lost its digits, the series has not: P(3, x) ≈ x³/6 − x⁴/8.
    let x = 1e-4;
    assert!((gamma_p(3, x) / (x.powi(3) / 6.0 - x.powi(4) / 8.0) - 1.0).abs() < 1e-8);
}

#[test]
fn the_length_scales_follow_the_height_within_the_low_altitude_range() {
    let [l_u, _, l_w] = DrydenTurbulence::length_scales_m(100.0);
    let h_ft: f64 = 100.0 / 0.3048;
    assert!((l_w - 100.0).abs() < 1e-9);
    assert!((l_u - 100.0 / (0.177 + 0.000823 * h_ft).powf(1.2)).abs() < 1e-9);
    // Clamped below 10 ft and above 1000 ft, where the model's formulas stop.
    assert_eq!(
        DrydenTurbulence::length_scales_m(0.1),
        DrydenTurbulence::length_scales_m(3.048)
    );
    let [.., top] = DrydenTurbulence::length_scales_m(2000.0);
    assert!((top - 304.8).abs() < 1e-9);
    // At 1000 ft the three intensities are equal.
    let [s_u, _, s_w] = DrydenTurbulence::intensities_m_s(2.0, 304.8);
    assert!((s_w - s_u).abs() < 1e-3 * s_u, "{s_u} {s_w}");
}
