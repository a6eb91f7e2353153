use super::*;

fn shipped(file: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(file);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn ports(text: &str) -> Vec<String> {
    let table: toml::Table = toml::from_str(text).unwrap();
    table["drive"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["port"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn the_vehicle_s_ports_move_into_the_hardware_dir_and_nothing_else_changes() {
    let text = shipped("tilt-driver.toml");
    let dir = Path::new("/tmp/run/hardware");
    let out = rewrite_tilt_ports(&text, dir).unwrap();
    let expected: Vec<String> = (0..6)
        .map(|i| format!("/tmp/run/hardware/ttyUSB{i}"))
        .collect();
    assert_eq!(ports(&out), expected);
    // The comments are still there, and every other line is unchanged.
    let changed: Vec<(&str, &str)> = text
        .lines()
        .zip(out.lines())
        .filter(|(a, b)| a != b)
        .collect();
    assert_eq!(changed.len(), 6, "{changed:?}");
    assert!(changed.iter().all(|(a, _)| a.starts_with("port = ")));
    assert_eq!(text.lines().count(), out.lines().count());
}

#[test]
fn a_shared_line_stays_one_port() {
    let out = rewrite_tilt_ports(&shipped("tilt-driver-shared.toml"), Path::new("/h")).unwrap();
    assert_eq!(ports(&out), vec!["/h/ttyUSB0".to_string(); 6]);
}

#[test]
fn ports_with_the_same_file_name_stay_apart() {
    let text = "baud_rate = 115200\n[[drive]]\nname = \"a\"\nport = \"/dev/x/tty0\"\n\
                [[drive]]\nname = \"b\"\nport = \"/dev/y/tty0\"\n[[drive]]\nname = \"c\"\nport = \"/dev/x/tty0\"\n";
    let out = rewrite_tilt_ports(text, Path::new("/h")).unwrap();
    assert_eq!(ports(&out), ["/h/tty0", "/h/tty0-2", "/h/tty0"]);
}

#[test]
fn a_port_that_is_also_written_elsewhere_is_not_rewritten_blindly() {
    // The same quoted text as another key's value: a textual edit would change that key too.
    let text = "note = \"/dev/ttyUSB0\"\n[[drive]]\nname = \"a\"\nport = \"/dev/ttyUSB0\"\n";
    let e = rewrite_tilt_ports(text, Path::new("/h")).unwrap_err();
    assert!(e.to_string().contains("more than the port names"), "{e}");
}

#[test]
fn the_bridge_talks_udp_to_the_emulated_fc() {
    let text = shipped("esc-bridge.toml");
    let out = rewrite_bridge_address(&text, "127.0.0.1:40123".parse().unwrap()).unwrap();
    let table: toml::Table = toml::from_str(&out).unwrap();
    assert_eq!(table["address"].as_str(), Some("udpout:127.0.0.1:40123"));
    let differing = text
        .lines()
        .zip(out.lines())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(differing, 1);
}

#[test]
fn the_endpoint_file_is_read_and_a_dead_simulator_ends_the_wait() {
    let dir = std::env::temp_dir().join(format!("voliro-endpoint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let _ = std::fs::remove_file(dir.join("endpoint.json"));
    let e =
        wait_for_endpoint(&dir, Duration::from_secs(10), || bail!("simulator exited")).unwrap_err();
    assert!(e.to_string().contains("simulator exited"));
    std::fs::write(dir.join("endpoint.json"), r#"{"fc_udp": "127.0.0.1:5000"}"#).unwrap();
    let a = wait_for_endpoint(&dir, Duration::from_secs(10), || Ok(())).unwrap();
    assert_eq!(a, "127.0.0.1:5000".parse().unwrap());
    std::fs::write(dir.join("endpoint.json"), r#"{"fc_udp": "10.0.0.1:5000"}"#).unwrap();
    assert!(wait_for_endpoint(&dir, Duration::from_secs(10), || Ok(())).is_err());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_directory_voliro_did_not_make_is_never_replaced() {
    let work = std::env::temp_dir().join(format!("voliro-prepare-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    // Someone's own directory where the run's would go.
    std::fs::create_dir_all(work.join("emulated")).unwrap();
    std::fs::write(work.join("emulated/precious.txt"), "keep me").unwrap();
    let e = prepare(&source, &work).unwrap_err();
    assert!(e.to_string().contains("refusing"), "{e}");
    assert!(work.join("emulated/precious.txt").is_file());
    // A run's own directory is replaced by the next run.
    std::fs::remove_dir_all(work.join("emulated")).unwrap();
    let dirs = prepare(&source, &work).unwrap();
    assert!(dirs.config_dir.join("scenarios/hover.toml").is_file());
    let again = prepare(&source, &work).unwrap();
    assert_eq!(again, dirs);
    let tilt = std::fs::read_to_string(dirs.config_dir.join("tilt-driver.toml")).unwrap();
    assert!(ports(&tilt)
        .iter()
        .all(|p| Path::new(p).starts_with(&dirs.hardware_dir)));
    let _ = std::fs::remove_dir_all(work);
}
