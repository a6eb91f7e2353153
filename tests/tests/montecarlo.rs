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
    // The worst runs, worst first, each with the command that re-flies it alone; the worst
    // one re-flown, giving the same record, with a figure of its worst moment.
    let worst = summary["worst_runs"].as_array().expect("worst_runs");
    assert_eq!(worst.len(), 2, "{summary}");
    let (ea, eb) = (
        number(&a, "position_max_error_m"),
        number(&b, "position_max_error_m"),
    );
    let worst_seed = if ea >= eb { 5 } else { 6 };
    assert_eq!(worst[0]["seed"], worst_seed, "{summary}");
    assert_eq!(summary["worst_seed"], worst_seed, "{summary}");
    let worst_record = if worst_seed == 5 { &a } else { &b };
    assert_eq!(
        worst[0]["position_max_error_at_s"],
        worst_record["position_max_error_at_s"]
    );
    let at_s = number(worst_record, "position_max_error_at_s");
    assert!(
        (number(worst_record, "scored_start_s")..=number(worst_record, "scored_end_s"))
            .contains(&at_s),
        "{worst_record}"
    );
    let replays: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("worst/replays.json")).expect("replays.json"),
    )
    .expect("JSON");
    let first = &replays[0];
    assert_eq!(first["seed"], worst_seed, "{replays}");
    assert_eq!(first["reflown_identical"], true, "{replays}");
    assert!(first["problem"].is_null(), "{replays}");
    let plot = std::path::PathBuf::from(first["plot"].as_str().expect("a plot"));
    let png = std::fs::read(&plot).expect("the worst moment's figure");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{}",
        plot.display()
    );
    let command = first["command"].as_str().expect("command");
    assert!(
        command.contains("sim hover --montecarlo ")
            && command.contains(&format!("--seed {worst_seed} ")),
        "{command}"
    );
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
