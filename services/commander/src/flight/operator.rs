//! The operator's commands: the one path by which the ground station (through the gcs-bridge)
//! and the command line (`voliro arm`, `takeoff`, `hold`, `land`, `disarm`, `kill`) change
//! what the vehicle does. Every command is answered, Accepted or Denied, with its reason.
//!
//! Nothing here may drop the vehicle: a disarm is refused in the air, and the emergency stop
//! (`Kill`) stops the rotors in the air only when forced.

use voliro_runtime::prelude::interfaces::{GcsCommandKind, GcsCommandResult};

use super::{
    level_attitude, prearm::ArmSource, Cause, EstimateView, Flight, Observation, Phase, Pose,
    Transition,
};

/// One command, as the commander takes it from `gcs/command`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatorCommand {
    pub kind: GcsCommandKind,
    /// `Takeoff`: the height above where the vehicle armed, m.
    pub altitude_m: f64,
    /// `Kill`: stop the rotors in the air too.
    pub force: bool,
}

impl OperatorCommand {
    pub fn new(kind: GcsCommandKind) -> Self {
        Self {
            kind,
            altitude_m: 0.0,
            force: false,
        }
    }
}

/// The answer to one command.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    pub result: GcsCommandResult,
    /// What was done, or why not.
    pub reason: String,
}

fn accepted(reason: impl Into<String>) -> Answer {
    Answer {
        result: GcsCommandResult::Accepted,
        reason: reason.into(),
    }
}

fn denied(reason: impl Into<String>) -> Answer {
    Answer {
        result: GcsCommandResult::Denied,
        reason: reason.into(),
    }
}

impl Flight {
    /// The operator's `command` at `now_ns`, with `seen` the cycle's view (the estimate the
    /// pre-arm checks judge): the answer, and the transitions it made.
    pub fn command(
        &mut self,
        now_ns: u64,
        command: &OperatorCommand,
        seen: &Observation,
    ) -> (Answer, Vec<Transition>) {
        let (estimate, quality) = self.judge_estimate(now_ns, seen.estimate.as_ref());
        let phase = self.state.phase;
        let in_air = self.state.in_air;
        let mut transitions = Vec::new();
        let arm_check = |f: &Self| {
            f.prearm_check(
                ArmSource::Operator,
                now_ns,
                estimate.as_ref(),
                quality,
                seen,
            )
            .map(|()| estimate.expect("the checks passed on an estimate"))
        };
        let answer = match command.kind {
            GcsCommandKind::Arm if self.state.armed => accepted("already armed"),
            GcsCommandKind::Arm => match arm_check(self) {
                Ok(e) => {
                    transitions.push(self.arm(
                        now_ns,
                        &e,
                        Phase::Mission,
                        "armed by the operator: the mission clock starts".into(),
                    ));
                    accepted("armed: the mission starts")
                }
                Err(reason) => denied(format!("arm refused: {reason}")),
            },
            GcsCommandKind::Disarm if in_air => {
                denied("disarm refused: in the air (land, or kill with force to stop the rotors)")
            }
            GcsCommandKind::Disarm if phase == Phase::Disarmed => accepted("already disarmed"),
            GcsCommandKind::Disarm => {
                transitions.push(self.disarm(
                    now_ns,
                    Cause::Commanded,
                    "disarmed by the operator".into(),
                ));
                accepted("disarmed")
            }
            GcsCommandKind::Hold | GcsCommandKind::OffboardStop => match phase {
                Phase::Mission | Phase::Offboard | Phase::Takeoff | Phase::Return => {
                    transitions.push(self.hold(
                        now_ns,
                        Cause::Commanded,
                        format!("{:?} from the operator", command.kind),
                    ));
                    accepted("holding")
                }
                Phase::Hold => accepted("already holding"),
                Phase::Land => denied("hold refused: landing (take off to leave the landing)"),
                Phase::Disarmed => denied("hold refused: disarmed"),
            },
            GcsCommandKind::Land => match phase {
                Phase::Land => accepted("already landing"),
                Phase::Mission | Phase::Hold | Phase::Offboard | Phase::Takeoff | Phase::Return
                    if in_air =>
                {
                    transitions.push(self.land(
                        now_ns,
                        Cause::Commanded,
                        "landing on the operator's command".into(),
                    ));
                    accepted("landing")
                }
                Phase::Disarmed => denied("land refused: disarmed"),
                _ => denied("land refused: on the ground (disarm instead)"),
            },
            GcsCommandKind::OffboardStart => {
                self.start_offboard(now_ns, estimate.as_ref(), &mut transitions)
            }
            GcsCommandKind::Takeoff => {
                self.take_off(now_ns, command.altitude_m, arm_check, &mut transitions)
            }
            GcsCommandKind::Kill => self.kill(now_ns, command.force, &mut transitions),
            GcsCommandKind::ReturnToLaunch => self.return_to_launch(now_ns, &mut transitions),
            GcsCommandKind::None => denied("no command"),
        };
        (answer, transitions)
    }

    fn start_offboard(
        &mut self,
        now_ns: u64,
        estimate: Option<&EstimateView>,
        transitions: &mut Vec<Transition>,
    ) -> Answer {
        let phase = self.state.phase;
        let usable = estimate.is_some_and(|e| e.quality == super::EstimateQuality::Usable);
        let fresh = self.offboard.as_ref().is_some_and(|o| o.fresh(now_ns));
        let refusal = if !self.state.in_air {
            Some("not in the air")
        } else if !usable {
            Some("the estimate is not usable")
        } else if !matches!(
            phase,
            Phase::Mission | Phase::Hold | Phase::Offboard | Phase::Takeoff | Phase::Return
        ) {
            Some("landing or disarmed")
        } else if !fresh {
            Some("no fresh offboard setpoint")
        } else {
            None
        };
        if let Some(why) = refusal {
            return denied(format!("offboard refused: {why}"));
        }
        if phase != Phase::Offboard {
            let from = self.sample(now_ns);
            if phase == Phase::Mission {
                self.state.held_mission_s = self.mission_time_s(now_ns);
            }
            if let Some(o) = self.offboard.as_mut() {
                o.start(now_ns, &from);
            }
            self.operator_flown = true;
            transitions.push(self.enter(
                now_ns,
                Phase::Offboard,
                Cause::None,
                "offboard: flying the ground station's setpoints".into(),
            ));
        }
        accepted("offboard")
    }

    /// Arms if need be (the pre-arm checks apply) and climbs to `altitude_m` above where the
    /// vehicle armed; from a hold, a mission or offboard it climbs (or descends) there.
    fn take_off(
        &mut self,
        now_ns: u64,
        altitude_m: f64,
        arm_check: impl Fn(&Self) -> Result<EstimateView, String>,
        transitions: &mut Vec<Transition>,
    ) -> Answer {
        let (min_m, max_m) = (
            self.config.liftoff_height_m,
            self.config.takeoff_max_altitude_m,
        );
        if !(altitude_m.is_finite() && altitude_m > min_m && altitude_m <= max_m) {
            return denied(format!(
                "take-off refused: {altitude_m} m is not a height between {min_m} m (exclusive) and {max_m} m"
            ));
        }
        let start = match self.state.phase {
            Phase::Disarmed => match arm_check(self) {
                Ok(e) => {
                    transitions.push(self.arm(
                        now_ns,
                        &e,
                        Phase::Takeoff,
                        "armed by the operator for a take-off".into(),
                    ));
                    Pose {
                        position_m: e.position_m,
                        attitude: level_attitude(&e.attitude),
                    }
                }
                Err(reason) => return denied(format!("take-off refused: {reason}")),
            },
            Phase::Land => return denied("take-off refused: landing (hold first)"),
            Phase::Mission | Phase::Hold | Phase::Offboard | Phase::Takeoff | Phase::Return => {
                let pose = self.current_pose(now_ns);
                if self.state.phase == Phase::Mission {
                    self.state.held_mission_s = self.mission_time_s(now_ns);
                }
                self.leave_offboard();
                transitions.push(self.enter(
                    now_ns,
                    Phase::Takeoff,
                    Cause::Commanded,
                    format!("climbing to {altitude_m} m on the operator's command"),
                ));
                pose
            }
        };
        self.state.pose = start;
        self.state.phase_start_ns = now_ns;
        self.state.takeoff_target_z_m = self.state.armed_position_m.z - altitude_m;
        self.operator_flown = true;
        accepted(format!("taking off to {altitude_m} m"))
    }

    /// Back at the present height to above where the vehicle armed, then a landing there.
    fn return_to_launch(&mut self, now_ns: u64, transitions: &mut Vec<Transition>) -> Answer {
        match self.state.phase {
            Phase::Return => return accepted("already returning"),
            Phase::Land => return denied("return refused: landing (hold first)"),
            Phase::Disarmed => return denied("return refused: disarmed"),
            Phase::Mission | Phase::Hold | Phase::Offboard | Phase::Takeoff => {}
        }
        if !self.state.in_air {
            return denied("return refused: on the ground (disarm instead)");
        }
        let pose = self.current_pose(now_ns);
        if self.state.phase == Phase::Mission {
            self.state.held_mission_s = self.mission_time_s(now_ns);
        }
        self.leave_offboard();
        let home = self.state.armed_position_m;
        let distance_m = (self.return_target(&pose) - pose.position_m).norm();
        transitions.push(self.enter(
            now_ns,
            Phase::Return,
            Cause::Commanded,
            format!(
                "returning {distance_m:.2} m to above where it armed ({:.2}, {:.2}), then landing",
                home.x, home.y
            ),
        ));
        self.state.pose = pose;
        self.state.phase_start_ns = now_ns;
        self.operator_flown = true;
        accepted(format!("returning {distance_m:.2} m, then landing"))
    }

    /// The emergency stop: on the ground a disarm; in the air only with `force`.
    fn kill(&mut self, now_ns: u64, force: bool, transitions: &mut Vec<Transition>) -> Answer {
        if !self.state.armed {
            return accepted("already disarmed");
        }
        if self.state.in_air && !force {
            return denied(
                "kill refused: in the air the emergency stop needs force (the vehicle falls)",
            );
        }
        let why = if self.state.in_air {
            tracing::error!(
                "EMERGENCY STOP IN THE AIR on the operator's forced kill: the rotors stop"
            );
            "emergency stop in the air (forced): the rotors stop"
        } else {
            "emergency stop on the ground: disarmed"
        };
        transitions.push(self.disarm(now_ns, Cause::Killed, why.into()));
        accepted(why)
    }
}
