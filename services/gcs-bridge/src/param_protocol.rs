//! The parameter protocol's state: the list streamed a few values a cycle, one set at a time
//! carried out as a hot-swap of its process, and the explicit save. [`crate::params`] holds the
//! table and the files; the binary carries the swap orders to the supervisor and its answers
//! back.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use mavlink::dialects::common::{
    MavMessage, MavParamError, MavParamType, MavResult, MavSeverity, PARAM_ERROR_DATA,
};
use mavlink::types::CharArray;

use crate::inbound::ParamRequest;
use crate::params::{Params, PARAMS};
use crate::telemetry;

/// PARAM_VALUEs sent per cycle while a list streams: 25 parameters go out in 7 cycles (28 ms at
/// 250 Hz), far within QGroundControl's per-parameter retry time, and a list costs the link a
/// bounded share of each cycle.
const VALUES_PER_CYCLE: usize = 4;

/// A swap that has not answered within this is given up: the old value stays, ns.
const SWAP_TIMEOUT_NS: u64 = 10_000_000_000;

/// A swap the binary is to ask the supervisor for.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapOrder {
    pub request_id: u64,
    pub process: &'static str,
    pub config_dir: PathBuf,
}

#[derive(Debug, Clone)]
struct PendingSet {
    /// Who asked: a refusal goes back to it as PARAM_ERROR.
    from: (u8, u8),
    index: usize,
    value: f64,
    request_id: u64,
    config_dir: PathBuf,
    deadline_ns: u64,
}

/// The parameter protocol of one bridge instance.
pub struct ParamProtocol {
    params: Params,
    /// The stack's own config directory: only a save writes it.
    stack_dir: PathBuf,
    /// Where the config directories of sets go.
    scratch_dir: PathBuf,
    to_send: VecDeque<usize>,
    pending: Option<PendingSet>,
    sets: u32,
    /// Distinguishes this instance's requests from other requesters' (`voliro swap`).
    request_base: u64,
}

impl ParamProtocol {
    pub fn new(params: Params, scratch_dir: &Path, request_base: u64) -> Self {
        Self {
            stack_dir: params.running_dir().to_path_buf(),
            params,
            scratch_dir: scratch_dir.to_path_buf(),
            to_send: VecDeque::new(),
            pending: None,
            sets: 0,
            request_base,
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    /// One request from the ground station `from` (system, component); a set may need a swap.
    pub fn on_request(
        &mut self,
        request: &ParamRequest,
        from: (u8, u8),
        now_ns: u64,
        out: &mut Vec<MavMessage>,
    ) -> Option<SwapOrder> {
        match *request {
            ParamRequest::List => {
                self.to_send = (0..self.params.len()).collect();
                None
            }
            ParamRequest::Read { name, index } => {
                let found = if index >= 0 {
                    usize::try_from(index)
                        .ok()
                        .filter(|&i| i < self.params.len())
                } else {
                    self.params.find(&ParamRequest::name_of(&name))
                };
                match found {
                    Some(i) => out.push(self.params.value_message(i)),
                    None => out.push(param_error(
                        from,
                        &ParamRequest::name_of(&name),
                        index,
                        MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                    )),
                }
                None
            }
            ParamRequest::Set {
                name,
                value,
                param_type,
            } => self.set(
                &ParamRequest::name_of(&name),
                value,
                param_type,
                from,
                now_ns,
                out,
            ),
        }
    }

    fn set(
        &mut self,
        name: &str,
        value: f32,
        param_type: MavParamType,
        from: (u8, u8),
        now_ns: u64,
        out: &mut Vec<MavMessage>,
    ) -> Option<SwapOrder> {
        let Some(index) = self.params.find(name) else {
            out.push(param_error(
                from,
                name,
                -1,
                MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
            ));
            return None;
        };
        // The refusal: PARAM_ERROR (MAVSDK's result), then the value that stays (what older
        // clients wait for), and the reason as a STATUSTEXT.
        let refuse = |this: &Self, out: &mut Vec<MavMessage>, error: MavParamError, why: &str| {
            tracing::warn!(parameter = name, value, %why, "parameter set refused");
            out.push(param_error(from, name, index as i16, error));
            out.push(this.params.value_message(index));
            out.extend(telemetry::status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                why,
            ));
        };
        let value = match self.params.check(index, value, param_type) {
            Ok(v) => v,
            Err(why) => {
                let error = if param_type == MavParamType::MAV_PARAM_TYPE_REAL32 {
                    MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
                } else {
                    MavParamError::MAV_PARAM_ERROR_TYPE_MISMATCH
                };
                refuse(self, out, error, &why);
                return None;
            }
        };
        if let Some(p) = &self.pending {
            // A client's resend of the set in progress: its answer answers both.
            if p.index != index || p.value != value {
                refuse(
                    self,
                    out,
                    MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED,
                    &format!("{name} not set: {} is being set", PARAMS[p.index].name),
                );
            }
            return None;
        }
        if value == self.params.value(index) {
            out.push(self.params.value_message(index));
            return None;
        }
        self.sets += 1;
        let dir = self.scratch_dir.join(format!("set-{}", self.sets));
        let config_dir = match self.params.prepare(index, value, &dir) {
            Ok(d) => d,
            Err(e) => {
                refuse(
                    self,
                    out,
                    MavParamError::MAV_PARAM_ERROR_READ_FAIL,
                    &format!("{name} not set: {e}"),
                );
                return None;
            }
        };
        let request_id = self.request_base + u64::from(self.sets);
        let process = PARAMS[index].process;
        tracing::info!(parameter = name, value, process, config_dir = %config_dir.display(), "parameter set: swapping its process onto the new config");
        self.pending = Some(PendingSet {
            from,
            index,
            value,
            request_id,
            config_dir: config_dir.clone(),
            deadline_ns: now_ns + SWAP_TIMEOUT_NS,
        });
        Some(SwapOrder {
            request_id,
            process,
            config_dir,
        })
    }

    /// The supervisor's answer to a swap this protocol ordered (others are ignored).
    pub fn on_swap_answer(
        &mut self,
        request_id: u64,
        done: bool,
        detail: &str,
        out: &mut Vec<MavMessage>,
    ) {
        let Some(p) = self.pending.take_if(|p| p.request_id == request_id) else {
            return;
        };
        let name = PARAMS[p.index].name;
        if done {
            self.params.adopt(p.index, p.value, &p.config_dir);
            tracing::info!(parameter = name, value = p.value, "parameter in effect");
            out.extend(telemetry::status_text(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("{name} = {} in effect", p.value),
            ));
            out.push(self.params.value_message(p.index));
        } else {
            tracing::warn!(parameter = name, value = p.value, %detail, "parameter not set: the swap was refused");
            out.push(param_error(
                p.from,
                name,
                p.index as i16,
                MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED,
            ));
            out.push(self.params.value_message(p.index));
            out.extend(telemetry::status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("{name} not set: {detail}"),
            ));
        }
    }

    /// Each cycle: the next values of a streaming list, and a swap that never answered.
    pub fn poll(&mut self, now_ns: u64, out: &mut Vec<MavMessage>) {
        for _ in 0..VALUES_PER_CYCLE {
            let Some(i) = self.to_send.pop_front() else {
                break;
            };
            out.push(self.params.value_message(i));
        }
        if let Some(p) = self.pending.take_if(|p| now_ns >= p.deadline_ns) {
            let name = PARAMS[p.index].name;
            tracing::warn!(
                parameter = name,
                "parameter not set: no answer from the supervisor"
            );
            out.push(param_error(
                p.from,
                name,
                p.index as i16,
                MavParamError::MAV_PARAM_ERROR_PERMISSION_DENIED,
            ));
            out.extend(telemetry::status_text(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!(
                    "{name} not set: no answer from the supervisor (is the stack supervised?)"
                ),
            ));
            out.push(self.params.value_message(p.index));
        }
    }

    /// MAV_CMD_PREFLIGHT_STORAGE param1 = 1: the values in effect written to the stack's config
    /// directory. The result, and what to tell the operator.
    pub fn save(&self) -> (MavResult, String) {
        match self.params.save(&self.stack_dir) {
            Ok(names) if names.is_empty() => (
                MavResult::MAV_RESULT_ACCEPTED,
                "parameters saved: nothing had changed".into(),
            ),
            Ok(names) => {
                tracing::info!(?names, dir = %self.stack_dir.display(), "parameters saved");
                (
                    MavResult::MAV_RESULT_ACCEPTED,
                    format!("parameters saved: {}", names.join(", ")),
                )
            }
            Err(e) => {
                tracing::error!(error = %e, "parameters not saved");
                (
                    MavResult::MAV_RESULT_FAILED,
                    format!("parameters not saved: {e}"),
                )
            }
        }
    }
}

/// PARAM_ERROR to `(system, component)` for parameter `name` (`index`, -1 if none).
fn param_error(to: (u8, u8), name: &str, index: i16, error: MavParamError) -> MavMessage {
    MavMessage::PARAM_ERROR(PARAM_ERROR_DATA {
        target_system: to.0,
        target_component: to.1,
        param_id: CharArray::from(name),
        param_index: index,
        error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn protocol(tag: &str) -> (ParamProtocol, PathBuf) {
        let root = std::env::temp_dir().join(format!("voliro-pp-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let stack = root.join("config");
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        // A copy: the save must not write the checkout's config.
        Params::load(&shipped)
            .unwrap()
            .prepare(0, 6.0, &stack)
            .unwrap();
        let params = Params::load(&stack).unwrap();
        (
            ParamProtocol::new(params, &root.join("sets"), 1 << 40),
            stack,
        )
    }

    fn name(s: &str) -> [u8; 16] {
        let mut n = [0; 16];
        n[..s.len()].copy_from_slice(s.as_bytes());
        n
    }

    fn values(out: &[MavMessage]) -> Vec<(String, f32)> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_VALUE(v) => {
                    Some((v.param_id.to_str().unwrap().to_string(), v.param_value))
                }
                _ => None,
            })
            .collect()
    }

    fn errors(out: &[MavMessage]) -> Vec<MavParamError> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_ERROR(e) => Some(e.error),
                _ => None,
            })
            .collect()
    }

    fn set(
        p: &mut ParamProtocol,
        n: &str,
        value: f32,
        out: &mut Vec<MavMessage>,
    ) -> Option<SwapOrder> {
        let request = ParamRequest::Set {
            name: name(n),
            value,
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        };
        p.on_request(&request, (255, 190), 0, out)
    }

    #[test]
    fn the_list_streams_every_value_a_few_a_cycle() {
        let (mut p, _) = protocol("list");
        let mut out = Vec::new();
        assert_eq!(
            p.on_request(&ParamRequest::List, (255, 190), 0, &mut out),
            None
        );
        let mut cycles = 0;
        while values(&out).len() < PARAMS.len() {
            let before = out.len();
            p.poll(0, &mut out);
            assert!(out.len() - before <= VALUES_PER_CYCLE);
            cycles += 1;
            assert!(cycles < 100);
        }
        let names: Vec<String> = values(&out).into_iter().map(|(n, _)| n).collect();
        let all: Vec<String> = PARAMS.iter().map(|s| s.name.to_string()).collect();
        assert_eq!(names, all);
    }

    #[test]
    fn a_set_is_a_swap_in_effect_only_once_done_and_a_refused_swap_keeps_the_value() {
        let (mut p, stack) = protocol("set");
        let mut out = Vec::new();
        // Out of range: refused at once, with PARAM_ERROR and the value that stays.
        assert_eq!(set(&mut p, "PC_KP_X", 99.0, &mut out), None);
        assert_eq!(values(&out), vec![("PC_KP_X".to_string(), 6.0)]);
        assert_eq!(
            errors(&out),
            vec![MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE]
        );
        out.clear();
        let order = set(&mut p, "PC_KP_X", 7.0, &mut out).expect("a swap");
        assert_eq!(order.process, "position-control");
        assert!(out.is_empty(), "no answer before the swap: {out:?}");
        // The client's resend: no second swap; another set meanwhile is refused.
        assert_eq!(set(&mut p, "PC_KP_X", 7.0, &mut out), None);
        assert!(out.is_empty());
        assert_eq!(set(&mut p, "AC_KRATE_X", 30.0, &mut out), None);
        assert_eq!(values(&out), vec![("AC_KRATE_X".to_string(), 25.0)]);
        out.clear();
        // Someone else's answer changes nothing; ours puts the value in effect.
        p.on_swap_answer(order.request_id + 7, true, "", &mut out);
        assert!(out.is_empty());
        p.on_swap_answer(order.request_id, true, "", &mut out);
        assert_eq!(values(&out), vec![("PC_KP_X".to_string(), 7.0)]);
        assert_eq!(p.params().running_dir(), order.config_dir);
        // The next set builds on the running config; its swap refused, the value stays.
        out.clear();
        let order = set(&mut p, "PC_KD_X", 5.0, &mut out).unwrap();
        assert_eq!(Params::load(&order.config_dir).unwrap().value(0), 7.0);
        p.on_swap_answer(order.request_id, false, "not ready within 5 s", &mut out);
        assert_eq!(values(&out), vec![("PC_KD_X".to_string(), 4.5)]);
        // Only the save writes the stack's config: the one value in effect.
        assert_eq!(Params::load(&stack).unwrap().value(0), 6.0);
        let (result, text) = p.save();
        assert_eq!(result, MavResult::MAV_RESULT_ACCEPTED, "{text}");
        assert!(
            text.contains("PC_KP_X") && !text.contains("PC_KD_X"),
            "{text}"
        );
        assert_eq!(Params::load(&stack).unwrap().value(0), 7.0);
    }

    #[test]
    fn a_swap_that_never_answers_is_given_up_and_reads_find_by_name_or_index() {
        let (mut p, _) = protocol("timeout");
        let mut out = Vec::new();
        let _order = set(&mut p, "CM_RTL_SPD", 0.7, &mut out).unwrap();
        p.poll(SWAP_TIMEOUT_NS - 1, &mut out);
        assert!(values(&out).is_empty());
        p.poll(SWAP_TIMEOUT_NS, &mut out);
        assert_eq!(values(&out), vec![("CM_RTL_SPD".to_string(), 0.5)]);
        out.clear();
        let by_name = ParamRequest::Read {
            name: name("AC_KATT_Z"),
            index: -1,
        };
        p.on_request(&by_name, (255, 190), 0, &mut out);
        let by_index = ParamRequest::Read {
            name: [0; 16],
            index: 2,
        };
        p.on_request(&by_index, (255, 190), 0, &mut out);
        assert_eq!(
            values(&out),
            vec![("AC_KATT_Z".to_string(), 4.0), ("PC_KP_Z".to_string(), 8.0)]
        );
    }
}
