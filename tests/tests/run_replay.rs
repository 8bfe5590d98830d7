//! `sang run` and `sang replay` end to end: determinism, record -> replay --verify, a tampered and a
//! truncated recording, and the recording read by Python's `mcap`.

mod common;

use std::path::Path;

use common::{policy_file, run_args, temp_dir};
use sang_runtime::record::{self, Recorder, Replayer};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, idx};
use sang_stack::replay;
use sang_stack::run;
use sang_stack::{PeopleSource, PUBLISH_ORDER, RUN_METADATA};

#[test]
fn the_same_seed_gives_the_same_digest_and_another_seed_does_not() {
    let scratch = temp_dir("determinism");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 1);
    let run = |seed| run::execute(&run_args(&policy, seed, 15.0, None), |_, _, _| {}).unwrap();
    let a = run(3);
    let b = run(3);
    assert_eq!(a.digest, b.digest);
    assert_eq!(a.messages, b.messages);
    assert!(a.latency.cycles > 10, "{} cycles", a.latency.cycles);
    assert_eq!(a.messages, a.latency.cycles * PUBLISH_ORDER.len() as u64);
    let c = run(4);
    assert_ne!(a.digest, c.digest);
    // The loop closes through CAN: once the drives are enabled the base follows the governor.
    assert!(a.stopped_cycles < a.latency.cycles, "the base never left its stop state");
}

fn record_run(dir: &Path, policy: &Path, seed: u64, duration: f64) -> (std::path::PathBuf, run::RunReport) {
    let file = dir.join(format!("run-{seed}.mcap"));
    let rep = run::execute(&run_args(policy, seed, duration, Some(file.clone())), |_, _, _| {}).unwrap();
    (file, rep)
}

#[test]
fn a_recorded_run_replays_bit_for_bit_and_a_tampered_one_names_topic_and_cycle() {
    let scratch = temp_dir("replay");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 2);
    let (file, live) = record_run(&dir, &policy, 5, 20.0);
    assert_eq!(live.recorded, Some(live.messages));

    let r = replay::execute(&file, true, None).unwrap();
    assert_eq!(r.mismatch, None);
    assert_eq!(r.cycles, live.latency.cycles);
    assert_eq!(r.digest, live.digest, "replay digest equals the live run's");
    assert_eq!(r.recorded_digest, live.digest);
    assert_eq!(r.equal, live.messages);
    // Raw channels only: the recording's own digest ignores the Foxglove channels.
    let bytes = record::read_file(&file).unwrap();
    assert_eq!(Replayer::new(&bytes).unwrap().digest(&topics::ALL).unwrap().value(), live.digest);

    // Flip one byte of the governor's output at cycle 7 in a copy of the recording.
    let tampered = dir.join("tampered.mcap");
    rewrite(&file, &tampered, |topic, k, data| {
        if topic == idx::SAFE_CMD && k == 7 {
            data[32] ^= 0x01; // first payload byte (v's lowest mantissa bit)
        }
    });
    let r = replay::execute(&tampered, true, None).unwrap();
    let m = r.mismatch.expect("the tampered message is found");
    assert_eq!((m.topic, m.cycle, m.byte), (topics::SAFE_CMD, 7, Some(32)));
    assert_eq!(r.cycles, 8, "replay stops at the first mismatch");

    // A different policy file is refused rather than replayed into a wall of mismatches.
    let other = policy_file(&dir, 3);
    let e = replay::execute(&file, true, Some(&other)).unwrap_err();
    assert!(e.to_string().contains("not the one recorded"), "{e}");
}

/// Copies a recording's metadata and raw messages, letting `edit` change message bytes.
fn rewrite(src: &Path, dst: &Path, mut edit: impl FnMut(usize, u64, &mut Vec<u8>)) {
    let bytes = record::read_file(src).unwrap();
    let meta = record::read_metadata(&bytes).unwrap();
    let mut rec = Recorder::create(dst, &topics::ALL, 10).unwrap();
    for (name, m) in meta.into_iter().filter(|(n, _)| n == RUN_METADATA) {
        rec.write_metadata(&name, m).unwrap();
    }
    for msg in Replayer::new(&bytes).unwrap().filter(|m| m.is_raw()) {
        let t = topics::ALL.iter().position(|t| t.name == msg.topic()).unwrap();
        let mut data = msg.data.to_vec();
        let k = u64::from_le_bytes(data[..8].try_into().unwrap());
        edit(t, k, &mut data);
        rec.write(t, Cycle { k, t_ns: msg.log_time }, &data).unwrap();
    }
    rec.finish().unwrap();
}

#[test]
fn a_truncated_recording_replays_its_complete_cycles() {
    let scratch = temp_dir("truncated");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 4);
    let (file, live) = record_run(&dir, &policy, 6, 20.0);
    let full = std::fs::read(&file).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &full[..full.len() * 6 / 10]).unwrap();
    let r = replay::execute(&cut, true, None).unwrap();
    assert!(r.truncated.is_some() && r.corrupt.is_none());
    assert_eq!(r.mismatch, None);
    assert!(r.cycles > 10 && r.cycles < live.latency.cycles, "{} of {}", r.cycles, live.latency.cycles);
    assert_eq!(r.digest, r.recorded_digest);
    // `--verify` names the truncation and fails, unless told to accept it.
    let e = r.verdict(false).unwrap_err();
    assert!(e.contains(&format!("truncated at cycle {}", r.cycles)), "{e}");
    assert!(r.verdict(true).is_ok());
}

#[test]
fn a_corrupt_recording_is_named_as_such() {
    let scratch = temp_dir("corrupt");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 6);
    let (file, live) = record_run(&dir, &policy, 8, 6.0);
    let mut bytes = std::fs::read(&file).unwrap();
    // Flip 50 bytes in the middle of the file: inside some chunk, past its record header.
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 50] {
        *b ^= 0xff;
    }
    let bad = dir.join("flipped.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let r = replay::execute(&bad, true, None).unwrap();
    let c = r.corrupt.clone().expect("the damaged chunk is found");
    assert!(c.contains("fails its CRC") && c.contains("sang/"), "{c}");
    assert!(r.truncated.is_none());
    assert_eq!(r.mismatch, None, "nothing of the damaged chunk is replayed as if recorded");
    assert!(r.cycles < live.latency.cycles);
    let e = r.verdict(true).unwrap_err();
    assert!(e.contains("corrupt"), "{e}");

    // The run's metadata sits outside the chunks: its own checksum catches a changed goal.
    let mut bytes = std::fs::read(&file).unwrap();
    let key = b"goal_x";
    let at = bytes.windows(key.len()).position(|w| w == key).expect("goal_x in the metadata");
    // Skip the key and the value's u32 length; change one hex digit of the value.
    let digit = at + key.len() + 4;
    bytes[digit] = if bytes[digit] == b'0' { b'1' } else { b'0' };
    std::fs::write(&bad, &bytes).unwrap();
    let e = replay::execute(&bad, true, None).unwrap_err();
    assert!(format!("{e:#}").contains("metadata is corrupt"), "{e:#}");
}

#[test]
fn python_mcap_reads_the_recording() {
    let ok = std::process::Command::new("python3")
        .args(["-c", "import mcap"])
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        eprintln!("skipped: python3 with the `mcap` package is not available (pip install -r tools/python/requirements.txt)");
        return;
    }
    let scratch = temp_dir("python");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 5);
    let (file, live) = record_run(&dir, &policy, 7, 5.0);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/python/mcap_read.py");
    let out = std::process::Command::new("python3").arg(&script).arg(&file).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let cycles = live.latency.cycles;
    for &t in &PUBLISH_ORDER {
        assert_eq!(v["topics"][topics::ALL[t].name]["count"], cycles, "{}", topics::ALL[t].name);
    }
    assert_eq!(v["topics"]["/foxglove/scan"]["schema"], "foxglove.LaserScan");
    assert_eq!(v["topics"]["/foxglove/scene"]["schema"], "foxglove.SceneUpdate");
    assert_eq!(v["topics"]["/foxglove/tf"]["schema"], "foxglove.FrameTransform");
    assert_eq!(v["metadata"][RUN_METADATA]["seed"], "7");
    assert_eq!(v["cycle_gaps"], 0);
}

#[test]
fn a_realtime_run_publishes_what_the_lockstep_run_does() {
    let scratch = temp_dir("realtime");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 8);
    // 2 s of wall clock: stages see scheduled times, never the clock, so the bytes are the same.
    let mut args = run_args(&policy, 9, 2.0, None);
    let lockstep = run::execute(&args, |_, _, _| {}).unwrap();
    args.realtime = true;
    let rt = run::execute(&args, |_, _, _| {}).unwrap();
    assert_eq!(rt.digest, lockstep.digest);
    assert_eq!(rt.latency.cycles, lockstep.latency.cycles);
    let r = rt.realtime.expect("wall-clock figures");
    assert!(r.lateness_max_us >= r.lateness_p50_us);
    assert!(lockstep.realtime.is_none());
}

#[test]
fn camera_people_run_record_and_replay_bit_for_bit() {
    // The default people source: the people stage on the simulated depth camera and the LiDAR.
    let scratch = temp_dir("camera");
    let dir = scratch.path().to_path_buf();
    let policy = policy_file(&dir, 21);
    let file = dir.join("camera.mcap");
    let mut args = run_args(&policy, 4, 1.5, Some(file.clone()));
    args.people = PeopleSource::Camera;
    let live = run::execute(&args, |stack, _, _| {
        let p = &stack.msgs.people;
        assert!(p.header.usable(), "cycle {}: people not usable", p.header.cycle);
        assert!(!p.header.has(sang_runtime::message::status::GROUND_TRUTH), "camera people flagged as truth");
    })
    .unwrap();
    assert_eq!(live.info.people, PeopleSource::Camera);
    let cycles = live.latency.cycles;
    assert!(cycles >= 10, "{cycles} cycles");
    let people = live.latency.stages.iter().find(|s| s.name == "people").expect("a people stage");
    assert_eq!(people.runs, cycles, "the people stage ran every cycle");
    let rep = replay::execute(&file, true, None).unwrap();
    assert_eq!(rep.mismatch, None);
    assert_eq!(rep.cycles, cycles);
    assert_eq!(rep.digest, live.digest);
    // The depth image is an input: recorded every cycle.
    let run = sang_stack::replay::load(&file).unwrap();
    assert!(run.cycles.iter().all(|c| c.msgs[idx::DEPTH].is_some()));
}
