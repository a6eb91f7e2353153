//! Payloads: point masses fixed to the frame. The physics runs about the composite centre of
//! gravity; the body frame (where the IMU sits, what the mocap tracks and what the truth reports)
//! stays at the vehicle's own CoG, `cog_shift_b` away.

use nalgebra::{Matrix3, Vector3};

use crate::body::MassProperties;
use crate::model::Model;

/// The vehicle with its payloads.
#[derive(Debug, Clone)]
pub(crate) struct Payload {
    /// The physics about the composite CoG: mass, inertia, rotor-plane offset, gear height.
    pub model: Model,
    /// From the vehicle's CoG to the composite CoG, in B, m.
    pub cog_shift_b: Vector3<f64>,
}

/// Why the payloads cannot be carried.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum PayloadRefusal {
    /// The composite CoG would be at or below the landing gear's contact point.
    BelowTheGear,
    /// The composite inertia is not invertible (it cannot be, but is not assumed).
    SingularInertia,
}

/// The inertia of a point mass `m` at `r` about the origin: m (|r|² I − r rᵀ).
fn point_inertia(m: f64, r: &Vector3<f64>) -> Matrix3<f64> {
    m * (Matrix3::identity() * r.norm_squared() - r * r.transpose())
}

/// The vehicle `nominal` carrying `payloads` (mass kg, position from its CoG in B m), or
/// `None` without payloads.
pub(crate) fn composite(
    nominal: &Model,
    payloads: &[(f64, Vector3<f64>)],
) -> Result<Option<Payload>, PayloadRefusal> {
    if payloads.is_empty() {
        return Ok(None);
    }
    let m0 = nominal.mass.mass_kg;
    let mass = m0 + payloads.iter().map(|(m, _)| m).sum::<f64>();
    let first_moment: Vector3<f64> = payloads.iter().map(|(m, r)| *m * r).sum();
    let c = first_moment / mass;
    // Parallel axes: the vehicle's inertia moved from its CoG to the composite one, plus each
    // point mass about the composite CoG.
    let inertia = nominal.mass.inertia_kg_m2
        + point_inertia(m0, &-c)
        + payloads
            .iter()
            .map(|(m, r)| point_inertia(*m, &(r - c)))
            .sum::<Matrix3<f64>>();
    let mut model = nominal.clone();
    model.mass = MassProperties::new(mass, inertia).ok_or(PayloadRefusal::SingularInertia)?;
    model.com_offset_m = nominal.com_offset_m - c;
    // The gear stays under the vehicle's CoG; the ground model measures from the composite
    // one, c_z lower (level; the ground model treats the gear as vertical anyway).
    let gear = nominal.ground.landing_gear_height_m - c.z;
    if gear <= 0.0 {
        return Err(PayloadRefusal::BelowTheGear);
    }
    model.ground.landing_gear_height_m = gear;
    Ok(Some(Payload {
        model,
        cog_shift_b: c,
    }))
}
