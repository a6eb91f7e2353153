//! Tilt choice: of the equivalent angles alpha + 2πk, the one within the cable travel that
//! moves the least from the measured tilt.

use std::f64::consts::TAU;

/// The angle equal to `target_rad` modulo 2π, within ±`travel_rad`, nearest `measured_rad`.
/// `travel_rad` must be at least π, so that every direction has an equivalent within it.
pub fn nearest_equivalent(target_rad: f64, measured_rad: f64, travel_rad: f64) -> f64 {
    // A caller's non-finite input must not reach the clamp below (which panics on NaN): the
    // tilt then stays where it is measured.
    if !measured_rad.is_finite() {
        return 0.0;
    }
    if !target_rad.is_finite() {
        return measured_rad.clamp(-travel_rad, travel_rad);
    }
    // |target + 2πk − measured| is convex in k, so rounding and then clamping k to the
    // admissible range gives the admissible minimiser.
    let k_min = ((-travel_rad - target_rad) / TAU).ceil();
    let k_max = ((travel_rad - target_rad) / TAU).floor();
    let k = ((measured_rad - target_rad) / TAU)
        .round()
        .clamp(k_min, k_max);
    let chosen = target_rad + TAU * k;
    // The bounds were found in floating point: an equivalent an ulp beyond the travel is
    // replaced by its neighbour, so that a driver checking the limit exactly never refuses it.
    if chosen > travel_rad {
        chosen - TAU
    } else if chosen < -travel_rad {
        chosen + TAU
    } else {
        chosen
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    #[test]
    fn a_non_finite_target_keeps_the_measured_tilt_instead_of_panicking() {
        assert_eq!(nearest_equivalent(f64::NAN, 1.0, TAU), 1.0);
        assert_eq!(nearest_equivalent(f64::INFINITY, 7.0, TAU), TAU);
        assert_eq!(nearest_equivalent(0.5, f64::NAN, TAU), 0.0);
    }

    #[test]
    fn near_plus_350_a_target_of_minus_5_becomes_plus_355() {
        let chosen = nearest_equivalent((-5f64).to_radians(), 350f64.to_radians(), TAU);
        assert!(
            (chosen.to_degrees() - 355.0).abs() < 1e-9,
            "{}",
            chosen.to_degrees()
        );
    }

    #[test]
    fn at_the_end_of_the_travel_it_unwinds_instead_of_passing_it() {
        // At +355°, +10° is 15° away through +365°, beyond the cables: take +10° itself.
        let chosen = nearest_equivalent(10f64.to_radians(), 355f64.to_radians(), TAU);
        assert!((chosen.to_degrees() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn brute_force_agrees_and_the_travel_is_never_exceeded() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10_000 {
            let travel = rng.random_range(PI..3.0 * PI);
            let target = rng.random_range(-PI..PI);
            let measured = rng.random_range(-travel - 0.1..travel + 0.1);
            let chosen = nearest_equivalent(target, measured, travel);
            assert!(chosen.abs() <= travel, "{chosen} beyond ±{travel}");
            assert!((((chosen - target) / TAU).round() * TAU - (chosen - target)).abs() < 1e-9);
            let best = (-4..=4)
                .map(|k| target + TAU * k as f64)
                .filter(|c| c.abs() <= travel)
                .map(|c| (c - measured).abs())
                .fold(f64::INFINITY, f64::min);
            assert!((chosen - measured).abs() <= best + 1e-12);
        }
    }
}
