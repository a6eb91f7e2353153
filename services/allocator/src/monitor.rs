//! Actuator-fault detection: which rotors and tilts the allocation may still use.
//!
//! **A failed rotor.** A healthy motor follows its command as a first-order lag,
//! `n_dot = (n_cmd − n) / tau` (`tau_up` rising, `tau_down` falling: vehicle.toml). Allow its
//! time constants to be off by the factor K (`actuator_lag_tolerance_factor`): then the slowest
//! speed a healthy rotor can have is the floor `n_floor`, propagated from the commands actually
//! sent with the slowest rise (`K tau_up`) and the fastest fall (`tau_down / K`):
//!
//!   n_floor ← c + (n_floor − c) exp(−dt / (K tau_up))   if c ≥ n_floor,
//!   n_floor ← c + (n_floor − c) exp(−dt K / tau_down)   otherwise.
//!
//! A measured speed below `(1 − rotor_speed_tolerance_fraction) n_floor` is more than any
//! healthy motor's lag explains; the fraction covers the measurement (ESC telemetry
//! resolution, steady-state error of the ESC's speed loop), not the dynamics. One such sample
//! is not enough: the deficit must last one `tau_down`, the motor's own time constant, so that
//! a telemetry glitch of a few samples is not a failure while a motor that has stopped (which
//! coasts down with `tau_down`: it is found about 3 ms + 25 ms after it stops at hover) is. A
//! rotor is judged only while its floor is above the speed of `min_thrust_for_tilt_n`: a rotor
//! commanded (about) zero cannot show that it fails. Each speed is judged against the floor of
//! the cycle it was measured in (ESC telemetry is late), kept for the last
//! [`FLOOR_HISTORY`] cycles; an older measurement is not judged. A failed rotor is latched for
//! the flight (handed over on restart and swap): it is commanded 0 and the allocation is
//! re-solved with the other five, which still span all six degrees of freedom (ten inputs).
//! Re-admitting it would need a spin-up test in flight, and a rotor that comes and goes would
//! make the allocation flap.
//!
//! **A stuck or faulted tilt.** Three signs, per drive:
//! - its angle is unknown (a non-finite reading, one beyond the travel plus
//!   `measured_tilt_margin_rad`, or a drive that reports it needs homing): the rotor is
//!   allocated without (speed 0), as a failed one;
//! - a fault flag of its driver, or a reading older than `max_tilt_reading_age_s`: the shaft
//!   is where it was last read (the drive holds its last target, a disabled one is held by its
//!   gear), so the rotor is treated as fixed at that angle and its speed is still used. Once
//!   the drive is healthy again for `tilt_readmit_s`, it is used again (the hold-off keeps an
//!   intermittent drive from flapping);
//! - it does not follow its command: a healthy drive (a position loop of gain k_p into a
//!   velocity loop limited to the rate r) closes its distance to the command at least at
//!   `min(r, k_p d) / K`. The bound B on that distance grows with every change of the command
//!   and shrinks at that rate, never below `tilt_tracking_tolerance_rad`; once the drive has
//!   settled (within that tolerance) B starts afresh, with room for its momentum (r times its
//!   velocity time constant). A drive farther from its command than B (plus r times its
//!   reading's age) for one tilt time constant is stuck. Latched, and fixed at its measured
//!   angle. A stuck drive is thus found once its command moves away from it by more than the
//!   tolerance: one that sticks where it is wanted does no harm until then.
//!
//! The whole allocation is never refused for one drive.

use voliro_vehicle::{VehicleParams, ROTOR_COUNT_USIZE as N};

use crate::allocator::Availability;
use crate::config::AllocatorConfig;

/// Cycles of the speed floor kept for late measurements.
pub const FLOOR_HISTORY: usize = 64;
/// "No stamp".
pub const NONE_NS: u64 = u64::MAX;

/// What a tilt drive's driver says about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveReport {
    /// Answering and enabled (or no driver: the simulator's reading).
    Ok,
    /// Faulted, with the shaft where it was last read: the name of the fault.
    Faulted(&'static str),
    /// Its counts no longer say where the shaft is: the name of the fault.
    PositionUnknown(&'static str),
}

/// Measured rotor speeds and when they were measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorSpeeds {
    pub speed_rad_s: [f64; N],
    pub stamp_ns: u64,
}

/// The tilt readings, each with its stamp and its driver's report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltReadings {
    pub tilt_rad: [f64; N],
    pub read_stamp_ns: [u64; N],
    pub report: [DriveReport; N],
}

/// Everything the detection keeps between cycles (the allocator's handover state holds it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonitorState {
    pub cycle_ns: u64,
    pub previous_tilt_rad: [f64; N],
    pub has_previous_tilt: bool,
    pub failed_rotor_mask: u32,
    pub stuck_tilt_mask: u32,
    pub held_tilt_mask: u32,
    pub lost_tilt_mask: u32,
    pub speed_floor_rad_s: [f64; N],
    pub speed_deficit_since_ns: [u64; N],
    pub speed_judged_stamp_ns: u64,
    pub floor_history_rad_s: [[f64; N]; FLOOR_HISTORY],
    pub floor_history_stamp_ns: [u64; FLOOR_HISTORY],
    pub floor_head: usize,
    pub tilt_lag_bound_rad: [f64; N],
    pub tilt_off_since_ns: [u64; N],
    pub tilt_clear_since_ns: [u64; N],
}

impl Default for MonitorState {
    fn default() -> Self {
        Self {
            cycle_ns: NONE_NS,
            previous_tilt_rad: [0.0; N],
            has_previous_tilt: false,
            failed_rotor_mask: 0,
            stuck_tilt_mask: 0,
            held_tilt_mask: 0,
            lost_tilt_mask: 0,
            speed_floor_rad_s: [0.0; N],
            speed_deficit_since_ns: [NONE_NS; N],
            speed_judged_stamp_ns: NONE_NS,
            floor_history_rad_s: [[0.0; N]; FLOOR_HISTORY],
            floor_history_stamp_ns: [NONE_NS; FLOOR_HISTORY],
            floor_head: 0,
            tilt_lag_bound_rad: [0.0; N],
            tilt_off_since_ns: [NONE_NS; N],
            tilt_clear_since_ns: [NONE_NS; N],
        }
    }
}

/// The figures the rules are built from (vehicle.toml and allocator.toml).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Limits {
    tau_up_s: f64,
    tau_down_s: f64,
    lag_factor: f64,
    speed_tolerance_fraction: f64,
    /// Below this floor a rotor is not judged: the speed of `min_thrust_for_tilt_n`, rad/s.
    judge_min_speed_rad_s: f64,
    tilt_tolerance_rad: f64,
    tilt_rate_limit_rad_s: f64,
    tilt_gain_per_s: f64,
    tilt_time_constant_s: f64,
    reading_limit_rad: f64,
    max_reading_age_ns: u64,
    readmit_ns: u64,
}

/// The detection: call [`Monitor::observe`] once per cycle, before allocating.
#[derive(Debug, Clone)]
pub struct Monitor {
    limits: Limits,
    state: MonitorState,
}

fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

impl Monitor {
    /// Both configurations must have passed their validation.
    pub fn new(params: &VehicleParams, config: &AllocatorConfig) -> Self {
        let judge_min_speed_rad_s =
            (config.min_thrust_for_tilt_n / params.thrust_coefficient_n_s2_per_rad2).sqrt();
        Self {
            limits: Limits {
                tau_up_s: params.rotor_time_constant_up_s,
                tau_down_s: params.rotor_time_constant_down_s,
                lag_factor: config.actuator_lag_tolerance_factor,
                speed_tolerance_fraction: config.rotor_speed_tolerance_fraction,
                judge_min_speed_rad_s,
                tilt_tolerance_rad: config.tilt_tracking_tolerance_rad,
                tilt_rate_limit_rad_s: params.max_tilt_rate_rad_s,
                tilt_gain_per_s: params.tilt_position_gain_per_s,
                tilt_time_constant_s: params.tilt_time_constant_s,
                reading_limit_rad: params.tilt_travel_rad + config.measured_tilt_margin_rad,
                max_reading_age_ns: secs_to_ns(config.max_tilt_reading_age_s),
                readmit_ns: secs_to_ns(config.tilt_readmit_s),
            },
            state: MonitorState::default(),
        }
    }

    pub fn state(&self) -> &MonitorState {
        &self.state
    }

    pub fn restore(&mut self, state: &MonitorState) {
        self.state = *state;
        self.state.floor_head %= FLOOR_HISTORY;
    }

    /// Rotors the allocation goes without: failed, or their tilt's angle unknown.
    pub fn excluded_mask(&self) -> u32 {
        self.state.failed_rotor_mask | self.state.lost_tilt_mask
    }

    /// Tilts treated as fixed at their reading.
    pub fn fixed_mask(&self) -> u32 {
        (self.state.stuck_tilt_mask | self.state.held_tilt_mask) & !self.excluded_mask()
    }

    /// What the allocator works around, for the health report ("rotor 1 failed", ...).
    pub fn degraded_reason(&self) -> Option<String> {
        let s = &self.state;
        let mut parts = Vec::new();
        let list = |mask: u32| {
            (0..N)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i| (i + 1).to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        if s.failed_rotor_mask != 0 {
            parts.push(format!("rotor {} failed", list(s.failed_rotor_mask)));
        }
        if s.lost_tilt_mask != 0 {
            parts.push(format!("tilt {} lost", list(s.lost_tilt_mask)));
        }
        let fixed = self.fixed_mask();
        if fixed != 0 {
            parts.push(format!("tilt {} fixed", list(fixed)));
        }
        (!parts.is_empty()).then(|| parts.join(", "))
    }

    /// Judges this cycle's measurements, given the command sent last (`None` before any), and
    /// says what the allocation may use.
    pub fn observe(
        &mut self,
        cycle_ns: u64,
        speeds: Option<&RotorSpeeds>,
        tilts: &TiltReadings,
        last_command: Option<&([f64; N], [f64; N])>,
    ) -> Availability {
        let dt_s = if self.state.cycle_ns == NONE_NS {
            0.0
        } else {
            // A cycle that is not newer (a repeated stamp) advances nothing.
            cycle_ns.saturating_sub(self.state.cycle_ns) as f64 * 1e-9
        };
        self.propagate_floor(cycle_ns, dt_s, last_command.map(|c| &c.0));
        if let Some(speeds) = speeds {
            self.judge_speeds(cycle_ns, speeds);
        }
        self.judge_tilts(cycle_ns, dt_s, tilts, last_command.map(|c| &c.1));
        self.state.has_previous_tilt = last_command.is_some();
        if let Some((_, tilt)) = last_command {
            self.state.previous_tilt_rad = *tilt;
        }
        if self.state.cycle_ns == NONE_NS || cycle_ns > self.state.cycle_ns {
            self.state.cycle_ns = cycle_ns;
        }
        let excluded_mask = self.excluded_mask();
        let fixed_mask = self.fixed_mask();
        let fixed_tilt_rad: [f64; N] = std::array::from_fn(|i| {
            if fixed_mask & (1 << i) != 0 {
                tilts.tilt_rad[i]
            } else {
                0.0
            }
        });
        Availability {
            excluded_mask,
            fixed_mask,
            fixed_tilt_rad,
        }
    }

    fn propagate_floor(&mut self, cycle_ns: u64, dt_s: f64, command: Option<&[f64; N]>) {
        let l = self.limits;
        let s = &mut self.state;
        for i in 0..N {
            let c = command.map_or(0.0, |c| c[i]);
            let floor = s.speed_floor_rad_s[i];
            let time_constant_s = if c >= floor {
                l.lag_factor * l.tau_up_s
            } else {
                l.tau_down_s / l.lag_factor
            };
            s.speed_floor_rad_s[i] = c + (floor - c) * (-dt_s / time_constant_s).exp();
        }
        let head = s.floor_head % FLOOR_HISTORY;
        s.floor_history_rad_s[head] = s.speed_floor_rad_s;
        s.floor_history_stamp_ns[head] = cycle_ns;
        s.floor_head = (head + 1) % FLOOR_HISTORY;
    }

    /// The floor of the newest kept cycle at or before `stamp_ns`.
    fn floor_at(&self, stamp_ns: u64) -> Option<[f64; N]> {
        let s = &self.state;
        (0..FLOOR_HISTORY)
            .filter(|&k| s.floor_history_stamp_ns[k] != NONE_NS)
            .filter(|&k| s.floor_history_stamp_ns[k] <= stamp_ns)
            .max_by_key(|&k| s.floor_history_stamp_ns[k])
            .map(|k| s.floor_history_rad_s[k])
    }

    fn judge_speeds(&mut self, cycle_ns: u64, speeds: &RotorSpeeds) {
        let s = &self.state;
        if s.speed_judged_stamp_ns != NONE_NS && speeds.stamp_ns <= s.speed_judged_stamp_ns {
            return; // judged already
        }
        let Some(floor) = self.floor_at(speeds.stamp_ns) else {
            tracing::debug!(
                cycle_ns,
                measured_stamp_ns = speeds.stamp_ns,
                "rotor speeds older than the kept floor: not judged"
            );
            return;
        };
        let l = self.limits;
        let confirm_ns = secs_to_ns(l.tau_down_s);
        let s = &mut self.state;
        s.speed_judged_stamp_ns = speeds.stamp_ns;
        for (i, &floor_i) in floor.iter().enumerate() {
            if s.failed_rotor_mask & (1 << i) != 0 {
                continue;
            }
            let n = speeds.speed_rad_s[i];
            if !n.is_finite() || n < 0.0 {
                tracing::warn!(
                    cycle_ns,
                    rotor = i + 1,
                    measured_rad_s = n,
                    "implausible rotor speed reading: not judged"
                );
                s.speed_deficit_since_ns[i] = NONE_NS;
                continue;
            }
            if floor_i < l.judge_min_speed_rad_s
                || n >= (1.0 - l.speed_tolerance_fraction) * floor_i
            {
                s.speed_deficit_since_ns[i] = NONE_NS;
                continue;
            }
            if s.speed_deficit_since_ns[i] == NONE_NS {
                s.speed_deficit_since_ns[i] = speeds.stamp_ns;
            }
            let lasted_ns = speeds.stamp_ns.saturating_sub(s.speed_deficit_since_ns[i]);
            if lasted_ns >= confirm_ns {
                s.failed_rotor_mask |= 1 << i;
                tracing::error!(
                    cycle_ns,
                    rotor = i + 1,
                    measured_rad_s = n,
                    floor_rad_s = floor_i,
                    below_floor_since_ns = s.speed_deficit_since_ns[i],
                    "rotor failed: its speed stayed below what a healthy motor can lag for one \
                     time constant; allocating with the other five"
                );
            }
        }
    }

    fn judge_tilts(
        &mut self,
        cycle_ns: u64,
        dt_s: f64,
        tilts: &TiltReadings,
        command: Option<&[f64; N]>,
    ) {
        let l = self.limits;
        let confirm_ns = secs_to_ns(l.tilt_time_constant_s);
        let s = &mut self.state;
        for i in 0..N {
            let bit = 1 << i;
            let a = tilts.tilt_rad[i];
            let age_ns = cycle_ns.saturating_sub(tilts.read_stamp_ns[i]);
            let lost = match tilts.report[i] {
                DriveReport::PositionUnknown(why) => Some(why),
                _ if !a.is_finite() => Some("non-finite reading"),
                _ if a.abs() > l.reading_limit_rad => Some("reading beyond the travel"),
                _ => None,
            };
            let held = match tilts.report[i] {
                DriveReport::Faulted(why) => Some(why),
                _ if age_ns > l.max_reading_age_ns => Some("stale reading"),
                _ => None,
            };
            if let Some(why) = lost {
                if s.lost_tilt_mask & bit == 0 {
                    tracing::error!(
                        cycle_ns,
                        tilt = i + 1,
                        reading_rad = a,
                        reason = why,
                        "tilt angle unknown: allocating without its rotor"
                    );
                }
                s.lost_tilt_mask |= bit;
                s.tilt_clear_since_ns[i] = NONE_NS;
            } else if let Some(why) = held {
                if s.held_tilt_mask & bit == 0 && s.stuck_tilt_mask & bit == 0 {
                    tracing::warn!(
                        cycle_ns,
                        tilt = i + 1,
                        reading_rad = a,
                        reading_age_ns = age_ns,
                        reason = why,
                        "tilt drive faulted: its rotor is allocated as fixed at its reading"
                    );
                }
                s.held_tilt_mask |= bit;
                s.tilt_clear_since_ns[i] = NONE_NS;
            } else if (s.lost_tilt_mask | s.held_tilt_mask) & bit != 0 {
                if s.tilt_clear_since_ns[i] == NONE_NS {
                    s.tilt_clear_since_ns[i] = cycle_ns;
                }
                if cycle_ns.saturating_sub(s.tilt_clear_since_ns[i]) >= l.readmit_ns {
                    s.lost_tilt_mask &= !bit;
                    s.held_tilt_mask &= !bit;
                    s.tilt_clear_since_ns[i] = NONE_NS;
                    tracing::info!(
                        cycle_ns,
                        tilt = i + 1,
                        reading_rad = a,
                        "tilt drive healthy again: used again"
                    );
                }
            }

            // Tracking: only a drive that is otherwise healthy and in use, with a command.
            let tracked = lost.is_none()
                && held.is_none()
                && (s.lost_tilt_mask | s.held_tilt_mask | s.stuck_tilt_mask) & bit == 0;
            let (Some(command), true) = (command, tracked) else {
                s.tilt_off_since_ns[i] = NONE_NS;
                s.tilt_lag_bound_rad[i] = l.tilt_tolerance_rad;
                continue;
            };
            let distance = (command[i] - a).abs();
            if !s.has_previous_tilt {
                // The first command: the drive starts wherever it is.
                s.tilt_lag_bound_rad[i] = distance.max(l.tilt_tolerance_rad);
                continue;
            }
            let grown = s.tilt_lag_bound_rad[i] + (command[i] - s.previous_tilt_rad[i]).abs();
            let proportional = grown * (-l.tilt_gain_per_s * dt_s / l.lag_factor).exp();
            let rate_limited = grown - l.tilt_rate_limit_rad_s / l.lag_factor * dt_s;
            s.tilt_lag_bound_rad[i] = proportional.max(rate_limited).max(l.tilt_tolerance_rad);
            let allowed = s.tilt_lag_bound_rad[i] + l.tilt_rate_limit_rad_s * age_ns as f64 * 1e-9;
            if distance <= allowed {
                s.tilt_off_since_ns[i] = NONE_NS;
                if distance <= l.tilt_tolerance_rad {
                    // Settled: from here the bound starts afresh (the triangle inequality
                    // above only ever grows it while the command comes and goes), with room
                    // for the drive's momentum: at its rate limit it runs on for about one
                    // velocity time constant.
                    s.tilt_lag_bound_rad[i] =
                        l.tilt_tolerance_rad + l.tilt_rate_limit_rad_s * l.tilt_time_constant_s;
                }
                continue;
            }
            if s.tilt_off_since_ns[i] == NONE_NS {
                s.tilt_off_since_ns[i] = cycle_ns;
            }
            if cycle_ns.saturating_sub(s.tilt_off_since_ns[i]) >= confirm_ns {
                s.stuck_tilt_mask |= bit;
                tracing::error!(
                    cycle_ns,
                    tilt = i + 1,
                    reading_rad = a,
                    command_rad = command[i],
                    bound_rad = allowed,
                    off_since_ns = s.tilt_off_since_ns[i],
                    "tilt stuck: farther from its command than a healthy drive can lag for one \
                     time constant; its rotor is allocated as fixed at its reading"
                );
            }
        }
    }
}
