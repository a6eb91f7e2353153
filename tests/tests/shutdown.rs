//! A finished run leaves nothing behind: every process stopped on SIGTERM and removed its
//! iceoryx2 node, and two runs in different namespaces do not meet.

use voliro_runtime::args::ServiceArgs;
use voliro_runtime::bus::{list_nodes, Bus};
use voliro_system_tests::{config_dir, json_of, scratch_dir, voliro};

#[test]
fn parallel_runs_stay_apart_and_leave_no_nodes_behind() {
    let namespaces = [
        format!("clean-a{}", std::process::id()),
        format!("clean-b{}", std::process::id()),
    ];
    let runs: Vec<_> = namespaces
        .iter()
        .map(|ns| {
            let ns = ns.clone();
            std::thread::spawn(move || {
                let log = scratch_dir(&ns);
                let output = voliro(&[
                    "sim",
                    "hover",
                    "--namespace",
                    &ns,
                    "--log",
                    log.to_str().unwrap(),
                    "--json",
                ]);
                (json_of(&output), log)
            })
        })
        .collect();
    let results: Vec<_> = runs.into_iter().map(|r| r.join().unwrap()).collect();
    // Same seed, separate namespaces: if the stacks had seen each other's messages, their
    // logs would differ.
    let truth = |dir: &std::path::Path| std::fs::read(dir.join("ground_truth.csv")).unwrap();
    assert!(truth(&results[0].1) == truth(&results[1].1));
    for (json, _) in &results {
        assert_eq!(json["crashed"], false);
    }
    // The listing sees a node of a namespace while it lives, so an empty result below means
    // something.
    let probe_args = ServiceArgs::new(config_dir(), namespaces[0].clone());
    let probe = Bus::open("probe", &probe_args).unwrap();
    let probe_name = format!("probe#{}@{}", std::process::id(), namespaces[0]);
    assert!(list_nodes(&config_dir())
        .unwrap()
        .iter()
        .any(|n| n.name == probe_name));
    drop(probe);
    let leftovers: Vec<_> = list_nodes(&config_dir())
        .unwrap()
        .into_iter()
        .filter(|n| {
            namespaces
                .iter()
                .any(|ns| n.name.ends_with(&format!("@{ns}")))
        })
        .collect();
    assert!(leftovers.is_empty(), "nodes left behind: {leftovers:?}");
}
