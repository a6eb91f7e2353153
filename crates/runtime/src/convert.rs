//! Conversions between bus arrays and nalgebra types, at the edge of each service.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

pub fn vector(v: &[f64; 3]) -> Vector3<f64> {
    Vector3::from(*v)
}

pub fn array(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A bus quaternion (w, x, y, z), renormalised: the sender normalised it, but 8-byte floats
/// through a chain of processes should not be trusted to stay exactly unit.
pub fn quaternion(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

pub fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Whether `q` is a unit quaternion to the precision every publisher on the bus keeps (its
/// norm within 1e-6 of 1). Finite is not enough for an input: garbage in every value is finite
/// too, and `quaternion` would normalise it into some attitude.
pub fn is_unit_quaternion(q: &[f64; 4]) -> bool {
    let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    (norm - 1.0).abs() < 1e-6
}
