//! Fixtures shared by the end-to-end tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use sang_planner::policy::{PolicyArch, PolicyNet};
use sang_stack::run::RunArgs;
use sang_stack::{GroupsMethod, PeopleSource};

/// A fresh directory under the system's temp dir, removed with the returned guard.
pub fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("sang-e2e-{name}-")).tempdir().unwrap()
}

/// A SANG-shaped policy file: the trainer's seeded initial weights (untrained, which is all these
/// tests need: the stack must run, record and replay whatever the policy does).
pub fn policy_file(dir: &Path, seed: u64) -> PathBuf {
    let arch = PolicyArch::small(4);
    let weights = sang_planner::policy::init_weights(&arch, seed);
    let mut meta = std::collections::BTreeMap::new();
    meta.insert("note".to_owned(), "untrained seeded weights (test fixture)".to_owned());
    let net = PolicyNet::new(arch, weights, meta).unwrap();
    let path = dir.join(format!("policy-{seed}.safetensors"));
    net.write(&path).unwrap();
    path
}

/// `sang run` arguments with the simulator's ground-truth people (fast: no rendering, no networks;
/// the camera people have their own tests).
pub fn run_args(policy: &Path, seed: u64, duration: f64, record: Option<PathBuf>) -> RunArgs {
    RunArgs {
        people: PeopleSource::GroundTruth,
        duration,
        scenario: "synthetic".into(),
        seed,
        groups: GroupsMethod::Igrowl,
        policy: Some(policy.to_path_buf()),
        record,
        json: false,
        quiet: true,
        realtime: false,
        multiprocess: false,
        ipc_can: false,
        ..RunArgs::default()
    }
}
