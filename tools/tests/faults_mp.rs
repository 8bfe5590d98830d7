//! `sang bench faults --multiprocess`: process faults injected into the real multi-process stack in
//! real time. Asserts behaviour only (every run ends with both drives commanded to zero, a stop time
//! was measured, nothing is left in shared memory); the time bound is asserted in simulated time
//! (`tests/tests/faults.rs`), the wall-clock figures are the bench's to report.

use std::process::Command;

#[test]
fn every_process_fault_ends_with_both_drives_commanded_to_zero_and_nothing_left_behind() {
    let out = Command::new(env!("CARGO_BIN_EXE_sang"))
        .args(["bench", "faults", "--multiprocess", "--runs", "2", "--json"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(v["time"], "wall");
    for fault in ["planner_killed", "perception_hung", "watchdog_killed", "sensor_dropout"] {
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
