//! The wind of the whole run (`[wind]` in `config/simulator.toml`): a mean wind plus Dryden
//! turbulence, the very model of the `wind` vehicle fault ([`crate::faults::DrydenTurbulence`],
//! advected at the vehicle's speed through the mean wind, at its height), blowing from t = 0.
//! Its turbulence draws from a generator stream of its own, so that neither the sensors' noise
//! nor a wind fault's turbulence changes with it.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::body::RigidBodyState;
use crate::config::WindConfig;
use crate::faults::DrydenTurbulence;

/// The run wind's generator stream (the sensors' is 0, the faults' 1 and 2).
const RUN_WIND_STREAM: u64 = 3;

/// The wind of `[wind]`, with its turbulence's state.
#[derive(Debug, Clone)]
pub struct RunWind {
    mean_w_m_s: Vector3<f64>,
    turbulence: Option<DrydenTurbulence>,
    rng: ChaCha8Rng,
}

/// The height above the ground (z_W = 0) of a body, m.
fn height_m(body: &RigidBodyState) -> f64 {
    -body.position_m.z
}

impl RunWind {
    /// The wind of `config` for a run of `seed`, or `None` in still air.
    pub fn new(config: &WindConfig, seed: u64) -> Option<Self> {
        if !config.blows() {
            return None;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RUN_WIND_STREAM);
        let mean_w_m_s = Vector3::from(config.mean_m_s);
        let turbulence = (config.turbulence_std_m_s > 0.0)
            .then(|| DrydenTurbulence::new(config.turbulence_std_m_s, &mean_w_m_s, &mut rng));
        Some(Self {
            mean_w_m_s,
            turbulence,
            rng,
        })
    }

    /// Moves the turbulence on by `dt_s` for a vehicle in `body`.
    pub fn advance(&mut self, body: &RigidBodyState, dt_s: f64) {
        if let Some(t) = &mut self.turbulence {
            let speed = (body.velocity_m_s - self.mean_w_m_s).norm();
            t.step(height_m(body), speed, dt_s, &mut self.rng);
        }
    }

    /// The wind at a vehicle in `body` now, in W, m/s.
    pub fn velocity_w(&self, body: &RigidBodyState) -> Vector3<f64> {
        self.mean_w_m_s
            + self
                .turbulence
                .as_ref()
                .map_or_else(Vector3::zeros, |t| t.velocity_w(height_m(body)))
    }
}
