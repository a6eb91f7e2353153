//! Monte-Carlo run sets (`voliro sim <scenario> --runs N --jobs J`): runs fly in parallel as
//! independent stacks, each with the plant its own seed draws, and their records summarise into
//! one table, the same whether flown as a set or merged from the per-run files.

use voliro_system_tests::{config_dir, json_of, number, scratch_dir, voliro_with_config};

#[test]
fn two_runs_fly_in_parallel_with_their_own_plants_and_merge_into_the_same_table() {
    let out = scratch_dir("montecarlo-set");
    let config = config_dir();
    let out_arg = out.to_str().expect("utf-8 path");
    let set = json_of(&voliro_with_config(
        &config,
        &[
            "sim",
            "hover",
            "--runs",
            "2",
            "--jobs",
            "2",
            "--first-seed",
            "5",
            "--out",
            out_arg,
            "--json",
        ],
    ));
    let summary = &set[0];
    assert_eq!(summary["runs"], 2, "{summary}");
    assert_eq!(summary["flown"], 2, "{summary}");
    assert_eq!(summary["failed"], 0, "{summary}");
    assert_eq!(summary["crashed"], 0, "{summary}");
    let read = |seed: u64| -> serde_json::Value {
        let path = out.join("runs").join(format!("{seed}.json"));
        serde_json::from_str(&std::fs::read_to_string(&path).expect("a record per run"))
            .expect("JSON")
    };
    let (a, b) = (read(5), read(6));
    assert_eq!((a["seed"].as_u64(), b["seed"].as_u64()), (Some(5), Some(6)));
    // Each run drew its own plant, and it is not the model.
    assert_ne!(a["montecarlo_draw"], b["montecarlo_draw"]);
    assert_ne!(number(&a["montecarlo_draw"], "mass_scale"), 1.0);
    // Two stacks at once in their own namespaces: both flew the whole hover.
    for run in [&a, &b] {
        assert_eq!(run["ended_on_ground"], true, "{run}");
        assert!(number(run, "position_rmse_m") < 0.05, "{run}");
    }
    // The table's p50 of two values is their mean, its max the larger.
    let rmse = summary["metrics"]
        .as_array()
        .expect("metrics")
        .iter()
        .find(|m| m["metric"] == "position_rmse_m")
        .expect("position_rmse_m summarised");
    let (ra, rb) = (number(&a, "position_rmse_m"), number(&b, "position_rmse_m"));
    assert!(
        (number(rmse, "p50") - 0.5 * (ra + rb)).abs() < 1e-12,
        "{rmse}"
    );
    assert_eq!(number(rmse, "max"), ra.max(rb));
    // The same records merged from their files give the same summary.
    let files = [out.join("runs/5.json"), out.join("runs/6.json")];
    let merged = json_of(&voliro_with_config(
        &config,
        &[
            "sim",
            "--merge",
            files[0].to_str().unwrap(),
            files[1].to_str().unwrap(),
            "--json",
        ],
    ));
    assert_eq!(&merged, summary);
}
