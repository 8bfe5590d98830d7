//! `sang bench faults [--runs N] [--json]`: every fault of the injection suite, `N` seeded runs each,
//! in simulated time on the in-process stack; per fault the time from the fault to the first CAN frame
//! pair commanding zero to both drives (read from the candump log), p50 and max.
//!
//! `--multiprocess`: the faults injected into the real multi-process stack in real time (process
//! faults as signals, the rest by SIGUSR1 into the node whose stage they hit), timed on the wall
//! clock (see [`super::faults_mp`]).

use std::path::PathBuf;

use clap::Args;
use serde_json::json;

use sang_stack::faults::{run_fault, summarise, FaultKind, FaultRun, STOP_BOUND_MS};

#[derive(Debug, Args)]
pub struct FaultsArgs {
    /// Seeded runs per fault (default 100; 10 with `--multiprocess`, where a run takes seconds).
    #[arg(long)]
    pub runs: Option<u64>,
    /// Inject the faults into the multi-process stack running in real time (SIGKILL, SIGSTOP, or
    /// SIGUSR1 to the node that plays the fault), and time the stop on the wall clock.
    #[arg(long)]
    pub multiprocess: bool,
    /// Policy weights (default: a network that always drives straight ahead at half speed, so the
    /// wheels are turning when the fault comes).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// With `--multiprocess`: keep each finished run in this JSON-lines file and skip runs already
    /// in it, so a long campaign (hours at 1000 runs per fault) resumes where it was stopped. Runs
    /// go seed by seed through every fault, so a stopped campaign has covered them all alike.
    #[arg(long, requires = "multiprocess")]
    pub checkpoint: Option<PathBuf>,
    /// With `--multiprocess`: inject only these faults (comma-separated names; default all).
    #[arg(long, value_delimiter = ',', requires = "multiprocess")]
    pub fault: Vec<String>,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// One multi-process run as the checkpoint keeps it.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct MpRecord {
    policy: String,
    fault: String,
    seed: u64,
    fault_cycle: Option<u64>,
    phase_ms: f64,
    moving_before: bool,
    stop_ms: Option<f64>,
    ended_at_zero: bool,
    incomplete_cycles: u64,
    dead_nodes_cleaned: u64,
    leftover_nodes: usize,
}

fn read_mp_checkpoint(path: &std::path::Path, policy: &str) -> anyhow::Result<Vec<MpRecord>> {
    use anyhow::Context;
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading checkpoint {}", path.display())),
    };
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let r: MpRecord = serde_json::from_str(line)
            .with_context(|| format!("{}:{}: not a fault-run line", path.display(), i + 1))?;
        anyhow::ensure!(
            r.policy == policy,
            "{}:{}: the checkpoint ran policy {}, this command {policy}; use another file",
            path.display(),
            i + 1,
            r.policy
        );
        out.push(r);
    }
    Ok(out)
}

fn append_mp_checkpoint(path: &std::path::Path, r: &MpRecord) -> anyhow::Result<()> {
    use anyhow::Context;
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening checkpoint {}", path.display()))?;
    // One write per line: a campaign killed mid-write leaves at most a torn last line.
    f.write_all(format!("{}\n", serde_json::to_string(r)?).as_bytes())
        .with_context(|| format!("writing checkpoint {}", path.display()))
}

/// `sang bench faults`.
pub fn faults(a: &FaultsArgs) -> anyhow::Result<()> {
    let policy = match &a.policy {
        Some(p) => sang_stack::robot::load_policy(p)?,
        None => sang_stack::faults::cruise_policy()?,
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

fn faults_multiprocess(a: &FaultsArgs, policy: &sang_stack::LoadedPolicy) -> anyhow::Result<()> {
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
        "{:<16} {:>5} {:>8} {:>8} {:>8} {:>8} {:>9} {:>11} {:>9}",
        "fault", "runs", "stopped", "p50_ms", "p99_ms", "max_ms", "over_300", "not_moving", "leftover"
    );
    let mut records = match &a.checkpoint {
        Some(p) => read_mp_checkpoint(p, &policy_name)?,
        None => Vec::new(),
    };
    let done = |records: &[MpRecord], fault: MpFault, seed: u64| {
        records.iter().any(|r| r.fault == fault.name() && r.seed == seed)
    };
    let faults: Vec<MpFault> = if a.fault.is_empty() {
        MpFault::ALL.to_vec()
    } else {
        a.fault
            .iter()
            .map(|n| {
                MpFault::ALL.into_iter().find(|f| f.name() == n).ok_or_else(|| {
                    let names: Vec<&str> = MpFault::ALL.iter().map(|f| f.name()).collect();
                    anyhow::anyhow!("unknown fault {n:?}; one of {}", names.join(", "))
                })
            })
            .collect::<anyhow::Result<_>>()?
    };
    let todo: Vec<(u64, MpFault)> = (0..runs)
        .flat_map(|seed| faults.iter().map(move |&f| (seed, f)))
        .filter(|&(seed, f)| !done(&records, f, seed))
        .collect();
    if todo.len() < runs as usize * faults.len() {
        eprintln!("resuming: {} runs left, the rest are in the checkpoint", todo.len());
    }
    let bar = indicatif::ProgressBar::new(todo.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} runs {elapsed_precise} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for (seed, fault) in todo {
        bar.set_message(format!("{} seed {seed}", fault.name()));
        let r = run_mp_fault(&file, fault, seed, &dir.0)?;
        if r.interrupted {
            bar.abandon_with_message("interrupted");
            eprintln!("interrupted: the unfinished run is dropped, the finished ones are reported below");
            break;
        }
        let rec = MpRecord {
            policy: policy_name.clone(),
            fault: fault.name().to_owned(),
            seed,
            fault_cycle: r.fault_cycle,
            phase_ms: r.phase_ms,
            moving_before: r.moving_before,
            stop_ms: r.stop_ms,
            ended_at_zero: r.ended_at_zero,
            incomplete_cycles: r.incomplete_cycles,
            dead_nodes_cleaned: r.dead_nodes_cleaned,
            leftover_nodes: r.leftover_nodes,
        };
        if let Some(p) = &a.checkpoint {
            append_mp_checkpoint(p, &rec)?;
        }
        records.push(rec);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mut per_fault = serde_json::Map::new();
    let mut leftover_total = 0;
    let mut missed = 0;
    for &fault in &faults {
        let mine: Vec<&MpRecord> =
            records.iter().filter(|r| r.fault == fault.name() && r.seed < runs).collect();
        let mut ms: Vec<f64> = mine.iter().filter_map(|r| r.stop_ms).collect();
        let stopped = ms.len();
        let count = |f: fn(&MpRecord) -> bool| mine.iter().filter(|r| f(r)).count();
        let ended_zero = count(|r| r.ended_at_zero);
        let not_moving = count(|r| !r.moving_before);
        let over = ms.iter().filter(|&&m| m > STOP_BOUND_MS).count();
        let leftover: usize = mine.iter().map(|r| r.leftover_nodes).sum();
        let cleaned: u64 = mine.iter().map(|r| r.dead_nodes_cleaned).sum();
        let incomplete: u64 = mine.iter().map(|r| r.incomplete_cycles).sum();
        leftover_total += leftover;
        missed += over + (mine.len() - stopped);
        ms.sort_by(f64::total_cmp);
        let p50 = if ms.is_empty() { None } else { Some(ms[(ms.len() - 1) / 2]) };
        let p99 = if ms.is_empty() { None } else { Some(ms[(ms.len() - 1) * 99 / 100]) };
        let max = ms.last().copied();
        let f = |x: Option<f64>| x.map_or("-".to_owned(), |v| format!("{v:.0}"));
        println!(
            "{:<16} {:>5} {:>8} {:>8} {:>8} {:>8} {:>9} {:>11} {:>9}",
            fault.name(),
            mine.len(),
            stopped,
            f(p50),
            f(p99),
            f(max),
            over,
            not_moving,
            leftover
        );
        per_fault.insert(
            fault.name().to_owned(),
            json!({"runs": mine.len(), "p50_ms": p50, "p99_ms": p99, "max_ms": max, "stopped": stopped,
                   "over_bound": over, "ended_at_zero": ended_zero, "not_moving": not_moving,
                   "stop_ms": ms, "leftover_nodes": leftover, "dead_nodes_cleaned": cleaned,
                   "incomplete_cycles": incomplete}),
        );
    }
    drop(dir);
    println!(
        "bound {STOP_BOUND_MS} ms (wall clock): {}",
        if missed == 0 { "held in every run".to_owned() } else { format!("missed in {missed} runs") }
    );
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
