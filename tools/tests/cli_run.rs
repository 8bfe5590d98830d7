//! The `sang run`, `sang replay` and `sang bench latency` command lines: exit codes, the `--json` last
//! line, and a tampered recording failing `--verify` with topic and cycle named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sang_planner::policy::{PolicyArch, PolicyNet};
use sang_runtime::record::{self, Recorder, Replayer};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, idx};

fn sang(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sang")).args(args).output().unwrap()
}

fn last_json(o: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&o.stdout);
    serde_json::from_str(text.lines().last().unwrap_or("")).unwrap_or_else(|e| panic!("{e}: {text}"))
}

/// A node's report that it ran on a stale input because the input missed its deadline: the
/// machine was too busy for real time, which says nothing about the code.
const MISSED_DEADLINE: &str = "inputs missing at their deadline";

/// A node of the run reported an input that missed its deadline ([`MISSED_DEADLINE`]).
fn missed_deadline(o: &Output) -> bool {
    String::from_utf8_lossy(&o.stderr).contains(MISSED_DEADLINE)
}

/// `sang` with `args`, a real-time run: tried again (at most three times in all) while a node
/// reports an input that missed its deadline, so a loaded machine does not fail a byte-exact check.
fn sang_realtime(args: &[&str]) -> Output {
    let mut o = sang(args);
    for _ in 0..2 {
        if !missed_deadline(&o) {
            break;
        }
        eprintln!("a node missed an input deadline (machine load); running again");
        o = sang(args);
    }
    o
}

/// A fresh directory under the system's temp dir, removed with the returned guard.
fn dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("sang-cli-{name}-")).tempdir().unwrap()
}

fn policy(d: &Path) -> PathBuf {
    let arch = PolicyArch::small(4);
    let net =
        PolicyNet::new(arch, sang_planner::policy::init_weights(&arch, 21), Default::default()).unwrap();
    let p = d.join("policy.safetensors");
    net.write(&p).unwrap();
    p
}

#[test]
fn run_record_replay_verify_and_a_tampered_recording() {
    let scratch = dir("run");
    let d = scratch.path().to_path_buf();
    let missing = sang(&["run", "--policy", "/nonexistent/sang.safetensors"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("not found"));

    let p = policy(&d);
    let p = p.to_str().unwrap();
    let rec = d.join("run.mcap");
    let rec_s = rec.to_str().unwrap();
    let o = sang(&[
        "run",
        "--policy",
        p,
        "--duration",
        "4",
        "--groups",
        "ahc",
        "--people",
        "ground-truth",
        "--record",
        rec_s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = last_json(&o);
    let cycles = v["cycles"].as_u64().unwrap();
    assert!(cycles > 0 && cycles <= 40);
    for stage in ["sim", "groups", "observe", "policy", "safety", "base"] {
        assert!(v["stages"][stage]["p99_us"].as_f64().is_some(), "{stage}");
        assert_eq!(v["stages"][stage]["allocs_per_cycle"].as_f64(), Some(0.0), "{stage}");
    }
    assert_eq!(v["people_source"], "ground-truth");
    // A 4 s run of a 50 s episode: the duration ran out, and the summary says so, with the scene's
    // free passage beside it.
    if v["done"].is_null() {
        assert_eq!(v["ending"], "the run's duration ran out before the episode ended");
    }
    assert!(v["passable"].is_boolean() && v["governor_held_cycles"].as_u64().unwrap() <= cycles, "{v}");

    let o = sang(&["replay", rec_s, "--verify", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = last_json(&o);
    assert_eq!(r["digest"], v["digest"]);
    assert_eq!(r["cycles"].as_u64(), Some(cycles));

    // Change the policy's command of cycle 2 in a copy: --verify must fail there.
    let bytes = record::read_file(&rec).unwrap();
    let bad = d.join("bad.mcap");
    let mut w = Recorder::create(&bad, &topics::ALL, 10).unwrap();
    for (name, m) in record::read_metadata(&bytes).unwrap() {
        w.write_metadata(&name, m).unwrap();
    }
    for m in Replayer::new(&bytes).unwrap().filter(|m| m.is_raw()) {
        let t = topics::ALL.iter().position(|t| t.name == m.topic()).unwrap();
        let mut data = m.data.to_vec();
        let k = u64::from_le_bytes(data[..8].try_into().unwrap());
        if t == idx::CMD_VEL && k == 2 {
            data[36] ^= 0x80;
        }
        w.write(t, Cycle { k, t_ns: m.log_time }, &data).unwrap();
    }
    w.finish().unwrap();
    let o = sang(&["replay", bad.to_str().unwrap(), "--verify"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("topic sang/planner/cmd_vel cycle 2"), "{err}");
}

#[test]
fn bench_latency_reports_the_design_fields() {
    let scratch = dir("bench");
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    let o = sang(&[
        "bench",
        "latency",
        "--cycles",
        "60",
        "--ipc-samples",
        "200",
        "--multiprocess",
        "--pin",
        "--people",
        "ground-truth",
        "--policy",
        p.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = last_json(&o);
    assert_eq!(v["cycles"], 60);
    for stage in ["sim", "groups", "observe", "policy", "safety", "base"] {
        for k in ["p50_us", "p99_us", "max_us", "allocs_per_cycle"] {
            assert!(v["stages"][stage][k].as_f64().is_some(), "{stage}.{k}");
        }
    }
    assert!(v["e2e_p99_us"].as_f64().is_some());
    assert!(v["deadline_misses"].as_u64().is_some());
    assert_eq!(v["ipc_hop"]["safe_cmd"]["samples"], 200);
    assert_eq!(v["multiprocess"]["cycles"], 60);
    assert!(v["multiprocess"]["p99_us"].as_f64().is_some());
    // Pinned: every stage was only ever seen on the CPU it was pinned to.
    let only_on_its_cpu = |what: &str, x: &serde_json::Value| {
        let cpu = x["cpu"].as_u64().unwrap().to_string();
        let seen = x["seen"].as_object().unwrap();
        assert_eq!(seen.keys().collect::<Vec<_>>(), vec![&cpu], "{what}: {x}");
        assert!(seen[&cpu].as_u64().unwrap() > 0, "{what}: {x}");
    };
    let pinning = &v["pinning"];
    for (stage, x) in pinning["in_process"].as_object().unwrap() {
        only_on_its_cpu(stage, x);
    }
    let nodes = pinning["multiprocess"].as_object().unwrap();
    assert_eq!(nodes.len(), gt_nodes());
    for (node, x) in nodes {
        only_on_its_cpu(node, x);
    }
}

#[test]
fn multiprocess_lockstep_gives_the_in_process_digest() {
    let scratch = dir("mp");
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    let p = p.to_str().unwrap();
    let args = ["--policy", p, "--seed", "2", "--duration", "3", "--people", "ground-truth", "--json"];
    let inproc = sang(&[&["run", "--quiet"][..], &args[..]].concat());
    assert!(inproc.status.success(), "{}", String::from_utf8_lossy(&inproc.stderr));
    let rec = d.join("mp.mcap");
    let mp = sang(&[&["run", "--multiprocess", "--record", rec.to_str().unwrap()][..], &args[..]].concat());
    assert!(mp.status.success(), "{}", String::from_utf8_lossy(&mp.stderr));
    let (a, b) = (last_json(&inproc), last_json(&mp));
    assert_eq!(a["cycles"], b["cycles"]);
    assert_eq!(a["messages"], b["messages"]);
    assert_eq!(a["digest"], b["digest"], "multi-process and in-process publish the same bytes");
    assert_eq!(b["interrupted"], false);
    // The drives in their own process behind the shared-memory CAN bus: the same bytes again.
    let hil = sang(&[&["run", "--multiprocess", "--ipc-can"][..], &args[..]].concat());
    assert!(hil.status.success(), "{}", String::from_utf8_lossy(&hil.stderr));
    assert_eq!(last_json(&hil)["digest"], a["digest"]);
    // The multi-process recording replays bit for bit through the in-process stages.
    let r = sang(&["replay", rec.to_str().unwrap(), "--verify", "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(last_json(&r)["digest"], a["digest"]);
}

#[test]
fn multiprocess_lockstep_and_real_time_with_camera_people_give_the_in_process_digest() {
    // Camera people are the default: the sim node renders the depth image, the people node runs the
    // shipped detector and orientation networks on it and publishes the people the groups node reads.
    let scratch = dir("mp-camera");
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    let p = p.to_str().unwrap();
    let args = ["--policy", p, "--seed", "3", "--duration", "1.5", "--json"];
    let inproc = sang(&[&["run", "--quiet"][..], &args[..]].concat());
    assert!(inproc.status.success(), "{}", String::from_utf8_lossy(&inproc.stderr));
    let rec = d.join("mp-camera.mcap");
    let mp = sang(&[&["run", "--multiprocess", "--record", rec.to_str().unwrap()][..], &args[..]].concat());
    assert!(mp.status.success(), "{}", String::from_utf8_lossy(&mp.stderr));
    let (a, b) = (last_json(&inproc), last_json(&mp));
    assert_eq!(a["cycles"], 15);
    assert_eq!(a["messages"], b["messages"]);
    assert_eq!(a["digest"], b["digest"], "multi-process and in-process publish the same bytes");
    // The recording holds the depth images and the people found in them, and replays bit for bit.
    let r = sang(&["replay", rec.to_str().unwrap(), "--verify", "--json"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert_eq!(last_json(&r)["digest"], a["digest"]);
    // Real time with camera people, on the wall clock: the same bytes, unless the machine was too
    // busy for a node to get its input in time (then the run says so and the digest may differ).
    let rt = sang_realtime(&[&["run", "--multiprocess", "--realtime"][..], &args[..]].concat());
    assert!(rt.status.success(), "{}", String::from_utf8_lossy(&rt.stderr));
    let c = last_json(&rt);
    assert_eq!(c["cycles"], 15, "{c}");
    if missed_deadline(&rt) {
        eprintln!(
            "a real-time camera run missed input deadlines three times (machine load): digest not compared"
        );
    } else {
        assert_eq!(c["digest"], a["digest"], "real time with camera people publishes the lockstep bytes");
    }
    // Hardware-in-the-loop replay of the camera recording: its depth images through the people node.
    let hil = sang_realtime(&["replay", rec.to_str().unwrap(), "--realtime", "--verify", "--json"]);
    let v = last_json(&hil);
    assert_eq!(v["cycles"], 15, "{v}");
    if missed_deadline(&hil) {
        eprintln!(
            "a real-time camera replay missed input deadlines three times (machine load): not compared"
        );
    } else {
        assert!(hil.status.success(), "{}", String::from_utf8_lossy(&hil.stderr));
        assert_eq!(v["matched"], true, "{v}");
        assert_eq!(v["digest"], a["digest"]);
    }
}

/// The nodes of a multi-process run with ground-truth people.
fn gt_nodes() -> usize {
    sang_stack::node::node_stages(sang_stack::PeopleSource::GroundTruth).count()
}

/// Children of `pid`, from /proc.
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else { continue };
        // pid (comm) state ppid ...; comm may hold spaces, so split after the last ')'.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else { continue };
        let ppid: Option<u32> = rest.split_whitespace().nth(1).and_then(|s| s.parse().ok());
        if ppid == Some(pid) {
            if let Some(c) = e.file_name().to_str().and_then(|s| s.parse().ok()) {
                out.push(c);
            }
        }
    }
    out
}

#[test]
fn an_interrupted_multiprocess_run_stops_its_nodes() {
    let scratch = dir("mp-int");
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    // In real time a run of seed 1 (to the 50 s time limit with these weights) is long enough to be
    // interrupted (lockstep, it is over in about a second).
    let launcher = Command::new(env!("CARGO_BIN_EXE_sang"))
        .args(["run", "--multiprocess", "--realtime", "--seed", "1", "--duration", "1000", "--json"])
        .args(["--people", "ground-truth"])
        .arg("--policy")
        .arg(&p)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = launcher.id();
    let mut kids = Vec::new();
    for _ in 0..600 {
        kids = children_of(pid);
        if kids.len() == gt_nodes() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    assert_eq!(kids.len(), gt_nodes(), "every node started (seven with the watchdog)");
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(Command::new("kill").args(["-INT", &pid.to_string()]).status().unwrap().success());
    let out = launcher.wait_with_output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(v["interrupted"], true, "{text}");
    for k in kids {
        assert!(!Path::new(&format!("/proc/{k}")).exists(), "node {k} outlived the launcher");
    }
}

#[test]
fn a_realtime_replay_through_the_processes_and_the_shared_memory_can_bus_matches_the_recording() {
    let scratch = dir("rt-replay");
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    let rec = d.join("short.mcap");
    let args = [
        "--policy",
        p.to_str().unwrap(),
        "--seed",
        "2",
        "--duration",
        "3",
        "--groups",
        "ahc",
        "--people",
        "ground-truth",
    ];
    let live =
        sang(&[&["run", "--quiet", "--json", "--record", rec.to_str().unwrap()][..], &args[..]].concat());
    assert!(live.status.success(), "{}", String::from_utf8_lossy(&live.stderr));
    let live = last_json(&live);
    // Recorded timing: 30 cycles at 10 Hz on the wall clock, about 3 s.
    let o = sang_realtime(&["replay", rec.to_str().unwrap(), "--realtime", "--verify", "--json"]);
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let v = last_json(&o);
    assert_eq!(v["realtime"], true);
    assert_eq!(v["cycles"], live["cycles"]);
    assert_eq!(v["recorded_cycles"], live["cycles"]);
    assert_eq!(v["overruns"], 0, "{v}");
    assert!(v["release_lateness_max_us"].as_f64().is_some());
    assert_eq!(v["matched"], true, "{v}");
    assert_eq!(v["digest"], live["digest"], "the processes and the CAN bus reproduce the live run");
    assert_eq!(v["identical_messages"], live["messages"]);
    assert_eq!(v["leftover_nodes"], 0, "every process and CAN port released its shared memory");
    assert!(v["mismatch"].is_null());
    // A tampered recording is reported as not matching (and fails --verify).
    let tampered = d.join("tampered.mcap");
    let bytes = record::read_file(&rec).unwrap();
    let meta = record::read_metadata(&bytes).unwrap();
    let mut w = Recorder::create(&tampered, &topics::ALL, 10).unwrap();
    for (name, m) in meta.into_iter().filter(|(n, _)| n == sang_stack::RUN_METADATA) {
        w.write_metadata(&name, m).unwrap();
    }
    for msg in Replayer::new(&bytes).unwrap().filter(|m| m.is_raw()) {
        let t = topics::ALL.iter().position(|t| t.name == msg.topic()).unwrap();
        let mut data = msg.data.to_vec();
        let k = u64::from_le_bytes(data[..8].try_into().unwrap());
        if t == idx::BASE_STATE && k == 12 {
            data[40] ^= 0x01;
        }
        w.write(t, Cycle { k, t_ns: msg.log_time }, &data).unwrap();
    }
    w.finish().unwrap();
    let o = sang_realtime(&["replay", tampered.to_str().unwrap(), "--realtime", "--verify", "--json"]);
    assert!(!o.status.success());
    let v = last_json(&o);
    assert_eq!(v["matched"], false);
    assert_eq!(
        v["mismatch"],
        serde_json::json!({"topic": topics::BASE_STATE, "cycle": 12, "byte": 40}),
        "{v}"
    );
}

/// One `sang node <stage>` driven by the test as its launcher: ticks on the clock topic, its inputs
/// never published. The node must not hang: it runs on its stale inputs once its deadline passes.
fn lone_node<T: sang_runtime::message::Payload>(
    stage: &str,
    output: &str,
) -> Vec<sang_runtime::message::Stamped<T>> {
    use sang_runtime::ipc::IpcNode;
    use sang_runtime::message::{ClockTick, Header, Stamped};
    use std::time::{Duration, Instant};
    let scratch = dir(&format!("lone-{stage}"));
    let d = scratch.path().to_path_buf();
    let p = policy(&d);
    let prefix = format!("sang-test-lone-{stage}-{}", std::process::id());
    let node = IpcNode::new(&format!("{prefix}-test")).unwrap();
    let wake = node.wake(&format!("{prefix}/wake")).unwrap();
    let clock = node.publisher::<ClockTick>(&format!("{prefix}/{}", topics::CLOCK)).unwrap();
    let out = node.subscriber::<T>(&format!("{prefix}/{output}")).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_sang"))
        .args(["node", stage, "--prefix", &prefix, "--groups", "ahc", "--policy"])
        .arg(&p)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while clock.subscribers() == 0 {
        assert!(start.elapsed() < Duration::from_secs(60), "the node never connected");
        assert!(child.try_wait().unwrap().is_none(), "the node exited");
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut got = Vec::new();
    for k in 0..3u64 {
        clock
            .send(&Stamped::new(Header::valid(k, k * 100_000_000), ClockTick { period_ns: 100_000_000 }))
            .unwrap();
        wake.notify().unwrap();
        // A generous wait, not a timing bound: a hung node would never publish.
        let mut m = Stamped::<T>::default();
        let start = Instant::now();
        while !out.receive_into(&mut m).unwrap() {
            assert!(start.elapsed() < Duration::from_secs(60), "{stage}: no output for cycle {k}: it hangs");
            wake.wait(&node, Duration::from_millis(100)).unwrap();
        }
        got.push(m);
    }
    clock.send(&Stamped::new(Header::valid(3, 0), ClockTick { period_ns: 0 })).unwrap();
    wake.notify().unwrap();
    // It ends, and says that a lockstep run on stale inputs is not the in-process one.
    assert!(
        !child.wait().unwrap().success(),
        "{stage}: ran on stale inputs in lockstep yet reported success"
    );
    got
}

#[test]
fn a_node_whose_inputs_never_come_runs_on_stale_ones_and_commands_a_stop() {
    use sang_runtime::message::{BaseState, SafeCommand};
    // The governor with no command from the policy: it publishes every cycle, and a zero.
    for (k, m) in lone_node::<SafeCommand>("safety", topics::SAFE_CMD).iter().enumerate() {
        assert_eq!(m.header.cycle, k as u64);
        assert_eq!((m.payload.v, m.payload.w), (0.0, 0.0), "cycle {k}: {m:?}");
    }
    // The base with neither command nor watchdog status: it runs every cycle, stopped.
    for (k, m) in lone_node::<BaseState>("base", topics::BASE_STATE).iter().enumerate() {
        assert_eq!(m.header.cycle, k as u64);
        assert_ne!(m.payload.stop_flags, 0, "cycle {k}: {m:?}");
        assert_eq!((m.payload.wheel_left, m.payload.wheel_right), (0.0, 0.0), "cycle {k}: {m:?}");
    }
}
