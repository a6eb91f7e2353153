//! The rotors' own aerodynamics and inertia (`[rotor_aero]` in `config/simulator.toml`), each
//! optional and off by default (then the physics is bit for bit the one without this module):
//!
//! **Inflow.** A rotor's thrust and drag torque depend on the air flowing through its disk along
//! its axis. Uniform inflow, momentum theory with blade-element thrust (Leishman, *Principles of
//! Helicopter Aerodynamics*, §2.2 and §3.3):
//! - blade element, blades at an effective pitch θ (at 75 % radius for a linear twist):
//!   C_T = (σa/2)(θ/3 − λ/2) = s(θ' − λ), with s = σa/4 and θ' = 2θ/3;
//! - momentum, axial climb at V_c: C_T = 2 λ_i (λ_c + λ_i), λ = λ_c + λ_i, λ_c = V_c/(nR);
//! - both together: 2λ² + (s − 2λ_c)λ − sθ' = 0, so λ = (2λ_c − s + √((s − 2λ_c)² + 8sθ'))/4.
//!
//! Here C_T = T/(ρA(nR)²) with A = πR². θ' is not configured: the hover thrust T = μn² fixes it,
//! C_T0 = μ/(ρπR⁴) at λ_c = 0 where λ_h = √(C_T0/2), so θ' = C_T0/s + λ_h. The thrust is then
//! T = μn² C_T/C_T0. The torque is the induced and climb power plus the profile power,
//! C_Q = λC_T + C_Qp, with C_Qp = C_Q0 − λ_h C_T0 from the hover torque κn² (C_Q0 = κ/(ρπR⁵)):
//! Q = κn² C_Q/C_Q0. At λ_c = 0 both factors are 1: vehicle.toml's μ and κ are the hover values.
//! To first order (differentiating both equations at λ_c = 0):
//! T ≈ T0 (1 − k/(1+k) · V_c/v_h), k = s/(4λ_h), v_h = λ_h nR the hover induced velocity:
//! for the 9-inch rotor (σ 0.11, a 5.7) k = 0.49, so a climb at 1 m/s against v_h = 7.2 m/s
//! costs 4.6 % of the thrust. V_c is the hub's velocity through the air along the thrust
//! direction, the body's rotation included (ω × r: the rotors damp the roll and pitch rates).
//! Valid for climb and slow descent; the vortex-ring state (descent near v_h), the edgewise
//! flow's effects (translational lift, blade flapping, the H-force) are not modelled.
//!
//! **Wake interference.** Far behind a rotor, momentum theory puts its slipstream at twice the
//! induced velocity, 2v_i, in a tube of half the disk's area (radius R/√2), flowing along +z_R
//! (the thrust is along −z_R). A rotor j whose hub lies downstream of rotor i's disk sees that
//! stream over the part of its disk inside the tube, taken as the overlap of two circles (the
//! tube's and j's disk, radius R) whose centres are the lateral offset e of hub j from rotor
//! i's axis apart; j's own disk orientation is accounted for only through the axial component.
//! Averaged over j's disk (first order: thrust is linear in the inflow), the stream is an axial
//! inflow V_c,j += f_ij · 2v_i · (z_R,i · z_R,j), f_ij the immersed fraction of j's disk, fed to
//! the inflow model above. No decay along the 0.3–0.6 m between hubs, and i's induced velocity
//! is its own (not itself corrected for the other wakes): one pass, no iteration. Level hubs
//! with untilted rotors never interfere (the wakes go down, past every disk).
//!
//! **Gyroscopic moment.** Rotor i spins at c_i n_i about z_R,i (c_i the drag sign: the drag torque
//! −c_i κ n² z_R opposes the spin), with angular momentum h_i = J_r c_i n_i z_R,i. The body
//! carries it: J ω̇ + ω × Jω = M − Σ (ḣ_i|_B + ω × h_i), and z_R turns about the tilt axis
//! x_R at the tilt rate, ż_R|_B = α̇ x_R × z_R. So the moment on the body is
//! M_gyro = −Σ J_r c_i n_i (α̇_i x_R,i × z_R,i + ω × z_R,i). With J_r = 6e-5 kg m² (propeller
//! and bell) a tilt slewing at 7.85 rad/s at the hover speed (782 rad/s) gives 0.37 N m. The
//! spin-up reaction −J_r c_i ṅ_i z_R,i (the motor's torque while a rotor accelerates) is left out.

use nalgebra::Vector3;
use serde::Deserialize;
use voliro_vehicle::{RotorGeometry, VehicleParams, ROTOR_COUNT_USIZE as N};

use crate::actuators::ActuatorReading;
use crate::body::{BodyWrench, RigidBodyState};
use crate::config::{refuse, SimConfigError};

/// `[rotor_aero]`: which of the rotors' effects act, and the rotor they need.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotorAeroConfig {
    /// Thrust and drag torque depend on the axial inflow.
    pub inflow: bool,
    /// A rotor in another's slipstream sees it as axial inflow.
    pub wake_interference: bool,
    /// The spinning rotors' angular momentum, turned by the tilts and the body.
    pub gyroscopic_moment: bool,
    /// Rotor radius R, m.
    pub rotor_radius_m: f64,
    /// Blade solidity σ = N_b c / (πR).
    pub blade_solidity: f64,
    /// The blade sections' lift-curve slope a, 1/rad.
    pub lift_curve_slope_per_rad: f64,
    /// The spinning parts' moment of inertia about the rotor axis (propeller and motor bell),
    /// kg m².
    pub rotor_inertia_kg_m2: f64,
}

impl Default for RotorAeroConfig {
    fn default() -> Self {
        Self {
            inflow: false,
            wake_interference: false,
            gyroscopic_moment: false,
            rotor_radius_m: 0.1143,
            blade_solidity: 0.11,
            lift_curve_slope_per_rad: 5.7,
            rotor_inertia_kg_m2: 6.0e-5,
        }
    }
}

impl RotorAeroConfig {
    /// Whether any of the effects acts.
    pub fn active(&self) -> bool {
        self.inflow || self.wake_interference || self.gyroscopic_moment
    }

    pub fn validate(&self) -> Result<(), SimConfigError> {
        for (key, v) in [
            ("rotor_aero.rotor_radius_m", self.rotor_radius_m),
            ("rotor_aero.blade_solidity", self.blade_solidity),
            (
                "rotor_aero.lift_curve_slope_per_rad",
                self.lift_curve_slope_per_rad,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(refuse(key, v, "must be finite and > 0"));
            }
        }
        if self.blade_solidity >= 1.0 {
            return Err(refuse(
                "rotor_aero.blade_solidity",
                self.blade_solidity,
                "must be < 1 (blades cover less than the disk)",
            ));
        }
        let j = self.rotor_inertia_kg_m2;
        if !(j.is_finite() && j >= 0.0) {
            return Err(refuse(
                "rotor_aero.rotor_inertia_kg_m2",
                j,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// What the inflow does to one rotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inflow {
    /// T / (μ n²).
    pub thrust_factor: f64,
    /// Q / (κ n²).
    pub torque_factor: f64,
    /// The induced velocity v_i = λ_i nR, m/s.
    pub induced_velocity_m_s: f64,
}

/// The rotor model of `[rotor_aero]` for one vehicle (its μ and κ).
#[derive(Debug, Clone, PartialEq)]
pub struct RotorAero {
    pub config: RotorAeroConfig,
    /// s = σa/4.
    s: f64,
    /// θ' = 2θ/3, from the hover thrust.
    theta_eff: f64,
    /// C_T0, λ_h, C_Q0 and the profile torque C_Qp, at hover (λ_c = 0).
    ct0: f64,
    lambda_h: f64,
    cq0: f64,
    cq_profile: f64,
}

/// The area of the overlap of two circles of radii `r1`, `r2` whose centres are `d` apart.
pub fn circle_overlap_area(r1: f64, r2: f64, d: f64) -> f64 {
    if d >= r1 + r2 {
        return 0.0;
    }
    if d <= (r1 - r2).abs() {
        let r = r1.min(r2);
        return std::f64::consts::PI * r * r;
    }
    // Two circular segments: each r² acos(·) sector minus the triangle, summed.
    let a1 = ((d * d + r1 * r1 - r2 * r2) / (2.0 * d * r1))
        .clamp(-1.0, 1.0)
        .acos();
    let a2 = ((d * d + r2 * r2 - r1 * r1) / (2.0 * d * r2))
        .clamp(-1.0, 1.0)
        .acos();
    let k = (-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2);
    r1 * r1 * a1 + r2 * r2 * a2 - 0.5 * k.max(0.0).sqrt()
}

impl RotorAero {
    /// The model for a vehicle with `params`' μ and κ in air of `air_density_kg_m3`. Refused
    /// if the rotor cannot make vehicle.toml's hover torque (its induced torque alone would
    /// exceed κ: a figure of merit above 1).
    pub fn new(
        params: &VehicleParams,
        config: &RotorAeroConfig,
        air_density_kg_m3: f64,
    ) -> Result<Self, SimConfigError> {
        config.validate()?;
        let r = config.rotor_radius_m;
        let area = std::f64::consts::PI * r * r;
        let ct0 = params.thrust_coefficient_n_s2_per_rad2 / (air_density_kg_m3 * area * r * r);
        let cq0 =
            params.drag_coefficient_n_m_s2_per_rad2() / (air_density_kg_m3 * area * r * r * r);
        let lambda_h = (0.5 * ct0).sqrt();
        let s = 0.25 * config.blade_solidity * config.lift_curve_slope_per_rad;
        let cq_profile = cq0 - lambda_h * ct0;
        if !(cq_profile >= 0.0 && ct0.is_finite()) {
            return Err(refuse(
                "rotor_aero.rotor_radius_m",
                r,
                "with vehicle.toml's thrust and drag coefficients the rotor's induced torque \
                 exceeds its whole hover torque (a figure of merit above 1)",
            ));
        }
        Ok(Self {
            config: *config,
            s,
            theta_eff: ct0 / s + lambda_h,
            ct0,
            lambda_h,
            cq0,
            cq_profile,
        })
    }

    /// The inflow ratio λ = λ_c + λ_i at climb ratio λ_c: the positive root of
    /// 2λ² + (s − 2λ_c)λ − sθ' = 0.
    fn inflow_ratio(&self, lambda_c: f64) -> f64 {
        let b = self.s - 2.0 * lambda_c;
        (-b + (b * b + 8.0 * self.s * self.theta_eff).sqrt()) / 4.0
    }

    /// A rotor at `speed_rad_s` moving through the air at `climb_m_s` along its thrust.
    pub fn inflow(&self, speed_rad_s: f64, climb_m_s: f64) -> Inflow {
        let tip_m_s = speed_rad_s * self.config.rotor_radius_m;
        if tip_m_s < 1e-3 {
            // A stopped rotor makes no thrust whatever the flow; the factors do not matter.
            return Inflow {
                thrust_factor: 1.0,
                torque_factor: 1.0,
                induced_velocity_m_s: 0.0,
            };
        }
        let lambda_c = climb_m_s / tip_m_s;
        let lambda = self.inflow_ratio(lambda_c);
        // A climb so fast that the blades meet the air at zero lift: no thrust (windmilling is
        // not modelled).
        let ct = (self.s * (self.theta_eff - lambda)).max(0.0);
        let cq = lambda * ct + self.cq_profile;
        Inflow {
            thrust_factor: ct / self.ct0,
            torque_factor: cq / self.cq0,
            induced_velocity_m_s: (lambda - lambda_c).max(0.0) * tip_m_s,
        }
    }

    /// The first-order thrust slope of the docs, d(T/T0)/d(V_c/v_h) at V_c = 0: −k/(1+k).
    pub fn first_order_thrust_slope(&self) -> f64 {
        let k = self.s / (4.0 * self.lambda_h);
        -k / (1.0 + k)
    }

    /// The hover induced velocity at `speed_rad_s`, m/s.
    pub fn hover_induced_velocity_m_s(&self, speed_rad_s: f64) -> f64 {
        self.lambda_h * speed_rad_s * self.config.rotor_radius_m
    }

    /// The fraction of rotor j's disk inside rotor i's slipstream: j's hub `hub_j` and i's
    /// `hub_i` (any common origin, in B), i's slipstream flowing along the unit `wake_dir`.
    pub fn immersed_fraction(
        &self,
        hub_i: &Vector3<f64>,
        wake_dir: &Vector3<f64>,
        hub_j: &Vector3<f64>,
    ) -> f64 {
        let d = hub_j - hub_i;
        let downstream = d.dot(wake_dir);
        if downstream <= 0.0 {
            return 0.0;
        }
        let lateral = (d - downstream * wake_dir).norm();
        let r = self.config.rotor_radius_m;
        let tube = r * std::f64::consts::FRAC_1_SQRT_2;
        circle_overlap_area(tube, r, lateral) / (std::f64::consts::PI * r * r)
    }

    /// Every rotor's wrench on the body, in B, about the centre of gravity, `com_offset_m` from
    /// which the geometry's rotor-plane centre lies: each rotor at its true tilt `tilt_rad` and
    /// with its thrust and torque scaled by `scale` (weak-rotor faults), in air moving at
    /// `air_w_m_s` (W), for a body in `body`; plus the gyroscopic moment if it acts.
    #[allow(clippy::too_many_arguments)]
    pub fn rotor_wrench(
        &self,
        geometry: &RotorGeometry,
        com_offset_m: &Vector3<f64>,
        body: &RigidBodyState,
        air_w_m_s: &Vector3<f64>,
        actuators: &ActuatorReading,
        tilt_rad: &[f64; N],
        scale: &[f64; N],
    ) -> BodyWrench {
        let v_rel_b = body
            .attitude
            .inverse_transform_vector(&(body.velocity_m_s - air_w_m_s));
        let w = body.body_rate_rad_s;
        let n = &actuators.rotor_speed_rad_s;
        let z: [Vector3<f64>; N] =
            std::array::from_fn(|i| geometry.rotor_frame(i, tilt_rad[i]).column(2).into_owned());
        let hub: [Vector3<f64>; N] =
            std::array::from_fn(|i| com_offset_m + geometry.hub_position_m[i]);
        // The hubs' own climb: their velocity through the air along the thrust (−z_R).
        let mut climb: [f64; N] = if self.config.inflow {
            std::array::from_fn(|i| -(v_rel_b + w.cross(&hub[i])).dot(&z[i]))
        } else {
            [0.0; N]
        };
        if self.config.wake_interference {
            let own: [f64; N] =
                std::array::from_fn(|i| self.inflow(n[i], climb[i]).induced_velocity_m_s);
            for (j, climb_j) in climb.iter_mut().enumerate() {
                for i in (0..N).filter(|&i| i != j) {
                    let f = self.immersed_fraction(&hub[i], &z[i], &hub[j]);
                    if f > 0.0 {
                        *climb_j += f * 2.0 * own[i] * z[i].dot(&z[j]);
                    }
                }
            }
        }
        let mut wrench = BodyWrench::zero();
        for i in 0..N {
            let n2 = n[i] * n[i];
            let (thrust_factor, torque_factor) =
                if self.config.inflow || self.config.wake_interference {
                    let f = self.inflow(n[i], climb[i]);
                    (f.thrust_factor, f.torque_factor)
                } else {
                    (1.0, 1.0)
                };
            let force = -scale[i] * thrust_factor * geometry.thrust_coefficient * n2 * z[i];
            let drag = -scale[i]
                * torque_factor
                * geometry.drag_sign[i]
                * geometry.drag_coefficient
                * n2
                * z[i];
            wrench.force_n += force;
            wrench.moment_n_m += hub[i].cross(&force) + drag;
        }
        if self.config.gyroscopic_moment {
            wrench.moment_n_m += self.gyroscopic_moment(geometry, &w, actuators, &z);
        }
        wrench
    }

    /// M_gyro = −Σ J_r c_i n_i (α̇_i x_R,i × z_R,i + ω × z_R,i), in B.
    pub fn gyroscopic_moment(
        &self,
        geometry: &RotorGeometry,
        body_rate_rad_s: &Vector3<f64>,
        actuators: &ActuatorReading,
        z_r: &[Vector3<f64>; N],
    ) -> Vector3<f64> {
        let mut m = Vector3::zeros();
        for (i, z) in z_r.iter().enumerate() {
            let spin = self.config.rotor_inertia_kg_m2
                * geometry.drag_sign[i]
                * actuators.rotor_speed_rad_s[i];
            let axis_rate = actuators.tilt_rate_rad_s[i] * geometry.tilt_axis[i].cross(z)
                + body_rate_rad_s.cross(z);
            m -= spin * axis_rate;
        }
        m
    }
}

#[cfg(test)]
mod tests;
