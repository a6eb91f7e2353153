//! The ground link's end-to-end tests share these: a config copy whose bridge listens and
//! sends on free ports, and the flight's ground truth to judge a ground station's flight by.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use crate::{bin_dir, config_copy, json_of, Table};

/// A free UDP port on the loopback (bound and released: another process may take it first,
/// which the bridge's bind would then report).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free UDP port")
        .port()
}

/// One ground-link run: its config, its log directory, its namespace and its two ports.
pub struct Run {
    pub config: PathBuf,
    pub log: PathBuf,
    pub namespace: String,
    pub bridge_port: u16,
    pub station_port: u16,
}

/// A config copy for `tag` whose bridge listens on the loopback's free port and sends its
/// telemetry to another; `edit` changes gcs-bridge.toml's text (and may change other files).
pub fn prepare(tag: &str, edit: impl FnOnce(&Path, &mut String)) -> Run {
    let config = config_copy(&format!("gcs-{tag}"));
    let log = config.parent().unwrap().join("log");
    let (bridge_port, station_port) = (free_udp_port(), free_udp_port());
    let path = config.join("gcs-bridge.toml");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text = text
        .replace(
            "listen = \"0.0.0.0:14580\"",
            &format!("listen = \"127.0.0.1:{bridge_port}\""),
        )
        .replace(
            "ground_station = \"127.0.0.1:14550\"",
            &format!("ground_station = \"127.0.0.1:{station_port}\""),
        );
    edit(&config, &mut text);
    std::fs::write(&path, text).unwrap();
    Run {
        config,
        log,
        namespace: format!("gcs{tag}{}", std::process::id()),
        bridge_port,
        station_port,
    }
}

/// `voliro sim gcs-offboard --realtime --with gcs-bridge` on `run`'s config, with `extra`
/// arguments, its JSON on stdout.
pub fn start_stack(run: &Run, extra: &[&str]) -> Child {
    Command::new(bin_dir().join("voliro"))
        .args([
            "sim",
            "gcs-offboard",
            "--realtime",
            "--json",
            "--with",
            "gcs-bridge",
        ])
        .args(extra)
        .args(["--namespace", &run.namespace])
        .arg("--log")
        .arg(&run.log)
        .arg("--config-dir")
        .arg(&run.config)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start voliro sim")
}

/// The JSON line a stack started by [`start_stack`] printed when it ended.
pub fn stack_result(child: Child) -> serde_json::Value {
    json_of(&child.wait_with_output().expect("voliro sim"))
}

/// Ground truth, as (t_ms, position, attitude).
pub fn truth(log: &Path) -> Vec<(f64, [f64; 3], [f64; 4])> {
    let t = Table::read(&log.join("ground_truth.csv"));
    let c = |n: &str| t.column(n);
    let (ct, cx, cy, cz) = (c("t_s"), c("x_m"), c("y_m"), c("z_m"));
    let (cw, ci, cj, ck) = (c("qw"), c("qx"), c("qy"), c("qz"));
    t.rows
        .iter()
        .map(|r| {
            (
                r[ct] * 1000.0,
                [r[cx], r[cy], r[cz]],
                [r[cw], r[ci], r[cj], r[ck]],
            )
        })
        .collect()
}

/// The truth row at or just after `t_ms` (the last row after the end).
pub fn truth_at(truth: &[(f64, [f64; 3], [f64; 4])], t_ms: f64) -> &(f64, [f64; 3], [f64; 4]) {
    let i = truth.partition_point(|r| r.0 < t_ms).min(truth.len() - 1);
    &truth[i]
}

/// The distance between two points, m.
pub fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The angle between two attitudes, rad.
pub fn angle(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    2.0 * dot.abs().min(1.0).acos()
}
