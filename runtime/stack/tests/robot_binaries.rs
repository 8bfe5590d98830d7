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
