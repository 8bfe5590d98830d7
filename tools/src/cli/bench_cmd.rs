//! `sang bench latency`: the in-process lockstep stack over many cycles (episodes back to back, one
//! executor, so histograms cover all of them), per-stage and whole-cycle latency, deadline misses and
//! allocations per cycle per stage; then the iceoryx2 transport hop alone.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use hdrhistogram::Histogram;
use sang_planner::policy::{PolicyArch, PolicyNet};
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::LockstepExecutor;
use sang_runtime::ipc::IpcNode;
use sang_runtime::message::{Header, LidarScan, Payload, SafeCommand, Stamped};
use serde_json::json;

use sang_stack::graph::stage_specs;
use sang_stack::launcher::{run_multiprocess_with, MultiprocessConfig, NodeCpus};
use sang_stack::report::LatencyReport;
use sang_stack::robot::{load_policy, scenario};
use sang_stack::{executor_config, GroupsMethod, LoadedPolicy, PeopleSource, Stack, DEFAULT_POLICY};

use super::{groups_method, people_source};

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Per-stage and end-to-end latency, deadline misses, allocations, iceoryx2 hop.
    Latency(LatencyArgs),
    /// Time from each injected fault to both drives commanded to zero (simulated time).
    Faults(super::faults_cmd::FaultsArgs),
    /// The people stage's detection and orientation per frame, on pre-rendered crowded scenes.
    Perception(super::eval_perception::PerceptionBenchArgs),
    /// The simulated depth camera: the fast renderer and the reference one, on the same crowds.
    Render(super::bench_render::RenderBenchArgs),
}

#[derive(Debug, Args)]
pub struct LatencyArgs {
    /// Cycles of the stack to measure.
    #[arg(long, default_value_t = 5_000)]
    pub cycles: u64,
    /// Send+receive pairs for the iceoryx2 hop.
    #[arg(long, default_value_t = 20_000)]
    pub ipc_samples: u64,
    /// Group detector.
    #[arg(long, value_parser = groups_method, default_value = "igrowl")]
    pub groups: GroupsMethod,
    /// Where the people come from (`camera`: the people stage on the simulated depth camera).
    #[arg(long, value_parser = people_source, default_value = "camera")]
    pub people: PeopleSource,
    /// Built-in scenario.
    #[arg(long, default_value = "synthetic")]
    pub scenario: String,
    /// Policy weights; when absent and models/sang-synthetic.safetensors is missing, an untrained
    /// network of the trainer's default size (seeded) is timed instead, and the output says so.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Also run the stack as seven processes (`sang node`) over iceoryx2 for the same number of
    /// cycles and report its wall time per cycle (with ground-truth people: there is no people node
    /// yet, whatever `--people` says for the in-process part).
    #[arg(long)]
    pub multiprocess: bool,
    /// Pin the in-process stack's thread to the last CPU this process may use, and each multi-process
    /// node to one CPU (round-robin in cycle order); report which CPU each stage ran on (sampled
    /// every cycle).
    #[arg(long)]
    pub pin: bool,
    /// Print one JSON object on the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Where the in-process stack ran with `--pin`.
#[derive(Debug, Clone)]
struct InProcessCpus {
    pinned: usize,
    seen: std::collections::BTreeMap<usize, u64>,
}

/// iceoryx2 hop figures for one message size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HopReport {
    /// Message size, bytes.
    pub bytes: usize,
    /// Samples.
    pub samples: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Longest, µs.
    pub max_us: f64,
}

/// One loan+send and one receive on the same thread: the transport cost a lockstep pipeline pays per
/// hop, without wake-up or scheduling.
pub fn ipc_hop<T: Payload + Default>(node: &IpcNode, topic: &str, n: u64) -> anyhow::Result<HopReport> {
    let publisher = node.publisher::<T>(topic)?;
    let subscriber = node.subscriber::<T>(topic)?;
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).context("histogram")?;
    let mut msg = Stamped::<T>::default();
    let mut got = 0;
    for k in 0..n {
        let out = Stamped::new(Header::valid(k, 0), T::default());
        let t0 = Instant::now();
        publisher.send(&out)?;
        if subscriber.receive_into(&mut msg)? {
            got += 1;
        }
        hist.saturating_record((t0.elapsed().as_nanos() as u64).max(1));
    }
    anyhow::ensure!(got == n, "iceoryx2 hop: {got} of {n} messages arrived");
    Ok(HopReport {
        bytes: Stamped::<T>::SIZE,
        samples: n,
        p50_us: hist.value_at_quantile(0.5) as f64 / 1e3,
        p99_us: hist.value_at_quantile(0.99) as f64 / 1e3,
        max_us: hist.max() as f64 / 1e3,
    })
}

/// Multi-process episodes (seeds 0, 1, ...) until `cycles` cycles have run; the merged histogram of
/// wall time per cycle.
fn multiprocess_cycles(
    a: &LatencyArgs,
    policy: &LoadedPolicy,
) -> anyhow::Result<(Histogram<u64>, Vec<NodeCpus>)> {
    let file = if policy.path.exists() {
        policy.path.clone()
    } else {
        // The untrained fallback has no file; the nodes read one.
        let f = std::env::temp_dir().join(format!("sang-bench-policy-{}.safetensors", std::process::id()));
        policy.net.write(&f).context("writing the benchmark policy for the nodes")?;
        f
    };
    let mut hist = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).context("histogram")?;
    let mut seed = 0;
    let mut cpus: Vec<NodeCpus> = Vec::new();
    while hist.len() < a.cycles {
        let mut cfg = MultiprocessConfig::new(&a.scenario, seed, a.groups, &file, a.cycles - hist.len());
        cfg.pin = a.pin;
        let r = run_multiprocess_with(&cfg, &mut |_, _, _| Ok(true), None)?;
        anyhow::ensure!(!r.interrupted && r.cycles > 0, "the multi-process run was interrupted");
        hist.add(&r.cycle_ns).context("merging histograms")?;
        for c in r.cpus {
            match cpus.iter_mut().find(|x| x.node == c.node) {
                Some(x) => {
                    for (cpu, n) in c.seen {
                        *x.seen.entry(cpu).or_default() += n;
                    }
                }
                None => cpus.push(c),
            }
        }
        seed += 1;
    }
    if !policy.path.exists() {
        let _ = std::fs::remove_file(&file);
    }
    Ok((hist, cpus))
}

/// Publisher thread to a busy-polling subscriber thread, each send stamped with a monotonic clock
/// and paced 20 µs apart so every hop is measured on its own: transport plus cross-core visibility,
/// no wake-up (on a loaded 2-core machine the tail is the scheduler's).
pub fn ipc_hop_threads(topic: &str, n: u64) -> anyhow::Result<HopReport> {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::Duration;
    let epoch = Instant::now();
    let ready = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let (t, r, d) = (topic.to_owned(), ready.clone(), done.clone());
    let receiver = std::thread::spawn(move || -> anyhow::Result<(Histogram<u64>, u64)> {
        let node = IpcNode::new(&format!("sang-bench-sub-{}", std::process::id()))?;
        let sub = node.subscriber::<SafeCommand>(&t)?;
        let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
        let mut msg = Stamped::<SafeCommand>::default();
        r.store(true, Ordering::Release);
        let mut got = 0;
        loop {
            if sub.receive_into(&mut msg)? {
                let now = epoch.elapsed().as_nanos() as u64;
                hist.saturating_record(now.saturating_sub(msg.header.t_source_ns).max(1));
                got += 1;
            } else if d.load(Ordering::Acquire) {
                return Ok((hist, got));
            }
        }
    });
    let node = IpcNode::new(&format!("sang-bench-pub-{}", std::process::id()))?;
    let publisher = node.publisher::<SafeCommand>(topic)?;
    let start = Instant::now();
    while !ready.load(Ordering::Acquire) || publisher.subscribers() == 0 {
        std::thread::sleep(Duration::from_millis(1));
        anyhow::ensure!(start.elapsed() < Duration::from_secs(10), "the subscriber thread did not start");
    }
    for k in 0..n {
        let mut h = Header::valid(k, 0);
        h.t_source_ns = epoch.elapsed().as_nanos() as u64;
        publisher.send(&Stamped::new(h, SafeCommand::default()))?;
        let until = Instant::now() + Duration::from_micros(20);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
    }
    std::thread::sleep(Duration::from_millis(10));
    done.store(true, Ordering::Release);
    let (hist, got) = receiver.join().map_err(|_| anyhow::anyhow!("the subscriber thread panicked"))??;
    Ok(HopReport {
        bytes: Stamped::<SafeCommand>::SIZE,
        samples: got,
        p50_us: hist.value_at_quantile(0.5) as f64 / 1e3,
        p99_us: hist.value_at_quantile(0.99) as f64 / 1e3,
        max_us: hist.max() as f64 / 1e3,
    })
}

fn policy_for_bench(arg: Option<&PathBuf>) -> anyhow::Result<(LoadedPolicy, String)> {
    match arg {
        Some(p) => Ok((load_policy(p)?, p.display().to_string())),
        None if std::path::Path::new(DEFAULT_POLICY).exists() => {
            Ok((load_policy(std::path::Path::new(DEFAULT_POLICY))?, DEFAULT_POLICY.to_owned()))
        }
        None => {
            // Timing does not depend on the weights' values, only on the architecture.
            let arch = PolicyArch::small(4);
            let net = PolicyNet::new(arch, sang_planner::policy::init_weights(&arch, 0), Default::default())
                .context("untrained policy")?;
            let what = "untrained seeded network, small arch (models/sang-synthetic.safetensors missing)";
            Ok((LoadedPolicy { net, path: PathBuf::from("<untrained>"), fnv: 0 }, what.to_owned()))
        }
    }
}

pub fn run(cmd: &BenchCommand) -> anyhow::Result<()> {
    match cmd {
        BenchCommand::Latency(a) => latency(a),
        BenchCommand::Faults(a) => super::faults_cmd::faults(a),
        BenchCommand::Perception(a) => super::eval_perception::bench(a),
        BenchCommand::Render(a) => super::bench_render::bench(a),
    }
}

fn latency(a: &LatencyArgs) -> anyhow::Result<()> {
    let scenario = scenario(&a.scenario)?;
    let (policy, policy_name) = policy_for_bench(a.policy.as_ref())?;
    let specs = stage_specs("sim", a.people);
    let mut exec = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default())
        .context("building the executor")?;
    let mut episodes = 0u64;
    let mut goals = 0u64;
    let allowed = sang_runtime::affinity::allowed_cpus().context("reading the CPU affinity")?;
    let mut in_cpus = match (a.pin, allowed.last()) {
        (true, Some(&cpu)) => {
            sang_runtime::affinity::pin(0, cpu).with_context(|| format!("pinning to CPU {cpu}"))?;
            Some(InProcessCpus { pinned: cpu, seen: Default::default() })
        }
        _ => None,
    };
    while exec.counters().cycles < a.cycles {
        let (mut stack, _) = Stack::simulated(&scenario, episodes, &policy, a.groups, a.people)?;
        episodes += 1;
        while exec.counters().cycles < a.cycles {
            exec.step(&mut *stack, None);
            if let (Some(c), Some(cpu)) = (in_cpus.as_mut(), sang_runtime::affinity::current_cpu()) {
                *c.seen.entry(cpu).or_default() += 1;
            }
            if let Some(d) = stack.msgs.sim.truth.done {
                goals += u64::from(d.name() == "goal");
                break;
            }
        }
    }
    if in_cpus.is_some() {
        // Unpinned again: the hop threads and the launcher share the CPUs as usual.
        sang_runtime::affinity::pin_set(0, &allowed).context("restoring the CPU affinity")?;
    }
    let l = LatencyReport::of(&exec);
    let node = IpcNode::new("sang-bench-latency")?;
    let pid = std::process::id();
    let hop_cmd = ipc_hop::<SafeCommand>(&node, &format!("sang/bench/{pid}/safe_cmd"), a.ipc_samples)?;
    let hop_scan = ipc_hop::<LidarScan>(&node, &format!("sang/bench/{pid}/scan"), a.ipc_samples)?;
    let hop_threads = ipc_hop_threads(&format!("sang/bench/{pid}/threads"), a.ipc_samples)?;

    println!(
        "{} cycles over {episodes} episodes ({goals} reached the goal), groups {} on {} people, policy: {policy_name}",
        l.cycles,
        a.groups.name(),
        a.people.name(),
    );
    print!("{}", l.table());
    println!("deadline misses {}  allocations per cycle {:.3}", l.deadline_misses, l.allocs_per_cycle);
    for (what, h) in [("safe_cmd", hop_cmd), ("scan", hop_scan)] {
        println!(
            "iceoryx2 hop (send+receive, same thread) {what} {} B: p50 {:.2} us  p99 {:.2} us  max {:.2} us  ({} samples)",
            h.bytes, h.p50_us, h.p99_us, h.max_us, h.samples
        );
    }
    let h = hop_threads;
    println!(
        "iceoryx2 hop (thread to busy-polling thread) safe_cmd {} B: p50 {:.2} us  p99 {:.2} us  max {:.2} us  ({} of {} arrived)",
        h.bytes, h.p50_us, h.p99_us, h.max_us, h.samples, a.ipc_samples
    );
    let (mp, mp_cpus) = match a.multiprocess {
        true => {
            let (h, c) = multiprocess_cycles(a, &policy)?;
            (Some(h), c)
        }
        false => (None, Vec::new()),
    };
    let q = |h: &Histogram<u64>, x: f64| h.value_at_quantile(x) as f64 / 1e3;
    let seen = |m: &std::collections::BTreeMap<usize, u64>| {
        m.iter().map(|(c, n)| format!("cpu {c}: {n}")).collect::<Vec<_>>().join(", ")
    };
    if let Some(c) = &in_cpus {
        println!(
            "pinned: in-process stack (every stage, one thread) to CPU {}; cycles seen on {}",
            c.pinned,
            seen(&c.seen)
        );
    }
    for c in &mp_cpus {
        println!("pinned: node {} to CPU {}; cycles last seen on {}", c.node, c.pinned, seen(&c.seen));
    }
    if let Some(h) = &mp {
        println!(
            "multi-process lockstep (7 processes over iceoryx2, event wake-ups), {} cycles: p50 {:.1} us  p99 {:.1} us  p99.9 {:.1} us  max {:.1} us per cycle",
            h.len(),
            q(h, 0.5),
            q(h, 0.99),
            q(h, 0.999),
            h.max() as f64 / 1e3
        );
    }
    if a.json {
        let mpj = mp.as_ref().map(|h| {
            json!({"cycles": h.len(), "p50_us": q(h, 0.5), "p99_us": q(h, 0.99), "p999_us": q(h, 0.999), "max_us": h.max() as f64 / 1e3})
        });
        let seen_json = |m: &std::collections::BTreeMap<usize, u64>| {
            m.iter().map(|(c, n)| (c.to_string(), json!(n))).collect::<serde_json::Map<_, _>>()
        };
        let pinning = in_cpus.as_ref().map(|c| {
            let stages: serde_json::Map<_, _> = specs
                .iter()
                .map(|s| (s.name.to_owned(), json!({"cpu": c.pinned, "seen": seen_json(&c.seen)})))
                .collect();
            let nodes: serde_json::Map<_, _> = mp_cpus
                .iter()
                .map(|n| (n.node.to_owned(), json!({"cpu": n.pinned, "seen": seen_json(&n.seen)})))
                .collect();
            json!({"in_process": stages, "multiprocess": nodes})
        });
        let hop = |h: HopReport| json!({"bytes": h.bytes, "samples": h.samples, "p50_us": h.p50_us, "p99_us": h.p99_us, "max_us": h.max_us});
        println!(
            "{}",
            json!({
                "cycles": l.cycles, "episodes": episodes, "groups": a.groups.name(), "policy": policy_name,
                "stages": l.stages_json(), "e2e_p50_us": l.e2e_p50_us, "e2e_p99_us": l.e2e_p99_us,
                "e2e_p999_us": l.e2e_p999_us, "e2e_max_us": l.e2e_max_us, "deadline_misses": l.deadline_misses,
                "allocs_per_cycle": l.allocs_per_cycle,
                "ipc_hop": {"safe_cmd": hop(hop_cmd), "scan": hop(hop_scan), "thread_to_thread": hop(hop_threads)},
                "multiprocess": mpj, "pinning": pinning
            })
        );
    }
    Ok(())
}
