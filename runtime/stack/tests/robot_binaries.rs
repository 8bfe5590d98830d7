//! The robot binaries: `sang-robot` gives main's digest for main's recorded run, in-process and as
//! the launcher of `sang-node` processes, and `sang-node` answers the launcher's build check.

use std::process::Command;

/// The digest `sang run --people ground-truth --duration 2` prints. It changes only when the run
/// does on purpose: `591c4346a40436f5` before `d24e007` built the synthetic hall around the scene's
/// floor (the fixture of `tests/replay_fixture.rs` is that run, and replays bit for bit still).
const MAIN_DIGEST: &str = "bddac057aa4e63f9";

fn robot(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_sang-robot")).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

#[test]
fn sang_robot_gives_mains_digest_in_process_and_over_sang_node_processes() {
    let args = ["--people", "ground-truth", "--duration", "2", "--quiet", "--json"];
    assert_eq!(robot(&args)["digest"], MAIN_DIGEST);
    let mp = robot(&[&["--multiprocess"][..], &args[..]].concat());
    assert_eq!((mp["digest"].as_str(), mp["cycles"].as_u64()), (Some(MAIN_DIGEST), Some(20)));
}

#[test]
fn sang_node_reports_the_onboard_fingerprint_the_launcher_checks() {
    let out = Command::new(env!("CARGO_BIN_EXE_sang-node")).arg("--fingerprint").output().unwrap();
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), sang_stack::launcher::ONBOARD_FINGERPRINT);
    let bad =
        Command::new(env!("CARGO_BIN_EXE_sang-node")).args(["policy", "--prefix", "x"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("missing --policy"));
}

/// The shipped example, `robot.toml` at the repository's root.
const SHIPPED_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../robot.toml");

#[test]
fn the_shipped_robot_toml_runs_the_simulated_robot_as_the_defaults_do() {
    let r = robot(&[
        "--config",
        SHIPPED_CONFIG,
        "--people",
        "ground-truth",
        "--duration",
        "2",
        "--quiet",
        "--json",
    ]);
    assert_eq!((r["digest"].as_str(), r["cycles"].as_u64()), (Some(MAIN_DIGEST), Some(20)));
    assert_eq!(r["scenario"], "synthetic");
}

#[test]
fn the_configuration_is_the_base_and_the_flags_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    std::fs::write(&cfg, "[sensors]\nseed = 3\n[perception]\npeople = \"ground-truth\"\ngroups = \"ahc\"\n")
        .unwrap();
    let cfg = cfg.to_str().unwrap();
    let r = robot(&["--config", cfg, "--duration", "0.5", "--quiet", "--json"]);
    assert_eq!(
        (r["seed"].as_u64(), r["groups"].as_str(), r["people_source"].as_str()),
        (Some(3), Some("ahc"), Some("ground-truth"))
    );
    let r = robot(&[
        "--seed",
        "4",
        "--config",
        cfg,
        "--groups",
        "growl",
        "--duration",
        "0.5",
        "--quiet",
        "--json",
    ]);
    assert_eq!((r["seed"].as_u64(), r["groups"].as_str()), (Some(4), Some("growl")));
}

#[test]
fn a_wrong_configuration_names_every_wrong_key_and_runs_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    std::fs::write(&cfg, "[base]\nwheel_radius_m = -1\n[base.left]\nnod = 1\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sang-robot")).arg("--config").arg(&cfg).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("base.wheel_radius_m: expected a positive number, got -1"), "{err}");
    assert!(err.contains("base.left.nod: unknown key"), "{err}");
    assert!(out.stdout.is_empty(), "ran: {}", String::from_utf8_lossy(&out.stdout));
}

#[test]
fn base_bus_ipc_runs_the_drives_in_their_own_process_with_mains_digest() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("robot.toml");
    std::fs::write(&cfg, "[base]\nbus = \"ipc\"\n[perception]\npeople = \"ground-truth\"\n").unwrap();
    let r = robot(&["--config", cfg.to_str().unwrap(), "--duration", "2", "--quiet", "--json"]);
    assert_eq!(r["multiprocess"], true);
    assert_eq!((r["digest"].as_str(), r["cycles"].as_u64()), (Some(MAIN_DIGEST), Some(20)));
}
