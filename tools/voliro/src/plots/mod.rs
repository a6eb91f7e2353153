//! PNG figures of a flight in the style of the paper's result plots.
//!
//! Every figure has time in seconds on x and one sub-panel per quantity. Colours are consistent:
//! truth or measured values are solid blue, setpoints or commanded values dashed red, and rotors
//! 1..6 use the tab10 colours blue, orange, green, red, purple, brown. Labels and legends are
//! drawn with DejaVu Sans, embedded in the binary (plotters' pure-Rust `ab_glyph` backend), so no
//! system font is needed. Non-finite values show as gaps in their curve.

mod panel;

#[cfg(test)]
mod tests;

use crate::euler::{unwrap_rad, EulerError, EulerZxy};
use crate::flight_log::FlightLog;
use panel::{draw_panel, padded_range, Line, MEASURED, REFERENCE, ROTOR_COLORS};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

/// File names of the figures [`write_all`] writes.
pub const POSITION_PNG: &str = "position.png";
/// See [`POSITION_PNG`].
pub const ORIENTATION_PNG: &str = "orientation.png";
/// See [`POSITION_PNG`].
pub const TILT_PNG: &str = "tilt.png";
/// See [`POSITION_PNG`].
pub const ROTOR_SPEED_PNG: &str = "rotor_speed.png";

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The stream this figure is drawn from has no rows.
    #[error("{figure}: the {stream} stream is empty")]
    NoData {
        /// The figure's file name.
        figure: &'static str,
        /// The empty stream.
        stream: &'static str,
    },
    /// The rotor speed limit used for normalisation is not a positive finite number.
    #[error("rotor speed limit {n_max_rad_s} rad/s is not positive and finite")]
    InvalidRotorSpeedLimit {
        /// The value given.
        n_max_rad_s: f64,
    },
    /// An attitude to plot is not a unit quaternion.
    #[error("{stream} at t_s = {t_s} s: attitude is not a rotation: {source}")]
    BadAttitude {
        /// The stream.
        stream: &'static str,
        /// The row's time.
        t_s: f64,
        /// What is wrong with it.
        source: EulerError,
    },
    /// The embedded font was refused by the font backend.
    #[error("the embedded DejaVu Sans font could not be registered")]
    Font,
    /// The output directory could not be created.
    #[error("cannot create plot directory {path}: {source}")]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Drawing or encoding the PNG failed (a partial file may be left behind).
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The file.
        path: PathBuf,
        /// The plotters error.
        message: String,
    },
}

/// Registers the embedded font once per process; plotters' `ab_glyph` backend has no fallback.
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(panel::FONT, FontStyle::Normal, dejavu::sans::regular())
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Writes the four figures into `dir` (created if missing) and returns their paths.
/// `n_max_rad_s` is the rotor speed limit for [`plot_rotor_speed`].
pub fn write_all(log: &FlightLog, dir: &Path, n_max_rad_s: f64) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let paths: Vec<PathBuf> = [POSITION_PNG, ORIENTATION_PNG, TILT_PNG, ROTOR_SPEED_PNG]
        .iter()
        .map(|f| dir.join(f))
        .collect();
    plot_position(log, &paths[0])?;
    plot_orientation(log, &paths[1])?;
    plot_tilt(log, &paths[2])?;
    plot_rotor_speed(log, n_max_rad_s, &paths[3])?;
    Ok(paths)
}

/// One figure of `grid` = (rows, cols) panels under a title; each entry of `panels` is one
/// panel's y label and curves, filled row by row.
fn figure(
    path: &Path,
    size_px: (u32, u32),
    title: &str,
    grid: (usize, usize),
    t_range_s: (f64, f64),
    panels: Vec<(String, Vec<Line>)>,
) -> Result<(), PlotError> {
    ensure_font()?;
    let err = |message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    let root = BitMapBackend::new(path, size_px).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    // A strip of its own for the title: `DrawingArea::titled` clips the top of ab_glyph text.
    let (head, body) = root.split_vertically(44);
    let centre = (i32::try_from(size_px.0 / 2).unwrap_or(0), 22);
    let style =
        TextStyle::from((panel::FONT, 24).into_font()).pos(Pos::new(HPos::Center, VPos::Center));
    head.draw_text(title, &style, centre)
        .map_err(|e| err(e.to_string()))?;
    for (area, (y_label, lines)) in body.split_evenly(grid).iter().zip(&panels) {
        draw_panel(area, y_label, t_range_s, lines).map_err(err)?;
    }
    root.present().map_err(|e| err(e.to_string()))
}

fn time_range(times: impl Iterator<Item = f64>) -> (f64, f64) {
    let times: Vec<f64> = times.filter(|t| t.is_finite()).collect();
    let lo = times.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if lo < hi {
        (lo, hi)
    } else {
        padded_range(times.into_iter())
    }
}

fn line(label: &str, color: RGBColor, dashed: bool, points: Vec<(f64, f64)>) -> Line {
    Line {
        label: label.to_string(),
        color,
        dashed,
        points,
    }
}

/// `position.png`: x, y, z (NED, m) in three panels; truth solid blue, setpoint dashed red.
pub fn plot_position(log: &FlightLog, path: &Path) -> Result<(), PlotError> {
    if log.ground_truth.is_empty() {
        return Err(PlotError::NoData {
            figure: POSITION_PNG,
            stream: "ground_truth",
        });
    }
    let t_range = time_range(log.ground_truth.iter().map(|r| r.t_s));
    let panels = ["x [m]", "y [m]", "z [m] (down)"]
        .iter()
        .enumerate()
        .map(|(axis, label)| {
            let truth = log.ground_truth.iter().map(|r| (r.t_s, r.position_m[axis]));
            let sp = log.setpoint.iter().map(|r| (r.t_s, r.position_m[axis]));
            let lines = vec![
                line("truth", MEASURED, false, truth.collect()),
                line("setpoint", REFERENCE, true, sp.collect()),
            ];
            (label.to_string(), lines)
        })
        .collect();
    figure(path, (1200, 900), "Position (NED)", (3, 1), t_range, panels)
}

/// The worst moment of a flight: position truth against setpoint (x, y, z), the error's norm,
/// and the commanded tilts, over `t_s ± half_window_s` (within the log), for a Monte-Carlo
/// set's worst run. The title names the error and its instant.
pub fn plot_moment(
    log: &FlightLog,
    at_s: f64,
    half_window_s: f64,
    error_m: f64,
    path: &Path,
) -> Result<(), PlotError> {
    if log.ground_truth.is_empty() {
        return Err(PlotError::NoData {
            figure: "worst moment",
            stream: "ground_truth",
        });
    }
    let (lo, hi) = (at_s - half_window_s, at_s + half_window_s);
    let inside = |t: f64| (lo..=hi).contains(&t);
    let truth: Vec<&_> = log.ground_truth.iter().filter(|r| inside(r.t_s)).collect();
    let setpoint: Vec<&_> = log.setpoint.iter().filter(|r| inside(r.t_s)).collect();
    let mut panels: Vec<(String, Vec<Line>)> = ["x [m]", "y [m]", "z [m] (down)"]
        .iter()
        .enumerate()
        .map(|(axis, label)| {
            let lines = vec![
                line(
                    "truth",
                    MEASURED,
                    false,
                    truth.iter().map(|r| (r.t_s, r.position_m[axis])).collect(),
                ),
                line(
                    "setpoint",
                    REFERENCE,
                    true,
                    setpoint
                        .iter()
                        .map(|r| (r.t_s, r.position_m[axis]))
                        .collect(),
                ),
            ];
            (label.to_string(), lines)
        })
        .collect();
    // The error at each setpoint row, against the truth row of the same cycle (the newest at
    // or before it), as the metrics pair them.
    let error: Vec<(f64, f64)> = setpoint
        .iter()
        .filter_map(|sp| {
            let k = log.ground_truth.partition_point(|r| r.t_s <= sp.t_s);
            let gt = log.ground_truth.get(k.checked_sub(1)?)?;
            let d: f64 = (0..3)
                .map(|i| (gt.position_m[i] - sp.position_m[i]).powi(2))
                .sum();
            Some((sp.t_s, d.sqrt()))
        })
        .collect();
    panels.push((
        "‖p − p_sp‖ [m]".into(),
        vec![line("error", MEASURED, false, error)],
    ));
    let tilts = (0..6)
        .map(|i| {
            let points = log
                .actuators
                .iter()
                .filter(|r| inside(r.t_s))
                .map(|r| (r.t_s, r.commanded_tilt_rad[i].to_degrees()))
                .collect();
            line(&format!("α{}", i + 1), ROTOR_COLORS[i], false, points)
        })
        .collect();
    panels.push(("commanded tilt [°]".into(), tilts));
    let title = format!("Worst moment: {error_m:.4} m at {at_s:.3} s");
    figure(path, (1200, 1400), &title, (5, 1), (lo, hi), panels)
}

/// Unwrapped zxy Euler angles in degrees, as [roll φ, pitch θ, yaw ψ] series.
fn euler_series_deg(
    stream: &'static str,
    rows: impl Iterator<Item = (f64, [f64; 4])>,
) -> Result<(Vec<f64>, [Vec<f64>; 3]), PlotError> {
    let mut t = Vec::new();
    let mut angles: [Vec<f64>; 3] = Default::default();
    for (t_s, q) in rows {
        let e = EulerZxy::from_quaternion_wxyz(q).map_err(|source| PlotError::BadAttitude {
            stream,
            t_s,
            source,
        })?;
        t.push(t_s);
        angles[0].push(e.roll_rad);
        angles[1].push(e.pitch_rad);
        angles[2].push(e.yaw_rad);
    }
    let deg = |a: &Vec<f64>| unwrap_rad(a).into_iter().map(f64::to_degrees).collect();
    Ok((t, [deg(&angles[0]), deg(&angles[1]), deg(&angles[2])]))
}

/// `orientation.png`: zxy Euler angles (R = Rz(ψ)·Rx(φ)·Ry(θ), see [`crate::euler`]) in degrees,
/// each unwrapped so that a flip reads 0→180°→0; truth solid blue, setpoint dashed red.
pub fn plot_orientation(log: &FlightLog, path: &Path) -> Result<(), PlotError> {
    if log.ground_truth.is_empty() {
        return Err(PlotError::NoData {
            figure: ORIENTATION_PNG,
            stream: "ground_truth",
        });
    }
    let t_range = time_range(log.ground_truth.iter().map(|r| r.t_s));
    let (t_gt, gt) = euler_series_deg(
        "ground_truth",
        log.ground_truth.iter().map(|r| (r.t_s, r.attitude_q_wxyz)),
    )?;
    let (t_sp, sp) = euler_series_deg(
        "setpoint",
        log.setpoint.iter().map(|r| (r.t_s, r.attitude_q_wxyz)),
    )?;
    let zip = |t: &[f64], v: &[f64]| t.iter().copied().zip(v.iter().copied()).collect();
    let labels = ["roll φ (x) [°]", "pitch θ (y) [°]", "yaw ψ (z) [°]"];
    let panels = labels
        .iter()
        .enumerate()
        .map(|(i, label)| {
            let lines = vec![
                line("truth", MEASURED, false, zip(&t_gt, &gt[i])),
                line("setpoint", REFERENCE, true, zip(&t_sp, &sp[i])),
            ];
            (label.to_string(), lines)
        })
        .collect();
    figure(
        path,
        (1200, 900),
        "Orientation (zxy Euler angles)",
        (3, 1),
        t_range,
        panels,
    )
}

/// `tilt.png`: the six tilt angles in degrees, one panel per rotor (rows 1–3 left, 4–6 right);
/// measured solid blue, commanded dashed red.
pub fn plot_tilt(log: &FlightLog, path: &Path) -> Result<(), PlotError> {
    if log.actuators.is_empty() {
        return Err(PlotError::NoData {
            figure: TILT_PNG,
            stream: "actuators",
        });
    }
    let t_range = time_range(log.actuators.iter().map(|r| r.t_s));
    // split_evenly fills row by row: order panels so rotors 1–3 go down the left column.
    let panels = [0, 3, 1, 4, 2, 5]
        .iter()
        .map(|&i| {
            let meas = log
                .actuators
                .iter()
                .map(|r| (r.t_s, r.measured_tilt_rad[i].to_degrees()));
            let cmd = log
                .actuators
                .iter()
                .map(|r| (r.t_s, r.commanded_tilt_rad[i].to_degrees()));
            let lines = vec![
                line("measured", MEASURED, false, meas.collect()),
                line("commanded", REFERENCE, true, cmd.collect()),
            ];
            (format!("tilt α{} [°]", i + 1), lines)
        })
        .collect();
    figure(path, (1400, 1000), "Tilt angles", (3, 2), t_range, panels)
}

/// `rotor_speed.png`: rotor speeds as n / n_max, rotors 1..6 in the tab10 colours (see the
/// module doc); top panel commanded, bottom panel measured, a dotted grey line at 1.
pub fn plot_rotor_speed(log: &FlightLog, n_max_rad_s: f64, path: &Path) -> Result<(), PlotError> {
    if !(n_max_rad_s.is_finite() && n_max_rad_s > 0.0) {
        return Err(PlotError::InvalidRotorSpeedLimit { n_max_rad_s });
    }
    if log.actuators.is_empty() {
        return Err(PlotError::NoData {
            figure: ROTOR_SPEED_PNG,
            stream: "actuators",
        });
    }
    let t_range = time_range(log.actuators.iter().map(|r| r.t_s));
    let limit = line(
        "n_max",
        RGBColor(128, 128, 128),
        true,
        vec![(t_range.0, 1.0), (t_range.1, 1.0)],
    );
    let normalised = |measured: bool| -> Vec<Line> {
        let mut lines: Vec<Line> = (0..ROTOR_COLORS.len())
            .map(|i| {
                let points = log.actuators.iter().map(|r| {
                    let n = if measured {
                        r.measured_rotor_speed_rad_s[i]
                    } else {
                        r.commanded_rotor_speed_rad_s[i]
                    };
                    (r.t_s, n / n_max_rad_s)
                });
                line(
                    &format!("rotor {}", i + 1),
                    ROTOR_COLORS[i],
                    false,
                    points.collect(),
                )
            })
            .collect();
        lines.push(line(&limit.label, limit.color, true, limit.points.clone()));
        lines
    };
    let panels = vec![
        ("commanded n / n_max".to_string(), normalised(false)),
        ("measured n / n_max".to_string(), normalised(true)),
    ];
    figure(path, (1200, 800), "Rotor speeds", (2, 1), t_range, panels)
}
