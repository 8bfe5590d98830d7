//! `sang eval groups --protocol thesis-code`, `--also-test` and `--ordered-split` as a user drives them,
//! on generated scenes (no shared data needed) with the shipped models (no training).

use std::process::{Command, Output};

use serde_json::Value;

fn sang(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sang")).args(args).output().expect("the sang binary runs")
}

fn json_of(out: &Output) -> Value {
    assert!(out.status.success(), "sang failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("output")).expect("last line is JSON")
}

const SET: &str = "synthetic:3:30:test";

fn eval(protocol: &str) -> (Value, String) {
    let out = sang(&[
        "eval",
        "groups",
        "--dataset",
        "synthetic:3:30",
        "--method",
        "igrowl",
        "--protocol",
        protocol,
        "--also-test",
        SET,
        "--json",
    ]);
    (json_of(&out), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn thesis_code_protocol_is_labelled_and_matches_its_also_test_combination() {
    let (code, stderr) = eval("thesis-code");
    assert!(code["protocol"].as_str().expect("protocol").contains("LEAKS GROUND TRUTH"), "{code}");
    assert!(stderr.contains("LEAKS GROUND TRUTH"), "no warning on stderr: {stderr}");
    let (text, _) = eval("thesis-text");
    assert_eq!(text["protocol"], "thesis-text");

    // One training (here: the shipped model) serves every combination; the main report of each
    // protocol is exactly its combination on the same frames.
    let combos = code["also_test"][SET].as_object().expect("also_test set");
    assert_eq!(combos.len(), 8, "2 decoders x 2 test graphs x 2 F1 rules: {combos:?}");
    let f1 = |v: &Value, combo: &str| v["also_test"][SET][combo]["f1_t23_mean"].as_f64().expect(combo);
    assert_eq!(code["f1_t23"].as_f64(), Some(f1(&code, "average-linkage/truth/thesis-code")));
    assert_eq!(text["f1_t23"].as_f64(), Some(f1(&text, "average-linkage/full/gcff")));
    // The thesis-code rule has no GTM.
    assert!(code["gtm"].is_null());
    assert!(text["gtm"].as_f64().is_some());
}

#[test]
fn ordered_split_tests_the_first_frames() {
    let v = json_of(&sang(&[
        "eval",
        "groups",
        "--dataset",
        "synthetic:1:40",
        "--method",
        "ahc",
        "--ordered-split",
        "10:20",
        "--json",
    ]));
    assert_eq!(v["frames"], 10);
    let v = json_of(&sang(&[
        "eval",
        "groups",
        "--dataset",
        "synthetic:1:40",
        "--method",
        "ahc",
        "--ordered-split",
        "10:20",
        "--split",
        "train",
        "--json",
    ]));
    assert_eq!(v["frames"], 20);
    assert!(!sang(&["eval", "groups", "--dataset", "synthetic:1:40", "--ordered-split", "10"])
        .status
        .success());
}

#[test]
fn epoch_search_cross_validates_every_candidate() {
    let v = json_of(&sang(&[
        "train",
        "growl",
        "--dataset",
        "synthetic:5:30",
        "--search-epochs",
        "1,3",
        "--folds",
        "2",
        "--repeats",
        "2",
        "--quiet",
        "--json",
    ]));
    let rows = v["search"].as_array().expect("search rows");
    assert_eq!(rows.len(), 2);
    for (row, epochs) in rows.iter().zip([1, 3]) {
        assert_eq!(row["epochs"], epochs);
        // 2 folds x 2 repeats validation scores behind each mean.
        assert_eq!(row["folds"], 4);
        let f1 = row["average_linkage_f1_t23_mean"].as_f64().expect("mean");
        assert!((0.0..=1.0).contains(&f1), "{row}");
    }
    // Without --search-epochs, --out is required.
    assert!(!sang(&["train", "growl", "--dataset", "synthetic:5:30"]).status.success());
}

/// A fresh directory under the system's temp dir, removed with the returned guard.
fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("sang-protocols-{name}-")).tempdir().expect("temp dir")
}

/// Leave-one-venue-out over three generated "venues" (seeds 1-3), two epochs per fold.
fn lovo(extra: &[&str], checkpoint: &std::path::Path) -> Output {
    let mut args = vec![
        "eval",
        "groups",
        "--protocol",
        "lovo",
        "--venues",
        "synthetic:1:12,synthetic:2:12,synthetic:3:12",
        "--epochs",
        "2",
        "--json",
        "--checkpoint",
        checkpoint.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    sang(&args)
}

#[test]
fn leave_one_venue_out_scores_every_frame_of_each_venue_and_resumes() {
    let guard = scratch("lovo");
    let dir = guard.path().to_path_buf();
    let ckpt = dir.join("lovo.jsonl");
    let _ = std::fs::remove_file(&ckpt);
    let v = json_of(&lovo(&["--method", "growl", "--synthetic", "synthetic-venues:9:10"], &ckpt));
    assert_eq!(v["protocol"], "leave-one-venue-out");
    let venues = v["venues"].as_array().expect("per-venue rows");
    assert_eq!(venues.len(), 3);
    for (k, row) in venues.iter().enumerate() {
        assert_eq!(row["venue"], format!("synthetic:{}:12", k + 1));
        assert_eq!(row["frames"], 12, "every frame of the held-out venue is scored: {row}");
        let trained: Vec<&str> =
            row["trained_on"].as_array().expect("trained_on").iter().map(|s| s.as_str().unwrap()).collect();
        assert_eq!(trained.len(), 3, "{trained:?}");
        assert!(!trained.iter().any(|t| t.starts_with(&format!("synthetic:{}:12", k + 1))), "{trained:?}");
        assert!(trained.contains(&"synthetic-venues:9:10 (10 frames)"), "{trained:?}");
    }
    let mean = venues.iter().map(|r| r["f1_t23_mean"].as_f64().unwrap()).sum::<f64>() / 3.0;
    assert!((v["f1_t23"].as_f64().unwrap() - mean).abs() < 1e-12);
    // One checkpoint line per fold; a rerun reads them back instead of training again.
    let lines = std::fs::read_to_string(&ckpt).expect("checkpoint").lines().count();
    assert_eq!(lines, 3);
    let again = lovo(&["--method", "growl", "--synthetic", "synthetic-venues:9:10"], &ckpt);
    assert!(String::from_utf8_lossy(&again.stderr).contains("3 of 3 folds already"));
    assert_eq!(json_of(&again)["f1_t23"], v["f1_t23"]);
}

#[test]
fn leave_one_venue_out_refuses_a_venue_that_holds_another_venues_frames() {
    let guard = scratch("lovo-leak");
    let copy = guard.path().join("copy.jsonl");
    let out = sang(&["data", "convert", "synthetic:2:12", copy.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let venues = format!("synthetic:1:12,synthetic:2:12,{}", copy.display());
    let out = sang(&[
        "eval",
        "groups",
        "--protocol",
        "lovo",
        "--method",
        "growl",
        "--epochs",
        "1",
        "--venues",
        &venues,
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("leak"), "{err}");
    // --dataset belongs to the other protocols.
    let out = sang(&["eval", "groups", "--protocol", "lovo", "--dataset", "synth"]);
    assert!(!out.status.success());
}

#[test]
fn robustness_curves_start_at_the_plain_scores_and_write_both_plots() {
    let guard = scratch("robust");
    let prefix = guard.path().join("curve");
    let v = json_of(&sang(&[
        "eval",
        "robustness",
        "--venues",
        "synthetic:4:20",
        "--orientation-deg",
        "0,90",
        "--position-cm",
        "0,80",
        "--out-prefix",
        prefix.to_str().expect("utf-8 path"),
        "--json",
    ]));
    let plain = |method: &str| {
        json_of(&sang(&[
            "eval",
            "groups",
            "--dataset",
            "synthetic:4:20",
            "--split",
            "all",
            "--method",
            method,
            "--json",
        ]))["f1_t23"]
            .as_f64()
            .expect("f1")
    };
    for (key, method) in [("learnt", "igrowl"), ("ahc", "ahc")] {
        for kind in ["orientation", "position"] {
            let curve: Vec<f64> =
                v[kind][key].as_array().expect("curve").iter().map(|x| x.as_f64().unwrap()).collect();
            assert_eq!(curve.len(), 2);
            assert!((curve[0] - plain(method)).abs() < 1e-12, "{kind} {key}: no noise is the plain score");
            assert!(curve[1] < curve[0], "{kind} {key}: heavy noise must cost F1: {curve:?}");
        }
    }
    for kind in ["orientation", "position"] {
        let png = std::fs::read(format!("{}-{kind}.png", prefix.display())).expect("png written");
        assert_eq!(&png[1..4], b"PNG");
    }
}
