//! The simulator's fault desk: the faults of the simulated vehicle, scheduled (a scenario's
//! `[[fault]]`, given as `--vehicle-fault`, started and ended at exact simulated instants) or
//! requested live (`voliro fault rotor-3 off`, started at the next step). It answers on
//! `system/fault/status` when each fault takes effect and when it ends, as every applier does.
//!
//! The faults of the emulated flight controller's link (`fc-link off|garbage`) go to the
//! emulated hardware ([`FaultTarget`] of the emulated-hardware loop); a simulator without it
//! refuses them, with the reason, on the status topic.

use voliro_runtime::faults::catalog;
use voliro_runtime::faults::spec::{check_params, parse_parts};
use voliro_runtime::prelude::interfaces::{
    FaultAction, FaultRequest, FaultState, FaultStatus, FAULT_REQUEST, FAULT_STATUS,
};
use voliro_runtime::prelude::*;
use voliro_runtime::text::{fixed, text};

use crate::faults::VehicleFault;
use crate::hardware::LinkFault;
use crate::Simulator;

/// One fault the desk applies: to the simulated vehicle, or to the emulated FC's link.
#[derive(Debug, Clone, PartialEq)]
pub enum DeskFault {
    Vehicle(VehicleFault),
    Link(LinkFault),
}

/// What the desk applies faults to: the simulator, or the simulator behind emulated hardware.
pub trait FaultTarget {
    /// Puts fault `id` in effect now, or says why not (nothing changed then).
    fn apply_fault(&mut self, id: u64, fault: &DeskFault) -> Result<(), String>;
    /// Ends fault `id`; false if it was not in effect.
    fn lift_fault(&mut self, id: u64) -> bool;
}

impl FaultTarget for Simulator {
    fn apply_fault(&mut self, id: u64, fault: &DeskFault) -> Result<(), String> {
        match fault {
            DeskFault::Vehicle(v) => self.start_fault(id, v.clone()).map_err(|e| e.to_string()),
            DeskFault::Link(_) => Err(
                "fc-link faults act on the emulated flight controller: run with --hardware emulated"
                    .into(),
            ),
        }
    }

    fn lift_fault(&mut self, id: u64) -> bool {
        self.end_fault(id)
    }
}

/// One fault of the vehicle, with its window in simulated time.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledFault {
    pub id: u64,
    pub target: String,
    pub kind: String,
    pub fault: DeskFault,
    pub from_ns: u64,
    pub until_ns: u64,
    started: bool,
    ended: bool,
}

/// The fault of vehicle target `target` and `kind` with `params` (checked against the catalog).
pub fn vehicle_fault(
    target: &str,
    kind: &str,
    given: &[(String, f64)],
) -> Result<DeskFault, String> {
    let (spec, number) = catalog::vehicle_kind(target, kind).ok_or_else(|| {
        format!("nothing implements `{kind}` of `{target}` (see `voliro fault --list`)")
    })?;
    let params = check_params(spec, given)?;
    let p = |key: &str| {
        params
            .iter()
            .find(|(k, _)| *k == key)
            .map_or(0.0, |(_, v)| *v)
    };
    // A direction is on or off: 0.5 is not a direction, and is refused rather than rounded.
    let flag = |key: &str| {
        let v = p(key);
        if v == 0.0 || v == 1.0 {
            Ok(v == 1.0)
        } else {
            Err(format!("`{key}` = {v}: must be 0 or 1"))
        }
    };
    if target == "fc-link" {
        let (to_bridge, to_fc) = (flag("to_bridge")?, flag("to_fc")?);
        if !(to_bridge || to_fc) {
            return Err("`to_bridge` and `to_fc` are both 0: the fault would do nothing".into());
        }
        return match kind {
            "off" => Ok(DeskFault::Link(LinkFault::Off { to_bridge, to_fc })),
            "garbage" => {
                let noise = p("noise_bytes");
                if noise.fract() != 0.0 {
                    return Err(format!("`noise_bytes` = {noise}: must be a whole number"));
                }
                Ok(DeskFault::Link(LinkFault::Garbage {
                    to_bridge,
                    to_fc,
                    noise_bytes: noise as usize,
                    corrupt_probability: p("corrupt_probability"),
                    // Set to the fault's id when it is applied.
                    seed: 0,
                }))
            }
            _ => Err(format!(
                "the catalog lists `{kind}` of `{target}`, the simulator has no model of it"
            )),
        };
    }
    let rotor = number.unwrap_or(0);
    let name = target.rsplit_once('-').map_or(target, |(name, _)| name);
    Ok(DeskFault::Vehicle(match (name, kind) {
        ("rotor", "off") => VehicleFault::RotorOff { rotor },
        ("rotor", "weak") => VehicleFault::RotorWeak {
            rotor,
            thrust_scale: p("thrust_scale"),
        },
        ("tilt", "stuck") => VehicleFault::TiltStuck { rotor },
        ("tilt", "slow") => VehicleFault::TiltSlow {
            rotor,
            rate_scale: p("rate_scale"),
        },
        ("tilt", "wrong") => VehicleFault::TiltOffset {
            rotor,
            offset_rad: p("offset_rad"),
        },
        ("mocap", "off") => VehicleFault::MocapDropout,
        ("mocap", "wrong") => VehicleFault::MocapOffset {
            offset_m: [p("north_m"), p("east_m"), p("down_m")],
        },
        ("mocap", "delayed") => VehicleFault::MocapLatency {
            extra_s: p("extra_s"),
        },
        ("imu", "drift") => VehicleFault::ImuBias {
            gyro_rad_s: [p("gyro_x_rad_s"), p("gyro_y_rad_s"), p("gyro_z_rad_s")],
            accel_m_s2: [p("accel_x_m_s2"), p("accel_y_m_s2"), p("accel_z_m_s2")],
        },
        ("imu", "noise") => VehicleFault::ImuNoise {
            gyro_std_rad_s: p("gyro_std_rad_s"),
            accel_std_m_s2: p("accel_std_m_s2"),
        },
        ("imu", "vibration") => VehicleFault::ImuVibration {
            accel_amplitude_m_s2: p("accel_amplitude_m_s2"),
            frequency_hz: p("frequency_hz"),
        },
        ("imu", "stuck") => VehicleFault::ImuStuck {
            axis: p("axis").round() as usize,
        },
        ("imu", "clip") => VehicleFault::ImuClip {
            gyro_range_rad_s: p("gyro_range_rad_s"),
            accel_range_m_s2: p("accel_range_m_s2"),
        },
        ("wind", "on") => VehicleFault::Wind {
            mean_m_s: [p("north_m_s"), p("east_m_s"), p("down_m_s")],
            turbulence_std_m_s: p("turbulence_std_m_s"),
        },
        ("payload", "on") => VehicleFault::Payload {
            extra_mass_kg: p("mass_kg"),
            cog_offset_m: [p("x_m"), p("y_m"), p("z_m")],
        },
        _ => {
            return Err(format!(
                "the catalog lists `{kind}` of `{target}`, the simulator has no model of it"
            ))
        }
    }))
}

impl std::str::FromStr for ScheduledFault {
    type Err = String;

    /// `<kind>:<target>@<from_s>..<until_s>[,<key>=<value>...]`, e.g.
    /// `off:rotor-1@10..inf,id=3`.
    fn from_str(text: &str) -> Result<Self, String> {
        let parts = parse_parts(text)?;
        let fault = vehicle_fault(&parts.target, &parts.kind, &parts.params)
            .map_err(|e| format!("fault {text:?}: {e}"))?;
        Ok(Self {
            id: parts.id,
            target: parts.target,
            kind: parts.kind,
            fault,
            from_ns: parts.from_ns,
            until_ns: parts.until_ns,
            started: false,
            ended: false,
        })
    }
}

pub struct VehicleFaultDesk {
    faults: Vec<ScheduledFault>,
    requests: Subscriber<FaultRequest>,
    status: Publisher<FaultStatus>,
}

impl VehicleFaultDesk {
    pub fn new(bus: &Bus, scheduled: Vec<ScheduledFault>) -> Result<Self, BusError> {
        Ok(Self {
            faults: scheduled,
            requests: bus.subscriber(FAULT_REQUEST, 16)?,
            status: bus.status_publisher(FAULT_STATUS)?,
        })
    }

    /// Before the step from `now_ns`: new requests (from now on), then starts and ends due.
    pub fn tick(&mut self, sim: &mut dyn FaultTarget, now_ns: u64) {
        let mut requests = Vec::new();
        if let Err(e) = self.requests.receive_each(|r| requests.push(*r)) {
            tracing::warn!(error = %e, "cannot read fault requests");
        }
        for request in requests {
            self.serve(&request, now_ns);
        }
        for i in 0..self.faults.len() {
            let f = &self.faults[i];
            if !f.started && now_ns >= f.from_ns && now_ns < f.until_ns {
                let f = &mut self.faults[i];
                f.started = true;
                match sim.apply_fault(f.id, &f.fault) {
                    Ok(()) => {
                        let f = self.faults[i].clone();
                        tracing::warn!(fault = f.id, target = %f.target, kind = %f.kind, t_s = now_ns as f64 * 1e-9, "vehicle fault starts");
                        self.report(&f, FaultState::Applied, now_ns, "");
                    }
                    Err(e) => {
                        let f = self.faults[i].clone();
                        self.faults[i].ended = true;
                        tracing::warn!(fault = f.id, target = %f.target, kind = %f.kind, reason = %e, "vehicle fault refused");
                        self.report(&f, FaultState::Refused, now_ns, &e);
                    }
                }
            } else if f.started && !f.ended && now_ns >= f.until_ns {
                self.faults[i].ended = true;
                let f = self.faults[i].clone();
                sim.lift_fault(f.id);
                tracing::warn!(fault = f.id, target = %f.target, kind = %f.kind, t_s = now_ns as f64 * 1e-9, "vehicle fault ends");
                self.report(&f, FaultState::Ended, now_ns, "");
            }
        }
    }

    fn serve(&mut self, request: &FaultRequest, now_ns: u64) {
        let target = text(&request.target);
        if catalog::vehicle_target(&target).is_none() {
            return;
        }
        let kind = text(&request.kind);
        if request.action == FaultAction::End {
            match self
                .faults
                .iter_mut()
                .find(|f| f.id == request.fault_id && !f.ended)
            {
                Some(f) => f.until_ns = f.until_ns.min(now_ns),
                None => self.refuse(request, "no such fault is in effect"),
            }
            return;
        }
        let given: Vec<(String, f64)> = request.params
            [..(request.param_count as usize).min(request.params.len())]
            .iter()
            .map(|p| (text(&p.key), p.value))
            .collect();
        match vehicle_fault(&target, &kind, &given) {
            Ok(fault) => self.faults.push(ScheduledFault {
                id: request.fault_id,
                target,
                kind,
                fault,
                from_ns: now_ns,
                until_ns: match request.duration_ns {
                    0 => u64::MAX,
                    d => now_ns.saturating_add(d),
                },
                started: false,
                ended: false,
            }),
            Err(reason) => self.refuse(request, &reason),
        }
    }

    fn refuse(&mut self, request: &FaultRequest, reason: &str) {
        let status = FaultStatus {
            fault_id: request.fault_id,
            state: FaultState::Refused,
            target: request.target,
            kind: request.kind,
            reason: fixed(reason),
            ..Default::default()
        };
        self.send(status);
    }

    fn report(&mut self, f: &ScheduledFault, state: FaultState, now_ns: u64, reason: &str) {
        let status = FaultStatus {
            fault_id: f.id,
            state,
            target: fixed(&f.target),
            kind: fixed(&f.kind),
            start_cycle_ns: if state == FaultState::Ended {
                f.from_ns
            } else {
                now_ns
            },
            end_cycle_ns: if state == FaultState::Ended {
                now_ns
            } else {
                0
            },
            reason: fixed(reason),
            ..Default::default()
        };
        self.send(status);
    }

    fn send(&mut self, status: FaultStatus) {
        let status = FaultStatus {
            applied_by_pid: std::process::id(),
            ..status
        };
        if let Err(e) = self.status.publish(status, monotonic_ns(), 0) {
            tracing::warn!(error = %e, "cannot report a fault");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vehicle_faults_parse_from_the_catalog_and_bad_ones_are_named() {
        let f: ScheduledFault = "weak:rotor-2@10..12,thrust_scale=0.6,id=4".parse().unwrap();
        assert_eq!(
            f.fault,
            DeskFault::Vehicle(VehicleFault::RotorWeak {
                rotor: 2,
                thrust_scale: 0.6
            })
        );
        assert_eq!(
            (f.id, f.from_ns, f.until_ns),
            (4, 10_000_000_000, 12_000_000_000)
        );
        let f: ScheduledFault = "on:wind@0..inf,north_m_s=3,turbulence_std_m_s=1"
            .parse()
            .unwrap();
        assert_eq!(
            f.fault,
            DeskFault::Vehicle(VehicleFault::Wind {
                mean_m_s: [3.0, 0.0, 0.0],
                turbulence_std_m_s: 1.0
            })
        );
        let f: ScheduledFault = "off:mocap@5..7".parse().unwrap();
        assert_eq!(f.fault, DeskFault::Vehicle(VehicleFault::MocapDropout));
        let f: ScheduledFault = "garbage:fc-link@5..5.5,noise_bytes=64,to_fc=0"
            .parse()
            .unwrap();
        assert_eq!(
            f.fault,
            DeskFault::Link(LinkFault::Garbage {
                to_bridge: true,
                to_fc: false,
                noise_bytes: 64,
                corrupt_probability: 0.5,
                seed: 0
            })
        );
        let f: ScheduledFault = "off:fc-link@5..6".parse().unwrap();
        assert_eq!(
            f.fault,
            DeskFault::Link(LinkFault::Off {
                to_bridge: true,
                to_fc: true
            })
        );
        for (bad, named) in [
            ("off:rotor-7@1..2", "rotor-7"),
            ("melt:rotor-1@1..2", "melt"),
            ("weak:rotor-1@1..2", "needs `thrust_scale`"),
            ("weak:rotor-1@1..2,thrust_scale=2", "within"),
            ("off:engine@1..2", "engine"),
            ("off:fc-link@1..2,to_fc=0.5", "0 or 1"),
            ("off:fc-link@1..2,to_fc=0,to_bridge=0", "do nothing"),
            ("garbage:fc-link@1..2,noise_bytes=1.5", "whole number"),
            ("garbage:fc-link@1..2,corrupt_probability=2", "within"),
            ("stuck:fc-link@1..2", "stuck"),
        ] {
            let e = bad.parse::<ScheduledFault>().unwrap_err();
            assert!(e.contains(named), "{bad}: {e}");
        }
    }

    #[test]
    fn a_simulator_without_emulated_hardware_refuses_link_faults_and_applies_the_rest() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/simulator.toml"
        ))
        .unwrap();
        let config: crate::SimConfig = toml::from_str(&text).unwrap();
        let mut sim =
            Simulator::new(&voliro_vehicle::VehicleParams::voliro_2018(), &config, 1).unwrap();
        let target: &mut dyn FaultTarget = &mut sim;
        let link: ScheduledFault = "off:fc-link@0..1".parse().unwrap();
        let e = target.apply_fault(1, &link.fault).unwrap_err();
        assert!(e.contains("--hardware emulated"), "{e}");
        assert!(!target.lift_fault(1), "nothing was applied");
        let rotor: ScheduledFault = "off:rotor-1@0..1".parse().unwrap();
        target.apply_fault(2, &rotor.fault).unwrap();
        assert!(target.lift_fault(2));
    }
}
