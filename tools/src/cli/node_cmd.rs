//! Multi-process lockstep: `sang node <stage>` runs one stage of the cycle as its own process, talking
//! over iceoryx2 shared memory; `sang run --multiprocess` launches the seven nodes, drives cycles with
//! the clock topic and checks that the run publishes exactly what the in-process one does.
//!
//! Lockstep: the launcher publishes `ClockTick` k; each node waits for the tick and for its inputs of
//! cycle k (the sim's plant motion and the observation's odometry of cycle k-1), runs its stage, and
//! publishes its outputs; the launcher collects every topic's cycle-k message, folds them into the
//! digest in the in-process publish order, and only then ticks k+1. A tick with period 0 ends the
//! run. Every node builds the same configuration (scenario, seed, policy, groups) and runs only its own
//! stage, so the stages are the same code as in-process.
//!
//! Waiting polls with iceoryx2's node wait (50 µs): simple and robust; an event service for
//! wake-ups would remove the polling latency. SIGINT/SIGTERM end a node's loop cleanly (dropping its
//! iceoryx2 ports releases the shared memory); the launcher kills and reaps any child still running
//! when it returns, errors or is interrupted.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use hdrhistogram::Histogram;
use sang_runtime::executor::{Digest, MessageSink};
use sang_runtime::ipc::{IpcError, IpcNode, IpcPublisher, IpcSubscriber};
use sang_runtime::message::{
    BaseState, ClockTick, EpisodeStatus, Groups, Header, LidarScan, Observation, Payload, People,
    PlantMotion, SafeCommand, Stamped, VelocityCommand, WatchdogStatus, CYCLE_NS,
};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, idx};

use crate::pipeline::foxglove::RunRecorder;
use crate::pipeline::{self, GroupsMethod, PeopleSource, Stack, PUBLISH_ORDER, STAGE_INPUTS, STAGE_OUTPUTS};

/// Stage names `sang node` accepts, by [`crate::pipeline::stage_idx`].
pub const NODE_STAGES: [&str; 7] = ["sim", "groups", "observe", "policy", "safety", "base", "watchdog"];

const POLL: Duration = Duration::from_micros(50);
/// How long a node or the launcher waits for a message before giving up.
const TIMEOUT: Duration = Duration::from_secs(30);

#[derive(Debug, Args)]
pub struct NodeArgs {
    /// The stage: sim, groups, observe, policy, safety, base or watchdog.
    pub stage: String,
    /// Prefix of the run's iceoryx2 service names (the launcher picks one per run).
    #[arg(long)]
    pub prefix: String,
    #[arg(long, default_value = "synthetic")]
    pub scenario: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = GroupsMethod::Igrowl)]
    pub groups: GroupsMethod,
    /// Policy weights (the same file for every node).
    #[arg(long)]
    pub policy: PathBuf,
}

trait AnyPub {
    fn send_bytes(&self, bytes: &[u8]) -> anyhow::Result<()>;
}
trait AnySub {
    /// The oldest pending message's bytes into `out`; `false` when none.
    fn recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError>;
}

impl<T: Payload> AnyPub for IpcPublisher<T> {
    fn send_bytes(&self, bytes: &[u8]) -> anyhow::Result<()> {
        let m = Stamped::<T>::from_bytes(bytes)?;
        self.send(&m)?;
        Ok(())
    }
}
impl<T: Payload> AnySub for IpcSubscriber<T> {
    fn recv_bytes(&self, out: &mut Vec<u8>) -> Result<bool, IpcError> {
        let mut m = Stamped::<T>::default();
        let got = self.receive_into(&mut m)?;
        if got {
            out.clear();
            out.extend_from_slice(m.as_bytes());
        }
        Ok(got)
    }
}

fn service(prefix: &str, t: usize) -> String {
    format!("{prefix}/{}", topics::ALL[t].name)
}

fn publisher(node: &IpcNode, prefix: &str, t: usize) -> anyhow::Result<Box<dyn AnyPub>> {
    let n = service(prefix, t);
    Ok(match t {
        idx::SCAN => Box::new(node.publisher::<LidarScan>(&n)?),
        idx::PEOPLE => Box::new(node.publisher::<People>(&n)?),
        idx::EPISODE => Box::new(node.publisher::<EpisodeStatus>(&n)?),
        idx::GROUPS => Box::new(node.publisher::<Groups>(&n)?),
        idx::OBSERVATION => Box::new(node.publisher::<Observation>(&n)?),
        idx::CMD_VEL => Box::new(node.publisher::<VelocityCommand>(&n)?),
        idx::SAFE_CMD => Box::new(node.publisher::<SafeCommand>(&n)?),
        idx::BASE_STATE => Box::new(node.publisher::<BaseState>(&n)?),
        idx::PLANT_MOTION => Box::new(node.publisher::<PlantMotion>(&n)?),
        idx::WATCHDOG => Box::new(node.publisher::<WatchdogStatus>(&n)?),
        _ => bail!("topic {} is not carried between nodes", topics::ALL[t].name),
    })
}

fn subscriber(node: &IpcNode, prefix: &str, t: usize) -> anyhow::Result<Box<dyn AnySub>> {
    let n = service(prefix, t);
    Ok(match t {
        idx::SCAN => Box::new(node.subscriber::<LidarScan>(&n)?),
        idx::PEOPLE => Box::new(node.subscriber::<People>(&n)?),
        idx::EPISODE => Box::new(node.subscriber::<EpisodeStatus>(&n)?),
        idx::GROUPS => Box::new(node.subscriber::<Groups>(&n)?),
        idx::OBSERVATION => Box::new(node.subscriber::<Observation>(&n)?),
        idx::CMD_VEL => Box::new(node.subscriber::<VelocityCommand>(&n)?),
        idx::SAFE_CMD => Box::new(node.subscriber::<SafeCommand>(&n)?),
        idx::BASE_STATE => Box::new(node.subscriber::<BaseState>(&n)?),
        idx::PLANT_MOTION => Box::new(node.subscriber::<PlantMotion>(&n)?),
        idx::WATCHDOG => Box::new(node.subscriber::<WatchdogStatus>(&n)?),
        _ => bail!("topic {} is not carried between nodes", topics::ALL[t].name),
    })
}

fn cycle_of(bytes: &[u8]) -> u64 {
    bytes.get(..8).and_then(|b| b.try_into().ok()).map_or(u64::MAX, u64::from_le_bytes)
}

/// Waits for `sub`'s message of cycle `k` (older ones are discarded). `Ok(false)`: interrupted.
fn wait_for(node: &IpcNode, sub: &dyn AnySub, k: u64, buf: &mut Vec<u8>, what: &str) -> anyhow::Result<bool> {
    let start = Instant::now();
    loop {
        while sub.recv_bytes(buf)? {
            let c = cycle_of(buf);
            if c == k {
                return Ok(true);
            }
            if c > k {
                bail!("{what}: cycle {c} arrived while waiting for cycle {k}");
            }
        }
        if !node.wait(POLL) {
            return Ok(false);
        }
        if start.elapsed() > TIMEOUT {
            bail!("{what}: no message for cycle {k} within {TIMEOUT:?}");
        }
    }
}

/// `sang node <stage>`.
pub fn run_node(a: &NodeArgs) -> anyhow::Result<()> {
    let id = NODE_STAGES
        .iter()
        .position(|s| *s == a.stage)
        .with_context(|| format!("unknown stage {:?}; one of {}", a.stage, NODE_STAGES.join(", ")))?;
    let scenario = pipeline::scenario(&a.scenario)?;
    let policy = pipeline::load_policy(&a.policy)?;
    let (mut stack, _) = Stack::simulated(&scenario, a.seed, &policy, a.groups, PeopleSource::GroundTruth)?;
    let node = IpcNode::new(&format!("sang-node-{}-{}", a.stage, std::process::id()))?;
    let inputs: Vec<(usize, bool, Box<dyn AnySub>)> = STAGE_INPUTS[id]
        .iter()
        .map(|&(t, prev)| Ok((t, prev, subscriber(&node, &a.prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    let outputs: Vec<(usize, Box<dyn AnyPub>)> = STAGE_OUTPUTS[id]
        .iter()
        .map(|&t| Ok((t, publisher(&node, &a.prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    // The clock subscriber comes last: the launcher starts ticking once every node has one, by which
    // time every other port of every node exists.
    let clock = node.subscriber::<ClockTick>(&format!("{}/{}", a.prefix, topics::CLOCK))?;
    let mut buf = Vec::with_capacity(8192);
    let mut tick = Stamped::<ClockTick>::default();
    let parent = std::os::unix::process::parent_id();
    let mut last_tick = Instant::now();
    loop {
        if !clock.receive_into(&mut tick)? {
            if !node.wait(POLL) {
                return Ok(());
            }
            // An orphan (the launcher died without ending the run) or a silent clock ends the node.
            if std::os::unix::process::parent_id() != parent {
                bail!("node {}: the launcher is gone", a.stage);
            }
            if last_tick.elapsed() > TIMEOUT {
                bail!("node {}: no clock tick within {TIMEOUT:?}", a.stage);
            }
            continue;
        }
        last_tick = Instant::now();
        if tick.payload.period_ns == 0 {
            return Ok(());
        }
        let k = tick.header.cycle;
        let cycle = Cycle { k, t_ns: tick.header.t_valid_ns };
        for (t, prev, sub) in &inputs {
            if *prev && k == 0 {
                continue;
            }
            let want = if *prev { k - 1 } else { k };
            if !wait_for(&node, sub.as_ref(), want, &mut buf, topics::ALL[*t].name)? {
                return Ok(());
            }
            stack.set_message_bytes(*t, &buf)?;
        }
        // Errors show as FAULT headers in the outputs, exactly as in-process.
        let _ = stack.run_stage(id, cycle);
        for (t, p) in &outputs {
            let bytes = stack.message_bytes(*t).context("output topic")?;
            p.send_bytes(bytes)?;
        }
    }
}

/// Kills and reaps the children that are still running when dropped (error, early return, panic).
struct Children(Vec<(&'static str, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

impl Children {
    fn check(&mut self) -> anyhow::Result<()> {
        for (name, c) in &mut self.0 {
            if let Some(status) = c.try_wait()? {
                bail!("node {name} exited early ({status})");
            }
        }
        Ok(())
    }
}

/// What a multi-process run did.
#[derive(Debug, Clone)]
pub struct MultiprocessReport {
    /// Wall time per cycle, from the clock tick to the last topic's message, ns.
    pub cycle_ns: Histogram<u64>,
    /// Cycles run.
    pub cycles: u64,
    /// Digest of every message, in the in-process publish order.
    pub digest: u64,
    /// Messages folded in.
    pub messages: u64,
    /// How the episode ended (`None`: duration or interrupt).
    pub done: Option<&'static str>,
    /// The run was interrupted (SIGINT/SIGTERM).
    pub interrupted: bool,
    /// Messages the recorder refused.
    pub record_errors: u64,
}

fn done_name(d: u32) -> Option<&'static str> {
    match d {
        EpisodeStatus::GOAL => Some("goal"),
        EpisodeStatus::HUMAN_COLLISION => Some("human_collision"),
        EpisodeStatus::WALL_COLLISION => Some("wall_collision"),
        EpisodeStatus::TIMEOUT => Some("timeout"),
        _ => None,
    }
}

/// Launches the seven nodes and runs up to `max_cycles` lockstep cycles.
pub fn run_multiprocess(
    scenario: &str,
    seed: u64,
    groups: GroupsMethod,
    policy: &std::path::Path,
    max_cycles: u64,
    record: Option<&std::path::Path>,
) -> anyhow::Result<MultiprocessReport> {
    // Fail here, with the in-process message, rather than in seven children.
    let sc = pipeline::scenario(scenario)?;
    let loaded = pipeline::load_policy(policy)?;
    // The launcher sees every message, so it records them as the in-process run does (same
    // metadata: the configuration is built the same way the nodes build it).
    let mut recorder = match record {
        Some(path) => {
            let (_, info) = Stack::simulated(&sc, seed, &loaded, groups, PeopleSource::GroundTruth)?;
            Some(RunRecorder::create(path, &info)?)
        }
        None => None,
    };
    let pid = std::process::id();
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let prefix = format!("sang-mp-{pid}-{nanos}");
    let exe = std::env::current_exe().context("locating the sang binary")?;
    let mut children = Children(Vec::new());
    for name in NODE_STAGES {
        let child = Command::new(&exe)
            .args(["node", name, "--prefix", &prefix, "--scenario", scenario, "--seed", &seed.to_string()])
            .args(["--groups", groups.name()])
            .arg("--policy")
            .arg(policy)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting node {name}"))?;
        children.0.push((name, child));
    }
    let node = IpcNode::new(&format!("sang-launcher-{pid}"))?;
    let clock = node.publisher::<ClockTick>(&format!("{prefix}/{}", topics::CLOCK))?;
    let subs: Vec<(usize, Box<dyn AnySub>)> = PUBLISH_ORDER
        .iter()
        .map(|&t| Ok((t, subscriber(&node, &prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    let cycle_ns = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).context("histogram")?;
    let mut report = MultiprocessReport {
        cycle_ns,
        cycles: 0,
        digest: 0,
        messages: 0,
        done: None,
        interrupted: false,
        record_errors: 0,
    };
    let start = Instant::now();
    while clock.subscribers() < NODE_STAGES.len() {
        children.check()?;
        if !node.wait(Duration::from_millis(2)) {
            report.interrupted = true;
            return Ok(report);
        }
        if start.elapsed() > TIMEOUT {
            bail!("the nodes did not connect within {TIMEOUT:?}");
        }
    }
    let mut digest = Digest::default();
    let mut bufs: Vec<Vec<u8>> = PUBLISH_ORDER.iter().map(|_| Vec::with_capacity(8192)).collect();
    'run: for k in 0..max_cycles {
        let tick = Stamped::new(Header::valid(k, k * CYCLE_NS), ClockTick { period_ns: CYCLE_NS });
        let t0 = Instant::now();
        clock.send(&tick)?;
        for ((t, sub), buf) in subs.iter().zip(bufs.iter_mut()) {
            if !wait_for(&node, sub.as_ref(), k, buf, topics::ALL[*t].name)
                .with_context(|| format!("cycle {k}"))
                .inspect_err(|_| {
                    let _ = children.check();
                })?
            {
                report.interrupted = true;
                break 'run;
            }
        }
        report.cycle_ns.saturating_record((t0.elapsed().as_nanos() as u64).max(1));
        for ((t, _), buf) in subs.iter().zip(&bufs) {
            digest.add(*t as u16, buf);
            if let Some(r) = recorder.as_mut() {
                if r.on_message(&topics::ALL[*t], Cycle { k, t_ns: k * CYCLE_NS }, buf).is_err() {
                    report.record_errors += 1;
                }
            }
        }
        report.cycles += 1;
        let ep = &bufs[PUBLISH_ORDER.iter().position(|&t| t == idx::EPISODE).unwrap_or(0)];
        let done = Stamped::<EpisodeStatus>::from_bytes(ep).map(|m| m.payload.done).unwrap_or(0);
        if let Some(d) = done_name(done) {
            report.done = Some(d);
            break;
        }
    }
    // End the run; nodes that do not exit in time are killed when `children` drops.
    let _ = clock.send(&Stamped::new(Header::valid(report.cycles, 0), ClockTick { period_ns: 0 }));
    let stop = Instant::now();
    while stop.elapsed() < Duration::from_secs(5)
        && children.0.iter_mut().any(|(_, c)| matches!(c.try_wait(), Ok(None)))
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    for (name, c) in &mut children.0 {
        if let Ok(Some(s)) = c.try_wait() {
            if !s.success() && !report.interrupted {
                bail!("node {name} failed ({s})");
            }
        }
    }
    report.digest = digest.value();
    report.messages = digest.messages();
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(report)
}
