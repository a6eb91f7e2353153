//! The simulator's side of emulated hardware, one step at a time: the flight controller's ESC
//! outputs and the drives' targets become the actuator command; after the step the drives'
//! shafts are set and the IMU sample goes to the flight-controller link.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;
use voliro_hardware_config::esc_bridge::EscBridgeConfig;
use voliro_hardware_config::tilt_driver::TiltDriverConfig;
use voliro_vehicle::VehicleParams;

use super::clock::{ClockCounters, ClockMatcher, Observation};
use super::config::{EmulatedHardwareConfig, HardwareConfigError};
use super::drives::{DrivesError, EmulatedDrives};
use super::esc::{EscModel, EscModelError};
use super::fc::{
    FcCounters, FcCrystal, FcEndpoint, FcError, FcSettings, LinkFault, Sent, CONTROLS,
};
use super::px4::{Px4Outputs, SimpleMixer};
use crate::fault_desk::{DeskFault, FaultTarget};
use crate::{ActuatorInput, ActuatorReading, ImuReading, Simulator};

/// Everything the emulated devices are configured from.
pub struct HardwareSetup<'a> {
    pub vehicle: &'a VehicleParams,
    pub bridge: &'a EscBridgeConfig,
    pub tilt: &'a TiltDriverConfig,
    pub emulated: &'a EmulatedHardwareConfig,
    /// Where the drives' pseudo-terminals are linked (every tilt-driver port is inside).
    pub dir: &'a Path,
    /// The simulator's IMU period, ns: `time_usec` must carry it exactly.
    pub imu_period_ns: u64,
    /// The flight controller's mixer file, parsed (`fc_mixer_file`).
    pub fc_mixers: &'a [SimpleMixer],
}

/// The FC's clock when the simulator starts it: it booted a while before (any value does; a
/// round one is easy to recognise in logs).
const FC_UPTIME_AT_START_NS: u64 = 30_000_000_000;

/// Why the emulated hardware could not start.
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    #[error(transparent)]
    Config(#[from] HardwareConfigError),
    #[error("the thrust curve of esc-bridge.toml: {0}")]
    Esc(#[from] EscModelError),
    #[error("flight-controller endpoint: {0}")]
    Fc(#[from] FcError),
    #[error("emulated drives: {0}")]
    Drives(#[from] DrivesError),
    /// The mixer file does not read the group the bridge sends, or too few outputs.
    #[error("the FC's mixer file: {0}")]
    Mixer(String),
    /// HIGHRES_IMU carries whole microseconds.
    #[error("IMU period {0} ns is not a whole number of microseconds")]
    ImuPeriod(u64),
}

/// What the emulated hardware did, for the run's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct HardwareReport {
    pub fc_actuator_frames: u64,
    pub fc_ignored_actuator_frames: u64,
    pub fc_refused_frames: u64,
    pub fc_undecodable_datagrams: u64,
    pub fc_heartbeats_sent: u64,
    /// The bridge's TIMESYNC requests the FC answered.
    pub fc_timesync_answered: u64,
    /// The FC crystal's drift against the stack clock, ppm (emulated-hardware.toml).
    pub fc_clock_drift_ppm: f64,
    pub fc_imu_sent: u64,
    pub fc_imu_without_peer: u64,
    pub fc_esc_status_sent: u64,
    pub fc_send_errors: u64,
    /// What the `fc-link` faults did (see `FcCounters`).
    pub fc_suppressed_to_bridge: u64,
    pub fc_unheard_from_bridge: u64,
    pub fc_noisy_to_bridge: u64,
    pub fc_corrupted_to_bridge: u64,
    pub fc_spoiled_from_bridge: u64,
    /// Output frames with a throttle no ESC takes (the previous speeds stayed).
    pub refused_throttle_frames: u64,
    /// Steps with the motors stopped because no fresh output frame was there.
    pub steps_without_outputs: u64,
    /// Drive targets beyond the vehicle's travel (the tilt was held).
    pub refused_tilt_targets: u64,
    /// Failed reads or writes of the emulated drives.
    pub drive_errors: u64,
    /// `M` commands the drives received.
    pub drive_moves: u64,
    /// Stack clock minus simulated time, ns, from the flight's first step (the true clock).
    pub stack_clock_offset_ns: Option<i64>,
    /// Bus IMU samples whose stamp is the true instant within 1 ms (the bridge's FC clock
    /// mapping), and those further off.
    pub clock_confirmed: u64,
    pub clock_contradicted: u64,
    pub clock_unmatched: u64,
    pub clock_ambiguous: u64,
    /// The bridge's IMU stamps minus the true instants: largest |·|, RMS and mean, µs.
    pub clock_residual_max_abs_us: Option<f64>,
    pub clock_residual_rms_us: Option<f64>,
    pub clock_residual_mean_us: Option<f64>,
}

/// The emulated flight controller, ESCs and drives around one simulator.
pub struct EmulatedHardware {
    fc: FcEndpoint,
    drives: EmulatedDrives,
    esc: EscModel,
    clock: ClockMatcher,
    travel_rad: f64,
    speeds_rad_s: [f64; 6],
    /// ESC index (motor output order) of each rotor: the mixer's channel.
    esc_of_rotor: [usize; 6],
    esc_status_period_ns: u64,
    next_esc_status_ns: u64,
    drift_ppm: f64,
    report: HardwareReport,
}

impl EmulatedHardware {
    pub fn start(setup: &HardwareSetup) -> Result<Self, HardwareError> {
        setup.emulated.validate()?;
        if !setup.imu_period_ns.is_multiple_of(1000) {
            return Err(HardwareError::ImuPeriod(setup.imu_period_ns));
        }
        let group = usize::from(setup.bridge.control_group);
        if let Some((g, i, _)) = setup
            .fc_mixers
            .iter()
            .flat_map(|m| &m.inputs)
            .find(|(g, _, _)| *g != group)
        {
            return Err(HardwareError::Mixer(format!(
                "it reads control {g}.{i}, but esc-bridge.toml sends group {group}"
            )));
        }
        if let Some(&c) = setup
            .bridge
            .output_channel
            .iter()
            .find(|&&c| usize::from(c) >= setup.fc_mixers.len())
        {
            return Err(HardwareError::Mixer(format!(
                "{} outputs, but esc-bridge.toml puts a rotor on control {c}",
                setup.fc_mixers.len()
            )));
        }
        let esc = EscModel::new(
            setup.vehicle,
            &setup.bridge.curve_thrust_n,
            &setup.bridge.curve_throttle,
        )?;
        // The flight controller is set up to match the companion link the bridge expects.
        let fc = FcEndpoint::start(FcSettings {
            bind: setup.emulated.fc_address()?,
            system_id: setup.bridge.fc_system_id,
            component_id: setup.bridge.fc_component_id,
            imu_id: setup.bridge.imu_id,
            control_group: setup.bridge.control_group,
            output_channel: setup.bridge.output_channel,
            heartbeat_period: setup.emulated.heartbeat_period(),
            offboard_loss_timeout: setup.emulated.offboard_loss_timeout(),
            crystal: FcCrystal {
                start_ns: voliro_runtime::clock::monotonic_ns(),
                boot_ns: FC_UPTIME_AT_START_NS,
                drift_ppm: setup.emulated.fc_clock_drift_ppm,
            },
            outputs: Px4Outputs {
                mixers: setup.fc_mixers.to_vec(),
                pwm: setup.emulated.pwm_limits(),
            },
        })?;
        let drives =
            EmulatedDrives::start(setup.tilt, setup.dir, setup.emulated.drive_reply_latency())?;
        Ok(Self {
            fc,
            drives,
            esc,
            clock: ClockMatcher::new(),
            travel_rad: setup.vehicle.tilt_travel_rad,
            speeds_rad_s: [0.0; 6],
            esc_of_rotor: setup.bridge.output_channel.map(usize::from),
            esc_status_period_ns: setup.emulated.esc_status_period().as_nanos() as u64,
            next_esc_status_ns: 0,
            drift_ppm: setup.emulated.fc_clock_drift_ppm,
            report: HardwareReport::default(),
        })
    }

    /// The flight controller's UDP endpoint.
    pub fn fc(&self) -> &FcEndpoint {
        &self.fc
    }

    pub fn drives(&self) -> &EmulatedDrives {
        &self.drives
    }

    /// The actuator command in force at `now`: rotor speeds from the newest ESC outputs (zero
    /// while there are none), tilts from the drives' targets (a drive that does not drive its
    /// shaft holds the present tilt).
    pub fn command(&mut self, present: &ActuatorReading, now: Instant) -> ActuatorInput {
        match self.fc.outputs(now) {
            None => {
                self.speeds_rad_s = [0.0; 6];
                self.report.steps_without_outputs += 1;
            }
            Some(throttle) => match self.esc.speeds_rad_s(&throttle) {
                Ok(speeds) => self.speeds_rad_s = speeds,
                Err(e) => {
                    self.report.refused_throttle_frames += 1;
                    if self.report.refused_throttle_frames <= 5 {
                        tracing::warn!(error = %e, "refused an ESC output frame; the previous speeds stay");
                    }
                }
            },
        }
        let mut tilt_rad = present.tilt_rad;
        match self.drives.targets() {
            Ok(targets) => {
                for (i, target) in targets.iter().enumerate() {
                    let Some(t) = target.filter(|t| t.driven) else {
                        continue;
                    };
                    if t.tilt_rad.is_finite() && t.tilt_rad.abs() <= self.travel_rad {
                        tilt_rad[i] = t.tilt_rad;
                    } else {
                        self.report.refused_tilt_targets += 1;
                    }
                }
            }
            Err(e) => {
                self.report.drive_errors += 1;
                tracing::warn!(error = %e, "reading the emulated drives failed; tilts held");
            }
        }
        ActuatorInput {
            rotor_speed_rad_s: self.speeds_rad_s,
            tilt_rad,
        }
    }

    /// Starts fault `id` of the flight-controller link.
    pub fn start_link_fault(&self, id: u64, fault: LinkFault) -> Result<(), String> {
        self.fc.start_link_fault(id, fault)
    }

    /// Ends fault `id` of the flight-controller link; false if it is not in force.
    pub fn end_link_fault(&self, id: u64) -> bool {
        self.fc.end_link_fault(id)
    }

    /// After the step to `sim_ns`: the shafts are where the physics put them, and the IMU
    /// sample of that instant goes to the flight-controller link, with the ESC telemetry when
    /// it is due.
    pub fn after_step(&mut self, sim_ns: u64, actuators: &ActuatorReading, imu: &ImuReading) {
        if let Err(e) = self.drives.set_positions(&actuators.tilt_rad) {
            self.report.drive_errors += 1;
            tracing::warn!(error = %e, "setting the emulated drives' positions failed");
        }
        // The first step fixes the true clock: this instant of simulated time is now.
        self.clock
            .start(voliro_runtime::clock::monotonic_ns(), sim_ns);
        // Stamped by the FC's crystal at the true instant of the sample.
        let fc_usec = |sim_ns: u64| {
            let stack_ns = self.clock.to_stack(sim_ns).unwrap_or_default();
            self.fc.fc_ns(stack_ns) / 1000
        };
        let gyro = [imu.gyro_rad_s.x, imu.gyro_rad_s.y, imu.gyro_rad_s.z].map(|v| v as f32);
        let accel = [imu.accel_m_s2.x, imu.accel_m_s2.y, imu.accel_m_s2.z].map(|v| v as f32);
        let time_usec = fc_usec(sim_ns);
        match self.fc.send_imu(time_usec, gyro, accel) {
            Ok(Sent::Sent) => self.clock.record_sent(sim_ns, gyro, accel),
            Ok(Sent::NoPeer | Sent::Suppressed) => {}
            Err(e) => tracing::debug!(error = %e, "sending HIGHRES_IMU failed"),
        }
        if sim_ns >= self.next_esc_status_ns {
            self.next_esc_status_ns = sim_ns + self.esc_status_period_ns;
            let rpm = esc_rpm(&actuators.rotor_speed_rad_s, &self.esc_of_rotor);
            // Measured at this step, on the FC's clock, as PX4 stamps `esc_status` when its ESC
            // driver publishes it.
            if let Err(e) = self.fc.send_esc_status(time_usec, rpm) {
                tracing::debug!(error = %e, "sending ESC_STATUS failed");
            }
        }
    }

    /// An IMU sample the bridge published on the bus.
    pub fn observe_bus_imu(
        &mut self,
        stamp_ns: u64,
        gyro: [f64; 3],
        accel: [f64; 3],
    ) -> Observation {
        let observation = self.clock.observe(stamp_ns, gyro, accel);
        if let Observation::Matched { residual_ns, .. } = observation {
            let c = self.clock.counters();
            if c.matched() == 1 {
                tracing::info!(
                    residual_ns,
                    "the bridge's first IMU stamp against the true clock"
                );
            }
            if residual_ns.abs() > super::clock::CONFIRM_TOLERANCE_NS && c.contradicted <= 5 {
                tracing::warn!(
                    residual_ns,
                    "a bridge IMU stamp is more than 1 ms off the true instant"
                );
            }
        }
        observation
    }

    pub fn clock(&self) -> &ClockMatcher {
        &self.clock
    }

    /// Waits until the bridge has been heard and the FC reports armed, for at most `timeout`.
    pub fn wait_for_bridge(&self, timeout: Duration) -> bool {
        let start = Instant::now();
        while self.fc.peer().is_none() || !self.fc.armed() {
            if start.elapsed() > timeout {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    /// The counters so far (reads the drives' receive logs: call it once, at the end).
    pub fn report(&self) -> HardwareReport {
        let fc: FcCounters = self.fc.counters();
        let clock: ClockCounters = self.clock.counters();
        HardwareReport {
            fc_actuator_frames: fc.actuator_frames,
            fc_ignored_actuator_frames: fc.ignored_actuator_frames,
            fc_refused_frames: fc.refused_frames,
            fc_undecodable_datagrams: fc.undecodable_datagrams,
            fc_heartbeats_sent: fc.heartbeats_sent,
            fc_timesync_answered: fc.timesync_answered,
            fc_clock_drift_ppm: self.drift_ppm,
            fc_imu_sent: fc.imu_sent,
            fc_imu_without_peer: fc.imu_without_peer,
            fc_esc_status_sent: fc.esc_status_sent,
            fc_send_errors: fc.send_errors,
            fc_suppressed_to_bridge: fc.suppressed_to_bridge,
            fc_unheard_from_bridge: fc.unheard_from_bridge,
            fc_noisy_to_bridge: fc.noisy_to_bridge,
            fc_corrupted_to_bridge: fc.corrupted_to_bridge,
            fc_spoiled_from_bridge: fc.spoiled_from_bridge,
            drive_moves: self.drives.moves_received(),
            stack_clock_offset_ns: self.clock.offset_ns(),
            clock_confirmed: clock.confirmed,
            clock_contradicted: clock.contradicted,
            clock_unmatched: clock.unmatched,
            clock_ambiguous: clock.ambiguous,
            clock_residual_max_abs_us: (clock.matched() > 0)
                .then(|| clock.residual_max_abs_ns as f64 / 1e3),
            clock_residual_rms_us: clock.residual_rms_ns().map(|ns| ns / 1e3),
            clock_residual_mean_us: clock.residual_mean_ns().map(|ns| ns / 1e3),
            ..self.report
        }
    }
}

/// The simulated vehicle behind its emulated hardware, as the fault desk sees it: vehicle
/// faults go to the physics, `fc-link` faults to the flight controller's endpoint.
pub struct EmulatedVehicle<'a> {
    pub sim: &'a mut Simulator,
    pub hardware: &'a EmulatedHardware,
}

impl FaultTarget for EmulatedVehicle<'_> {
    fn apply_fault(&mut self, id: u64, fault: &DeskFault) -> Result<(), String> {
        match fault {
            DeskFault::Link(link) => {
                // Each garbage fault draws its bytes from a generator seeded on its id: the
                // same scenario spoils the same bytes (when they go out depends on real time).
                let link = match *link {
                    LinkFault::Garbage {
                        to_bridge,
                        to_fc,
                        noise_bytes,
                        corrupt_probability,
                        ..
                    } => LinkFault::Garbage {
                        to_bridge,
                        to_fc,
                        noise_bytes,
                        corrupt_probability,
                        seed: id,
                    },
                    off => off,
                };
                self.hardware.start_link_fault(id, link)
            }
            vehicle => self.sim.apply_fault(id, vehicle),
        }
    }

    fn lift_fault(&mut self, id: u64) -> bool {
        self.hardware.end_link_fault(id) || self.sim.lift_fault(id)
    }
}

/// The rotors' true speeds (rad/s, rotor order) as the ESCs report them: mechanical rpm, rounded
/// to whole rpm as DShot telemetry is, in ESC order. ESCs that drive no rotor report 0.
pub fn esc_rpm(rotor_speed_rad_s: &[f64; 6], esc_of_rotor: &[usize; 6]) -> [i32; CONTROLS] {
    let mut rpm = [0i32; CONTROLS];
    for (&n, &esc) in rotor_speed_rad_s.iter().zip(esc_of_rotor) {
        // A simulated rotor turns one way, at most at n_max (≈ 10⁴ rpm): the cast cannot
        // saturate, and a non-finite speed cannot come out of the physics' checked state.
        rpm[esc % CONTROLS] = (n * 60.0 / std::f64::consts::TAU).round() as i32;
    }
    rpm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotor_speeds_reach_their_escs_in_whole_rpm() {
        let tau = std::f64::consts::TAU;
        let speeds = [100.0 * tau / 60.0, 0.0, 1.4 * tau / 60.0, 3.0, 500.0, 1e3];
        let rpm = esc_rpm(&speeds, &[6, 4, 2, 0, 1, 3]);
        assert_eq!(rpm[6], 100);
        assert_eq!(rpm[4], 0);
        assert_eq!(rpm[2], 1);
        assert_eq!(rpm[0], (3.0 * 60.0 / tau).round() as i32);
        assert_eq!(rpm[5], 0, "ESC 5 drives no rotor here");
        assert_eq!(rpm[7], 0);
    }
}
