//! Writing a [`FlightLog`] as four CSV files.

use super::columns::*;
use super::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Why the flight log could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The output directory could not be created.
    #[error("cannot create log directory {path}: {source}")]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A CSV file could not be created, written or flushed.
    #[error("cannot write {path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The CSV or I/O error.
        source: csv::Error,
    },
}

/// Writes `ground_truth.csv`, `setpoint.csv`, `estimate.csv` and `actuators.csv` into `dir`
/// (created if missing), each with a header row, overwriting earlier files.
///
/// Floats use Rust's shortest round-trip formatting, so reading back gives the same bits and two
/// identical runs give byte-identical files. Non-finite values are written as `NaN`, `inf`, `-inf`.
pub fn write_csv_dir(log: &FlightLog, dir: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    write_file(
        &dir.join(GROUND_TRUTH_FILE),
        &GROUND_TRUTH_HEADER,
        &log.ground_truth,
        truth_fields,
    )?;
    write_file(
        &dir.join(SETPOINT_FILE),
        &SETPOINT_HEADER,
        &log.setpoint,
        setpoint_fields,
    )?;
    write_file(
        &dir.join(ESTIMATE_FILE),
        &ESTIMATE_HEADER,
        &log.estimate,
        estimate_fields,
    )?;
    write_file(
        &dir.join(ACTUATORS_FILE),
        &ACTUATORS_HEADER,
        &log.actuators,
        actuator_fields,
    )
}

fn write_file<R>(
    path: &Path,
    header: &[&str],
    rows: &[R],
    fields: fn(&R, &mut Fields),
) -> Result<(), WriteError> {
    let err = |source| WriteError::Csv {
        path: path.to_path_buf(),
        source,
    };
    let mut writer = csv::Writer::from_path(path).map_err(err)?;
    writer.write_record(header).map_err(err)?;
    let mut out = Fields::default();
    for row in rows {
        out.record.clear();
        fields(row, &mut out);
        writer.write_record(&out.record).map_err(err)?;
    }
    writer.flush().map_err(|e| err(e.into()))
}

/// One record being filled, with a reused formatting buffer.
#[derive(Default)]
struct Fields {
    record: csv::StringRecord,
    scratch: String,
}

impl Fields {
    fn f64(&mut self, v: f64) {
        self.scratch.clear();
        // Writing into a String cannot fail.
        let _ = write!(self.scratch, "{v}");
        self.record.push_field(&self.scratch);
    }

    fn f64s(&mut self, vs: &[f64]) {
        for &v in vs {
            self.f64(v);
        }
    }

    fn flag(&mut self, b: bool) {
        self.record.push_field(if b { "1" } else { "0" });
    }

    fn u32(&mut self, v: u32) {
        self.scratch.clear();
        let _ = write!(self.scratch, "{v}");
        self.record.push_field(&self.scratch);
    }
}

fn truth_fields(r: &GroundTruthRow, out: &mut Fields) {
    out.f64(r.t_s);
    out.f64s(&r.position_m);
    out.f64s(&r.attitude_q_wxyz);
    out.f64s(&r.velocity_m_s);
    out.f64s(&r.body_rate_rad_s);
    out.flag(r.on_ground);
    out.flag(r.crashed);
    out.f64s(&r.contact_force_w_n);
    out.flag(r.in_contact);
}

fn setpoint_fields(r: &SetpointRow, out: &mut Fields) {
    out.f64(r.t_s);
    out.f64s(&r.position_m);
    out.f64s(&r.attitude_q_wxyz);
    out.flag(r.scored);
    out.u32(r.phase);
    out.u32(r.failsafe);
    out.f64s(&r.push_direction_w);
    out.f64(r.push_force_n);
}

fn estimate_fields(r: &EstimateRow, out: &mut Fields) {
    out.f64(r.t_s);
    out.f64s(&r.position_m);
    out.f64s(&r.attitude_q_wxyz);
    out.f64s(&r.velocity_m_s);
    out.f64s(&r.gyro_bias_rad_s);
    out.f64s(&r.accel_bias_m_s2);
    out.flag(r.tracking);
    out.u32(r.status);
    out.f64s(&r.position_var_m2);
    out.f64s(&r.attitude_var_rad2);
}

fn actuator_fields(r: &ActuatorRow, out: &mut Fields) {
    out.f64(r.t_s);
    out.f64s(&r.commanded_rotor_speed_rad_s);
    out.f64s(&r.measured_rotor_speed_rad_s);
    out.f64s(&r.commanded_tilt_rad);
    out.f64s(&r.measured_tilt_rad);
    out.u32(r.saturated_rotor_mask);
    out.u32(r.failed_rotor_mask);
    out.u32(r.fixed_tilt_mask);
}
