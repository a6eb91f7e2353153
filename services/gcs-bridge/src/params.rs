//! The parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, PARAM_VALUE) over
//! the tunable part of the config: the controllers' gains, the commander's speeds and failsafe
//! times, and the geofence.
//!
//! A parameter is a number in one config file of a hot-swappable process. Its value is what the
//! config the stack runs on says; nothing else holds it. A PARAM_SET inside its range makes a new
//! config directory (a copy of the running one with that one number changed) and asks the
//! supervisor to hot-swap the owning process onto it: the new instance takes over bumplessly at
//! a cycle boundary, as any swap does, and the value is in effect once the swap is done (the
//! PARAM_VALUE echo says so). A value outside its range, or a swap the supervisor refuses, is
//! answered with the value that stays, and the reason as a STATUSTEXT. The running config is
//! written back to the stack's own config directory only on an explicit save
//! (MAV_CMD_PREFLIGHT_STORAGE, param1 = 1), comments and layout kept.
//!
//! The ranges are the envelope in which each loop stays what it was designed as, not the
//! process's own validation (which is wider): the position loop's natural frequency √kp stays
//! below the attitude loop's gain (6 /s), the attitude gain at most half the rate gain
//! (25 /s), the rate gain far below the 1 kHz cycle's Nyquist rate.

use std::path::{Path, PathBuf};

use mavlink::dialects::common::{MavMessage, MavParamType, PARAM_VALUE_DATA};
use mavlink::types::CharArray;
use voliro_runtime::config::copy_dir;

/// One parameter: its MAVLink name (at most 16 characters), where it lives, and its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    pub name: &'static str,
    /// The process whose config it is, and which a set swaps.
    pub process: &'static str,
    /// The file, relative to the config directory.
    pub file: &'static str,
    /// The table (None: the top level) and the key in it.
    pub table: Option<&'static str>,
    pub key: &'static str,
    /// For an array: the element.
    pub element: Option<usize>,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
}

const fn gain(
    name: &'static str,
    (process, file): (&'static str, &'static str),
    key: &'static str,
    element: usize,
    (min, max): (f64, f64),
    unit: &'static str,
) -> ParamSpec {
    ParamSpec {
        name,
        process,
        file,
        table: None,
        key,
        element: Some(element),
        min,
        max,
        unit,
    }
}

const fn commander(
    name: &'static str,
    table: &'static str,
    key: &'static str,
    element: Option<usize>,
    (min, max): (f64, f64),
    unit: &'static str,
) -> ParamSpec {
    ParamSpec {
        name,
        process: "commander",
        file: "commander.toml",
        table: Some(table),
        key,
        element,
        min,
        max,
        unit,
    }
}

const PC: (&str, &str) = ("position-control", "position-control.toml");
const AC: (&str, &str) = ("attitude-control", "attitude-control.toml");
/// Position loop: √kp from 1 to 4.5 rad/s, under the attitude loop's 6 /s.
const KP: (f64, f64) = (1.0, 20.0);
/// Damping from kd / (2√kp): 0.3 to 3 over KP's span.
const KD: (f64, f64) = (1.0, 12.0);
const KI: (f64, f64) = (0.0, 8.0);
/// Attitude gain: at most half the shipped rate gain (25 /s), so the two loops stay apart.
const KATT: (f64, f64) = (1.0, 12.0);
/// Rate gain: at least twice the attitude gain's top, and far below the 1 kHz cycle's
/// Nyquist rate (3140 rad/s), where the 1 ms delay would cost it its phase margin.
const KRATE: (f64, f64) = (5.0, 60.0);

/// Every parameter, in the order PARAM_REQUEST_LIST sends them (their index).
pub const PARAMS: &[ParamSpec] = &[
    gain("PC_KP_X", PC, "kp_per_s2", 0, KP, "1/s^2"),
    gain("PC_KP_Y", PC, "kp_per_s2", 1, KP, "1/s^2"),
    gain("PC_KP_Z", PC, "kp_per_s2", 2, KP, "1/s^2"),
    gain("PC_KD_X", PC, "kd_per_s", 0, KD, "1/s"),
    gain("PC_KD_Y", PC, "kd_per_s", 1, KD, "1/s"),
    gain("PC_KD_Z", PC, "kd_per_s", 2, KD, "1/s"),
    gain("PC_KI_X", PC, "ki_per_s3", 0, KI, "1/s^3"),
    gain("PC_KI_Y", PC, "ki_per_s3", 1, KI, "1/s^3"),
    gain("PC_KI_Z", PC, "ki_per_s3", 2, KI, "1/s^3"),
    gain("AC_KATT_X", AC, "k_attitude_per_s", 0, KATT, "1/s"),
    gain("AC_KATT_Y", AC, "k_attitude_per_s", 1, KATT, "1/s"),
    gain("AC_KATT_Z", AC, "k_attitude_per_s", 2, KATT, "1/s"),
    gain("AC_KRATE_X", AC, "k_rate_per_s", 0, KRATE, "1/s"),
    gain("AC_KRATE_Y", AC, "k_rate_per_s", 1, KRATE, "1/s"),
    gain("AC_KRATE_Z", AC, "k_rate_per_s", 2, KRATE, "1/s"),
    commander(
        "CM_LAND_SPD",
        "flight",
        "land_speed_m_s",
        None,
        (0.1, 1.0),
        "m/s",
    ),
    commander(
        "CM_TKO_SPD",
        "flight",
        "takeoff_speed_m_s",
        None,
        (0.1, 1.0),
        "m/s",
    ),
    commander(
        "CM_RTL_SPD",
        "flight",
        "return_speed_m_s",
        None,
        (0.1, 1.0),
        "m/s",
    ),
    commander(
        "CM_MOCAP_HOLD",
        "flight",
        "mocap_loss_hold_s",
        None,
        (0.0, 10.0),
        "s",
    ),
    commander(
        "GF_MIN_X",
        "offboard",
        "fence_min_m",
        Some(0),
        (-10.0, 0.0),
        "m",
    ),
    commander(
        "GF_MIN_Y",
        "offboard",
        "fence_min_m",
        Some(1),
        (-10.0, 0.0),
        "m",
    ),
    commander(
        "GF_MIN_Z",
        "offboard",
        "fence_min_m",
        Some(2),
        (-10.0, 0.0),
        "m",
    ),
    commander(
        "GF_MAX_X",
        "offboard",
        "fence_max_m",
        Some(0),
        (0.0, 10.0),
        "m",
    ),
    commander(
        "GF_MAX_Y",
        "offboard",
        "fence_max_m",
        Some(1),
        (0.0, 10.0),
        "m",
    ),
    commander(
        "GF_MAX_Z",
        "offboard",
        "fence_max_m",
        Some(2),
        (-10.0, 0.0),
        "m",
    ),
];

/// Why the parameters cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{file}: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not TOML: {source}")]
    Parse {
        file: PathBuf,
        source: toml_edit::TomlError,
    },
    #[error("{file}: parameter {name} ({key}) is not a number there")]
    Missing {
        file: PathBuf,
        name: &'static str,
        key: String,
    },
    #[error("copying {from} to {to}: {source}")]
    Copy {
        from: PathBuf,
        to: PathBuf,
        source: std::io::Error,
    },
}

/// The parameters' values, as the config directory the stack runs on says.
#[derive(Debug, Clone)]
pub struct Params {
    /// The directory the values were read from: the stack's, or the newest one a set made.
    running_dir: PathBuf,
    values: Vec<f64>,
}

fn item<'a>(doc: &'a toml_edit::DocumentMut, spec: &ParamSpec) -> Option<&'a toml_edit::Item> {
    let table = match spec.table {
        Some(t) => doc.get(t)?,
        None => doc.as_item(),
    };
    let value = table.get(spec.key)?;
    match spec.element {
        Some(i) => value.as_array()?.get(i).map(|_| value),
        None => Some(value),
    }
}

fn number(v: &toml_edit::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

fn read_value(doc: &toml_edit::DocumentMut, spec: &ParamSpec) -> Option<f64> {
    let item = item(doc, spec)?;
    match spec.element {
        Some(i) => number(item.as_array()?.get(i)?),
        None => number(item.as_value()?),
    }
}

fn read_doc(path: &Path) -> Result<toml_edit::DocumentMut, ParamError> {
    let text = std::fs::read_to_string(path).map_err(|source| ParamError::Read {
        file: path.into(),
        source,
    })?;
    text.parse().map_err(|source| ParamError::Parse {
        file: path.into(),
        source,
    })
}

/// `doc` with `spec` set to `value`; its decoration (comments, spacing) kept.
fn write_value(doc: &mut toml_edit::DocumentMut, spec: &ParamSpec, value: f64) -> Option<()> {
    let table = match spec.table {
        Some(t) => doc.get_mut(t)?,
        None => doc.as_item_mut(),
    };
    let item = table.get_mut(spec.key)?;
    let slot = match spec.element {
        Some(i) => item.as_array_mut()?.get_mut(i)?,
        None => item.as_value_mut()?,
    };
    let decor = slot.decor().clone();
    *slot = toml_edit::Value::from(value);
    *slot.decor_mut() = decor;
    Some(())
}

impl Params {
    /// Reads every parameter from `config_dir`; a missing one is an error that names it.
    pub fn load(config_dir: &Path) -> Result<Self, ParamError> {
        let mut values = Vec::with_capacity(PARAMS.len());
        let mut docs: Vec<(&str, toml_edit::DocumentMut)> = Vec::new();
        for spec in PARAMS {
            if !docs.iter().any(|(f, _)| *f == spec.file) {
                docs.push((spec.file, read_doc(&config_dir.join(spec.file))?));
            }
            let (_, doc) = docs
                .iter()
                .find(|(f, _)| *f == spec.file)
                .expect("read above");
            let value = read_value(doc, spec).ok_or_else(|| ParamError::Missing {
                file: config_dir.join(spec.file),
                name: spec.name,
                key: spec.key.into(),
            })?;
            values.push(value);
        }
        Ok(Self {
            running_dir: config_dir.to_path_buf(),
            values,
        })
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn value(&self, index: usize) -> f64 {
        self.values[index]
    }

    /// The config directory the stack runs on now.
    pub fn running_dir(&self) -> &Path {
        &self.running_dir
    }

    /// The geofence box in effect, NED, m: (min, max) corners (`GF_MIN_*`, `GF_MAX_*`).
    pub fn fence_m(&self) -> ([f64; 3], [f64; 3]) {
        let get = |name: &str| self.find(name).map_or(f64::NAN, |i| self.values[i]);
        (
            ["GF_MIN_X", "GF_MIN_Y", "GF_MIN_Z"].map(get),
            ["GF_MAX_X", "GF_MAX_Y", "GF_MAX_Z"].map(get),
        )
    }

    /// The index of `name` (PARAM_REQUEST_READ, PARAM_SET).
    pub fn find(&self, name: &str) -> Option<usize> {
        PARAMS.iter().position(|p| p.name == name)
    }

    /// PARAM_VALUE of parameter `index`.
    pub fn value_message(&self, index: usize) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.values[index] as f32,
            param_count: PARAMS.len() as u16,
            param_index: index as u16,
            param_id: CharArray::from(PARAMS[index].name),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    /// Whether `value` may be set for parameter `index`: the value in f64, or why not.
    pub fn check(&self, index: usize, value: f32, param_type: MavParamType) -> Result<f64, String> {
        let spec = &PARAMS[index];
        if param_type != MavParamType::MAV_PARAM_TYPE_REAL32 {
            return Err(format!("{}: a REAL32, not {param_type:?}", spec.name));
        }
        let value = f64::from(value);
        if !(value.is_finite() && value >= spec.min && value <= spec.max) {
            return Err(format!(
                "{} = {value} refused: outside [{}, {}] {}",
                spec.name, spec.min, spec.max, spec.unit
            ));
        }
        Ok(value)
    }

    /// A new config directory `into`: the running one with parameter `index` set to `value`.
    /// The stack's directory is never written here.
    pub fn prepare(&self, index: usize, value: f64, into: &Path) -> Result<PathBuf, ParamError> {
        copy_dir(&self.running_dir, into).map_err(|source| ParamError::Copy {
            from: self.running_dir.clone(),
            to: into.into(),
            source,
        })?;
        let spec = &PARAMS[index];
        let path = into.join(spec.file);
        let mut doc = read_doc(&path)?;
        write_value(&mut doc, spec, value).ok_or_else(|| ParamError::Missing {
            file: path.clone(),
            name: spec.name,
            key: spec.key.into(),
        })?;
        std::fs::write(&path, doc.to_string()).map_err(|source| ParamError::Read {
            file: path.clone(),
            source,
        })?;
        Ok(into.to_path_buf())
    }

    /// The swap onto `dir` is done: it is the running config, `value` is in effect.
    pub fn adopt(&mut self, index: usize, value: f64, dir: &Path) {
        self.values[index] = value;
        self.running_dir = dir.to_path_buf();
    }

    /// Writes every value that differs from `stack_dir`'s into its files (MAV_CMD_PREFLIGHT_STORAGE
    /// 1: the explicit save), keeping their comments. Returns the names written.
    pub fn save(&self, stack_dir: &Path) -> Result<Vec<&'static str>, ParamError> {
        let saved = Params::load(stack_dir)?;
        let mut written = Vec::new();
        let mut files: Vec<&str> = PARAMS.iter().map(|p| p.file).collect();
        files.dedup();
        for file in files {
            let path = stack_dir.join(file);
            let mut doc = read_doc(&path)?;
            let mut changed = false;
            for (i, spec) in PARAMS.iter().enumerate().filter(|(_, p)| p.file == file) {
                if saved.values[i] != self.values[i] {
                    write_value(&mut doc, spec, self.values[i]).ok_or_else(|| {
                        ParamError::Missing {
                            file: path.clone(),
                            name: spec.name,
                            key: spec.key.into(),
                        }
                    })?;
                    written.push(spec.name);
                    changed = true;
                }
            }
            if changed {
                std::fs::write(&path, doc.to_string()).map_err(|source| ParamError::Read {
                    file: path.clone(),
                    source,
                })?;
            }
        }
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
    }

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("voliro-params-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn every_parameter_is_in_the_shipped_config_inside_its_range_with_a_short_unique_name() {
        let params = Params::load(&shipped()).expect("the shipped config has them all");
        for (i, spec) in PARAMS.iter().enumerate() {
            assert!(spec.name.len() <= 16, "{}", spec.name);
            assert_eq!(params.find(spec.name), Some(i), "{} twice", spec.name);
            let v = params.value(i);
            assert!(v >= spec.min && v <= spec.max, "{} = {v}", spec.name);
            let MavMessage::PARAM_VALUE(m) = params.value_message(i) else {
                unreachable!()
            };
            assert_eq!(m.param_id.to_str().unwrap(), spec.name);
            assert_eq!(
                (m.param_index as usize, m.param_count as usize),
                (i, PARAMS.len())
            );
        }
        let kp_y = params.find("PC_KP_Y").unwrap();
        assert_eq!(params.value(kp_y), 6.0);
        assert_eq!(params.fence_m(), ([-2.5, -2.5, -3.0], [2.5, 2.5, -0.3]));
    }

    #[test]
    fn a_set_makes_a_new_directory_and_only_a_save_writes_the_stacks() {
        let stack = scratch("stack");
        copy_dir(&shipped(), &stack).unwrap();
        let before = std::fs::read_to_string(stack.join("position-control.toml")).unwrap();
        let mut params = Params::load(&stack).unwrap();
        let i = params.find("PC_KP_Y").unwrap();
        let refused = params.check(i, 50.0, MavParamType::MAV_PARAM_TYPE_REAL32);
        assert!(refused.unwrap_err().contains("outside [1, 20]"));
        assert!(params
            .check(i, f32::NAN, MavParamType::MAV_PARAM_TYPE_REAL32)
            .is_err());
        assert!(params
            .check(i, 7.0, MavParamType::MAV_PARAM_TYPE_INT32)
            .is_err());
        let value = params
            .check(i, 7.5, MavParamType::MAV_PARAM_TYPE_REAL32)
            .unwrap();
        let new_dir = params.prepare(i, value, &scratch("set-1")).unwrap();
        // The new directory has the one number changed; the stack's is untouched.
        let reread = Params::load(&new_dir).unwrap();
        assert_eq!(reread.value(i), 7.5);
        for j in (0..PARAMS.len()).filter(|&j| j != i) {
            assert_eq!(reread.value(j), params.value(j), "{}", PARAMS[j].name);
        }
        assert_eq!(
            std::fs::read_to_string(stack.join("position-control.toml")).unwrap(),
            before
        );
        params.adopt(i, value, &new_dir);
        assert_eq!(params.running_dir(), new_dir);
        // The save writes that number only, comments kept.
        assert_eq!(params.save(&stack).unwrap(), vec!["PC_KP_Y"]);
        let after = std::fs::read_to_string(stack.join("position-control.toml")).unwrap();
        assert_eq!(Params::load(&stack).unwrap().value(i), 7.5);
        let changed: Vec<(&str, &str)> = before
            .lines()
            .zip(after.lines())
            .filter(|(a, b)| a != b)
            .collect();
        assert_eq!(changed.len(), 1, "{changed:?}");
        assert!(
            changed[0].1.contains("kp_per_s2 = [6.0, 7.5, 8.0]"),
            "{changed:?}"
        );
        assert_eq!(before.lines().count(), after.lines().count());
    }
}
