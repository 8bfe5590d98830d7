//! `sang bench faults --multiprocess`: faults injected into the real multi-process stack in real
//! time. Asserts behaviour only (every run ends with both drives commanded to zero, a stop time
//! was measured, nothing is left in shared memory); the time bound is asserted in simulated time
//! (`tests/tests/faults.rs`), the wall-clock figures are the bench's to report.

use std::process::Command;
use std::sync::Mutex;

/// The tests of this file one at a time: creating an iceoryx2 node cleans up dead ones, which the
/// second test must see for a moment.
static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn every_fault_in_the_multiprocess_stack_ends_with_both_drives_commanded_to_zero_and_nothing_left_behind() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = Command::new(env!("CARGO_BIN_EXE_sang"))
        .args(["bench", "faults", "--multiprocess", "--runs", "2", "--json"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(v["time"], "wall");
    let faults = [
        "planner_killed",
        "perception_hung",
        "watchdog_killed",
        "sensor_dropout",
        "nan_command",
        "corrupted_frames",
        "dropped_frames",
        "heartbeat_lost",
        "drive_fault",
        "bus_off",
        "executor_overrun",
        "silent_drive",
    ];
    assert_eq!(v["faults"].as_object().unwrap().len(), faults.len(), "{}", v["faults"]);
    for fault in faults {
        let f = &v["faults"][fault];
        assert_eq!(f["runs"], 2, "{fault}: {f}");
        assert_eq!(f["not_moving"], 0, "{fault}: the wheels were turning when the fault came: {f}");
        assert_eq!(f["stopped"], 2, "{fault}: every run stopped for good after the fault: {f}");
        assert_eq!(f["ended_at_zero"], 2, "{fault}: {f}");
        let ms = f["stop_ms"].as_array().unwrap();
        assert_eq!(ms.len(), 2, "{fault}: {f}");
        assert!(ms.iter().all(|m| m.as_f64().is_some_and(|m| m >= 0.0)), "{fault}: {f}");
        assert!(f["max_ms"].as_f64().is_some() && f["p50_ms"].as_f64().is_some(), "{fault}: {f}");
        assert_eq!(f["leftover_nodes"], 0, "{fault}: {f}");
    }
    assert_eq!(v["leftover_nodes"], 0);
}

#[test]
fn a_killed_node_is_listed_dead_until_its_shared_memory_is_removed() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use sang_runtime::ipc::{nodes_named, IpcNode};
    use std::time::{Duration, Instant};
    let d = std::env::temp_dir().join(format!("sang-dead-node-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let policy = d.join("p.safetensors");
    let arch = sang_planner::policy::PolicyArch::small(4);
    sang_planner::policy::PolicyNet::new(
        arch,
        sang_planner::policy::init_weights(&arch, 1),
        Default::default(),
    )
    .unwrap()
    .write(&policy)
    .unwrap();
    let prefix = format!("sang-test-dead-{}", std::process::id());
    let mut child = Command::new(env!("CARGO_BIN_EXE_sang"))
        .args(["node", "policy", "--prefix", &prefix, "--policy"])
        .arg(&policy)
        .spawn()
        .unwrap();
    let start = Instant::now();
    while nodes_named(&prefix).unwrap() != (1, 0) {
        assert!(start.elapsed() < Duration::from_secs(60), "the node never came up");
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(nodes_named(&prefix).unwrap(), (0, 1), "SIGKILL leaves the node's resources behind");
    // What the launcher does after a run (iceoryx2's default configuration also cleans dead nodes up
    // when a node is created, so the explicit call may find nothing left to do).
    let cleaner = IpcNode::new(&format!("sang-test-cleaner-{}", std::process::id())).unwrap();
    let _ = cleaner.cleanup_dead_nodes();
    assert_eq!(nodes_named(&prefix).unwrap(), (0, 0));
    let _ = std::fs::remove_dir_all(&d);
}
