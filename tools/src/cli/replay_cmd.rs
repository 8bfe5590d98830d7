//! `sang replay F.mcap [--verify]`: feeds a recording's inputs (scan, people) through the same stages
//! and, with `--verify`, compares every message they publish with the recording, bit for bit.
//!
//! `--realtime`: hardware-in-the-loop replay. The recorded inputs go at the recorded timing (10 Hz,
//! wall clock) through the multi-process stack (`sang node` per stage, replay source instead of the
//! simulator) down to the base's CANopen master, which talks over the shared-memory CAN bus to the
//! simulated drives in their own process, standing in for the hardware. Reported: cycles not complete
//! by the next release (overruns), the latest tick, and whether the digest of everything published
//! equals the recording's.

use std::path::{Path, PathBuf};

use anyhow::bail;
use clap::Args;
use sang_stack::launcher::{run_multiprocess_with, MultiprocessConfig};
use sang_stack::replay::{execute, load_with_policy, Mismatch, VerifySink};
use serde_json::json;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A recording written by `sang run --record`.
    pub file: PathBuf,
    /// Compare every output message with the recording; the first difference fails.
    #[arg(long)]
    pub verify: bool,
    /// Policy weights to use instead of the recorded path (must be the same bytes).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// With `--verify`, verify what a truncated recording holds (one cut short by a crash) instead
    /// of failing because it ends early. A corrupt recording always fails.
    #[arg(long)]
    pub allow_truncated: bool,
    /// Print the result as one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// Replay at the recorded 10 Hz on the wall clock through the multi-process stack, the drives
    /// behind a shared-memory CAN bus in their own process; with `--verify`, fail unless every cycle
    /// was complete in time and the digest equals the recording's.
    #[arg(long)]
    pub realtime: bool,
}

/// What a real-time (hardware-in-the-loop) replay did.
#[derive(Debug, Clone)]
pub struct RealtimeReplayReport {
    /// Complete cycles in the recording.
    pub recorded_cycles: u64,
    /// Cycles released.
    pub cycles: u64,
    /// Cycles whose messages were not all there by the next release.
    pub overruns: u64,
    /// Largest lateness of a release, µs.
    pub release_lateness_max_us: f64,
    /// Tick to last message, p50 and max, µs (complete cycles).
    pub cycle_p50_us: f64,
    /// See `cycle_p50_us`.
    pub cycle_max_us: f64,
    /// Digest of the complete cycles.
    pub digest: u64,
    /// The recording's digest.
    pub recorded_digest: u64,
    /// Messages equal to the recording's.
    pub equal: u64,
    /// The first message that differs from the recording's.
    pub mismatch: Option<Mismatch>,
    /// iceoryx2 nodes of the run left behind (alive or dead) once it was over.
    pub leftover_nodes: usize,
    /// The recording is corrupt (which chunk), if it is.
    pub corrupt: Option<String>,
    /// The recording ends early (cut short), if it does.
    pub truncated: bool,
}

impl RealtimeReplayReport {
    /// Every cycle ran in time and the outputs are the recording's, bit for bit.
    pub fn matched(&self) -> bool {
        self.overruns == 0
            && self.cycles == self.recorded_cycles
            && self.digest == self.recorded_digest
            && self.mismatch.is_none()
    }
}

/// Replays `file` in real time through the multi-process stack (see the module documentation).
pub fn execute_realtime(file: &Path, policy: Option<&Path>) -> anyhow::Result<RealtimeReplayReport> {
    let (run, loaded) = load_with_policy(file, policy)?;
    let n = run.cycles.len() as u64;
    let mut cfg =
        MultiprocessConfig::new(&run.info.scenario, run.info.seed, run.info.groups, &loaded.path, n);
    cfg.recording = Some(file);
    cfg.realtime = true;
    cfg.ipc_can = true;
    let mut verify = VerifySink::new(&run);
    let r = run_multiprocess_with(&cfg, &mut |_, _, _| Ok(true), Some(&mut verify))?;
    if r.interrupted {
        bail!("interrupted after {} cycles", r.cycles);
    }
    let h = &r.cycle_ns;
    Ok(RealtimeReplayReport {
        recorded_cycles: n,
        cycles: r.cycles,
        overruns: r.incomplete_cycles,
        release_lateness_max_us: r.release_lateness_max_ns as f64 / 1e3,
        cycle_p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
        cycle_max_us: h.max() as f64 / 1e3,
        digest: r.digest,
        recorded_digest: run.digest.value(),
        equal: verify.equal,
        mismatch: verify.first.clone(),
        leftover_nodes: r.leftover_nodes,
        corrupt: run.corrupt.clone(),
        truncated: run.truncated.is_some(),
    })
}

fn run_realtime(args: &ReplayArgs) -> anyhow::Result<()> {
    let r = execute_realtime(&args.file, args.policy.as_deref())?;
    println!(
        "real-time replay through the multi-process stack, drives behind the shared-memory CAN bus: {} of {} cycles",
        r.cycles, r.recorded_cycles
    );
    println!(
        "overruns (cycles not complete by the next release) {}  release lateness max {:.1} us  tick to last message p50 {:.1} us max {:.1} us",
        r.overruns, r.release_lateness_max_us, r.cycle_p50_us, r.cycle_max_us
    );
    println!(
        "digest {:016x}, recorded {:016x}: {}",
        r.digest,
        r.recorded_digest,
        if r.matched() {
            "outputs match the recording bit for bit"
        } else {
            "outputs DIFFER from the recording"
        }
    );
    if args.json {
        println!(
            "{}",
            json!({
                "realtime": true, "cycles": r.cycles, "recorded_cycles": r.recorded_cycles, "overruns": r.overruns,
                "release_lateness_max_us": r.release_lateness_max_us, "cycle_p50_us": r.cycle_p50_us,
                "cycle_max_us": r.cycle_max_us, "digest": format!("{:016x}", r.digest),
                "recorded_digest": format!("{:016x}", r.recorded_digest), "matched": r.matched(),
                "verify": args.verify, "ok": !args.verify || r.matched(), "identical_messages": r.equal, "leftover_nodes": r.leftover_nodes,
                "mismatch": r.mismatch.as_ref().map(|m| json!({"topic": m.topic, "cycle": m.cycle, "byte": m.byte}))
            })
        );
    }
    if let Some(c) = &r.corrupt {
        println!("recording CORRUPT: {c}; replayed the {} complete cycles before it", r.recorded_cycles);
    } else if r.truncated {
        println!("recording truncated at cycle {}: replayed its complete cycles", r.recorded_cycles);
    }
    if args.verify && !r.matched() {
        bail!("the real-time replay does not match the recording");
    }
    if args.verify && r.corrupt.is_some() {
        bail!("the recording is corrupt: only the cycles before the damaged chunk were verified");
    }
    if args.verify && r.truncated && !args.allow_truncated {
        bail!("the recording is truncated at cycle {}; --allow-truncated accepts that", r.recorded_cycles);
    }
    Ok(())
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    if args.realtime {
        return run_realtime(args);
    }
    let r = execute(&args.file, args.verify, args.policy.as_deref())?;
    if let Some(t) = &r.truncated {
        println!(
            "recording truncated at cycle {} (no summary: cut short; {t}); replaying its {} complete cycles",
            r.recorded_cycles, r.recorded_cycles
        );
    }
    if let Some(c) = &r.corrupt {
        println!("recording CORRUPT: {c}; replaying the {} complete cycles before it", r.recorded_cycles);
    }
    print!("{}", r.latency.table());
    println!(
        "replayed {} cycles: digest {:016x}, recorded {:016x}{}",
        r.cycles,
        r.digest,
        r.recorded_digest,
        if args.verify { format!(", {} messages identical", r.equal) } else { String::new() }
    );
    let verdict =
        if args.verify { r.verdict(args.allow_truncated).map(|line| println!("{line}")) } else { Ok(()) };
    if args.json {
        println!(
            "{}",
            json!({
                "cycles": r.cycles, "digest": format!("{:016x}", r.digest),
                "recorded_digest": format!("{:016x}", r.recorded_digest), "verify": args.verify, "ok": verdict.is_ok(),
                "identical_messages": r.equal, "mismatch": r.mismatch.as_ref().map(|m| json!({"topic": m.topic, "cycle": m.cycle, "byte": m.byte})),
                "truncated": r.truncated.is_some(), "corrupt": r.corrupt, "recorded_cycles": r.recorded_cycles,
                "stages": r.latency.stages_json(), "e2e_p99_us": r.latency.e2e_p99_us
            })
        );
    }
    verdict.map_err(anyhow::Error::msg)
}
