//! The multi-process launcher: starts one node process per stage ([`crate::node`]), drives cycles
//! with the clock topic, collects every topic's message of each cycle in the in-process publish
//! order (digest, recording, sinks) and ends the run, leaving no process or shared memory behind.
//! See [`crate::node`] for the protocol.
//!
//! The node program: `sang-node` beside the running executable when it is there and was built from
//! the same onboard code ([`ONBOARD_FINGERPRINT`]; one left there by an earlier build would run
//! other stage code than this launcher's), else this executable's own `node` subcommand (`sang
//! node`, `sang-robot node`), which runs the same [`crate::node::run_node`].

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use hdrhistogram::Histogram;
use sang_runtime::executor::{Digest, MessageSink};
use sang_runtime::ipc::IpcNode;
use sang_runtime::message::{ClockTick, EpisodeStatus, Header, Stamped, CYCLE_NS};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, idx};

use crate::config::{BaseBus, RobotConfig};
use crate::faults::FaultKind;
use crate::foxglove::RunRecorder;
use crate::graph::{PeopleSource, NODE_STAGES};
use crate::node::{drives_depth, due_after_tick, fault_node, node_stages, DRIVES_ID, DRIVES_NODE};
use crate::replay;
use crate::robot::{load_policy, scenario, GroupsMethod};
use crate::stack::{booted_sim_base, simulated_run};
use crate::transport::{cycle_of, subscriber, wake_service, AnySub, Input, Waiter, CLOCK_SILENCE};

/// The fingerprint of the onboard code this binary was built from (see `build.rs`).
pub const ONBOARD_FINGERPRINT: &str = env!("SANG_ONBOARD_FINGERPRINT");

/// The program and leading arguments that run a node (see the module documentation).
pub fn node_program() -> anyhow::Result<(PathBuf, &'static [&'static str])> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let node = exe.with_file_name(format!("sang-node{}", std::env::consts::EXE_SUFFIX));
    let same_build = || {
        let out = Command::new(&node).arg("--fingerprint").stderr(Stdio::null()).output().ok()?;
        Some(out.status.success() && out.stdout.trim_ascii() == ONBOARD_FINGERPRINT.as_bytes())
    };
    if node != exe && node.is_file() && same_build() == Some(true) {
        Ok((node, &[]))
    } else {
        Ok((exe, &["node"]))
    }
}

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

/// The process ids of a run's nodes, by stage index ([`NODE_STAGES`]) (for fault injection); 0 for a node
/// the run does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodePids(pub [u32; NODE_STAGES.len()]);

impl NodePids {
    /// The pid of `stage` (a [`NODE_STAGES`] name), if the run has that node.
    pub fn of(&self, stage: &str) -> Option<u32> {
        NODE_STAGES.iter().position(|s| *s == stage).map(|i| self.0[i]).filter(|&p| p != 0)
    }
}

/// What a multi-process run is.
#[derive(Debug, Clone)]
pub struct MultiprocessConfig<'a> {
    /// Built-in scenario (ignored with `recording`).
    pub scenario: &'a str,
    /// Episode seed (ignored with `recording`).
    pub seed: u64,
    /// Group detector (ignored with `recording`).
    pub groups: GroupsMethod,
    /// Where the people come from (ignored with `recording`).
    pub people: PeopleSource,
    /// Policy weights.
    pub policy: &'a Path,
    /// Most cycles to run.
    pub max_cycles: u64,
    /// Record every topic to this MCAP file (complete cycles).
    pub record: Option<&'a Path>,
    /// Tick by the wall clock at 10 Hz instead of lockstep.
    pub realtime: bool,
    /// The base node logs the CAN bus here (candump format, wall-clock stamps).
    pub candump: Option<&'a Path>,
    /// Replay this recording's inputs instead of simulating.
    pub recording: Option<&'a Path>,
    /// Nodes may die or hang (fault injection): the run goes on and its end does not fail for it.
    pub faults: bool,
    /// The node that injects this fault starts with `--on-sigusr1` (see [`fault_node`]).
    pub on_sigusr1: Option<FaultKind>,
    /// The simulated drives run in their own process (`sang node drives`) behind a shared-memory CAN
    /// bus to the base's master, as hardware would be.
    pub ipc_can: bool,
    /// Pin each node to one of the CPUs this process may use, round-robin in cycle order, and
    /// sample after every cycle which CPU each node last ran on.
    pub pin: bool,
    /// The robot configuration every node reads (`--config`; flags given here override it). Its
    /// `base.bus = "ipc"` runs the drives node as `ipc_can` does.
    pub config: Option<&'a Path>,
}

impl<'a> MultiprocessConfig<'a> {
    /// A lockstep simulated run with ground-truth people, nothing recorded.
    pub fn new(
        scenario: &'a str,
        seed: u64,
        groups: GroupsMethod,
        policy: &'a Path,
        max_cycles: u64,
    ) -> Self {
        Self {
            scenario,
            seed,
            groups,
            people: PeopleSource::GroundTruth,
            policy,
            max_cycles,
            record: None,
            realtime: false,
            candump: None,
            recording: None,
            faults: false,
            on_sigusr1: None,
            ipc_can: false,
            pin: false,
            config: None,
        }
    }
}

/// What a multi-process run did.
#[derive(Debug, Clone)]
pub struct MultiprocessReport {
    /// Wall time per cycle, from the clock tick to the last topic's message, ns (complete cycles).
    pub cycle_ns: Histogram<u64>,
    /// Cycles run.
    pub cycles: u64,
    /// Digest of every message of the complete cycles, in the in-process publish order.
    pub digest: u64,
    /// Messages folded in.
    pub messages: u64,
    /// How the episode ended (`None`: duration or interrupt).
    pub done: Option<&'static str>,
    /// The run was interrupted (SIGINT/SIGTERM).
    pub interrupted: bool,
    /// Messages the recorder refused.
    pub record_errors: u64,
    /// Real time: cycles whose messages were not all there by the next release (overruns).
    pub incomplete_cycles: u64,
    /// Real time: largest lateness of a tick after its scheduled release, ns.
    pub release_lateness_max_ns: u64,
    /// Nodes whose shared memory the launcher had to clean up (killed nodes).
    pub dead_nodes_cleaned: u64,
    /// The run's prefix of iceoryx2 node and service names.
    pub prefix: String,
    /// iceoryx2 nodes of the run (its nodes, the launcher's, the CAN bus ports) still listed, alive
    /// or dead, once it is over: none, when everything was cleaned up.
    pub leftover_nodes: usize,
    /// With `pin`: per node, the CPU it was pinned to and how many cycles it was last seen on each
    /// CPU (sampled after every complete cycle from `/proc/<pid>/stat`).
    pub cpus: Vec<NodeCpus>,
}

/// Where one node ran (see [`MultiprocessReport::cpus`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeCpus {
    /// The node's stage name.
    pub node: &'static str,
    /// The CPU it was pinned to.
    pub pinned: usize,
    /// Cycles it was last seen on each CPU, by CPU.
    pub seen: std::collections::BTreeMap<usize, u64>,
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

/// Launches the nodes and runs up to `max_cycles` lockstep cycles.
pub fn run_multiprocess(
    scenario: &str,
    seed: u64,
    groups: GroupsMethod,
    policy: &Path,
    max_cycles: u64,
    record: Option<&Path>,
) -> anyhow::Result<MultiprocessReport> {
    let mut cfg = MultiprocessConfig::new(scenario, seed, groups, policy, max_cycles);
    cfg.record = record;
    run_multiprocess_with(&cfg, &mut |_, _, _| Ok(true), None)
}

/// Sleeps until `t`, spinning the last 2 ms (the sleep's wake-up latency stays out of the release).
pub fn sleep_until(t: Instant) {
    let spin = Duration::from_millis(2);
    let now = Instant::now();
    if t > now + spin {
        std::thread::sleep(t - now - spin);
    }
    while Instant::now() < t {
        core::hint::spin_loop();
    }
}

/// Makes `cmd`'s process start pinned to `cpu` (set in the child before it runs the program, so every
/// thread it starts inherits it).
fn pin_before_exec(cmd: &mut Command, cpu: usize) -> anyhow::Result<()> {
    use std::os::unix::process::CommandExt;
    anyhow::ensure!(cpu < 8 * std::mem::size_of::<libc::cpu_set_t>(), "cpu {cpu} out of range");
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes an index below its capacity.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    unsafe { libc::CPU_SET(cpu, &mut set) };
    // SAFETY: the closure only makes one async-signal-safe system call on a set built beforehand, and
    // builds its error from errno without allocating.
    unsafe {
        cmd.pre_exec(move || {
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    Ok(())
}

/// Sends `sig` to `pid` (a child of this process).
pub fn signal(pid: u32, sig: libc::c_int) -> anyhow::Result<()> {
    let pid = libc::pid_t::try_from(pid).context("pid out of range")?;
    // SAFETY: kill(2) has no memory-safety preconditions.
    if unsafe { libc::kill(pid, sig) } != 0 {
        bail!("kill({pid}, {sig}) failed: {}", std::io::Error::last_os_error());
    }
    Ok(())
}

/// Launches the nodes and runs `cfg`. `before_cycle(k, release, pids)` is called before cycle
/// `k` is released (at `release`, in real time): the fault bench injects from there; `false` ends
/// the run. `sink` sees every message of every complete cycle (the real-time replay checks them).
pub fn run_multiprocess_with(
    cfg: &MultiprocessConfig<'_>,
    before_cycle: &mut dyn FnMut(u64, Instant, &NodePids) -> anyhow::Result<bool>,
    mut sink: Option<&mut dyn MessageSink>,
) -> anyhow::Result<MultiprocessReport> {
    let policy = cfg.policy;
    let loaded = load_policy(policy)?;
    let robot = match cfg.config {
        Some(path) => RobotConfig::load(path)?,
        None => RobotConfig::default(),
    };
    let ipc_can = cfg.ipc_can || robot.bus == BaseBus::Ipc;
    // Fail here, with the in-process message, rather than in seven children. The launcher sees every
    // message, so it records them as the in-process run does (same metadata: the configuration is
    // built the same way the nodes build it).
    let info = match cfg.recording {
        Some(path) => replay::load(path)?.info,
        None => {
            let scenario = scenario(cfg.scenario)?;
            let (info, _) = simulated_run(&scenario, cfg.seed, &loaded, cfg.groups, cfg.people, false)?;
            // The simulated drives boot the same way in the launcher as in the base's nodes; real
            // ones take what they take.
            let boot = match robot.bus {
                BaseBus::Sim | BaseBus::Ipc => Some(booted_sim_base(&robot)?.boot_cycles()),
                BaseBus::SocketCan(_) => None,
            };
            crate::RunInfo { base_boot_cycles: boot, ..info }
        }
    };
    let publish_order = info.people.publish_order();
    let mut recorder = match cfg.record {
        Some(path) => Some(RunRecorder::create(path, &info)?),
        None => None,
    };
    let pid = std::process::id();
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let prefix = format!("sang-mp-{pid}-{nanos}");
    let (program, program_args) = node_program()?;
    let mut children = Children(Vec::new());
    let bus = format!("{prefix}-can");
    let drives: &[&'static str] = if ipc_can { &[DRIVES_NODE] } else { &[] };
    let allowed = if cfg.pin {
        sang_runtime::affinity::allowed_cpus().context("reading the CPU affinity")?
    } else {
        Vec::new()
    };
    let mut pinned = Vec::new();
    let nodes: Vec<&'static str> = node_stages(info.people).collect();
    let mut pids = [0; NODE_STAGES.len()];
    for (i, &name) in nodes.iter().chain(drives).enumerate() {
        let id = NODE_STAGES.iter().position(|&s| s == name).unwrap_or(DRIVES_ID);
        let mut cmd = Command::new(&program);
        cmd.args(program_args)
            .args([name, "--prefix", &prefix, "--scenario", cfg.scenario])
            .args(["--seed", &cfg.seed.to_string(), "--groups", cfg.groups.name()])
            .args(["--people", info.people.name()])
            .arg("--policy")
            .arg(policy);
        if cfg.realtime {
            cmd.arg("--realtime");
        }
        if let Some(r) = cfg.recording {
            cmd.arg("--recording").arg(r);
        }
        if let (Some(c), "base") = (cfg.candump, name) {
            cmd.arg("--candump").arg(c);
        }
        if ipc_can && (name == "base" || name == DRIVES_NODE) {
            cmd.args(["--can-bus", &bus]);
        }
        if let Some(c) = cfg.config {
            cmd.arg("--config").arg(c);
        }
        if let Some(f) = cfg.on_sigusr1.filter(|&f| fault_node(f, ipc_can) == id) {
            cmd.args(["--on-sigusr1", f.name()]);
        }
        if let Some(&cpu) = allowed.get(i % allowed.len().max(1)) {
            pin_before_exec(&mut cmd, cpu)?;
            pinned.push(cpu);
        }
        let child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting node {name}"))?;
        if let Some(p) = pids.get_mut(id) {
            *p = child.id();
        }
        children.0.push((name, child));
    }
    let n_nodes = children.0.len();
    let pids = NodePids(pids);
    let node = IpcNode::new(&format!("{prefix}-launcher"))?;
    let wake = node.wake(&wake_service(&prefix))?;
    let clock = node.publisher::<ClockTick>(&format!("{prefix}/{}", topics::CLOCK))?;
    let subs: Vec<(usize, Box<dyn AnySub>)> = publish_order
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
        incomplete_cycles: 0,
        release_lateness_max_ns: 0,
        dead_nodes_cleaned: 0,
        prefix: prefix.clone(),
        leftover_nodes: 0,
        cpus: pinned
            .iter()
            .zip(&children.0)
            .map(|(&cpu, (node, _))| NodeCpus { node, pinned: cpu, seen: Default::default() })
            .collect(),
    };
    let start = Instant::now();
    while clock.subscribers() < n_nodes {
        children.check()?;
        if !node.wait(Duration::from_millis(2)) {
            report.interrupted = true;
            return Ok(report);
        }
        if start.elapsed() > CLOCK_SILENCE {
            bail!("the nodes did not connect within {CLOCK_SILENCE:?}");
        }
    }
    let mut digest = Digest::default();
    let mut bufs: Vec<Vec<u8>> = publish_order.iter().map(|_| Vec::with_capacity(8192)).collect();
    let period = Duration::from_nanos(CYCLE_NS);
    // Lockstep: the deepest node (the drives, when there) gives up after its depth in units, the
    // launcher one unit later.
    let lockstep_budget = due_after_tick(drives_depth(info.people) + 1, false, info.people);
    let epoch = Instant::now() + Duration::from_millis(20);
    let waiter = Waiter { node: &node, wake: &wake, strict: !cfg.realtime };
    'run: for k in 0..cfg.max_cycles {
        let release = epoch + period.saturating_mul(u32::try_from(k).unwrap_or(u32::MAX));
        if node.interrupted() {
            report.interrupted = true;
            break;
        }
        if !before_cycle(k, release, &pids)? {
            break;
        }
        if cfg.realtime {
            sleep_until(release);
        }
        let tick = Stamped::new(Header::valid(k, k * CYCLE_NS), ClockTick { period_ns: CYCLE_NS });
        let t0 = Instant::now();
        if cfg.realtime {
            let late = t0.saturating_duration_since(release).as_nanos() as u64;
            report.release_lateness_max_ns = report.release_lateness_max_ns.max(late);
        }
        clock.send(&tick)?;
        wake.notify()?;
        // Real time: collect until shortly before the next release; lockstep: until every node has
        // had its full input budget.
        let deadline =
            if cfg.realtime { release + period - Duration::from_millis(3) } else { t0 + lockstep_budget };
        let mut complete = true;
        for ((t, sub), buf) in subs.iter().zip(bufs.iter_mut()) {
            let name = topics::ALL[*t].name;
            match waiter
                .wait_for(sub.as_ref(), k, buf, deadline, name)
                .with_context(|| format!("cycle {k}"))?
            {
                Input::Arrived if cycle_of(buf) == k => {}
                Input::Arrived | Input::Missing { .. } => {
                    if !cfg.realtime {
                        children.check().with_context(|| format!("cycle {k}: no {name}"))?;
                        bail!("cycle {k}: no message on {name} within {lockstep_budget:?}");
                    }
                    complete = false;
                }
                Input::Interrupted => {
                    report.interrupted = true;
                    break 'run;
                }
            }
        }
        report.cycles += 1;
        if !complete {
            report.incomplete_cycles += 1;
            if !cfg.faults {
                children.check().with_context(|| format!("cycle {k}"))?;
            }
            continue;
        }
        report.cycle_ns.saturating_record((t0.elapsed().as_nanos() as u64).max(1));
        for (c, (_, child)) in report.cpus.iter_mut().zip(&children.0) {
            if let Some(cpu) = sang_runtime::affinity::last_cpu_of(child.id()) {
                *c.seen.entry(cpu).or_default() += 1;
            }
        }
        for ((t, _), buf) in subs.iter().zip(&bufs) {
            digest.add(*t as u16, buf);
            if let Some(s) = sink.as_deref_mut() {
                let _ = s.on_message(&topics::ALL[*t], Cycle { k, t_ns: k * CYCLE_NS }, buf);
            }
            if let Some(r) = recorder.as_mut() {
                if r.on_message(&topics::ALL[*t], Cycle { k, t_ns: k * CYCLE_NS }, buf).is_err() {
                    report.record_errors += 1;
                }
            }
        }
        let ep = &bufs[publish_order.iter().position(|&t| t == idx::EPISODE).unwrap_or(0)];
        let done = Stamped::<EpisodeStatus>::from_bytes(ep).map(|m| m.payload.done).unwrap_or(0);
        if let Some(d) = done_name(done) {
            report.done = Some(d);
            break;
        }
    }
    // End the run: a hung (stopped) node is continued so that it can end cleanly too; nodes that do
    // not exit in time are killed when `children` drops.
    if cfg.faults {
        for (_, c) in &mut children.0 {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = signal(c.id(), libc::SIGCONT);
            }
        }
    }
    let _ = clock.send(&Stamped::new(Header::valid(report.cycles, 0), ClockTick { period_ns: 0 }));
    let _ = wake.notify();
    let stop = Instant::now();
    while stop.elapsed() < Duration::from_secs(5)
        && children.0.iter_mut().any(|(_, c)| matches!(c.try_wait(), Ok(None)))
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    for (name, c) in &mut children.0 {
        if let Ok(Some(s)) = c.try_wait() {
            if !s.success() && !report.interrupted && !cfg.faults {
                bail!("node {name} failed ({s})");
            }
        }
    }
    drop(children);
    // Nodes killed by a signal could not release their shared memory: remove it now (iceoryx2's
    // default configuration also does so whenever a node is created or dropped; this covers
    // configurations that do not).
    report.dead_nodes_cleaned = node.cleanup_dead_nodes().0;
    drop((wake, clock, subs, node));
    // What is left of the run (nothing, when every node ended or was cleaned up): its nodes and the
    // CAN bus ports.
    for p in [prefix.clone(), format!("sang-can-{bus}")] {
        let (alive, dead) = sang_runtime::ipc::nodes_named(&p)?;
        report.leftover_nodes += alive + dead;
    }
    report.digest = digest.value();
    report.messages = digest.messages();
    if let Some(r) = recorder {
        r.finish()?;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{self, stage, Lag};

    #[test]
    fn a_node_waits_for_an_input_one_unit_past_its_producer_and_never_past_its_own_deadline() {
        let gt = PeopleSource::GroundTruth;
        let budget = crate::node::input_budget;
        let depth = |s: usize| graph::depth(s, gt);
        // The watchdog (6) gives up on a silent groups node (2) at 3 units, on safety (5) at 6.
        assert_eq!(budget(idx::GROUPS, depth(stage::WATCHDOG), gt), 3);
        assert_eq!(budget(idx::SAFE_CMD, depth(stage::WATCHDOG), gt), 6);
        // The base (7) waits for the watchdog's status to the end of its own budget.
        assert_eq!(budget(idx::WATCHDOG, depth(stage::BASE), gt), 7);
        // With camera people the groups node (3) waits for the people node (2), not the sim.
        let cam = PeopleSource::Camera;
        assert_eq!(budget(idx::PEOPLE, graph::depth(stage::GROUPS, cam), cam), 3);
        assert_eq!(budget(idx::DEPTH, graph::depth(stage::PEOPLE, cam), cam), 2);
        // Each consumer is one unit deeper than its latest producer, so that input keeps its budget.
        for people in PeopleSource::ALL {
            for s in (0..graph::N_STAGES).filter(|&s| graph::runs(s, people)) {
                let d = graph::depth(s, people);
                let latest = graph::inputs(s)
                    .iter()
                    .filter(|i| i.lag == Lag::ThisCycle)
                    .map(|i| budget(i.topic, d, people));
                assert!(
                    latest.max().is_none_or(|b| b == d),
                    "stage {}, {} people",
                    NODE_STAGES[s],
                    people.name()
                );
            }
        }
        // The drives answer the base's frames: one unit deeper (the hand-written 8, 9 with camera).
        assert_eq!((drives_depth(gt), drives_depth(cam)), (8, 9));
    }

    #[test]
    fn a_real_time_camera_cycle_gives_the_sim_and_the_people_node_most_of_it_and_ends_inside_the_period() {
        use crate::node::input_unit;
        let cam = PeopleSource::Camera;
        let due = |n| due_after_tick(n, true, cam);
        let deepest = drives_depth(cam);
        // Later in the cycle, later due; the drives behind the bus still answer inside the period.
        for n in 1..=deepest {
            assert!(due(n) > due(n - 1), "depth {n}");
        }
        assert!(due(deepest) < Duration::from_millis(100));
        // The sim's render and the people node's networks take more than half of the period.
        let (sim, people) = (graph::depth(stage::SOURCE, cam), graph::depth(stage::PEOPLE, cam));
        assert_eq!((sim, people), (1, 2));
        assert!(due(people) > Duration::from_millis(50));
        // Every other run keeps its equal units.
        for (realtime, people) in
            [(true, PeopleSource::GroundTruth), (false, cam), (false, PeopleSource::GroundTruth)]
        {
            for n in 0..=deepest {
                assert_eq!(due_after_tick(n, realtime, people), input_unit(realtime, people) * n);
            }
        }
    }

    #[test]
    fn the_nodes_of_a_run_are_its_stages_and_their_pids_are_found_by_name() {
        assert_eq!(node_stages(PeopleSource::GroundTruth).count(), 7);
        assert_eq!(node_stages(PeopleSource::Camera).collect::<Vec<_>>(), NODE_STAGES);
        let mut pids = [0; NODE_STAGES.len()];
        pids[stage::GROUPS] = 42;
        assert_eq!(NodePids(pids).of("groups"), Some(42));
        assert_eq!(NodePids(pids).of("people"), None);
    }
}
