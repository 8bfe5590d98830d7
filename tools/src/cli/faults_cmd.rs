//! `sang bench faults [--runs N] [--json]`: every fault of the injection suite, `N` seeded runs each,
//! in simulated time on the in-process stack; per fault the time from the fault to the first CAN frame
//! pair commanding zero to both drives (read from the candump log), p50 and max.
//!
//! `--multiprocess`: four process-level faults injected into the real multi-process stack in real
//! time, timed on the wall clock (see [`super::faults_mp`]).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use crate::pipeline::faults::{run_fault, summarise, FaultKind, FaultRun, STOP_BOUND_MS};

#[derive(Debug, Args)]
pub struct FaultsArgs {
    /// Seeded runs per fault (default 100; 10 with `--multiprocess`, where a run takes seconds).
    #[arg(long)]
    pub runs: Option<u64>,
    /// Inject process faults (SIGKILL, SIGSTOP, SIGUSR1) into the multi-process stack running in real
    /// time, and time the stop on the wall clock.
    #[arg(long)]
    pub multiprocess: bool,
    /// Policy weights (default: a network that always drives straight ahead at half speed, so the
    /// wheels are turning when the fault comes).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `sang bench faults`.
pub fn faults(a: &FaultsArgs) -> anyhow::Result<()> {
    let policy = match &a.policy {
        Some(p) => crate::pipeline::load_policy(p)?,
        None => crate::pipeline::faults::cruise_policy()?,
    };
    if a.multiprocess {
        return faults_multiprocess(a, &policy);
    }
    let runs = a.runs.unwrap_or(100);
    let policy_name = policy.path.display().to_string();
    println!("fault injection, simulated time, {runs} runs per fault, policy {policy_name}");
    println!(
        "{:<22} {:>5} {:>8} {:>8} {:>8} {:>10} {:>11}",
        "fault", "runs", "stopped", "p50_ms", "max_ms", "violating", "not_moving"
    );
    let mut per_fault = serde_json::Map::new();
    let mut over_bound = 0usize;
    for fault in FaultKind::ALL {
        let runs: Vec<FaultRun> =
            (0..runs).map(|seed| run_fault(&policy, fault, seed, None)).collect::<anyhow::Result<_>>()?;
        let s = summarise(fault, &runs);
        let f = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.0}"));
        println!(
            "{:<22} {:>5} {:>8} {:>8} {:>8} {:>10} {:>11}",
            fault.name(),
            s.runs,
            s.stopped,
            f(s.p50_ms),
            f(s.max_ms),
            s.violating_runs,
            s.not_moving
        );
        if fault.must_stop() && (s.stopped < s.runs || s.max_ms.is_some_and(|m| m > STOP_BOUND_MS)) {
            over_bound += 1;
        }
        per_fault.insert(
            fault.name().to_owned(),
            json!({"runs": s.runs, "p50_ms": s.p50_ms, "max_ms": s.max_ms, "stopped": s.stopped,
                   "must_stop": fault.must_stop(), "violating_runs": s.violating_runs,
                   "not_moving": s.not_moving}),
        );
    }
    println!(
        "bound {STOP_BOUND_MS} ms (simulated): {}",
        if over_bound == 0 {
            "held for every fault".to_owned()
        } else {
            format!("missed for {over_bound} faults")
        }
    );
    if a.json {
        println!(
            "{}",
            json!({"faults": per_fault, "time": "simulated", "bound_ms": STOP_BOUND_MS, "policy": policy_name})
        );
    }
    Ok(())
}

fn faults_multiprocess(a: &FaultsArgs, policy: &crate::pipeline::LoadedPolicy) -> anyhow::Result<()> {
    use super::faults_mp::{iceoryx2_files, run_mp_fault, BenchDir, MpFault};
    let runs = a.runs.unwrap_or(10);
    let dir = BenchDir::new()?;
    // The nodes read the policy from a file.
    let file = match &a.policy {
        Some(p) => p.clone(),
        None => {
            let f = dir.0.join("cruise.safetensors");
            policy.net.write(&f).map_err(|e| anyhow::anyhow!("writing the cruise policy: {e}"))?;
            f
        }
    };
    let policy_name = policy.path.display().to_string();
    let files_before = iceoryx2_files();
    println!(
        "fault injection, multi-process stack in real time (wall clock), {runs} runs per fault, policy {policy_name}"
    );
    println!(
        "{:<16} {:>5} {:>8} {:>8} {:>8} {:>11} {:>9}",
        "fault", "runs", "stopped", "p50_ms", "max_ms", "not_moving", "leftover"
    );
    let mut per_fault = serde_json::Map::new();
    let mut leftover_total = 0;
    for fault in MpFault::ALL {
        let mut ms = Vec::new();
        let (mut stopped, mut ended_zero, mut not_moving, mut leftover, mut cleaned, mut incomplete) =
            (0, 0, 0, 0, 0, 0);
        for seed in 0..runs {
            let r = run_mp_fault(&file, fault, seed, &dir.0)?;
            if let Some(m) = r.stop_ms {
                ms.push(m);
                stopped += 1;
            }
            ended_zero += usize::from(r.ended_at_zero);
            not_moving += usize::from(!r.moving_before);
            leftover += r.leftover_nodes;
            cleaned += r.dead_nodes_cleaned;
            incomplete += r.incomplete_cycles;
        }
        leftover_total += leftover;
        ms.sort_by(f64::total_cmp);
        let p50 = if ms.is_empty() { None } else { Some(ms[(ms.len() - 1) / 2]) };
        let max = ms.last().copied();
        let f = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.0}"));
        println!(
            "{:<16} {:>5} {:>8} {:>8} {:>8} {:>11} {:>9}",
            fault.name(),
            runs,
            stopped,
            f(p50),
            f(max),
            not_moving,
            leftover
        );
        per_fault.insert(
            fault.name().to_owned(),
            json!({"runs": runs, "p50_ms": p50, "max_ms": max, "stopped": stopped,
                   "ended_at_zero": ended_zero, "not_moving": not_moving, "stop_ms": ms,
                   "leftover_nodes": leftover, "dead_nodes_cleaned": cleaned,
                   "incomplete_cycles": incomplete}),
        );
    }
    drop(dir);
    let files_after = iceoryx2_files();
    println!(
        "iceoryx2 nodes left behind: {leftover_total}; iceoryx2 files on the machine before {files_before}, after {files_after}"
    );
    if a.json {
        println!(
            "{}",
            json!({"faults": per_fault, "time": "wall", "multiprocess": true, "policy": policy_name,
                   "leftover_nodes": leftover_total, "iceoryx2_files_before": files_before,
                   "iceoryx2_files_after": files_after})
        );
    }
    Ok(())
}
