//! MCAP recording: round trip, crash and truncation, record-then-replay digest.

mod common;

use common::{ToyPipeline, STAGES};
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::{ExecutorConfig, LockstepExecutor};
use sang_runtime::message::{LidarScan, SafeCommand, CYCLE_NS};
use sang_runtime::record::{read_file, Recorder, Replayer};
use sang_runtime::topics;
use std::path::PathBuf;

const MSGS_PER_CYCLE: u64 = 5;

fn config() -> ExecutorConfig<'static> {
    ExecutorConfig { stages: &STAGES, topics: &topics::ALL, cycle_budget_ns: 50_000_000, period_ns: CYCLE_NS }
}

/// A fresh directory under the system's temp dir (removed with the guard) and `name` in it.
fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::Builder::new().prefix("sang-runtime-test-").tempdir().unwrap();
    let path = dir.path().join(name);
    (dir, path)
}

/// Runs the toy pipeline for `cycles` with a recorder attached; returns the executor's digest.
fn record(path: &PathBuf, cycles: u64, flush_every: u64, finish: bool) -> u64 {
    let mut rec = Recorder::create(path, &topics::ALL, flush_every).unwrap();
    let mut pipeline = ToyPipeline::new(3);
    let mut exec = LockstepExecutor::new(config(), MonotonicClock::default()).unwrap();
    for _ in 0..cycles {
        exec.step(&mut *pipeline, Some(&mut rec));
    }
    assert_eq!(exec.counters().sink_errors, 0, "{:?}", rec.last_error());
    assert_eq!(rec.messages(), cycles * MSGS_PER_CYCLE);
    if finish {
        rec.finish().unwrap();
    } else {
        // A crash: nothing after the last flush reaches the file, no summary, no footer.
        std::mem::forget(rec);
    }
    exec.digest().value()
}

#[test]
fn a_recording_reads_back_in_order_and_matches_the_live_digest() {
    let (_scratch, path) = tmp("roundtrip.mcap");
    let live = record(&path, 200, 10, true);
    let bytes = read_file(&path).unwrap();

    let mut replayer = Replayer::new(&bytes).unwrap();
    let msgs: Vec<_> = replayer.by_ref().collect();
    assert!(replayer.error().is_none(), "{:?}", replayer.error());
    assert_eq!(msgs.len() as u64, 200 * MSGS_PER_CYCLE);
    let order = [topics::SCAN, topics::PEOPLE, topics::GROUPS, topics::CMD_VEL, topics::SAFE_CMD];
    for (i, m) in msgs.iter().enumerate() {
        let k = i as u64 / MSGS_PER_CYCLE;
        assert_eq!(m.topic(), order[i % 5]);
        assert_eq!(m.log_time, k * CYCLE_NS);
        assert_eq!(m.sequence, i as u32);
    }
    let scan = msgs[5 * 6].decode::<LidarScan>().unwrap();
    assert_eq!(scan.header.cycle, 6);
    assert!(scan.header.dropped > 0, "cycle 6 overflows the scan and says so");
    let safe = msgs[4].decode::<SafeCommand>().unwrap();
    assert_eq!(safe.header.cycle, 0);
    assert!(msgs[4].decode::<LidarScan>().is_err(), "schema checked");

    let digest = Replayer::new(&bytes).unwrap().digest(&topics::ALL).unwrap();
    assert_eq!(digest.value(), live);
    assert_eq!(digest.messages(), 200 * MSGS_PER_CYCLE);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_crash_leaves_every_flushed_chunk_readable() {
    let (_scratch, path) = tmp("crash.mcap");
    record(&path, 95, 10, false);
    let bytes = read_file(&path).unwrap();
    let mut replayer = Replayer::new(&bytes).unwrap();
    let n = replayer.by_ref().count() as u64;
    // Chunks end before cycles 10, 20, ..., 90; cycles 90..95 were still in memory.
    assert_eq!(n, 90 * MSGS_PER_CYCLE);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_truncated_recording_loads_up_to_its_last_complete_chunk() {
    let (_scratch, path) = tmp("truncate.mcap");
    record(&path, 100, 7, true);
    let full = read_file(&path).unwrap();
    let all: Vec<_> = Replayer::new(&full).unwrap().collect();
    let summary = mcap::Summary::read(&full).unwrap().unwrap();
    assert_eq!(summary.chunk_indexes.len(), 15, "100 cycles in chunks of 7");

    for cut in [full.len() / 3, full.len() / 2, full.len() * 9 / 10, full.len() - 40] {
        let part = &full[..cut];
        let complete = summary
            .chunk_indexes
            .iter()
            .filter(|c| c.chunk_start_offset + c.chunk_length <= cut as u64)
            .map(|c| c.message_end_time)
            .max();
        let expected = all.iter().filter(|m| complete.is_some_and(|t| m.log_time <= t)).count();
        let mut replayer = Replayer::new(part).unwrap();
        let got: Vec<_> = replayer.by_ref().collect();
        // At least every message of the complete chunks; the mcap reader streams uncompressed chunks
        // record by record, so whole messages from the cut chunk come back too.
        assert!(got.len() >= expected, "cut at {cut}: {} of at least {expected}", got.len());
        assert!(expected > 0);
        if cut <= full.len() / 2 {
            assert!(got.len() < all.len());
            assert!(replayer.error().is_some(), "a cut inside the data section is reported");
        }
        for (a, b) in got.iter().zip(&all) {
            assert_eq!((a.topic(), a.sequence, &a.data), (b.topic(), b.sequence, &b.data));
        }
    }
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn a_recorded_run_replays_to_the_same_digest() {
    let (_scratch, path) = tmp("replay.mcap");
    let live = record(&path, 300, 10, true);
    let bytes = read_file(&path).unwrap();

    // Feed the recorded scans back in place of the source; every other stage recomputes.
    let mut pipeline = ToyPipeline::new(999); // a different seed: the source must not be used
    let mut exec = LockstepExecutor::new(config(), MonotonicClock::default()).unwrap();
    for m in Replayer::new(&bytes).unwrap().filter(|m| m.topic() == topics::SCAN) {
        let scan = m.decode::<LidarScan>().unwrap();
        assert_eq!(scan.header.cycle, exec.next_cycle().k);
        pipeline.feed = Some(scan);
        exec.step(&mut *pipeline, None);
    }
    assert_eq!(exec.counters().cycles, 300);
    assert_eq!(exec.digest().value(), live);
    assert_eq!(exec.stages()[0].runs, 0, "source stage skipped in replay");
    std::fs::remove_file(&path).unwrap();
}
