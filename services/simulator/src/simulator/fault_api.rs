//! Faults of the simulated vehicle ([`crate::faults`]) started and ended at the present
//! simulated instant, and the sensors as the faults make them.

use nalgebra::Vector3;

use super::Simulator;
use crate::body::{BodyWrench, RigidBodyState};
use crate::faults::{FaultError, MocapFaults, VehicleFault};

impl Simulator {
    /// Starts fault `id` now (at the present simulated time); a second fault with the same id
    /// replaces the first. Refuses a fault with values that make no sense (a rotor outside
    /// 1..=6, a scale outside its range, a non-finite value, a payload that would put the
    /// centre of gravity below the gear) with an error naming the parameter; the faults in
    /// force then stay as they were.
    pub fn start_fault(&mut self, id: u64, fault: VehicleFault) -> Result<(), FaultError> {
        fault.validate()?;
        let before = self.cog_shift_b();
        self.faults
            .start(id, fault, self.time_ns, &self.imu, &self.model)?;
        self.after_fault_change(before);
        Ok(())
    }

    /// Ends fault `id`; the vehicle part works normally again (a stuck tilt moves again from
    /// where it stands, the mocap comes back with the next capture, a payload is dropped).
    /// False if no fault `id` is in force.
    pub fn end_fault(&mut self, id: u64) -> bool {
        let before = self.cog_shift_b();
        if !self.faults.end(id, &self.model) {
            return false;
        }
        self.after_fault_change(before);
        true
    }

    /// The faults in force, by increasing id.
    pub fn active_faults(&self) -> impl Iterator<Item = (u64, &VehicleFault)> {
        self.faults.iter()
    }

    /// Every force and moment on the body now but gravity and the ground, in B, about the
    /// (composite) centre of gravity: the rotors, under their faults, and the drag.
    pub fn wrench(&self) -> BodyWrench {
        let model = self.faults.payload().map_or(&self.model, |p| &p.model);
        model.applied_wrench(&self.state, &self.disturbance)
    }

    /// A payload came or went: the composite CoG moved by the change of `cog_shift_b` in the
    /// body, which itself does not move. Then the physics of the next step is recomputed.
    fn after_fault_change(&mut self, before: Option<Vector3<f64>>) {
        let after = self.cog_shift_b();
        if before != after {
            let d = after.unwrap_or_else(Vector3::zeros) - before.unwrap_or_else(Vector3::zeros);
            let b = &mut self.state.body;
            b.position_m += b.attitude * d;
            b.velocity_m_s += b.attitude * b.body_rate_rad_s.cross(&d);
        }
        self.disturbance = self.current_disturbance();
    }

    /// The body frame's motion: the physics' state itself, or, with a payload, that of the
    /// vehicle's own CoG, `cog_shift_b` from the composite one.
    pub(super) fn body_frame(&self) -> RigidBodyState {
        let b = self.state.body;
        match self.cog_shift_b() {
            None => b,
            Some(c) => RigidBodyState {
                position_m: b.position_m - b.attitude * c,
                velocity_m_s: b.velocity_m_s - b.attitude * b.body_rate_rad_s.cross(&c),
                ..b
            },
        }
    }

    /// The sensors with faults in force: the healthy readings (same draws of the simulator's
    /// generator as without faults), taken where the sensors are, then what the faults do.
    pub(super) fn sample_faulty_sensors(&mut self) {
        let model = self.faults.payload().map_or(&self.model, |p| &p.model);
        let (mut accel_w, angular_accel_b) = model.motion(&self.state, &self.disturbance);
        accel_w += self.impact_accel_w_m_s2;
        if let Some(c) = self.cog_shift_b() {
            // The IMU sits at the vehicle's CoG, −c from the composite one:
            // a_O = a_C + ω̇ × (−c) + ω × (ω × (−c)).
            let w = self.state.body.body_rate_rad_s;
            let lever_b = -(angular_accel_b.cross(&c) + w.cross(&w.cross(&c)));
            accel_w += self.state.body.attitude * lever_b;
        }
        let mut healthy =
            self.imu_model
                .sample(self.time_ns, &self.state.body, &accel_w, &mut self.rng);
        if let Some(errors) = &mut self.sensor_errors {
            healthy = errors.corrupt_imu(healthy, self.time_ns);
        }
        self.imu = self.faults.corrupt_imu(healthy, self.time_ns);
        let seen = self.body_frame();
        let mut mocap_faults = self.faults.mocap();
        if let Some(errors) = &mut self.sensor_errors {
            if self.mocap.capture_due(self.time_ns) {
                let outlier = errors.mocap_capture_error();
                if outlier != Vector3::zeros() {
                    let f = mocap_faults.get_or_insert(MocapFaults {
                        dropout: false,
                        offset_w_m: Vector3::zeros(),
                        extra_latency_ns: 0,
                    });
                    f.offset_w_m += outlier;
                }
            }
        }
        self.mocap
            .capture_if_due_with(self.time_ns, &seen, &mut self.rng, mocap_faults.as_ref());
    }
}
