//! The whole vehicle as plain data ([`VehicleState`]) and one pure integration substep
//! ([`substep`]): actuators, rotor wrench and drag, rigid body and ground, in that causal order.

use nalgebra::{Matrix3, Vector3};
use voliro_vehicle::{RotorGeometry, VehicleParams, ROTOR_COUNT_USIZE as N};

use crate::actuators::{advance_actuators, ActuatorInput, ActuatorModel, ActuatorReading};
use crate::aero::AeroConfig;
use crate::body::{
    derivatives, rk4_step, rk4_step_over, rk4_step_with, BodyWrench, MassProperties,
    RigidBodyState, WrenchOverStep,
};
use crate::contact::ContactModel;
use crate::faults::ActuatorFaults;
use crate::ground::{GroundModel, Touchdown};
use crate::rotor_aero::RotorAero;
use crate::SimConfig;

/// What acts on the physics from outside the healthy vehicle during a step: actuator faults
/// and the wind. The default is neither, and then the physics takes the healthy vehicle's code
/// path: its results are bit for bit those from before faults existed.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Disturbance {
    /// Rotor and tilt faults; `None`: all twelve actuators healthy.
    pub actuators: Option<ActuatorFaults>,
    /// The wind at the vehicle, in W, m/s; `None`: still air.
    pub wind_w_m_s: Option<Vector3<f64>>,
}

/// Everything that evolves in the physics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    pub body: RigidBodyState,
    pub actuators: ActuatorReading,
    /// The vehicle is on the ground (resting, or lying there crashed).
    pub on_ground: bool,
    /// The vehicle has crashed: it stays where it is for good.
    pub crashed: bool,
}

/// Everything constant in the physics.
#[derive(Debug, Clone)]
pub struct Model {
    pub geometry: RotorGeometry,
    pub mass: MassProperties,
    /// From the centre of gravity to the centre of the rotor plane, in B, m.
    pub com_offset_m: Vector3<f64>,
    pub actuators: ActuatorModel,
    pub ground: GroundModel,
    pub aero: AeroConfig,
    /// The tilt drives' zero errors (`[plant] tilt_zero_offset_rad`): true tilt minus reading,
    /// rad; `None` when all are zero (the healthy code path).
    pub tilt_zero_offset_rad: Option<[f64; N]>,
    /// The rotors' inflow, wake and gyroscopic effects (`[rotor_aero]`), if any acts.
    pub rotor_aero: Option<RotorAero>,
    /// A wall the vehicle can touch (`None`: none, and the physics is that without walls).
    pub contact: Option<ContactModel>,
}

impl Model {
    /// `params` (the plant's: `config.plant` applied) and `config` must have passed their
    /// `validate()`, and `[rotor_aero]` its [`RotorAero::new`] for these `params`. A CoG error
    /// (`[plant] cog_offset_m`, c) moves the physics' centre: the rotor plane is c closer and
    /// the gear c_z shorter, as for a payload.
    pub fn new(params: &VehicleParams, config: &SimConfig) -> Self {
        let mut model = Self::without_plant_offsets(params, config);
        if let Some(c) = config.plant.cog_offset() {
            model.com_offset_m -= c;
            model.ground.landing_gear_height_m -= c.z;
        }
        model.tilt_zero_offset_rad = config.plant.tilt_zero_offsets();
        model.rotor_aero = config
            .rotor_aero
            .active()
            .then(|| RotorAero::new(params, &config.rotor_aero, config.aero.air_density_kg_m3).ok())
            .flatten();
        model
    }

    fn without_plant_offsets(params: &VehicleParams, config: &SimConfig) -> Self {
        let [jx, jy, jz] = params.inertia_diag_kg_m2;
        Self {
            geometry: RotorGeometry::new(params),
            mass: MassProperties {
                mass_kg: params.mass_kg,
                inertia_kg_m2: params.inertia(),
                inverse_inertia: Matrix3::from_diagonal(&Vector3::new(
                    1.0 / jx,
                    1.0 / jy,
                    1.0 / jz,
                )),
            },
            com_offset_m: Vector3::from(params.com_offset_m),
            actuators: ActuatorModel::new(params),
            ground: GroundModel {
                landing_gear_height_m: config.landing_gear_height_m,
                crash_speed_m_s: config.crash_speed_m_s,
                max_ground_tilt_rad: config.max_ground_tilt_rad,
                friction_time_constant_s: config.ground_friction_time_constant_s,
            },
            aero: config.aero,
            tilt_zero_offset_rad: None,
            rotor_aero: None,
            contact: None,
        }
    }

    /// The true tilts: the readings plus the zero errors (and `fault_offset_rad`).
    pub fn true_tilts(&self, reading_rad: &[f64; N], fault_offset_rad: &[f64; N]) -> [f64; N] {
        let zero = self.tilt_zero_offset_rad.unwrap_or([0.0; N]);
        std::array::from_fn(|i| reading_rad[i] + zero[i] + fault_offset_rad[i])
    }

    /// The rotors' wrench in B, the moment taken about the centre of gravity: the geometry
    /// gives it about the rotor-plane centre, which sits `com_offset_m` from the CoG.
    pub fn rotor_wrench(&self, actuators: &ActuatorReading) -> BodyWrench {
        let w = match &self.tilt_zero_offset_rad {
            None => self
                .geometry
                .total_wrench(&actuators.rotor_speed_rad_s, &actuators.tilt_rad),
            Some(_) => self.geometry.total_wrench(
                &actuators.rotor_speed_rad_s,
                &self.true_tilts(&actuators.tilt_rad, &[0.0; N]),
            ),
        };
        BodyWrench {
            force_n: w.force_n,
            moment_n_m: w.moment_n_m + self.com_offset_m.cross(&w.force_n),
        }
    }

    /// The rotors' wrench under the actuator faults of `d`.
    fn rotor_wrench_in(&self, actuators: &ActuatorReading, d: &Disturbance) -> BodyWrench {
        match &d.actuators {
            None => self.rotor_wrench(actuators),
            Some(faults) => faults.rotor_wrench(self, actuators),
        }
    }

    /// `rotors` plus the drag on `body` in the air `air_w` (if drag acts).
    fn with_drag(
        &self,
        body: &RigidBodyState,
        rotors: &BodyWrench,
        air_w: Option<&Vector3<f64>>,
    ) -> BodyWrench {
        match air_w {
            None => *rotors,
            Some(air) => BodyWrench {
                force_n: rotors.force_n + self.aero.drag_force_b(body, air),
                moment_n_m: rotors.moment_n_m,
            },
        }
    }

    /// Every force and moment on the body but gravity and the ground, in B, about the centre
    /// of gravity: the rotors (under `d`'s faults) and the drag.
    pub fn applied_wrench(&self, state: &VehicleState, d: &Disturbance) -> BodyWrench {
        let air = self.aero.air_velocity_w(d.wind_w_m_s);
        let wrench = if let Some(rotor_aero) = &self.rotor_aero {
            self.aero_stage_wrench(rotor_aero, &state.body, &state.actuators, d, air)
        } else {
            let rotors = self.rotor_wrench_in(&state.actuators, d);
            self.with_drag(&state.body, &rotors, air.as_ref())
        };
        match &self.contact {
            None => wrench,
            Some(wall) => wall.add_to(&state.body, &wrench),
        }
    }

    /// With `[rotor_aero]`: the rotors' wrench depends on the body's motion through the air,
    /// so it is evaluated at every RK4 stage, with the actuators of that stage's time.
    fn aero_stage_wrench(
        &self,
        rotor_aero: &RotorAero,
        body: &RigidBodyState,
        actuators: &ActuatorReading,
        d: &Disturbance,
        air_w: Option<Vector3<f64>>,
    ) -> BodyWrench {
        let (fault_offset, scale) = match &d.actuators {
            None => ([0.0; N], [1.0; N]),
            Some(f) => (f.tilt_offset_rad, f.thrust_scale),
        };
        let tilts = self.true_tilts(&actuators.tilt_rad, &fault_offset);
        let still = Vector3::zeros();
        let rotors = rotor_aero.rotor_wrench(
            &self.geometry,
            &self.com_offset_m,
            body,
            air_w.as_ref().unwrap_or(&still),
            actuators,
            &tilts,
            &scale,
        );
        self.with_drag(body, &rotors, air_w.as_ref())
    }

    /// Whether a vehicle in `state` is held by the ground right now.
    fn is_resting(&self, state: &VehicleState, wrench: &BodyWrench) -> bool {
        state.on_ground
            && self
                .ground
                .holds(&(state.body.attitude * wrench.force_n), self.mass.mass_kg)
    }

    /// The true acceleration of the centre of gravity in W, m/s², ground reaction included:
    /// what an accelerometer senses (after subtracting gravity).
    pub fn acceleration_w(&self, state: &VehicleState) -> Vector3<f64> {
        self.motion(state, &Disturbance::default()).0
    }

    /// The true accelerations under `d`: of the centre of gravity in W, m/s², and the angular
    /// one in B, rad/s², ground reaction included.
    pub fn motion(&self, state: &VehicleState, d: &Disturbance) -> (Vector3<f64>, Vector3<f64>) {
        if state.crashed {
            return (Vector3::zeros(), Vector3::zeros());
        }
        let wrench = self.applied_wrench(state, d);
        if self.is_resting(state, &wrench) {
            self.ground.resting_acceleration(&state.body)
        } else {
            let dx = derivatives(&state.body, &wrench, &self.mass);
            (dx.acceleration_m_s2, dx.angular_acceleration_rad_s2)
        }
    }
}

/// Advances the vehicle by `dt_s` under the (already checked) command `cmd`. Returns the new
/// state and, if the gear reached the ground during the step, what the touchdown was like.
///
/// The actuators are advanced exactly (their own discretisation) to the step's middle and
/// end; the rigid body sees the resulting wrench at RK4's three sample times.
pub fn substep(
    state: &VehicleState,
    cmd: &ActuatorInput,
    model: &Model,
    dt_s: f64,
) -> (VehicleState, Option<Touchdown>) {
    substep_in(state, cmd, model, &Disturbance::default(), dt_s)
}

/// [`substep`] under the disturbance `d`, held over the step. Drag, which depends on the
/// state, is evaluated at each RK4 stage.
pub fn substep_in(
    state: &VehicleState,
    cmd: &ActuatorInput,
    model: &Model,
    d: &Disturbance,
    dt_s: f64,
) -> (VehicleState, Option<Touchdown>) {
    let advance = |dt| match &d.actuators {
        None => advance_actuators(&state.actuators, cmd, &model.actuators, dt),
        Some(faults) => faults.advance(&state.actuators, cmd, &model.actuators, dt),
    };
    let act_mid = advance(0.5 * dt_s);
    let act_end = advance(dt_s);
    let mut next = VehicleState {
        actuators: act_end,
        ..*state
    };
    if state.crashed {
        next.body.velocity_m_s = Vector3::zeros();
        next.body.body_rate_rad_s = Vector3::zeros();
        return (next, None);
    }
    if let Some(rotor_aero) = &model.rotor_aero {
        return substep_with_rotor_aero(
            state,
            next,
            [act_mid, act_end],
            model,
            rotor_aero,
            d,
            dt_s,
        );
    }
    let start = model.rotor_wrench_in(&state.actuators, d);
    let air = model.aero.air_velocity_w(d.wind_w_m_s);
    if model.is_resting(state, &model.with_drag(&state.body, &start, air.as_ref())) {
        next.body = model.ground.rest(&state.body, dt_s);
        return (next, None);
    }
    // Airborne, or lifting off this step: thrust exceeds weight.
    let wrench = WrenchOverStep {
        start,
        mid: model.rotor_wrench_in(&act_mid, d),
        end: model.rotor_wrench_in(&act_end, d),
    };
    next.body = match (air, &model.contact) {
        (None, None) => rk4_step(&state.body, &wrench, dt_s, &model.mass),
        (Some(air), None) => rk4_step_with(&state.body, &wrench, dt_s, &model.mass, |stage, w| {
            model.with_drag(stage, w, Some(&air))
        }),
        // A wall: its push depends on the state, so it is evaluated at every RK4 stage.
        (air, Some(wall)) => rk4_step_with(&state.body, &wrench, dt_s, &model.mass, |stage, w| {
            wall.add_to(stage, &model.with_drag(stage, w, air.as_ref()))
        }),
    };
    land_if_in_contact(next, model)
}

/// After an airborne step: the gear's touchdown, if it reached the ground.
fn land_if_in_contact(mut next: VehicleState, model: &Model) -> (VehicleState, Option<Touchdown>) {
    next.on_ground = false;
    if !model.ground.in_contact(&next.body) {
        return (next, None);
    }
    let (body, touchdown) = model.ground.touch_down(&next.body);
    next.body = body;
    next.crashed = touchdown.crashed;
    next.on_ground = true;
    (next, Some(touchdown))
}

/// [`substep_in`] with `[rotor_aero]`: the rotors' wrench, which depends on the body's motion,
/// is evaluated at each RK4 stage with the actuators of the stage's time.
fn substep_with_rotor_aero(
    state: &VehicleState,
    mut next: VehicleState,
    [act_mid, act_end]: [ActuatorReading; 2],
    model: &Model,
    rotor_aero: &RotorAero,
    d: &Disturbance,
    dt_s: f64,
) -> (VehicleState, Option<Touchdown>) {
    let air = model.aero.air_velocity_w(d.wind_w_m_s);
    let start = model.aero_stage_wrench(rotor_aero, &state.body, &state.actuators, d, air);
    if model.is_resting(state, &start) {
        next.body = model.ground.rest(&state.body, dt_s);
        return (next, None);
    }
    let stages = [state.actuators, act_mid, act_end];
    next.body = rk4_step_over(&state.body, &stages, dt_s, &model.mass, |stage, act| {
        let wrench = model.aero_stage_wrench(rotor_aero, stage, act, d, air);
        match &model.contact {
            None => wrench,
            Some(wall) => wall.add_to(stage, &wrench),
        }
    });
    land_if_in_contact(next, model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use voliro_vehicle::ROTOR_COUNT_USIZE as N;

    fn config() -> SimConfig {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .unwrap();
        toml::from_str(&text).unwrap()
    }

    #[test]
    fn moment_about_the_cog_includes_the_offset_rotor_plane() {
        let mut params = VehicleParams::voliro_2018();
        params.com_offset_m = [0.01, -0.02, 0.05];
        let model = Model::new(&params, &config());
        let act = ActuatorReading {
            rotor_speed_rad_s: [800.0, 900.0, 1000.0, 700.0, 850.0, 950.0],
            tilt_rad: [0.3, -0.5, 1.0, 0.0, -1.2, 2.0],
            tilt_rate_rad_s: [0.0; N],
        };
        // Independently, rotor by rotor: hub seen from the CoG = offset + hub in the plane.
        let offset = Vector3::from(params.com_offset_m);
        let (mut force, mut moment) = (Vector3::zeros(), Vector3::zeros());
        for i in 0..N {
            let az = params.rotor_azimuth_deg[i].to_radians();
            let arm = Vector3::new(az.cos(), az.sin(), 0.0);
            let z_r0 = Vector3::z();
            let y_r0 = z_r0.cross(&arm);
            // Tilt is right-handed about the arm: z_R = cos α z_R0 − sin α y_R0.
            let (s, c) = act.tilt_rad[i].sin_cos();
            let z_r = c * z_r0 - s * y_r0;
            let n2 = act.rotor_speed_rad_s[i].powi(2);
            let f = -params.thrust_coefficient_n_s2_per_rad2 * n2 * z_r;
            let tau =
                -params.rotor_drag_sign[i] * params.drag_coefficient_n_m_s2_per_rad2() * n2 * z_r;
            force += f;
            moment += (offset + arm * params.arm_length_m).cross(&f) + tau;
        }
        let w = model.rotor_wrench(&act);
        assert!((w.force_n - force).norm() < 1e-9 * force.norm());
        assert!(
            (w.moment_n_m - moment).norm() < 1e-9 * moment.norm(),
            "{} vs {moment}",
            w.moment_n_m
        );
    }

    #[test]
    fn a_crashed_vehicle_does_not_move_but_its_actuators_do() {
        let model = Model::new(&VehicleParams::voliro_2018(), &config());
        let mut state = VehicleState {
            body: RigidBodyState::at_rest(
                Vector3::new(0.0, 0.0, -0.15),
                nalgebra::UnitQuaternion::identity(),
            ),
            actuators: ActuatorReading::idle(),
            on_ground: true,
            crashed: true,
        };
        state.body.velocity_m_s = Vector3::new(1.0, 0.0, 0.0);
        let cmd = ActuatorInput {
            rotor_speed_rad_s: [1200.0; N],
            tilt_rad: [0.0; N],
        };
        let (next, touchdown) = substep(&state, &cmd, &model, 1e-3);
        assert_eq!(touchdown, None);
        assert_eq!(next.body.position_m, state.body.position_m);
        assert_eq!(next.body.velocity_m_s, Vector3::zeros());
        assert!(next.actuators.rotor_speed_rad_s[0] > 0.0);
    }
}
