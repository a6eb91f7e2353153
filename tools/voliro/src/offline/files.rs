//! The three CSV layouts of the offline path, read and written: the EuRoC IMU file, the mocap
//! file (arrival and capture stamps) and the state file (EuRoC ground-truth layout: stamp,
//! position, quaternion, velocity, biases; the estimate adds a `status` column).
//!
//! Every number is written with Rust's shortest round-trip formatting, so a file read back
//! gives the very same f64 values.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use voliro_estimator::{ImuInput, MocapInput};

use super::table::{Column, CsvError, Monotonic, TableReader};

const fn col(names: &'static [&'static str]) -> Column {
    Column { names }
}

/// Columns of the EuRoC IMU file (`imu0/data.csv`).
pub const IMU_COLUMNS: [Column; 7] = [
    col(&["timestamp"]),
    col(&["w_x", "w_RS_S_x"]),
    col(&["w_y", "w_RS_S_y"]),
    col(&["w_z", "w_RS_S_z"]),
    col(&["a_x", "a_RS_S_x"]),
    col(&["a_y", "a_RS_S_y"]),
    col(&["a_z", "a_RS_S_z"]),
];
const IMU_HEADER: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]";

/// Columns of the mocap file.
pub const MOCAP_COLUMNS: [Column; 9] = [
    col(&["arrival_timestamp"]),
    col(&["capture_timestamp"]),
    col(&["p_x", "p_RS_R_x"]),
    col(&["p_y", "p_RS_R_y"]),
    col(&["p_z", "p_RS_R_z"]),
    col(&["q_w", "q_RS_w"]),
    col(&["q_x", "q_RS_x"]),
    col(&["q_y", "q_RS_y"]),
    col(&["q_z", "q_RS_z"]),
];
const MOCAP_HEADER: &str = "#arrival_timestamp [ns],capture_timestamp [ns],p_x [m],p_y [m],p_z [m],q_w [],q_x [],q_y [],q_z []";

/// Columns of a state file: 17 required (the EuRoC ground-truth layout), then `status`.
pub const STATE_COLUMNS: [Column; 18] = [
    col(&["timestamp"]),
    col(&["p_x", "p_RS_R_x"]),
    col(&["p_y", "p_RS_R_y"]),
    col(&["p_z", "p_RS_R_z"]),
    col(&["q_w", "q_RS_w"]),
    col(&["q_x", "q_RS_x"]),
    col(&["q_y", "q_RS_y"]),
    col(&["q_z", "q_RS_z"]),
    col(&["v_x", "v_RS_R_x"]),
    col(&["v_y", "v_RS_R_y"]),
    col(&["v_z", "v_RS_R_z"]),
    col(&["b_w_x", "b_w_RS_S_x"]),
    col(&["b_w_y", "b_w_RS_S_y"]),
    col(&["b_w_z", "b_w_RS_S_z"]),
    col(&["b_a_x", "b_a_RS_S_x"]),
    col(&["b_a_y", "b_a_RS_S_y"]),
    col(&["b_a_z", "b_a_RS_S_z"]),
    col(&["status"]),
];
/// Required columns of a state file.
const STATE_REQUIRED: usize = 17;
const STATE_HEADER: &str = "#timestamp [ns],p_x [m],p_y [m],p_z [m],q_w [],q_x [],q_y [],q_z [],v_x [m s^-1],v_y [m s^-1],v_z [m s^-1],b_w_x [rad s^-1],b_w_y [rad s^-1],b_w_z [rad s^-1],b_a_x [m s^-2],b_a_y [m s^-2],b_a_z [m s^-2]";

/// A quaternion read from a file may be off unit norm by its printed precision (EuRoC prints
/// 6 decimals, ~1e-6). Further off than this it is not a rotation but a wrong column.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

fn quaternion(row: &super::table::Row<'_>, index: usize) -> Result<UnitQuaternion<f64>, CsvError> {
    let [w, x, y, z] = [
        row.number(index)?,
        row.number(index + 1)?,
        row.number(index + 2)?,
        row.number(index + 3)?,
    ];
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(row.invalid(format!(
            "quaternion (w, x, y, z) = ({w}, {x}, {y}, {z}) has norm {norm}, not 1"
        )));
    }
    Ok(UnitQuaternion::new_normalize(q))
}

/// One IMU row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuRow {
    /// Its line in the file.
    pub line: u64,
    /// The sample.
    pub input: ImuInput,
}

/// Streams an IMU file, checking the header, every number and the stamp order.
pub struct ImuReader {
    table: TableReader,
    order: Monotonic,
}

impl ImuReader {
    /// Opens the file and checks its header.
    pub fn open(path: &Path) -> Result<Self, CsvError> {
        Ok(Self {
            table: TableReader::open(path, &IMU_COLUMNS, IMU_COLUMNS.len())?,
            order: Monotonic::default(),
        })
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        self.table.path()
    }

    /// The next sample; `None` at the end.
    pub fn next_row(&mut self) -> Option<Result<ImuRow, CsvError>> {
        let row = match self.table.next_row()? {
            Ok(row) => row,
            Err(e) => return Some(Err(e)),
        };
        let parsed = (|| {
            let stamp_ns = row.stamp_ns(0)?;
            let gyro = row.vector3(1)?;
            let accel = row.vector3(4)?;
            self.order
                .check(row.path(), "timestamp", stamp_ns, row.line)?;
            Ok(ImuRow {
                line: row.line,
                input: ImuInput {
                    stamp_ns,
                    // A recording has no chain: each sample is its own cycle.
                    cycle_stamp_ns: stamp_ns,
                    gyro_rad_s: Vector3::from(gyro),
                    accel_m_s2: Vector3::from(accel),
                },
            })
        })();
        Some(parsed)
    }
}

/// One mocap row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapRow {
    /// Its line in the file.
    pub line: u64,
    /// When the pose reached the estimator, ns.
    pub arrival_ns: u64,
    /// The pose with its capture stamp.
    pub input: MocapInput,
}

/// Streams a mocap file: both stamps strictly increasing, capture not after arrival, a unit
/// quaternion (renormalised within `QUATERNION_NORM_TOLERANCE`).
pub struct MocapReader {
    table: TableReader,
    arrival_order: Monotonic,
    capture_order: Monotonic,
}

impl MocapReader {
    /// Opens the file and checks its header.
    pub fn open(path: &Path) -> Result<Self, CsvError> {
        Ok(Self {
            table: TableReader::open(path, &MOCAP_COLUMNS, MOCAP_COLUMNS.len())?,
            arrival_order: Monotonic::default(),
            capture_order: Monotonic::default(),
        })
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        self.table.path()
    }

    /// The next pose; `None` at the end.
    pub fn next_row(&mut self) -> Option<Result<MocapRow, CsvError>> {
        let row = match self.table.next_row()? {
            Ok(row) => row,
            Err(e) => return Some(Err(e)),
        };
        let parsed = (|| {
            let arrival_ns = row.stamp_ns(0)?;
            let capture_ns = row.stamp_ns(1)?;
            let position = row.vector3(2)?;
            let attitude = quaternion(&row, 5)?;
            self.arrival_order
                .check(row.path(), "arrival_timestamp", arrival_ns, row.line)?;
            self.capture_order
                .check(row.path(), "capture_timestamp", capture_ns, row.line)?;
            if capture_ns > arrival_ns {
                return Err(row.invalid(format!(
                    "capture_timestamp {capture_ns} ns is after arrival_timestamp {arrival_ns} ns"
                )));
            }
            Ok(MocapRow {
                line: row.line,
                arrival_ns,
                input: MocapInput {
                    capture_stamp_ns: capture_ns,
                    position_m: Vector3::from(position),
                    attitude,
                },
            })
        })();
        Some(parsed)
    }
}

/// One row of a state file (truth or estimate).
#[derive(Debug, Clone, PartialEq)]
pub struct StateRow {
    /// The instant, ns.
    pub stamp_ns: u64,
    /// p_W, m.
    pub position_m: Vector3<f64>,
    /// q_wb.
    pub attitude: UnitQuaternion<f64>,
    /// v_W, m/s.
    pub velocity_m_s: Vector3<f64>,
    /// b_g, rad/s.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// b_a, m/s².
    pub accel_bias_m_s2: Vector3<f64>,
    /// The estimator status (`tracking`, …) if the file has the column.
    pub status: Option<String>,
}

/// Reads a whole state file, with strictly increasing stamps.
pub fn read_state_file(path: &Path) -> Result<Vec<StateRow>, CsvError> {
    let mut table = TableReader::open(path, &STATE_COLUMNS, STATE_REQUIRED)?;
    let has_status = table.width() > STATE_REQUIRED;
    let mut order = Monotonic::default();
    let mut rows = Vec::new();
    while let Some(row) = table.next_row() {
        let row = row?;
        let stamp_ns = row.stamp_ns(0)?;
        order.check(row.path(), "timestamp", stamp_ns, row.line)?;
        rows.push(StateRow {
            stamp_ns,
            position_m: Vector3::from(row.vector3(1)?),
            attitude: quaternion(&row, 4)?,
            velocity_m_s: Vector3::from(row.vector3(8)?),
            gyro_bias_rad_s: Vector3::from(row.vector3(11)?),
            accel_bias_m_s2: Vector3::from(row.vector3(14)?),
            status: has_status.then(|| row.raw(STATE_REQUIRED).to_string()),
        });
    }
    Ok(rows)
}

/// Why a file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot write: {error}")]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// The I/O error.
    pub error: std::io::Error,
}

/// A buffered text file that names itself in its errors.
pub struct TextWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl TextWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, WriteError> {
        let file = File::create(path).map_err(|error| WriteError {
            path: path.to_path_buf(),
            error,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
        })
    }

    fn write_error(&self, error: std::io::Error) -> WriteError {
        WriteError {
            path: self.path.clone(),
            error,
        }
    }

    /// Writes one line (the newline is added).
    pub fn line(&mut self, text: &str) -> Result<(), WriteError> {
        writeln!(self.out, "{text}").map_err(|e| self.write_error(e))
    }

    /// Writes the fields of one row, comma-separated.
    pub fn row(
        &mut self,
        stamps: &[u64],
        numbers: &[f64],
        tail: Option<&str>,
    ) -> Result<(), WriteError> {
        let mut text = String::with_capacity(24 * (stamps.len() + numbers.len()));
        for s in stamps {
            if !text.is_empty() {
                text.push(',');
            }
            text.push_str(&s.to_string());
        }
        for n in numbers {
            text.push(',');
            text.push_str(&n.to_string());
        }
        if let Some(tail) = tail {
            text.push(',');
            text.push_str(tail);
        }
        self.line(&text)
    }

    /// Flushes and closes the file.
    pub fn finish(mut self) -> Result<(), WriteError> {
        self.out.flush().map_err(|e| self.write_error(e))
    }
}

/// Writes the EuRoC IMU header.
pub fn imu_writer(path: &Path) -> Result<TextWriter, WriteError> {
    let mut w = TextWriter::create(path)?;
    w.line(IMU_HEADER)?;
    Ok(w)
}

/// Writes one IMU sample.
pub fn write_imu(w: &mut TextWriter, input: &ImuInput) -> Result<(), WriteError> {
    let (g, a) = (input.gyro_rad_s, input.accel_m_s2);
    w.row(&[input.stamp_ns], &[g.x, g.y, g.z, a.x, a.y, a.z], None)
}

/// Writes the mocap header.
pub fn mocap_writer(path: &Path) -> Result<TextWriter, WriteError> {
    let mut w = TextWriter::create(path)?;
    w.line(MOCAP_HEADER)?;
    Ok(w)
}

/// Writes one mocap pose.
pub fn write_mocap(
    w: &mut TextWriter,
    arrival_ns: u64,
    input: &MocapInput,
) -> Result<(), WriteError> {
    let (p, q) = (input.position_m, input.attitude);
    w.row(
        &[arrival_ns, input.capture_stamp_ns],
        &[p.x, p.y, p.z, q.w, q.i, q.j, q.k],
        None,
    )
}

/// Writes the state header, with the `status` column if `with_status`.
pub fn state_writer(path: &Path, with_status: bool) -> Result<TextWriter, WriteError> {
    let mut w = TextWriter::create(path)?;
    if with_status {
        w.line(&format!("{STATE_HEADER},status"))?;
    } else {
        w.line(STATE_HEADER)?;
    }
    Ok(w)
}

/// Writes one state row.
pub fn write_state(w: &mut TextWriter, row: &StateRow) -> Result<(), WriteError> {
    let (p, q, v) = (row.position_m, row.attitude, row.velocity_m_s);
    let (bg, ba) = (row.gyro_bias_rad_s, row.accel_bias_m_s2);
    w.row(
        &[row.stamp_ns],
        &[
            p.x, p.y, p.z, q.w, q.i, q.j, q.k, v.x, v.y, v.z, bg.x, bg.y, bg.z, ba.x, ba.y, ba.z,
        ],
        row.status.as_deref(),
    )
}
