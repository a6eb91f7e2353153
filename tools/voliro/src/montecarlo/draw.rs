//! One run's plant errors, drawn from `config/montecarlo.toml`'s distributions with the run's
//! seed, and the config directory that flies them: a copy of the run set's config whose
//! simulator.toml has the drawn `[plant]` and `[wind]` and the set's fixed `[simulator]` settings.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// The stream of the run's seed the plant is drawn from (the simulator's own use 0..=4).
const DRAW_STREAM: u64 = 7;
/// Normal draws beyond this many standard deviations are drawn again (a truncated normal:
/// the tails would be other vehicles, and `[plant]` refuses factors outside 0.5..=2).
pub const TRUNCATE_SIGMA: f64 = 3.0;

/// `montecarlo.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonteCarloConfig {
    /// Run k of a set of N flies seed `first_seed + k`.
    pub first_seed: u64,
    pub plant: PlantDistribution,
    pub wind: WindDistribution,
    /// Settings every run gets on top of the config directory's simulator.toml (tables merged
    /// key by key), e.g. the rotor aerodynamics and sensor errors on.
    #[serde(default)]
    pub simulator: toml::Table,
}

/// Standard deviations of the `[plant]` errors (normal, mean 1 for the scales, 0 for the
/// offsets, truncated at 3σ).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantDistribution {
    pub mass_scale_std: f64,
    pub inertia_scale_std: [f64; 3],
    pub thrust_coefficient_scale_std: f64,
    pub drag_to_thrust_scale_std: f64,
    pub rotor_time_constant_scale_std: f64,
    pub tilt_time_constant_scale_std: f64,
    pub cog_offset_std_m: [f64; 3],
    pub tilt_zero_offset_std_rad: f64,
}

/// The run's wind: a horizontal mean of uniform speed in 0..=`mean_speed_max_m_s` from a
/// uniform direction, turbulence of uniform intensity in 0..=`turbulence_std_max_m_s`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindDistribution {
    pub mean_speed_max_m_s: f64,
    pub turbulence_std_max_m_s: f64,
}

impl MonteCarloConfig {
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let config: Self =
            toml::from_str(&text).with_context(|| format!("{} is malformed", path.display()))?;
        config
            .validate()
            .with_context(|| format!("{}", path.display()))?;
        Ok(config)
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        let p = &self.plant;
        let mut stds = vec![
            ("plant.mass_scale_std", p.mass_scale_std),
            (
                "plant.thrust_coefficient_scale_std",
                p.thrust_coefficient_scale_std,
            ),
            ("plant.drag_to_thrust_scale_std", p.drag_to_thrust_scale_std),
            (
                "plant.rotor_time_constant_scale_std",
                p.rotor_time_constant_scale_std,
            ),
            (
                "plant.tilt_time_constant_scale_std",
                p.tilt_time_constant_scale_std,
            ),
        ];
        stds.extend(p.inertia_scale_std.map(|s| ("plant.inertia_scale_std", s)));
        for (key, s) in stds {
            // 3σ must stay inside the simulator's 0.5..=2 range for a scale.
            if !(s.is_finite() && (0.0..=0.5 / TRUNCATE_SIGMA).contains(&s)) {
                bail!(
                    "`{key}` = {s}: must be within 0..=0.1667 (3 sigma inside the plant's 0.5..=2)"
                );
            }
        }
        for s in p.cog_offset_std_m {
            if !(s.is_finite() && (0.0..=0.1 / TRUNCATE_SIGMA).contains(&s)) {
                bail!("`plant.cog_offset_std_m` = {s}: must be within 0..=0.0333 m (3 sigma inside ±0.1 m)");
            }
        }
        let t = p.tilt_zero_offset_std_rad;
        if !(t.is_finite() && (0.0..=0.2 / TRUNCATE_SIGMA).contains(&t)) {
            bail!("`plant.tilt_zero_offset_std_rad` = {t}: must be within 0..=0.0667 rad (3 sigma inside ±0.2 rad)");
        }
        let w = &self.wind;
        if !(w.mean_speed_max_m_s.is_finite() && (0.0..=30.0).contains(&w.mean_speed_max_m_s)) {
            bail!(
                "`wind.mean_speed_max_m_s` = {}: must be within 0..=30 m/s",
                w.mean_speed_max_m_s
            );
        }
        if !(w.turbulence_std_max_m_s.is_finite()
            && (0.0..=10.0).contains(&w.turbulence_std_max_m_s))
        {
            bail!(
                "`wind.turbulence_std_max_m_s` = {}: must be within 0..=10 m/s",
                w.turbulence_std_max_m_s
            );
        }
        for key in self.simulator.keys() {
            if key == "plant" || key == "wind" || key == "seed" {
                bail!("`simulator.{key}`: drawn or set per run, not a fixed setting");
            }
        }
        Ok(())
    }
}

/// What one run drew: simulator.toml's `[plant]` and `[wind]` values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantDraw {
    pub mass_scale: f64,
    pub inertia_scale: [f64; 3],
    pub thrust_coefficient_scale: f64,
    pub drag_to_thrust_scale: f64,
    pub rotor_time_constant_scale: f64,
    pub tilt_time_constant_scale: f64,
    pub cog_offset_m: [f64; 3],
    pub tilt_zero_offset_rad: [f64; 6],
    pub wind_mean_m_s: [f64; 3],
    pub wind_turbulence_std_m_s: f64,
}

/// A standard normal truncated at ±[`TRUNCATE_SIGMA`] (drawn again beyond).
fn truncated_normal(rng: &mut ChaCha8Rng) -> f64 {
    loop {
        let z: f64 = rng.sample(StandardNormal);
        if z.abs() <= TRUNCATE_SIGMA {
            return z;
        }
    }
}

/// Draws run `seed`'s errors, in a fixed order (the same seed, the same plant).
pub fn draw(config: &MonteCarloConfig, seed: u64) -> PlantDraw {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(DRAW_STREAM);
    let p = &config.plant;
    let mut scale = |std: f64| 1.0 + std * truncated_normal(&mut rng);
    let mass_scale = scale(p.mass_scale_std);
    let inertia_scale = p.inertia_scale_std.map(&mut scale);
    let thrust_coefficient_scale = scale(p.thrust_coefficient_scale_std);
    let drag_to_thrust_scale = scale(p.drag_to_thrust_scale_std);
    let rotor_time_constant_scale = scale(p.rotor_time_constant_scale_std);
    let tilt_time_constant_scale = scale(p.tilt_time_constant_scale_std);
    let cog_offset_m = p.cog_offset_std_m.map(|s| s * truncated_normal(&mut rng));
    let tilt_zero_offset_rad =
        std::array::from_fn(|_| p.tilt_zero_offset_std_rad * truncated_normal(&mut rng));
    let speed = config.wind.mean_speed_max_m_s * rng.random::<f64>();
    let direction = std::f64::consts::TAU * rng.random::<f64>();
    let wind_turbulence_std_m_s = config.wind.turbulence_std_max_m_s * rng.random::<f64>();
    PlantDraw {
        mass_scale,
        inertia_scale,
        thrust_coefficient_scale,
        drag_to_thrust_scale,
        rotor_time_constant_scale,
        tilt_time_constant_scale,
        cog_offset_m,
        tilt_zero_offset_rad,
        wind_mean_m_s: [speed * direction.cos(), speed * direction.sin(), 0.0],
        wind_turbulence_std_m_s,
    }
}

/// Merges `overlay` into `base`, table by table (a value of `overlay` replaces `base`'s).
fn merge(base: &mut toml::Table, overlay: &toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

fn floats<const K: usize>(v: [f64; K]) -> toml::Value {
    toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect())
}

/// `simulator.toml`'s text with the set's fixed settings and the run's draw.
pub fn simulator_toml(
    base: &str,
    config: &MonteCarloConfig,
    d: &PlantDraw,
) -> anyhow::Result<String> {
    let mut table: toml::Table = toml::from_str(base).context("simulator.toml is malformed")?;
    merge(&mut table, &config.simulator);
    let mut plant = toml::Table::new();
    plant.insert("mass_scale".into(), toml::Value::Float(d.mass_scale));
    plant.insert("inertia_scale".into(), floats(d.inertia_scale));
    plant.insert(
        "thrust_coefficient_scale".into(),
        toml::Value::Float(d.thrust_coefficient_scale),
    );
    plant.insert(
        "drag_to_thrust_scale".into(),
        toml::Value::Float(d.drag_to_thrust_scale),
    );
    plant.insert(
        "rotor_time_constant_scale".into(),
        toml::Value::Float(d.rotor_time_constant_scale),
    );
    plant.insert(
        "tilt_time_constant_scale".into(),
        toml::Value::Float(d.tilt_time_constant_scale),
    );
    plant.insert("cog_offset_m".into(), floats(d.cog_offset_m));
    plant.insert(
        "tilt_zero_offset_rad".into(),
        floats(d.tilt_zero_offset_rad),
    );
    let mut wind = toml::Table::new();
    wind.insert("mean_m_s".into(), floats(d.wind_mean_m_s));
    wind.insert(
        "turbulence_std_m_s".into(),
        toml::Value::Float(d.wind_turbulence_std_m_s),
    );
    let mut drawn = toml::Table::new();
    drawn.insert("plant".into(), toml::Value::Table(plant));
    drawn.insert("wind".into(), toml::Value::Table(wind));
    merge(&mut table, &drawn);
    Ok(format!(
        "# Written by voliro sim --montecarlo: the run set's simulator.toml with its fixed settings\n\
         # and this run's drawn [plant] and [wind].\n{}",
        toml::to_string(&table)?
    ))
}

/// Makes `<work_dir>/montecarlo-config`: a copy of `config_dir` that flies `draw`.
pub fn prepare_config_dir(
    config_dir: &Path,
    work_dir: &Path,
    config: &MonteCarloConfig,
    draw: &PlantDraw,
) -> anyhow::Result<PathBuf> {
    let dir = work_dir.join("montecarlo-config");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("cannot clear {}", dir.display()))?;
    }
    voliro_runtime::config::copy_dir(config_dir, &dir)?;
    let path = dir.join("simulator.toml");
    let base = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    std::fs::write(&path, simulator_toml(&base, config, draw)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> MonteCarloConfig {
        MonteCarloConfig::load(Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/montecarlo.toml"
        )))
        .unwrap()
    }

    #[test]
    fn a_seed_draws_one_plant_and_another_seed_another() {
        let c = shipped();
        assert_eq!(draw(&c, 5), draw(&c, 5));
        assert_ne!(draw(&c, 5), draw(&c, 6));
    }

    #[test]
    fn the_draws_have_the_configured_spread_and_stay_within_three_sigma() {
        let c = shipped();
        let draws: Vec<PlantDraw> = (0..4000).map(|s| draw(&c, s)).collect();
        let stats = |f: &dyn Fn(&PlantDraw) -> f64| {
            let v: Vec<f64> = draws.iter().map(f).collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
            let max_dev = v.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max);
            (mean, var.sqrt(), max_dev)
        };
        // A normal truncated at 3σ keeps 98.7 % of its variance: σ_t = 0.9866 σ.
        let truncated = 0.9866;
        let (mean, std, max_dev) = stats(&|d| d.mass_scale);
        let s = c.plant.mass_scale_std;
        assert!((mean - 1.0).abs() < 4.0 * s / 4000f64.sqrt(), "{mean}");
        assert!((std - truncated * s).abs() < 0.05 * s, "{std}");
        assert!(max_dev <= 3.0 * s + 1e-3 * s, "{max_dev}");
        let (mean, std, _) = stats(&|d| d.cog_offset_m[2]);
        let s = c.plant.cog_offset_std_m[2];
        assert!(mean.abs() < 4.0 * s / 4000f64.sqrt() && (std - truncated * s).abs() < 0.05 * s);
        // Wind: speed uniform on 0..max (mean max/2), horizontal.
        let (mean, _, _) = stats(&|d| d.wind_mean_m_s[0].hypot(d.wind_mean_m_s[1]));
        assert!(
            (mean - 0.5 * c.wind.mean_speed_max_m_s).abs() < 0.05,
            "{mean}"
        );
        assert!(draws.iter().all(|d| d.wind_mean_m_s[2] == 0.0));
        assert!(draws
            .iter()
            .all(|d| (0.0..=c.wind.turbulence_std_max_m_s).contains(&d.wind_turbulence_std_m_s)));
    }

    #[test]
    fn the_run_s_simulator_toml_holds_the_draw_and_the_fixed_settings() {
        let c = shipped();
        let d = draw(&c, 11);
        let base = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .unwrap();
        let text = simulator_toml(&base, &c, &d).unwrap();
        let table: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(table["plant"]["mass_scale"].as_float(), Some(d.mass_scale));
        assert_eq!(
            table["plant"]["tilt_zero_offset_rad"][5].as_float(),
            Some(d.tilt_zero_offset_rad[5])
        );
        assert_eq!(
            table["wind"]["mean_m_s"][1].as_float(),
            Some(d.wind_mean_m_s[1])
        );
        assert_eq!(table["rotor_aero"]["inflow"].as_bool(), Some(true));
        // Untouched keys stay: the IMU rate, and the rotor's radius next to the switched-on inflow.
        assert_eq!(table["imu_rate_hz"].as_float(), Some(1000.0));
        assert_eq!(
            table["rotor_aero"]["rotor_radius_m"].as_float(),
            Some(0.1143)
        );
    }

    #[test]
    fn a_distribution_that_reaches_outside_the_plant_s_range_is_refused() {
        let mut c = shipped();
        c.plant.mass_scale_std = 0.2;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plant.mass_scale_std"));
        let mut c = shipped();
        c.simulator
            .insert("plant".into(), toml::Value::Table(toml::Table::new()));
        assert!(c.validate().is_err());
    }
}
