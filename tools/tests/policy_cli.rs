//! `sang train policy` and `sang eval nav` keep their command-line contracts: the files a run
//! writes, resuming from its checkpoint, and the JSON field names DESIGN.md fixes.

use std::process::Command;

fn sang(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sang")).args(args).output().expect("the sang binary runs")
}

#[test]
fn train_writes_weights_checkpoint_and_curve_and_resumes() {
    let dir = std::env::temp_dir().join(format!("sang-policy-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("p.safetensors");
    let o = out.to_str().unwrap();
    let common = [
        "train",
        "policy",
        "--reward",
        "do2019",
        "--setting",
        "ps",
        "--arch",
        "tiny",
        "--envs",
        "2",
        "--seed",
        "4",
        "--checkpoint-every",
        "2",
        "--eval-episodes",
        "2",
        "--quiet",
        "--json",
        "--out",
        o,
    ];
    let mut first: Vec<&str> = common.to_vec();
    first.extend(["--updates", "2"]);
    let r = sang(&first);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    for suffix in ["", ".ckpt", ".ckpt.csv", ".curve.png", ".curve.png.csv"] {
        let p = format!("{o}{suffix}");
        assert!(std::path::Path::new(&p).is_file(), "{p} missing");
    }
    let mut more: Vec<&str> = common.to_vec();
    more.extend(["--updates", "4", "--resume"]);
    let r = sang(&more);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(v["updates"], 4, "resumed from update 2 and ran to 4: {v}");
    assert_eq!(v["env_steps"], 4 * 2 * 20);
    let net = sang_planner::policy::PolicyNet::from_file(&out).unwrap();
    assert_eq!(net.metadata()["policy"], "do2019");
    assert_eq!(net.metadata()["updates"], "4");

    let records = dir.join("records.jsonl");
    let r = sang(&[
        "eval",
        "nav",
        "--policy",
        o,
        "--setting",
        "ps",
        "--episodes",
        "3",
        "--json",
        "--records",
        records.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let stdout = String::from_utf8_lossy(&r.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    for key in [
        "episodes",
        "success_rate",
        "collision_rate",
        "timeout_rate",
        "time_to_goal_s",
        "path_length_m",
        "smoothness",
        "min_dist_humans_m",
        "min_dist_group_centroids_m",
        "ospace_breaches",
    ] {
        assert!(v.get(key).is_some(), "eval nav --json lacks {key}: {v}");
    }
    assert_eq!(v["episodes"], 3);
    let rates = v["success_rate"].as_f64().unwrap()
        + v["collision_rate"].as_f64().unwrap()
        + v["timeout_rate"].as_f64().unwrap();
    assert!((rates - 1.0).abs() < 1e-9, "outcome rates sum to {rates}");
    // One record per episode, agreeing with the summary.
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&records)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3, "one record per episode");
    let goals = lines.iter().filter(|e| e["outcome"] == "goal").count() as f64;
    assert!((goals / 3.0 - v["success_rate"].as_f64().unwrap()).abs() < 1e-9);
    assert!(lines.iter().all(|e| e["passable"].is_boolean() && e["seed"].is_u64()));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_nav_rejects_a_missing_policy_file_with_a_message() {
    let r = sang(&["eval", "nav", "--policy", "/nonexistent/p.safetensors", "--episodes", "1"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("loading policy"));
}

#[test]
fn mirror_crowd_is_refused_for_synthetic_crowds_with_a_clear_error() {
    let out = std::env::temp_dir().join(format!("sang-mirror-{}.safetensors", std::process::id()));
    let r = sang(&[
        "train",
        "policy",
        "--mirror-crowd",
        "--updates",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success(), "mirroring synthetic crowds should be refused");
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("mirroring applies to a recorded crowd"), "{err}");
    assert!(!out.exists(), "no weights written on a refused run");
}
