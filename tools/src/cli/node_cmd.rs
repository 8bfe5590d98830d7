//! Multi-process stack: `sang node <stage>` runs one stage of the cycle as its own process, talking
//! over iceoryx2 shared memory; `sang run --multiprocess` launches the nodes (seven; eight with camera
//! people, whose people node finds them in the sim's depth image), drives cycles with the clock topic
//! and checks that the run publishes exactly what the in-process one does.
//!
//! Lockstep: the launcher publishes `ClockTick` k; each node waits for the tick and for its inputs of
//! cycle k (the sim's plant motion and the observation's odometry of cycle k-1), runs its stage, and
//! publishes its outputs; the launcher collects every topic's cycle-k message, folds them into the
//! digest in the in-process publish order, and only then ticks k+1. A tick with period 0 ends the
//! run. Every node builds the same configuration (scenario, seed, policy, groups, people; or the
//! recording's, in replay) and runs only its own stage, so the stages are the same code as
//! in-process.
//!
//! Real time (`realtime`): the launcher ticks by the wall clock at 10 Hz whatever the nodes do, and
//! collects each cycle until the next release; a cycle not complete by then is counted, not waited
//! for. Stages still see the scheduled time `k * 100 ms`, so a complete real-time run has the
//! lockstep digest.
//!
//! Waiting: every process of a run shares one iceoryx2 event service (`<prefix>/wake`); a process
//! notifies it after publishing, and a waiting process sleeps in the listener until a notification
//! or its deadline, never sleep-polling. Deadlines are bounded: a stage at depth d of the cycle
//! ([`STAGE_DEPTH`]) waits for its inputs at most `d` input units after it saw the tick
//! ([`input_unit`]), and for each input at most one unit past
//! its producer's depth ([`input_budget`]), so a dead or hung producer costs its
//! consumers a few cycles' worth of waiting, not a hang. An input that did not come is left at its
//! last value (now stale) and the stage runs anyway: exactly what an in-process dead stage leaves
//! behind. The watchdog node then sees the producer silent and trips, and the base commands zero; if
//! the watchdog itself is dead, the base treats the missing status as no command and its driver's own
//! 250 ms timeout stops the wheels. In a lockstep run a node that had to do so exits with an error at
//! the end (its outputs are no longer the in-process ones), so the launcher fails rather than print a
//! digest that silently differs.
//!
//! SIGINT/SIGTERM end a node's loop cleanly (dropping its iceoryx2 ports releases the shared memory);
//! With `--on-sigusr1 FAULT`, SIGUSR1 injects that fault of the suite into the node's stage (a
//! sensor dropout into the sim, a NaN command into the policy, a CAN fault into a drive...).
//! The launcher kills and reaps any child still running when it returns, errors or is interrupted,
//! and removes the shared memory of nodes that were killed.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;
use hdrhistogram::Histogram;
use sang_drivers::can::{BaseConfig, CandumpWriter, IpcCanBus};
use sang_drivers::stage::base::{boot_cycle_start, BootProgress, MAX_BOOT_CYCLES};
use sang_drivers::stage::{BaseInput, CandumpSink, DriveRig, MasterBase};
use sang_runtime::executor::{Digest, MessageSink};
use sang_runtime::ipc::{IpcError, IpcNode, IpcPublisher, IpcSubscriber, IpcWake, Woken};
use sang_runtime::message::{
    BaseState, ClockTick, DepthImage, EpisodeStatus, Groups, Header, LidarScan, Observation, Payload, People,
    PlantMotion, SafeCommand, Stamped, VelocityCommand, WatchdogStatus, CYCLE_NS,
};
use sang_runtime::stage::Cycle;
use sang_runtime::topics::{self, idx};

use crate::pipeline::faults::{inject_into, inject_into_drive, FaultKind, OVERRUN};
use crate::pipeline::foxglove::RunRecorder;
use crate::pipeline::replay::ReplaySource;
use crate::pipeline::{self, stage_idx, stage_outputs, GroupsMethod, PeopleSource, Stack, STAGE_INPUTS};

/// Stage names `sang node` accepts, by [`crate::pipeline::stage_idx`].
pub const NODE_STAGES: [&str; 8] =
    ["sim", "groups", "observe", "policy", "safety", "base", "watchdog", "people"];

/// The nodes of a run whose people come from `people`, in [`NODE_STAGES`] order: the people node
/// runs only when there are camera people to find.
pub fn node_stages(people: PeopleSource) -> &'static [&'static str] {
    match people {
        PeopleSource::Camera => &NODE_STAGES,
        PeopleSource::GroundTruth => &NODE_STAGES[..stage_idx::PEOPLE],
    }
}

/// Depth of each stage in the cycle (by [`stage_idx`]) with ground-truth people: how many input
/// units after the tick its inputs may take. Each consumer gets one unit more than its latest
/// producer, so when a producer gives up waiting and publishes on stale inputs, its consumers still
/// see that output. With camera people, see [`stage_depth`].
pub const STAGE_DEPTH: [u32; 8] = [1, 2, 3, 4, 5, 7, 6, 2];

/// [`STAGE_DEPTH`] for a run whose people come from `people`: with camera people the people node
/// sits between the sim and the groups, so every stage after it is one unit deeper.
pub fn stage_depth(stage: usize, people: PeopleSource) -> u32 {
    let after_people =
        people == PeopleSource::Camera && stage != stage_idx::SOURCE && stage != stage_idx::PEOPLE;
    STAGE_DEPTH[stage] + u32::from(after_people)
}

/// Input units after the tick a node at `depth` waits for this cycle's message on topic `t`: one
/// past its producer's depth, and never past its own. Waiting for a silent producer until its own
/// deadline instead, the watchdog (depth 6) would publish 72 ms into a real-time cycle and leave the
/// base (84 ms) 12 ms to get its status: under load the base then missed it and stopped a cycle late.
fn input_budget(t: usize, depth: u32, people: PeopleSource) -> u32 {
    let producer = (0..node_stages(people).len()).find(|&s| stage_outputs(s, people).contains(&t));
    producer.map_or(depth, |s| (stage_depth(s, people) + 1).min(depth))
}

/// The input unit of a lockstep run (generous: simulated time does not pass while a node waits, and
/// on a loaded machine a node may not be scheduled for a while).
pub const LOCKSTEP_INPUT_UNIT: Duration = Duration::from_millis(100);
/// The input unit of a real-time run: the base, deepest at 7 units, gives up 84 ms into the 100 ms
/// cycle.
pub const REALTIME_INPUT_UNIT: Duration = Duration::from_millis(12);
/// The input unit of a lockstep run with camera people: the sim renders a 640x480 depth image each
/// cycle, about 40 ms on this machine idle and several times that with the run's eight other
/// processes and a loaded machine beside it; 100 ms units then made nodes miss their inputs.
pub const LOCKSTEP_CAMERA_INPUT_UNIT: Duration = Duration::from_millis(500);

/// The input unit of a run (see the module documentation).
pub fn input_unit(realtime: bool, people: PeopleSource) -> Duration {
    match (realtime, people) {
        (true, _) => REALTIME_INPUT_UNIT,
        (false, PeopleSource::GroundTruth) => LOCKSTEP_INPUT_UNIT,
        (false, PeopleSource::Camera) => LOCKSTEP_CAMERA_INPUT_UNIT,
    }
}

/// How long a node waits for a clock tick between checks that its launcher is alive.
const TICK_CHECK: Duration = Duration::from_millis(100);
/// A node whose clock has been silent this long ends (the launcher hung without ending the run);
/// the launcher's own wait for the nodes to connect is bounded the same way.
const CLOCK_SILENCE: Duration = Duration::from_secs(30);

#[derive(Debug, Args)]
pub struct NodeArgs {
    /// The stage: sim, people, groups, observe, policy, safety, base or watchdog (or drives).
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
    /// Where the people come from (ignored with `recording`, which says): with `camera` the sim
    /// renders the depth image and the people node finds the people in it.
    #[arg(long, value_enum, default_value_t = PeopleSource::GroundTruth)]
    pub people: PeopleSource,
    /// Policy weights (the same file for every node).
    #[arg(long)]
    pub policy: PathBuf,
    /// Real-time run: short input deadlines ([`REALTIME_INPUT_UNIT`]), and a node that fell behind
    /// takes the newest tick and accepts newer inputs instead of failing.
    #[arg(long)]
    pub realtime: bool,
    /// Replay: the source is this recording (`sang run --record`), and every stage is configured
    /// from its metadata.
    #[arg(long)]
    pub recording: Option<PathBuf>,
    /// Base node: log every CAN frame in candump format to this file, stamped with the wall clock
    /// (seconds since the Unix epoch) at which the base ran the cycle.
    #[arg(long)]
    pub candump: Option<PathBuf>,
    /// Base and drives nodes: the base's master and the simulated drives talk over this
    /// shared-memory CAN bus (`sang/can/<NAME>`), each in its own process.
    #[arg(long)]
    pub can_bus: Option<String>,
    /// Fault injection: SIGUSR1 injects this fault (a `sang bench faults` name) into this node's
    /// stage and holds it. The node must run the fault's stage (the CAN faults: the base, or the
    /// drives node with `--can-bus`); a drive fault hits the left drive for an even seed, else the
    /// right; `executor_overrun` makes the policy node take [`OVERRUN`] longer every cycle.
    #[arg(long, value_parser = parse_fault)]
    pub on_sigusr1: Option<FaultKind>,
}

fn parse_fault(name: &str) -> Result<FaultKind, String> {
    FaultKind::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = FaultKind::ALL.iter().map(|f| f.name()).collect();
        format!("unknown fault {name:?}; one of {}", names.join(", "))
    })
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

fn wake_service(prefix: &str) -> String {
    format!("{prefix}/wake")
}

fn publisher(node: &IpcNode, prefix: &str, t: usize) -> anyhow::Result<Box<dyn AnyPub>> {
    let n = service(prefix, t);
    Ok(match t {
        idx::SCAN => Box::new(node.publisher::<LidarScan>(&n)?),
        idx::DEPTH => Box::new(node.publisher::<DepthImage>(&n)?),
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
        idx::DEPTH => Box::new(node.subscriber::<DepthImage>(&n)?),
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

/// How a wait for one input ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Input {
    /// The wanted cycle's message (or, when not strict, a newer one) is in the buffer.
    Arrived,
    /// The deadline passed; `older`: an older message arrived meanwhile and is in the buffer (the
    /// freshest there is).
    Missing { older: bool },
    /// SIGINT/SIGTERM.
    Interrupted,
}

/// Waits until `deadline` for `sub`'s message of cycle `k`, sleeping on `wake` between checks (older
/// messages are passed over). `strict`: a newer cycle is a protocol error (lockstep), else it is
/// taken (real time, after falling behind).
struct Waiter<'a> {
    node: &'a IpcNode,
    wake: &'a IpcWake,
    strict: bool,
}

impl Waiter<'_> {
    fn wait_for(
        &self,
        sub: &dyn AnySub,
        k: u64,
        buf: &mut Vec<u8>,
        deadline: Instant,
        what: &str,
    ) -> anyhow::Result<Input> {
        let Self { node, wake, strict } = *self;
        let mut older = false;
        loop {
            while sub.recv_bytes(buf)? {
                let c = cycle_of(buf);
                if c == k || (c > k && !strict) {
                    return Ok(Input::Arrived);
                }
                if c > k {
                    bail!("{what}: cycle {c} arrived while waiting for cycle {k}");
                }
                older = true;
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Input::Missing { older });
            }
            if wake.wait(node, deadline - now)? == Woken::Interrupted {
                return Ok(Input::Interrupted);
            }
        }
    }
}

static FAULT_SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    FAULT_SIGNALLED.store(true, Ordering::Relaxed);
}

/// The fault hook of a node run with `--on-sigusr1`.
fn install_fault_signal() -> anyhow::Result<()> {
    let handler = on_sigusr1 as extern "C" fn(libc::c_int);
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    let old = unsafe { libc::signal(libc::SIGUSR1, handler as libc::sighandler_t) };
    if old == libc::SIG_ERR {
        bail!("installing the SIGUSR1 handler failed");
    }
    Ok(())
}

/// The node that runs the simulated drives behind the shared-memory CAN bus (with `--can-bus`).
pub const DRIVES_NODE: &str = "drives";
const DRIVES_ID: usize = NODE_STAGES.len();
/// Depth of the drives node with ground-truth people: after the base (one more with camera people).
const DRIVES_DEPTH: u32 = 8;

fn drives_depth(people: PeopleSource) -> u32 {
    DRIVES_DEPTH + u32::from(people == PeopleSource::Camera)
}
/// The base's inputs when its drives are behind the shared-memory bus: also the drives' motion of the
/// previous cycle, so the master reads the bus only after the drives have run their period.
const MASTER_INPUTS: &[(usize, bool)] =
    &[(idx::SAFE_CMD, false), (idx::WATCHDOG, false), (idx::PLANT_MOTION, true)];
const MASTER_OUTPUTS: &[usize] = &[idx::BASE_STATE];
/// The drives run once the master has sent this cycle's frames (its state is published after).
const DRIVES_INPUTS: &[(usize, bool)] = &[(idx::BASE_STATE, false)];
const DRIVES_OUTPUTS: &[usize] = &[idx::PLANT_MOTION];

/// The node (by [`NODE_STAGES`] index, or the drives node) that injects `fault`: its stage's, or for
/// a CAN fault the drives node when the drives run there (`ipc_can`).
pub fn fault_node(fault: FaultKind, ipc_can: bool) -> usize {
    if ipc_can && fault.stage() == stage_idx::BASE {
        DRIVES_ID
    } else {
        fault.stage()
    }
}

/// What a node runs.
enum Runner {
    /// One stage of the stack.
    Stack(usize),
    /// The CANopen master on the shared-memory bus.
    Master(Box<MasterBase<IpcCanBus>>),
    /// The simulated drives on the shared-memory bus.
    Drives(Box<DriveRig<IpcCanBus>>),
}

impl Runner {
    fn tables(&self, people: PeopleSource) -> (&'static [(usize, bool)], &'static [usize], u32) {
        match self {
            Self::Stack(id) => (STAGE_INPUTS[*id], stage_outputs(*id, people), stage_depth(*id, people)),
            Self::Master(_) => (MASTER_INPUTS, MASTER_OUTPUTS, stage_depth(stage_idx::BASE, people)),
            Self::Drives(_) => (DRIVES_INPUTS, DRIVES_OUTPUTS, drives_depth(people)),
        }
    }

    fn run(&mut self, stack: &mut Stack, cycle: Cycle) {
        use sang_runtime::stage::Stage;
        // Errors show as FAULT headers in the outputs.
        let _ = match self {
            Self::Stack(id) => stack.run_stage(*id, cycle),
            Self::Master(m) => {
                let input = BaseInput { safe: stack.safe, watchdog: stack.wd };
                m.process(cycle, &input, &mut stack.base_out.state)
            }
            Self::Drives(d) => d.process(cycle, &(), &mut stack.base_out.motion),
        };
    }

    /// When the base's command lapses (stage time), if this node runs the base and its drives move.
    fn command_lapses_at(&self, stack: &Stack) -> Option<Duration> {
        match self {
            Self::Stack(stage_idx::BASE) => stack.base().command_lapses_at(),
            Self::Master(m) => m.command_lapses_at(),
            _ => None,
        }
    }

    /// Where the mission's time zero is on the base's power-on clock (the candump log's), if this
    /// node runs the base.
    fn mission_start(&self, stack: &Stack) -> Duration {
        match self {
            Self::Stack(_) => stack.base().mission_start(),
            Self::Master(m) => m.mission_start(),
            Self::Drives(_) => Duration::ZERO,
        }
    }

    /// The base's command-timeout stop between cycles, at stage time `now`; true if it was sent.
    fn stop_if_command_lapsed(&mut self, stack: &mut Stack, now: Duration) -> bool {
        match self {
            Self::Stack(stage_idx::BASE) => stack.base_mut().stop_if_command_lapsed(now),
            Self::Master(m) => m.stop_if_command_lapsed(now),
            _ => false,
        }
    }

    /// Injects `fault` (see [`NodeArgs::on_sigusr1`], checked against [`fault_node`], so never
    /// into the master, whose drives are elsewhere) into what this node runs. The executor's
    /// overrun is the node loop's to play.
    fn inject(&mut self, stack: &mut Stack, fault: FaultKind, side: usize) {
        let _ = match self {
            Self::Drives(d) => inject_into_drive(&mut d.drives_mut()[side], fault),
            Self::Master(_) => false,
            Self::Stack(_) => inject_into(stack, fault, side),
        };
    }

    fn candump<'a>(&'a mut self, stack: &'a mut Stack) -> Option<&'a mut CandumpWriter<CandumpSink>> {
        match self {
            Self::Stack(_) => stack.base_mut().candump_mut(),
            Self::Master(m) => m.candump_mut(),
            Self::Drives(_) => None,
        }
    }
}

/// Real time, a base node: the base's own command timeout on the wall clock, between and within
/// cycles. If the drives' command has lapsed by now (`anchor`: the wall instant of the latest tick
/// and that cycle's scheduled time), sends the stop at once; otherwise returns when it will lapse.
/// A 10 Hz cycle alone would send that stop up to a period late: with a silent watchdog, 250 ms
/// after the last command, not at the first cycle after that.
fn lapse_due(runner: &mut Runner, stack: &mut Stack, anchor: Option<(Instant, u64)>) -> Option<Instant> {
    let (at, t_ns) = anchor?;
    let lapse = runner.command_lapses_at(stack)?;
    let t0 = Duration::from_nanos(t_ns);
    let due = at + lapse.saturating_sub(t0);
    let now = Instant::now();
    if now < due {
        return Some(due);
    }
    let stage_now = t0 + now.duration_since(at);
    let on_base_clock = runner.mission_start(stack) + stage_now;
    if let Some(log) = runner.candump(stack) {
        // Stamped with the wall clock now, as a cycle's frames are with the instant it ran.
        log.set_epoch(wall_since_epoch().saturating_sub(on_base_clock));
    }
    if runner.stop_if_command_lapsed(stack, stage_now) {
        if let Some(log) = runner.candump(stack) {
            // The stop is on the bus: the log shows it whenever the run ends.
            let _ = std::io::Write::flush(log.writer_mut());
        }
    }
    None
}

/// The boot phase of a base split over two nodes: the master here and the drives in the drives node,
/// over the shared-memory CAN bus; nothing for any other node (an in-process base booted when the
/// stack was built). Before either node takes part in the mission, they run the boot cycles of
/// `SimBase::boot` in the same order, the master's half of boot cycle `b` and then the drives',
/// each telling the other on `<prefix>/boot/<side>` that its half is done (what the mission's
/// cycles do with the base state and plant motion topics), so the bus carries the same frames in
/// the same order as in-process and the two bases stay bit-for-bit equal. The launcher does not
/// tick before every node has its clock subscriber, which these two make only after the boot: the
/// mission's cycle 0 finds the base ready. A failed boot ends the master node with the boot error
/// (and so the run) before anything moved. False: interrupted.
fn boot_split_base(
    runner: &mut Runner,
    node: &IpcNode,
    wake: &IpcWake,
    prefix: &str,
) -> anyhow::Result<bool> {
    let (mine, theirs) = match runner {
        Runner::Master(_) => ("master", "drives"),
        Runner::Drives(_) => ("drives", "master"),
        Runner::Stack(_) => return Ok(true),
    };
    let tx = node.publisher::<ClockTick>(&format!("{prefix}/boot/{mine}"))?;
    let rx = node.subscriber::<ClockTick>(&format!("{prefix}/boot/{theirs}"))?;
    // A message sent before its subscriber exists is lost: each node waits for the other's.
    let t0 = Instant::now();
    while tx.subscribers() == 0 {
        if t0.elapsed() > CLOCK_SILENCE {
            bail!("boot: the {theirs} node did not connect within {CLOCK_SILENCE:?}");
        }
        if wake.wait(node, Duration::from_millis(2))? == Woken::Interrupted {
            return Ok(false);
        }
    }
    let waiter = Waiter { node, wake, strict: true };
    let mut buf = Vec::with_capacity(64);
    let period = Duration::from_nanos(CYCLE_NS);
    for b in 0..MAX_BOOT_CYCLES {
        let t = boot_cycle_start(period, b);
        let mut ready = false;
        if let Runner::Master(m) = runner {
            if let Some(log) = m.candump_mut() {
                log.set_epoch(wall_since_epoch().saturating_sub(t));
            }
            match m.boot_cycle(b) {
                BootProgress::Booting => {}
                BootProgress::Ready { .. } => ready = true,
                BootProgress::Failed(e) => {
                    if let Some(log) = m.candump_mut() {
                        let _ = std::io::Write::flush(log.writer_mut());
                    }
                    bail!("node {mine}: {e}");
                }
            }
            let period_ns = if ready { 0 } else { CYCLE_NS };
            tx.send(&Stamped::new(Header::valid(b, b * CYCLE_NS), ClockTick { period_ns }))?;
            wake.notify()?;
        }
        match waiter.wait_for(&rx, b, &mut buf, Instant::now() + CLOCK_SILENCE, "boot")? {
            Input::Arrived => {}
            Input::Missing { .. } => {
                bail!("boot cycle {b}: nothing from the {theirs} node within {CLOCK_SILENCE:?}")
            }
            Input::Interrupted => return Ok(false),
        }
        if let Runner::Drives(d) = runner {
            ready = Stamped::<ClockTick>::from_bytes(&buf)?.payload.period_ns == 0;
            d.boot_cycle(b, ready);
            tx.send(&Stamped::new(Header::valid(b, b * CYCLE_NS), ClockTick { period_ns: CYCLE_NS }))?;
            wake.notify()?;
        }
        if ready {
            return Ok(true);
        }
    }
    bail!("boot: the base was not ready after {MAX_BOOT_CYCLES} boot cycles")
}

/// Counters a node prints when it ends (stderr), for diagnosis.
#[derive(Debug, Default)]
struct NodeCounters {
    cycles: u64,
    skipped_ticks: u64,
    missing_inputs: u64,
}

fn build_stack(a: &NodeArgs) -> anyhow::Result<Box<Stack>> {
    let policy = pipeline::load_policy(&a.policy)?;
    match &a.recording {
        Some(path) => {
            let run = pipeline::replay::load(path)?;
            Stack::replayed(ReplaySource::new(&run)?, &run.info, policy.net)
        }
        None => {
            let scenario = pipeline::scenario(&a.scenario)?;
            Ok(Stack::simulated(&scenario, a.seed, &policy, a.groups, a.people)?.0)
        }
    }
}

fn wall_since_epoch() -> Duration {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default()
}

/// `sang node <stage>`.
pub fn run_node(a: &NodeArgs) -> anyhow::Result<()> {
    let id = match NODE_STAGES.iter().position(|s| *s == a.stage) {
        Some(i) => i,
        None if a.stage == DRIVES_NODE => DRIVES_ID,
        None => bail!("unknown stage {:?}; one of {}, {DRIVES_NODE}", a.stage, NODE_STAGES.join(", ")),
    };
    if let Some(f) = a.on_sigusr1 {
        if matches!(f, FaultKind::PlannerDead | FaultKind::PerceptionHung | FaultKind::WatchdogDead) {
            bail!(
                "--on-sigusr1 {}: a dead or hung stage is a signal to its node (SIGKILL, SIGSTOP), not a fault the node plays",
                f.name()
            );
        }
        if fault_node(f, a.can_bus.is_some()) != id {
            bail!("--on-sigusr1 {}: the fault is not node {}'s to inject", f.name(), a.stage);
        }
    }
    let mut stack = build_stack(a)?;
    let candump = match &a.candump {
        Some(path) if id == stage_idx::BASE => {
            let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
            Some(CandumpWriter::new(CandumpSink(Box::new(std::io::BufWriter::new(f))), "vcan0"))
        }
        _ => None,
    };
    // The CAN bus ports exist before the clock subscriber, so no frame is sent before every port
    // can receive it.
    let mut runner = match (id, &a.can_bus) {
        (stage_idx::BASE, Some(bus)) => {
            let port = IpcCanBus::open(bus, 0)?;
            let period = Duration::from_nanos(CYCLE_NS);
            let mut m = MasterBase::new(BaseConfig::default(), port, period).context("base configuration")?;
            m.set_candump(candump);
            Runner::Master(Box::new(m))
        }
        (DRIVES_ID, Some(bus)) => {
            let ports = [IpcCanBus::open(bus, 1)?, IpcCanBus::open(bus, 2)?];
            Runner::Drives(Box::new(DriveRig::new(
                BaseConfig::default(),
                ports,
                Duration::from_nanos(CYCLE_NS),
                10,
            )))
        }
        (DRIVES_ID, None) => bail!("the drives node needs --can-bus"),
        _ => {
            stack.base_mut().set_candump(candump);
            Runner::Stack(id)
        }
    };
    let people = stack.people_source();
    if id == stage_idx::PEOPLE && people != PeopleSource::Camera {
        bail!("the people node runs with camera people only (--people camera, or a recording of them)");
    }
    let (input_table, output_table, depth) = runner.tables(people);
    let node = IpcNode::new(&format!("{}-{}", a.prefix, a.stage))?;
    let wake = node.wake(&wake_service(&a.prefix))?;
    let side = (a.seed % 2) as usize;
    if a.on_sigusr1.is_some() {
        // After iceoryx2's signal handler is set up (it captures SIGUSR1 too, lazily, on first use).
        let _ = node.interrupted();
        install_fault_signal()?;
    }
    let inputs: Vec<(usize, bool, Box<dyn AnySub>)> = input_table
        .iter()
        .map(|&(t, prev)| Ok((t, prev, subscriber(&node, &a.prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    let outputs: Vec<(usize, Box<dyn AnyPub>)> = output_table
        .iter()
        .map(|&t| Ok((t, publisher(&node, &a.prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    if !boot_split_base(&mut runner, &node, &wake, &a.prefix)? {
        return Ok(());
    }
    // The clock subscriber comes last: the launcher starts ticking once every node has one, by which
    // time every other port of every node exists (and a base split over two nodes has booted).
    let clock = node.subscriber::<ClockTick>(&format!("{}/{}", a.prefix, topics::CLOCK))?;
    let unit = input_unit(a.realtime, people);
    let budget = unit * depth;
    let mut buf = Vec::with_capacity(8192);
    let mut tick = Stamped::<ClockTick>::default();
    let parent = std::os::unix::process::parent_id();
    let mut last_tick = Instant::now();
    // Real time: when this node saw the latest tick and that cycle's scheduled time, which maps
    // the stage's time base to the wall clock.
    let mut anchor: Option<(Instant, u64)> = None;
    let mut n = NodeCounters::default();
    let waiter = Waiter { node: &node, wake: &wake, strict: !a.realtime };
    let mut injected = false;
    let result = loop {
        // A SIGINT/SIGTERM that arrived outside a wait is seen here.
        if node.interrupted() {
            break Ok(());
        }
        let pending = clock.receive_latest(&mut tick)?;
        if pending == 0 {
            let mut wait = TICK_CHECK;
            if let Some(due) = lapse_due(&mut runner, &mut stack, anchor) {
                wait = wait.min(due.saturating_duration_since(Instant::now()));
            }
            if wake.wait(&node, wait)? == Woken::Interrupted {
                break Ok(());
            }
            // An orphan (the launcher died without ending the run) or a silent clock ends the node.
            if std::os::unix::process::parent_id() != parent {
                break Err(anyhow::anyhow!("node {}: the launcher is gone", a.stage));
            }
            if last_tick.elapsed() > CLOCK_SILENCE {
                break Err(anyhow::anyhow!("node {}: no clock tick within {CLOCK_SILENCE:?}", a.stage));
            }
            continue;
        }
        last_tick = Instant::now();
        if a.realtime {
            anchor = Some((last_tick, tick.header.t_valid_ns));
        }
        n.skipped_ticks += pending as u64 - 1;
        if tick.payload.period_ns == 0 {
            break Ok(());
        }
        let deadline = last_tick + budget;
        let k = tick.header.cycle;
        let cycle = Cycle { k, t_ns: tick.header.t_valid_ns };
        let mut interrupted = false;
        for (t, prev, sub) in &inputs {
            if *prev && k == 0 {
                continue;
            }
            let want = if *prev { k - 1 } else { k };
            let name = topics::ALL[*t].name;
            let deadline = if *prev { deadline } else { last_tick + unit * input_budget(*t, depth, people) };
            // Waits in steps that end where the base's command lapses, to send that stop on time.
            let mut older_seen = false;
            let input = loop {
                let until = lapse_due(&mut runner, &mut stack, anchor).map_or(deadline, |d| d.min(deadline));
                match waiter.wait_for(sub.as_ref(), want, &mut buf, until, name)? {
                    Input::Missing { older } if until < deadline => older_seen |= older,
                    Input::Missing { older } => break Input::Missing { older: older || older_seen },
                    arrived_or_interrupted => break arrived_or_interrupted,
                }
            };
            match input {
                Input::Arrived => stack.set_message_bytes(*t, &buf)?,
                Input::Missing { older } => {
                    n.missing_inputs += 1;
                    if older {
                        stack.set_message_bytes(*t, &buf)?;
                    }
                }
                Input::Interrupted => {
                    interrupted = true;
                    break;
                }
            }
        }
        if interrupted {
            break Ok(());
        }
        if let (Some(f), false) = (a.on_sigusr1, injected) {
            if FAULT_SIGNALLED.load(Ordering::Relaxed) {
                runner.inject(&mut stack, f, side);
                injected = true;
            }
        }
        let on_base_clock = runner.mission_start(&stack) + Duration::from_nanos(cycle.t_ns);
        if let Some(log) = runner.candump(&mut stack) {
            // Stamps = the wall clock now (the executor's time, not the stage's: the stage still
            // sets the scheduled time on the base's power-on clock, to which this epoch is added).
            log.set_epoch(wall_since_epoch().saturating_sub(on_base_clock));
        }
        // Errors show as FAULT headers in the outputs, exactly as in-process.
        runner.run(&mut stack, cycle);
        if injected && a.on_sigusr1 == Some(FaultKind::ExecutorOverrun) {
            std::thread::sleep(OVERRUN);
        }
        for (t, p) in &outputs {
            let bytes = stack.message_bytes(*t).context("output topic")?;
            p.send_bytes(bytes)?;
        }
        wake.notify()?;
        if let Some(log) = runner.candump(&mut stack) {
            // So the log is complete whenever the run ends (one write per cycle).
            let _ = std::io::Write::flush(log.writer_mut());
        }
        n.cycles += 1;
    };
    if n.skipped_ticks > 0 || n.missing_inputs > 0 {
        // One write, so that the lines of nodes ending together do not interleave.
        let line = format!(
            "node {}: {} cycles, {} ticks skipped (fell behind), {} inputs missing at their deadline\n",
            a.stage, n.cycles, n.skipped_ticks, n.missing_inputs
        );
        let _ = std::io::Write::write_all(&mut std::io::stderr().lock(), line.as_bytes());
    }
    if let Some(log) = runner.candump(&mut stack) {
        let _ = std::io::Write::flush(log.writer_mut());
    }
    // Lockstep promises the in-process bytes; a stage that ran on a stale input broke that promise
    // (the stop path still worked), so the node says so by failing.
    if result.is_ok() && !a.realtime && n.missing_inputs > 0 {
        bail!(
            "node {}: {} inputs missed their deadline in a lockstep run; its outputs are not the in-process ones",
            a.stage,
            n.missing_inputs
        );
    }
    result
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

/// The process ids of a run's nodes, by [`NODE_STAGES`] order (for fault injection); 0 for a node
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
    let loaded = pipeline::load_policy(policy)?;
    // Fail here, with the in-process message, rather than in seven children. The launcher sees every
    // message, so it records them as the in-process run does (same metadata: the configuration is
    // built the same way the nodes build it).
    let info = match cfg.recording {
        Some(path) => pipeline::replay::load(path)?.info,
        None => {
            let scenario = pipeline::scenario(cfg.scenario)?;
            Stack::simulated(&scenario, cfg.seed, &loaded, cfg.groups, cfg.people)?.1
        }
    };
    if info.people == PeopleSource::Camera && cfg.realtime {
        bail!(
            "a real-time multi-process run takes ground-truth people (run or record with --people ground-truth): the simulated \
             camera's rendering (about 40 ms a frame) and the people node do not fit the real-time input \
             budget of {REALTIME_INPUT_UNIT:?} a stage; lockstep runs and the in-process run have camera people"
        );
    }
    let publish_order = info.people.publish_order();
    let mut recorder = match cfg.record {
        Some(path) => Some(RunRecorder::create(path, &info)?),
        None => None,
    };
    let pid = std::process::id();
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let prefix = format!("sang-mp-{pid}-{nanos}");
    let exe = std::env::current_exe().context("locating the sang binary")?;
    let mut children = Children(Vec::new());
    let bus = format!("{prefix}-can");
    let drives: &[&'static str] = if cfg.ipc_can { &[DRIVES_NODE] } else { &[] };
    let allowed = if cfg.pin {
        sang_runtime::affinity::allowed_cpus().context("reading the CPU affinity")?
    } else {
        Vec::new()
    };
    let mut pinned = Vec::new();
    let nodes = node_stages(info.people);
    for (i, &name) in nodes.iter().chain(drives).enumerate() {
        let id = if name == DRIVES_NODE { DRIVES_ID } else { i };
        let mut cmd = Command::new(&exe);
        cmd.args(["node", name, "--prefix", &prefix, "--scenario", cfg.scenario])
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
        if cfg.ipc_can && (name == "base" || name == DRIVES_NODE) {
            cmd.args(["--can-bus", &bus]);
        }
        if let Some(f) = cfg.on_sigusr1.filter(|&f| fault_node(f, cfg.ipc_can) == id) {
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
        children.0.push((name, child));
    }
    let n_nodes = children.0.len();
    let mut pids = [0; NODE_STAGES.len()];
    for (p, (_, c)) in pids.iter_mut().zip(&children.0[..nodes.len()]) {
        *p = c.id();
    }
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
    let lockstep_budget = input_unit(false, info.people) * (drives_depth(info.people) + 1);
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

    #[test]
    fn a_node_waits_for_an_input_one_unit_past_its_producer_and_never_past_its_own_deadline() {
        let gt = PeopleSource::GroundTruth;
        let depth = |stage: usize| stage_depth(stage, gt);
        // The watchdog (6) gives up on a silent groups node (2) at 3 units, on safety (5) at 6.
        assert_eq!(input_budget(idx::GROUPS, depth(stage_idx::WATCHDOG), gt), 3);
        assert_eq!(input_budget(idx::SAFE_CMD, depth(stage_idx::WATCHDOG), gt), 6);
        // The base (7) waits for the watchdog's status to the end of its own budget.
        assert_eq!(input_budget(idx::WATCHDOG, depth(stage_idx::BASE), gt), 7);
        // With camera people the groups node (3) waits for the people node (2), not the sim.
        let cam = PeopleSource::Camera;
        assert_eq!(input_budget(idx::PEOPLE, stage_depth(stage_idx::GROUPS, cam), cam), 3);
        assert_eq!(input_budget(idx::DEPTH, stage_depth(stage_idx::PEOPLE, cam), cam), 2);
        // Each consumer is one unit deeper than its latest producer, so that input keeps its budget.
        for people in [gt, cam] {
            for (stage, name) in node_stages(people).iter().enumerate() {
                let d = stage_depth(stage, people);
                let latest = STAGE_INPUTS[stage]
                    .iter()
                    .filter(|(_, prev)| !prev)
                    .map(|&(t, _)| input_budget(t, d, people));
                assert!(latest.max().is_none_or(|b| b == d), "stage {name}, {} people", people.name());
            }
        }
    }
}
