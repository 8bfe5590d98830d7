//! The `sang` command line as a user drives it: contracts of DESIGN.md's "Command line" section.

use std::process::{Command, Output};

use serde_json::Value;

fn sang(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sang")).args(args).output().expect("the sang binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = sang(args);
    assert!(out.status.success(), "sang {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// `--json` prints one JSON object as the last line of stdout.
fn last_json(stdout: &str) -> Value {
    let last = stdout.lines().last().expect("some output");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {last}"))
}

/// A fresh directory under the system's temp dir, removed with the returned guard.
fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("sang-cli-{name}-")).tempdir().expect("temp dir")
}

#[test]
fn eval_groups_json_names_every_contract_field() {
    let v = last_json(&ok(&["eval", "groups", "--dataset", "synthetic:1:50", "--method", "ahc", "--json"]));
    for k in [
        "frames",
        "f1_t23",
        "f1_t1",
        "gtm",
        "precision_t23",
        "recall_t23",
        "frame_mean_f1_t23",
        "count_mae",
        "count_rmse",
        "us_per_frame",
    ] {
        assert!(v.get(k).is_some(), "missing {k} in {v}");
    }
    // The default split is the held-out 40 %.
    assert_eq!(v["frames"], 20);
    let f1 = v["f1_t23"].as_f64().expect("number");
    assert!((0.0..=1.0).contains(&f1));
}

#[test]
fn repeated_runs_report_mean_and_std() {
    let v = last_json(&ok(&["eval", "groups", "--dataset", "synthetic:2:40", "--runs", "3", "--json"]));
    assert_eq!(v["runs"], 3);
    assert!(v["f1_t23_mean"].as_f64().is_some());
    assert!(v["f1_t23_std"].as_f64().expect("std") >= 0.0);
}

#[test]
fn groups_output_scores_the_same_as_running_the_method() {
    let guard = scratch("roundtrip");
    let dir = guard.path().to_path_buf();
    let frames = dir.join("frames.jsonl");
    let groups = dir.join("groups.jsonl");
    let (f, g) = (frames.to_str().expect("path"), groups.to_str().expect("path"));
    ok(&["data", "convert", "synthetic:3:30", f]);
    ok(&["groups", "--method", "ahc", "--input", f, "--output", g]);

    let text = std::fs::read_to_string(&groups).expect("groups written");
    let input = std::fs::read_to_string(&frames).expect("frames written");
    assert_eq!(text.lines().count(), 30);
    for (gl, fl) in text.lines().zip(input.lines()) {
        let gv: Value = serde_json::from_str(gl).expect("groups line is JSON");
        let fv: Value = serde_json::from_str(fl).expect("frames line is JSON");
        assert_eq!(gv["t"], fv["t"]);
        // Every person is in exactly one group.
        let mut ids: Vec<u64> = gv["groups"]
            .as_array()
            .expect("groups")
            .iter()
            .flat_map(|g| g.as_array().expect("group").iter().map(|i| i.as_u64().expect("id")))
            .collect();
        let mut want: Vec<u64> =
            fv["people"].as_array().expect("people").iter().map(|p| p["id"].as_u64().expect("id")).collect();
        ids.sort_unstable();
        want.sort_unstable();
        assert_eq!(ids, want);
    }

    let direct = last_json(&ok(&["eval", "groups", "--dataset", f, "--split", "all", "--json"]));
    let scored =
        last_json(&ok(&["eval", "groups", "--dataset", f, "--predictions", g, "--split", "all", "--json"]));
    for k in ["frames", "f1_t23", "f1_t1", "gtm", "count_mae"] {
        assert_eq!(direct[k], scored[k], "{k} differs");
    }
}

#[test]
fn unknown_dataset_is_a_clear_error() {
    let out = sang(&["eval", "groups", "--dataset", "no-such-dataset"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-such-dataset"), "error does not name the argument: {err}");
}

#[test]
fn a_node_refuses_a_fault_it_cannot_play() {
    for (stage, fault, says) in [
        ("policy", "planner_dead", "SIGKILL"),
        ("sim", "nan_command", "not node sim's"),
        ("policy", "no_such_fault", "unknown fault"),
    ] {
        let out =
            sang(&["node", stage, "--prefix", "sang-test-refuse", "--policy", "none", "--on-sigusr1", fault]);
        assert!(!out.status.success(), "{stage} {fault}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{stage} {fault}: {err}");
    }
}

#[test]
fn predictions_missing_a_frame_are_refused() {
    let guard = scratch("missing");
    let dir = guard.path().to_path_buf();
    let frames = dir.join("frames.jsonl");
    let f = frames.to_str().expect("path");
    ok(&["data", "convert", "synthetic:4:5", f]);
    let pred = dir.join("pred.jsonl");
    std::fs::write(&pred, "{\"t\": 12345.0, \"groups\": [[1, 2]]}\n").expect("write");
    let out = sang(&[
        "eval",
        "groups",
        "--dataset",
        f,
        "--predictions",
        pred.to_str().expect("p"),
        "--split",
        "all",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no frame at t="));
}

#[test]
fn shipped_igrowl_runs_from_the_command_line() {
    let v = last_json(&ok(&[
        "eval",
        "groups",
        "--dataset",
        "synthetic:1:20",
        "--method",
        "igrowl",
        "--split",
        "all",
        "--json",
    ]));
    assert_eq!(v["frames"], 20);
    assert!(v["method"].as_str().expect("method").starts_with("igrowl"));
    assert!(v["f1_t23"].as_f64().expect("f1") > 0.5, "{v}");
}

#[test]
fn repeated_runs_resume_from_a_checkpoint() {
    let guard = scratch("checkpoint");
    let dir = guard.path().to_path_buf();
    let ckpt = dir.join("runs.jsonl");
    let _ = std::fs::remove_file(&ckpt);
    let c = ckpt.to_str().expect("path");
    let args = ["eval", "groups", "--dataset", "synthetic:5:30", "--runs", "3", "--json", "--checkpoint", c];
    let first = last_json(&ok(&args));
    assert_eq!(std::fs::read_to_string(&ckpt).expect("checkpoint written").lines().count(), 3);
    // A stopped job: keep two runs, resume, and get the same answer with only one run recomputed.
    let kept: Vec<String> =
        std::fs::read_to_string(&ckpt).expect("read").lines().take(2).map(String::from).collect();
    std::fs::write(&ckpt, kept.join("\n") + "\n").expect("truncate");
    let out = sang(&args);
    assert!(String::from_utf8_lossy(&out.stderr).contains("resuming: 2 of 3 runs"));
    let resumed = last_json(&String::from_utf8(out.stdout).expect("utf-8"));
    assert_eq!(first["f1_t23_mean"], resumed["f1_t23_mean"]);
    // A checkpoint of another command is refused rather than mixed in.
    let other = sang(&["eval", "groups", "--dataset", "synthetic:6:30", "--runs", "3", "--checkpoint", c]);
    assert!(!other.status.success());
}

#[test]
fn bench_perception_times_the_most_crowded_scenes() {
    let out = ok(&["bench", "perception", "--scenes", "4", "--keep", "2", "--runs", "6", "--json"]);
    let v = last_json(&out);
    assert_eq!(v["runs"], 6);
    assert_eq!(v["scenes"], 2);
    assert_eq!(v["scenes_rendered"], 4);
    assert!(v["people_in_view_min"].as_u64().unwrap() <= v["people_in_view_max"].as_u64().unwrap());
    for k in ["p50_us", "p99_us", "max_us", "cpu_p50_us", "cpu_p99_us", "p99_over_p50"] {
        assert!(v[k].as_f64().is_some_and(|x| x > 0.0), "{k}: {}", v[k]);
    }
    assert!(v["p50_us"].as_f64() <= v["p99_us"].as_f64());
    // Where the time goes: the cycle thread's sections and each network's worker thread, in CPU time.
    let names: Vec<&str> =
        v["sections"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "cycle thread",
            "cycle: detect",
            "cycle: place",
            "cycle: orient",
            "detector worker",
            "orientation worker"
        ]
    );
    for s in v["sections"].as_array().unwrap() {
        assert!(
            s["p50_us"].as_f64().is_some_and(|x| x > 0.0) && s["p50_us"].as_f64() <= s["p99_us"].as_f64(),
            "{s}"
        );
    }
    // Zero runs is a clear error, not a division by zero.
    let bad = sang(&["bench", "perception", "--runs", "0"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("at least 1"));
}
