//! Reading the four CSV files back into a [`FlightLog`].
//!
//! A plain positional parse, independent of the writer's code, so that tests comparing the
//! written files with in-memory results check the files themselves.

use super::columns::*;
use super::{ActuatorRow, EstimateRow, FlightLog, GroundTruthRow, SetpointRow};
use std::path::{Path, PathBuf};

/// Why a flight-log file could not be read. Lines are 1-based with the header on line 1;
/// columns are 1-based.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The CSV or I/O error.
        source: csv::Error,
    },
    /// The CSV layer failed (I/O error, invalid UTF-8, broken quoting).
    #[error("{file}: line {line}: {source}")]
    Csv {
        /// The file name.
        file: &'static str,
        /// Line of the record that failed.
        line: u64,
        /// The CSV error.
        source: csv::Error,
    },
    /// The header row differs from the expected layout.
    #[error("{file}: line 1, column {column}: header expected `{expected}`, found `{found}`")]
    Header {
        /// The file name.
        file: &'static str,
        /// First column that differs.
        column: usize,
        /// The expected name (empty if the header is too long).
        expected: &'static str,
        /// The name found (empty if the header is too short).
        found: String,
    },
    /// A data row has the wrong number of fields.
    #[error("{file}: line {line}: expected {expected} fields, found {found}")]
    FieldCount {
        /// The file name.
        file: &'static str,
        /// Line of the row.
        line: u64,
        /// Number of columns in the layout.
        expected: usize,
        /// Number of fields found.
        found: usize,
    },
    /// A field does not parse as its column's type.
    #[error("{file}: line {line}, column {column} ({column_name}): `{value}` is not {expected}")]
    Field {
        /// The file name.
        file: &'static str,
        /// Line of the row.
        line: u64,
        /// Column number.
        column: usize,
        /// Column name from the layout.
        column_name: &'static str,
        /// The text found.
        value: String,
        /// What the column holds.
        expected: &'static str,
    },
}

/// Reads the four files written by [`super::write_csv_dir`] from `dir`.
pub fn read_csv_dir(dir: &Path) -> Result<FlightLog, ReadError> {
    Ok(FlightLog {
        ground_truth: read_file(dir, GROUND_TRUTH_FILE, &GROUND_TRUTH_HEADER, |c| {
            Ok(GroundTruthRow {
                t_s: c.f64()?,
                position_m: c.f64s()?,
                attitude_q_wxyz: c.f64s()?,
                velocity_m_s: c.f64s()?,
                body_rate_rad_s: c.f64s()?,
                on_ground: c.flag()?,
                crashed: c.flag()?,
                contact_force_w_n: c.f64s()?,
                in_contact: c.flag()?,
            })
        })?,
        setpoint: read_file(dir, SETPOINT_FILE, &SETPOINT_HEADER, |c| {
            Ok(SetpointRow {
                t_s: c.f64()?,
                position_m: c.f64s()?,
                attitude_q_wxyz: c.f64s()?,
                scored: c.flag()?,
                phase: c.u32()?,
                failsafe: c.u32()?,
                push_direction_w: c.f64s()?,
                push_force_n: c.f64()?,
            })
        })?,
        estimate: read_file(dir, ESTIMATE_FILE, &ESTIMATE_HEADER, |c| {
            Ok(EstimateRow {
                t_s: c.f64()?,
                position_m: c.f64s()?,
                attitude_q_wxyz: c.f64s()?,
                velocity_m_s: c.f64s()?,
                gyro_bias_rad_s: c.f64s()?,
                accel_bias_m_s2: c.f64s()?,
                tracking: c.flag()?,
                status: c.u32()?,
                position_var_m2: c.f64s()?,
                attitude_var_rad2: c.f64s()?,
            })
        })?,
        actuators: read_file(dir, ACTUATORS_FILE, &ACTUATORS_HEADER, |c| {
            Ok(ActuatorRow {
                t_s: c.f64()?,
                commanded_rotor_speed_rad_s: c.f64s()?,
                measured_rotor_speed_rad_s: c.f64s()?,
                commanded_tilt_rad: c.f64s()?,
                measured_tilt_rad: c.f64s()?,
                saturated_rotor_mask: c.u32()?,
                failed_rotor_mask: c.u32()?,
                fixed_tilt_mask: c.u32()?,
            })
        })?,
    })
}

fn read_file<R>(
    dir: &Path,
    file: &'static str,
    header: &'static [&'static str],
    parse: impl Fn(&mut Cursor) -> Result<R, ReadError>,
) -> Result<Vec<R>, ReadError> {
    let path = dir.join(file);
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        // Field counts are checked here, to name the line in the error.
        .flexible(true)
        .from_path(&path)
        .map_err(|source| ReadError::Open { path, source })?;
    let mut record = csv::StringRecord::new();
    let mut rows = Vec::new();
    let mut line = 1;
    let mut seen_header = false;
    loop {
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(source) => return Err(ReadError::Csv { file, line, source }),
        }
        line = record.position().map_or(line, |p| p.line());
        if !seen_header {
            check_header(file, header, &record)?;
            seen_header = true;
            continue;
        }
        if record.len() != header.len() {
            return Err(ReadError::FieldCount {
                file,
                line,
                expected: header.len(),
                found: record.len(),
            });
        }
        let mut cursor = Cursor {
            file,
            header,
            line,
            record: &record,
            column: 0,
        };
        rows.push(parse(&mut cursor)?);
    }
    if !seen_header {
        return Err(ReadError::Header {
            file,
            column: 1,
            expected: header[0],
            found: String::new(),
        });
    }
    Ok(rows)
}

fn check_header(
    file: &'static str,
    header: &'static [&'static str],
    record: &csv::StringRecord,
) -> Result<(), ReadError> {
    for i in 0..header.len().max(record.len()) {
        let expected = header.get(i).copied().unwrap_or("");
        let found = record.get(i).unwrap_or("");
        if expected != found {
            return Err(ReadError::Header {
                file,
                column: i + 1,
                expected,
                found: found.to_string(),
            });
        }
    }
    Ok(())
}

/// Reads the fields of one record left to right.
struct Cursor<'a> {
    file: &'static str,
    header: &'static [&'static str],
    line: u64,
    record: &'a csv::StringRecord,
    column: usize,
}

impl Cursor<'_> {
    fn next<T>(
        &mut self,
        expected: &'static str,
        parse: fn(&str) -> Option<T>,
    ) -> Result<T, ReadError> {
        let index = self.column;
        self.column += 1;
        // The field count was checked against the header, so the field exists.
        let text = self.record.get(index).unwrap_or("");
        parse(text).ok_or_else(|| ReadError::Field {
            file: self.file,
            line: self.line,
            column: index + 1,
            column_name: self.header.get(index).copied().unwrap_or(""),
            value: text.to_string(),
            expected,
        })
    }

    fn f64(&mut self) -> Result<f64, ReadError> {
        self.next("a number", |s| s.parse().ok())
    }

    fn f64s<const N: usize>(&mut self) -> Result<[f64; N], ReadError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }

    fn flag(&mut self) -> Result<bool, ReadError> {
        self.next("0 or 1", |s| match s {
            "0" => Some(false),
            "1" => Some(true),
            _ => None,
        })
    }

    fn u32(&mut self) -> Result<u32, ReadError> {
        self.next("an unsigned 32-bit integer", |s| s.parse().ok())
    }
}
