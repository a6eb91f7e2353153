//! The active faults: what each one remembers, their generators, and what they add up to in
//! the physics and the sensors at a given instant.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::payload::{composite, Payload, PayloadRefusal};
use super::sensors::{axis_value, bias_step, corrupt_imu, mocap_faults, MocapFaults};
use super::{ActuatorFaults, DrydenTurbulence, FaultError, VehicleFault};
use crate::body::RigidBodyState;
use crate::model::{Disturbance, Model};
use crate::sensors::ImuReading;

/// The simulator's generator is stream 0 of the seed; the faults' are further streams of the
/// same seed, one per use, so that one fault's draws never move another's.
const TURBULENCE_STREAM: u64 = 1;
const IMU_NOISE_STREAM: u64 = 2;

/// What a fault keeps from its start on.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Memory {
    Nothing,
    /// The stuck IMU axis's last reading.
    StuckValue(f64),
    /// A wind's turbulence filters (none for a steady wind).
    Turbulence(DrydenTurbulence),
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Active {
    pub fault: VehicleFault,
    pub started_ns: u64,
    pub memory: Memory,
}

/// The faults in force, by id.
#[derive(Debug, Clone)]
pub(crate) struct FaultSet {
    active: BTreeMap<u64, Active>,
    turbulence_rng: ChaCha8Rng,
    imu_noise_rng: ChaCha8Rng,
    payload: Option<Payload>,
}

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// The height above the ground (z_W = 0) of a body, m.
fn height_m(body: &RigidBodyState) -> f64 {
    -body.position_m.z
}

impl FaultSet {
    pub fn new(seed: u64) -> Self {
        Self {
            active: BTreeMap::new(),
            turbulence_rng: stream(seed, TURBULENCE_STREAM),
            imu_noise_rng: stream(seed, IMU_NOISE_STREAM),
            payload: None,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.active.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = (u64, &VehicleFault)> {
        self.active.iter().map(|(id, a)| (*id, &a.fault))
    }

    /// The vehicle with its payloads, if it carries any.
    pub fn payload(&self) -> Option<&Payload> {
        self.payload.as_ref()
    }

    /// From the vehicle's CoG to the composite CoG, in B, if it carries a payload.
    pub fn cog_shift_b(&self) -> Option<Vector3<f64>> {
        self.payload.as_ref().map(|p| p.cog_shift_b)
    }

    /// Starts `fault` (already validated) as `id` at `now_ns`, replacing any fault `id`.
    /// `imu` is the last reading (what a stuck axis repeats). On success the payload may have
    /// changed: the caller moves the state from the old CoG shift to the new one.
    pub fn start(
        &mut self,
        id: u64,
        fault: VehicleFault,
        now_ns: u64,
        imu: &ImuReading,
        nominal: &Model,
    ) -> Result<(), FaultError> {
        let payload = self.payloads_with(id, Some(&fault), nominal)?;
        let memory = match fault {
            VehicleFault::ImuStuck { axis } => Memory::StuckValue(axis_value(imu, axis)),
            VehicleFault::Wind {
                mean_m_s,
                turbulence_std_m_s,
            } if turbulence_std_m_s > 0.0 => Memory::Turbulence(DrydenTurbulence::new(
                turbulence_std_m_s,
                &Vector3::from(mean_m_s),
                &mut self.turbulence_rng,
            )),
            _ => Memory::Nothing,
        };
        self.active.insert(
            id,
            Active {
                fault,
                started_ns: now_ns,
                memory,
            },
        );
        self.payload = payload;
        Ok(())
    }

    /// Ends fault `id`; false if there is none.
    pub fn end(&mut self, id: u64, nominal: &Model) -> bool {
        let Some(ended) = self.active.remove(&id) else {
            return false;
        };
        if matches!(ended.fault, VehicleFault::Payload { .. }) {
            // Fewer payloads than an accepted set: always carriable.
            self.payload = self.payloads_with(id, None, nominal).unwrap_or(None);
        }
        true
    }

    /// The composite of the active payloads but fault `id`'s, plus `new`'s if it is one (a
    /// refusal is in `new`'s name: the others were carried already).
    fn payloads_with(
        &self,
        id: u64,
        new: Option<&VehicleFault>,
        nominal: &Model,
    ) -> Result<Option<Payload>, FaultError> {
        let masses: Vec<(f64, Vector3<f64>)> = self
            .active
            .iter()
            .filter(|(k, _)| **k != id)
            .map(|(_, a)| &a.fault)
            .chain(new)
            .filter_map(|f| match *f {
                VehicleFault::Payload {
                    extra_mass_kg,
                    cog_offset_m,
                } => Some((extra_mass_kg, Vector3::from(cog_offset_m))),
                _ => None,
            })
            .collect();
        composite(nominal, &masses).map_err(|refusal| FaultError {
            fault: new.map_or("payload", VehicleFault::name),
            parameter: "cog_offset_m",
            value: match new {
                Some(VehicleFault::Payload { cog_offset_m, .. }) => format!("{cog_offset_m:?}"),
                _ => String::new(),
            },
            reason: match refusal {
                PayloadRefusal::BelowTheGear => {
                    "puts the centre of gravity below the landing gear's contact point"
                }
                PayloadRefusal::SingularInertia => "makes the inertia singular",
            },
        })
    }

    /// Advances every wind's turbulence by one step `dt_s`, for a vehicle in `body`.
    pub fn advance_wind(&mut self, body: &RigidBodyState, dt_s: f64) {
        let rng = &mut self.turbulence_rng;
        for a in self.active.values_mut() {
            if let (VehicleFault::Wind { mean_m_s, .. }, Memory::Turbulence(t)) =
                (&a.fault, &mut a.memory)
            {
                let speed = (body.velocity_m_s - Vector3::from(*mean_m_s)).norm();
                t.step(height_m(body), speed, dt_s, rng);
            }
        }
    }

    /// The wind at a vehicle in `body`, in W, if any blows.
    pub fn wind_w(&self, body: &RigidBodyState) -> Option<Vector3<f64>> {
        self.active
            .values()
            .fold(None, |sum, a| match (&a.fault, &a.memory) {
                (VehicleFault::Wind { mean_m_s, .. }, memory) => {
                    let gust = match memory {
                        Memory::Turbulence(t) => t.velocity_w(height_m(body)),
                        _ => Vector3::zeros(),
                    };
                    Some(sum.unwrap_or_else(Vector3::zeros) + Vector3::from(*mean_m_s) + gust)
                }
                _ => sum,
            })
    }

    /// The rotor and tilt faults, combined per rotor, if there are any.
    pub fn actuator_faults(&self) -> Option<ActuatorFaults> {
        let mut out: Option<ActuatorFaults> = None;
        for a in self.active.values() {
            let Some(i) = a.fault.rotor_index() else {
                continue;
            };
            let f = out.get_or_insert_with(ActuatorFaults::healthy);
            match a.fault {
                VehicleFault::RotorOff { .. } => f.rotor_off[i] = true,
                VehicleFault::RotorWeak { thrust_scale, .. } => f.thrust_scale[i] *= thrust_scale,
                VehicleFault::TiltStuck { .. } => f.tilt_stuck[i] = true,
                VehicleFault::TiltSlow { rate_scale, .. } => f.tilt_rate_scale[i] *= rate_scale,
                VehicleFault::TiltOffset { offset_rad, .. } => f.tilt_offset_rad[i] += offset_rad,
                _ => {}
            }
        }
        out
    }

    /// Everything the faults do to the physics now, for a vehicle in `body`.
    pub fn disturbance(&self, body: &RigidBodyState) -> Disturbance {
        Disturbance {
            actuators: self.actuator_faults(),
            wind_w_m_s: self.wind_w(body),
        }
    }

    /// The IMU faults applied to a healthy reading taken at `now_ns`.
    pub fn corrupt_imu(&mut self, healthy: ImuReading, now_ns: u64) -> ImuReading {
        corrupt_imu(
            self.active.values(),
            healthy,
            now_ns,
            &mut self.imu_noise_rng,
        )
    }

    /// The bias steps in force, (gyro, accel), if any.
    pub fn bias_step(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        bias_step(self.active.values())
    }

    /// The mocap faults in force, if any.
    pub fn mocap(&self) -> Option<MocapFaults> {
        mocap_faults(self.active.values())
    }
}
