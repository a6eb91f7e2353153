//! The rigid body: Newton–Euler derivatives as a pure function, and an RK4 step that keeps the
//! attitude on the rotation manifold.
//!
//! m v̇_W = R F_B + m g_W, J ω̇ = M_B − ω × Jω, q̇ = ½ q ⊗ (0, ω).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use voliro_vehicle::GRAVITY_M_S2;

/// The rigid body's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyState {
    /// Centre of gravity in W (NED), m.
    pub position_m: Vector3<f64>,
    /// Velocity of the centre of gravity in W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// `q_wb`: rotates body vectors into W.
    pub attitude: UnitQuaternion<f64>,
    /// Angular velocity of B w.r.t. W, in B, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
}

impl RigidBodyState {
    /// At rest at `position_m`, with attitude `attitude`.
    pub fn at_rest(position_m: Vector3<f64>, attitude: UnitQuaternion<f64>) -> Self {
        Self {
            position_m,
            velocity_m_s: Vector3::zeros(),
            attitude,
            body_rate_rad_s: Vector3::zeros(),
        }
    }
}

/// Mass and inertia about the centre of gravity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    pub mass_kg: f64,
    /// Inertia about the centre of gravity, in B, kg m².
    pub inertia_kg_m2: Matrix3<f64>,
    pub inverse_inertia: Matrix3<f64>,
}

impl MassProperties {
    /// `None` if the inertia is singular or the mass is not positive.
    pub fn new(mass_kg: f64, inertia_kg_m2: Matrix3<f64>) -> Option<Self> {
        if !(mass_kg.is_finite() && mass_kg > 0.0) {
            return None;
        }
        let inverse_inertia = inertia_kg_m2.try_inverse()?;
        Some(Self {
            mass_kg,
            inertia_kg_m2,
            inverse_inertia,
        })
    }
}

/// Force and moment on the body, both in B, the moment about the centre of gravity. Gravity is
/// not included (the dynamics add it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyWrench {
    pub force_n: Vector3<f64>,
    pub moment_n_m: Vector3<f64>,
}

impl BodyWrench {
    pub fn zero() -> Self {
        Self {
            force_n: Vector3::zeros(),
            moment_n_m: Vector3::zeros(),
        }
    }
}

/// The applied wrench at the start, the middle and the end of one integration step: what RK4
/// needs of an input that changes during the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchOverStep {
    pub start: BodyWrench,
    pub mid: BodyWrench,
    pub end: BodyWrench,
}

impl WrenchOverStep {
    pub fn constant(w: BodyWrench) -> Self {
        Self {
            start: w,
            mid: w,
            end: w,
        }
    }
}

/// Time derivative of [`RigidBodyState`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyDerivative {
    /// ṗ_W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// v̇_W, m/s² (includes gravity).
    pub acceleration_m_s2: Vector3<f64>,
    /// The attitude's rate, as the body rate ω (q̇ = ½ q ⊗ ω), rad/s.
    pub body_rate_rad_s: Vector3<f64>,
    /// ω̇ in B, rad/s².
    pub angular_acceleration_rad_s2: Vector3<f64>,
}

/// Gravity in W (NED): down.
pub fn gravity_w() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, GRAVITY_M_S2)
}

/// Newton–Euler for a free rigid body under `wrench` and gravity.
pub fn derivatives(
    state: &RigidBodyState,
    wrench: &BodyWrench,
    mass: &MassProperties,
) -> RigidBodyDerivative {
    let w = state.body_rate_rad_s;
    let j = &mass.inertia_kg_m2;
    let gyroscopic = w.cross(&(j * w));
    RigidBodyDerivative {
        velocity_m_s: state.velocity_m_s,
        acceleration_m_s2: state.attitude * wrench.force_n / mass.mass_kg + gravity_w(),
        body_rate_rad_s: w,
        angular_acceleration_rad_s2: mass.inverse_inertia * (wrench.moment_n_m - gyroscopic),
    }
}

/// Exp: rotation vector (rad) → unit quaternion, smooth through zero.
pub fn exp_rotation(theta: &Vector3<f64>) -> UnitQuaternion<f64> {
    let angle = theta.norm();
    let half = 0.5 * angle;
    // sin(half)/angle, by its series where the division would lose digits.
    let k = if angle < 1e-4 {
        0.5 - angle * angle / 48.0
    } else {
        half.sin() / angle
    };
    UnitQuaternion::new_normalize(Quaternion::new(
        half.cos(),
        k * theta.x,
        k * theta.y,
        k * theta.z,
    ))
}

/// θ̇ for q(t) = q₀ ⊗ Exp(θ(t)) given the body rate ω: the inverse right Jacobian of SO(3),
/// θ̇ = ω + ½ θ×ω + c(θ) θ×(θ×ω).
fn chart_rate(theta: &Vector3<f64>, body_rate: &Vector3<f64>) -> Vector3<f64> {
    let a = theta.norm();
    let c = if a < 0.1 {
        // Series of 1/a² − (1 + cos a)/(2 a sin a); the closed form cancels badly here.
        1.0 / 12.0 + a * a / 720.0 + a.powi(4) / 30240.0
    } else {
        1.0 / (a * a) - (1.0 + a.cos()) / (2.0 * a * a.sin())
    };
    let t_x_w = theta.cross(body_rate);
    body_rate + 0.5 * t_x_w + c * theta.cross(&t_x_w)
}

/// A point of the local chart around the step's starting attitude: (p, v, θ, ω).
#[derive(Clone, Copy)]
struct Chart {
    p: Vector3<f64>,
    v: Vector3<f64>,
    theta: Vector3<f64>,
    w: Vector3<f64>,
}

impl Chart {
    fn offset(&self, d: &Chart, h: f64) -> Chart {
        Chart {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            theta: self.theta + d.theta * h,
            w: self.w + d.w * h,
        }
    }
}

/// One classical RK4 step of length `dt_s`. The attitude is integrated in exponential
/// coordinates around the starting attitude (so each stage stays a rotation), mapped back with
/// the exponential map and renormalised: fourth order in every state.
pub fn rk4_step(
    state: &RigidBodyState,
    wrench: &WrenchOverStep,
    dt_s: f64,
    mass: &MassProperties,
) -> RigidBodyState {
    rk4_step_with(state, wrench, dt_s, mass, |_, w| *w)
}

/// [`rk4_step`] with a wrench that also depends on the state (drag on the velocity): each
/// stage's wrench is `stage_wrench(stage state, input wrench at the stage's time)`, so the
/// state-dependent part is as accurate as the rest of the step.
pub fn rk4_step_with(
    state: &RigidBodyState,
    wrench: &WrenchOverStep,
    dt_s: f64,
    mass: &MassProperties,
    stage_wrench: impl Fn(&RigidBodyState, &BodyWrench) -> BodyWrench,
) -> RigidBodyState {
    rk4_step_over(
        state,
        &[wrench.start, wrench.mid, wrench.end],
        dt_s,
        mass,
        stage_wrench,
    )
}

/// [`rk4_step_with`] for any input given at the step's start, middle and end (`inputs`): each
/// stage's wrench is `stage_wrench(stage state, input at the stage's time)`.
pub fn rk4_step_over<T>(
    state: &RigidBodyState,
    inputs: &[T; 3],
    dt_s: f64,
    mass: &MassProperties,
    stage_wrench: impl Fn(&RigidBodyState, &T) -> BodyWrench,
) -> RigidBodyState {
    let q0 = state.attitude;
    let f = |y: &Chart, w: &T| -> Chart {
        let stage = RigidBodyState {
            position_m: y.p,
            velocity_m_s: y.v,
            attitude: q0 * exp_rotation(&y.theta),
            body_rate_rad_s: y.w,
        };
        let d = derivatives(&stage, &stage_wrench(&stage, w), mass);
        Chart {
            p: d.velocity_m_s,
            v: d.acceleration_m_s2,
            theta: chart_rate(&y.theta, &d.body_rate_rad_s),
            w: d.angular_acceleration_rad_s2,
        }
    };
    let y0 = Chart {
        p: state.position_m,
        v: state.velocity_m_s,
        theta: Vector3::zeros(),
        w: state.body_rate_rad_s,
    };
    let h = dt_s;
    let [start, mid, end] = inputs;
    let k1 = f(&y0, start);
    let k2 = f(&y0.offset(&k1, 0.5 * h), mid);
    let k3 = f(&y0.offset(&k2, 0.5 * h), mid);
    let k4 = f(&y0.offset(&k3, h), end);
    let sum = Chart {
        p: k1.p + 2.0 * k2.p + 2.0 * k3.p + k4.p,
        v: k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v,
        theta: k1.theta + 2.0 * k2.theta + 2.0 * k3.theta + k4.theta,
        w: k1.w + 2.0 * k2.w + 2.0 * k3.w + k4.w,
    };
    let y1 = y0.offset(&sum, h / 6.0);
    let mut attitude = q0 * exp_rotation(&y1.theta);
    attitude.renormalize();
    RigidBodyState {
        position_m: y1.p,
        velocity_m_s: y1.v,
        attitude,
        body_rate_rad_s: y1.w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tumbler() -> MassProperties {
        let j = Matrix3::from_diagonal(&Vector3::new(0.0348, 0.0459, 0.0977));
        MassProperties::new(3.2, j).unwrap()
    }

    fn momentum_w(s: &RigidBodyState, m: &MassProperties) -> Vector3<f64> {
        s.attitude * (m.inertia_kg_m2 * s.body_rate_rad_s)
    }

    fn energy(s: &RigidBodyState, m: &MassProperties) -> f64 {
        0.5 * s
            .body_rate_rad_s
            .dot(&(m.inertia_kg_m2 * s.body_rate_rad_s))
    }

    #[test]
    fn torque_free_tumbling_conserves_momentum_and_energy() {
        let m = tumbler();
        // Not about a principal axis: ω wanders in B and the ω×Jω term does all the work.
        let mut s = RigidBodyState {
            position_m: Vector3::zeros(),
            velocity_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
            body_rate_rad_s: Vector3::new(4.0, 0.5, 3.0),
        };
        let l0 = momentum_w(&s, &m);
        let e0 = energy(&s, &m);
        let w0 = s.body_rate_rad_s;
        let mut max_rate_change: f64 = 0.0;
        // Gravity acts at the centre of gravity: it makes the body fall, never turn.
        let wrench = WrenchOverStep::constant(BodyWrench::zero());
        for _ in 0..20_000 {
            s = rk4_step(&s, &wrench, 2.5e-4, &m);
            max_rate_change = max_rate_change.max((s.body_rate_rad_s - w0).norm());
        }
        let dl = (momentum_w(&s, &m) - l0).norm() / l0.norm();
        let de = (energy(&s, &m) - e0).abs() / e0;
        assert!(dl < 1e-9, "angular momentum drift {dl:e}");
        assert!(de < 1e-9, "energy drift {de:e}");
        // Proof that the body rate really changed (a constant ω would conserve energy trivially).
        assert!(max_rate_change > 1.0, "{max_rate_change}");
    }

    #[test]
    fn constant_force_gives_the_parabola() {
        let m = tumbler();
        let force_b = Vector3::new(1.0, -2.0, 0.5);
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let mut s = RigidBodyState::at_rest(Vector3::new(1.0, 2.0, -3.0), q);
        let wrench = WrenchOverStep::constant(BodyWrench {
            force_n: force_b,
            moment_n_m: Vector3::zeros(),
        });
        for _ in 0..1000 {
            s = rk4_step(&s, &wrench, 1e-3, &m);
        }
        let a = q * force_b / m.mass_kg + gravity_w();
        let expected = Vector3::new(1.0, 2.0, -3.0) + 0.5 * a;
        assert!((s.position_m - expected).norm() < 1e-10);
        assert!((s.velocity_m_s - a).norm() < 1e-10);
    }

    #[test]
    fn constant_rate_about_a_principal_axis_matches_the_closed_form() {
        let m = tumbler();
        let w = Vector3::new(0.0, 0.0, 2.0);
        let q0 = UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0);
        let mut s = RigidBodyState {
            body_rate_rad_s: w,
            ..RigidBodyState::at_rest(Vector3::zeros(), q0)
        };
        let wrench = WrenchOverStep::constant(BodyWrench::zero());
        for _ in 0..1000 {
            s = rk4_step(&s, &wrench, 1e-3, &m);
        }
        let expected = q0 * UnitQuaternion::from_scaled_axis(w * 1.0);
        assert!(s.attitude.angle_to(&expected) < 1e-12);
    }

    #[test]
    fn exp_is_smooth_through_zero() {
        let tiny = Vector3::new(1e-9, -2e-9, 3e-9);
        let q = exp_rotation(&tiny);
        assert!((q.scaled_axis() - tiny).norm() < 1e-20);
        let big = Vector3::new(0.4, -1.0, 2.0);
        assert!(exp_rotation(&big).angle_to(&UnitQuaternion::from_scaled_axis(big)) < 1e-14);
    }
}
