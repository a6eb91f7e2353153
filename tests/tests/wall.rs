//! Contact with a wall (issue 12, `config/scenarios/wall.toml`): at 90° pitch the vehicle
//! pushes 5 N against a stiff wall (5000 N/m ± 30% per seed, Coulomb friction 0.3 ± 30%) and
//! slides a 0.30 m circle along it. Flown in lockstep with the hybrid position/force control
//! (position-control.toml `contact_force_control`), and again with it off, where position
//! control alone aims the tool 1 mm into the nominal wall: that must fail the force bars.
//!
//! The bars come from the default seed's flight (December 16: force RMS error 0.047 N, largest
//! 0.22 N, no cycle out of contact, 2.6 mm RMS and 5.4 mm largest position error along the
//! wall, 0.83° largest attitude error), with margin for another machine's floating point.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use voliro_system_tests::{config_copy, fly_with, number, Table};

/// The wall's figures over the scored window (pushing 5 N), from the logs.
#[derive(Debug)]
struct WallFigures {
    force_rmse_n: f64,
    force_max_error_n: f64,
    out_of_contact_cycles: usize,
    along_wall_rmse_m: f64,
    along_wall_max_m: f64,
}

/// From the truth (the wall's push, in W) against the setpoint's push, cycle by cycle. The
/// wall's normal is +x (north), the push south: the wall pushes back along +x.
fn wall_figures(dir: &Path) -> WallFigures {
    let truth = Table::read(&dir.join("ground_truth.csv"));
    let setpoint = Table::read(&dir.join("setpoint.csv"));
    let key = |t: f64| (t * 1e9).round() as i64;
    let truth_at: HashMap<i64, &Vec<f64>> = truth.rows.iter().map(|r| (key(r[0]), r)).collect();
    let (scored, push, push_nx) = (
        setpoint.column("scored"),
        setpoint.column("push_force_n"),
        setpoint.column("push_nx"),
    );
    let (y, z) = (setpoint.column("y_m"), setpoint.column("z_m"));
    let (fx, contact) = (truth.column("contact_fx_n"), truth.column("in_contact"));
    let (ty, tz) = (truth.column("y_m"), truth.column("z_m"));
    let (mut force_sq, mut force_max, mut along_sq, mut along_max) = (0.0, 0.0f64, 0.0, 0.0f64);
    let (mut cycles, mut out_of_contact) = (0, 0);
    for sp in setpoint.rows.iter().filter(|r| r[scored] == 1.0) {
        assert_eq!(
            sp[push_nx], -1.0,
            "the scored window pushes south throughout"
        );
        let gt = truth_at[&key(sp[0])];
        let error = gt[fx] - sp[push];
        force_sq += error * error;
        force_max = force_max.max(error.abs());
        if gt[contact] == 0.0 {
            out_of_contact += 1;
        }
        let along = (gt[ty] - sp[y]).hypot(gt[tz] - sp[z]);
        along_sq += along * along;
        along_max = along_max.max(along);
        cycles += 1;
    }
    assert!(
        cycles > 10_000,
        "{cycles} scored cycles in {}",
        dir.display()
    );
    let n = cycles as f64;
    WallFigures {
        force_rmse_n: (force_sq / n).sqrt(),
        force_max_error_n: force_max,
        out_of_contact_cycles: out_of_contact,
        along_wall_rmse_m: (along_sq / n).sqrt(),
        along_wall_max_m: along_max,
    }
}

const FORCE_RMSE_BAR_N: f64 = 0.15;
const FORCE_MAX_ERROR_BAR_N: f64 = 0.5;

fn fly_wall(tag: &str, force_control: bool) -> (serde_json::Value, PathBuf) {
    let config = config_copy(&format!("wall-{tag}"));
    if !force_control {
        let path = config.join("position-control.toml");
        let text = std::fs::read_to_string(&path).expect("position-control.toml");
        let from = "contact_force_control = true";
        assert!(text.contains(from), "position-control.toml has no `{from}`");
        std::fs::write(&path, text.replace(from, "contact_force_control = false"))
            .expect("write position-control.toml");
    }
    let log = config.parent().expect("scratch dir").join("log");
    (fly_with(&config, "wall", 2018, &log), log)
}

#[test]
fn the_wall_is_pushed_with_the_set_force_while_sliding_a_circle_along_it() {
    let (json, log) = fly_wall("force", true);
    assert_eq!(json["crashed"], false, "{json}");
    assert_eq!(json["ended_on_ground"], true, "{json}");
    let figures = wall_figures(&log);
    println!("force control: {figures:?}");
    assert!(figures.force_rmse_n <= FORCE_RMSE_BAR_N, "{figures:?}");
    assert!(
        figures.force_max_error_n <= FORCE_MAX_ERROR_BAR_N,
        "{figures:?}"
    );
    assert_eq!(figures.out_of_contact_cycles, 0, "{figures:?}");
    assert!(figures.along_wall_rmse_m <= 0.005, "{figures:?}");
    assert!(figures.along_wall_max_m <= 0.010, "{figures:?}");
    assert!(number(&json, "attitude_max_error_deg") <= 2.0, "{json}");
}

#[test]
fn position_control_alone_does_not_hold_the_contact_force() {
    let (json, log) = fly_wall("position", false);
    assert_eq!(json["crashed"], false, "{json}");
    let figures = wall_figures(&log);
    println!("position control alone: {figures:?}");
    // Aimed 1 mm into a wall of 5000 N/m ± 30%, a position error of a millimetre is the whole
    // force: the bars of the force-controlled flight are missed by far.
    assert!(figures.force_rmse_n > 5.0 * FORCE_RMSE_BAR_N, "{figures:?}");
    assert!(
        figures.force_max_error_n > FORCE_MAX_ERROR_BAR_N,
        "{figures:?}"
    );
}
