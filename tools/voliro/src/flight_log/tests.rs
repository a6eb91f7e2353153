use super::sample::{noisy_flip_log, temp_dir};
use super::*;

fn read_lines(dir: &std::path::Path, file: &str) -> Vec<String> {
    std::fs::read_to_string(dir.join(file))
        .expect("file written")
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn csv_round_trip_is_exact() {
    let mut log = noisy_flip_log(500, 1);
    // Values whose text form is unusual: signed zero, subnormal, huge, and a long fraction.
    log.ground_truth[3].position_m = [-0.0, 5e-324, 1.7976931348623157e308];
    log.estimate[4].velocity_m_s = [0.1 + 0.2, -1e-300, 123456789.00000001];
    log.actuators[2].saturated_rotor_mask = u32::MAX;
    let dir = temp_dir("roundtrip");
    write_csv_dir(&log, &dir).expect("write");
    let back = read_csv_dir(&dir).expect("read");
    assert_eq!(back, log);
    // PartialEq treats −0.0 == 0.0: check the sign bit survived too.
    assert!(back.ground_truth[3].position_m[0].is_sign_negative());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn headers_are_the_documented_ones() {
    let log = noisy_flip_log(3, 2);
    let dir = temp_dir("headers");
    write_csv_dir(&log, &dir).expect("write");
    let expect = [
        (GROUND_TRUTH_FILE, "t_s,x_m,y_m,z_m,qw,qx,qy,qz,vx_m_s,vy_m_s,vz_m_s,p_rad_s,q_rad_s,r_rad_s,on_ground,crashed,contact_fx_n,contact_fy_n,contact_fz_n,in_contact"),
        (SETPOINT_FILE, "t_s,x_m,y_m,z_m,qw,qx,qy,qz,scored,phase,failsafe,push_nx,push_ny,push_nz,push_force_n"),
        (ESTIMATE_FILE, "t_s,x_m,y_m,z_m,qw,qx,qy,qz,vx_m_s,vy_m_s,vz_m_s,gyro_bias_x_rad_s,gyro_bias_y_rad_s,gyro_bias_z_rad_s,accel_bias_x_m_s2,accel_bias_y_m_s2,accel_bias_z_m_s2,tracking,status,var_x_m2,var_y_m2,var_z_m2,var_att_x_rad2,var_att_y_rad2,var_att_z_rad2"),
        (ACTUATORS_FILE, "t_s,n_cmd_1_rad_s,n_cmd_2_rad_s,n_cmd_3_rad_s,n_cmd_4_rad_s,n_cmd_5_rad_s,n_cmd_6_rad_s,n_meas_1_rad_s,n_meas_2_rad_s,n_meas_3_rad_s,n_meas_4_rad_s,n_meas_5_rad_s,n_meas_6_rad_s,tilt_cmd_1_rad,tilt_cmd_2_rad,tilt_cmd_3_rad,tilt_cmd_4_rad,tilt_cmd_5_rad,tilt_cmd_6_rad,tilt_meas_1_rad,tilt_meas_2_rad,tilt_meas_3_rad,tilt_meas_4_rad,tilt_meas_5_rad,tilt_meas_6_rad,saturated_mask,failed_rotor_mask,fixed_tilt_mask"),
    ];
    for (file, header) in expect {
        let lines = read_lines(&dir, file);
        assert_eq!(lines[0], header, "{file}");
        assert_eq!(lines.len(), 4, "{file}: header + 3 rows");
    }
    // Spot-check the column order of one actuator row against the struct fields.
    let row = &log.actuators[1];
    let fields: Vec<String> = read_lines(&dir, ACTUATORS_FILE)[2]
        .split(',')
        .map(str::to_string)
        .collect();
    assert_eq!(fields[1], row.commanded_rotor_speed_rad_s[0].to_string());
    assert_eq!(fields[7], row.measured_rotor_speed_rad_s[0].to_string());
    assert_eq!(fields[13], row.commanded_tilt_rad[0].to_string());
    assert_eq!(fields[19], row.measured_tilt_rad[0].to_string());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn identical_logs_give_identical_bytes() {
    let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
    write_csv_dir(&noisy_flip_log(200, 3), &a).expect("write a");
    write_csv_dir(&noisy_flip_log(200, 3), &b).expect("write b");
    for file in [
        GROUND_TRUTH_FILE,
        SETPOINT_FILE,
        ESTIMATE_FILE,
        ACTUATORS_FILE,
    ] {
        let (fa, fb) = (std::fs::read(a.join(file)), std::fs::read(b.join(file)));
        assert_eq!(fa.expect("a"), fb.expect("b"), "{file}");
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

/// Writes a good log, then replaces `line` (1-based) of `file` with `text`.
fn corrupted(file: &str, line: usize, text: &str) -> ReadError {
    let dir = temp_dir("corrupt");
    write_csv_dir(&noisy_flip_log(5, 4), &dir).expect("write");
    let mut lines = read_lines(&dir, file);
    lines[line - 1] = text.to_string();
    std::fs::write(dir.join(file), lines.join("\n") + "\n").expect("rewrite");
    let err = read_csv_dir(&dir).expect_err("corrupt file must fail");
    let _ = std::fs::remove_dir_all(&dir);
    err
}

#[test]
fn bad_field_names_file_line_and_column() {
    let err = corrupted(SETPOINT_FILE, 3, "0.001,0,0,-1,1,0,0,0,yes,1,0,0,0,0,0");
    let msg = err.to_string();
    assert!(
        matches!(
            err,
            ReadError::Field {
                file: SETPOINT_FILE,
                line: 3,
                column: 9,
                column_name: "scored",
                ..
            }
        ),
        "{msg}"
    );
    assert!(
        msg.contains("setpoint.csv") && msg.contains("line 3") && msg.contains("column 9"),
        "{msg}"
    );

    let err = corrupted(
        GROUND_TRUTH_FILE,
        4,
        "0.002,1,2,x3,1,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0",
    );
    assert!(
        matches!(
            err,
            ReadError::Field {
                file: GROUND_TRUTH_FILE,
                line: 4,
                column: 4,
                column_name: "z_m",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn wrong_field_count_and_header_are_reported() {
    let err = corrupted(ESTIMATE_FILE, 2, "0,1,2");
    assert!(
        matches!(
            err,
            ReadError::FieldCount {
                file: ESTIMATE_FILE,
                line: 2,
                expected: 25,
                found: 3
            }
        ),
        "{err}"
    );
    let err = corrupted(ACTUATORS_FILE, 1, "t_s,n_cmd_1_rad_s,oops");
    assert!(
        matches!(
            err,
            ReadError::Header {
                file: ACTUATORS_FILE,
                column: 3,
                expected: "n_cmd_2_rad_s",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn missing_file_is_reported() {
    let dir = temp_dir("missing");
    write_csv_dir(&noisy_flip_log(5, 5), &dir).expect("write");
    std::fs::remove_file(dir.join(ESTIMATE_FILE)).expect("remove");
    let err = read_csv_dir(&dir).expect_err("missing file");
    assert!(matches!(err, ReadError::Open { .. }), "{err}");
    assert!(err.to_string().contains("estimate.csv"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
