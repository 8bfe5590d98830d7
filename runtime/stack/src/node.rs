//! Multi-process stack: `sang-node <stage>` (or `sang node <stage>`) runs one stage of the cycle as
//! its own process, talking over iceoryx2 shared memory; the launcher ([`crate::launcher`], `sang-robot
//! --multiprocess`, `sang run --multiprocess`) starts the nodes (seven; eight with camera people,
//! whose people node finds them in the sim's depth image), drives cycles with the clock topic and
//! checks that the run publishes exactly what the in-process one does.
//!
//! Lockstep: the launcher publishes `ClockTick` k; each node waits for the tick and for its inputs of
//! cycle k (the sim's plant motion and the observation's odometry of cycle k-1), runs its stage, and
//! publishes its outputs; the launcher collects every topic's cycle-k message, folds them into the
//! digest in the in-process publish order, and only then ticks k+1. A tick with period 0 ends the
//! run. Every node derives the same configuration (scenario, seed, policy, groups, people; or the
//! recording's, in replay) and builds and runs only its own stage (the policy node loads no ONNX
//! network and no GROWL weights), through the same [`Messages::run`] as in-process.
//!
//! Real time (`realtime`): the launcher ticks by the wall clock at 10 Hz whatever the nodes do, and
//! collects each cycle until the next release; a cycle not complete by then is counted, not waited
//! for. Stages still see the scheduled time `k * 100 ms`, so a complete real-time run has the
//! lockstep digest.
//!
//! Waiting: every process of a run shares one iceoryx2 event service (`<prefix>/wake`); a process
//! notifies it after publishing, and a waiting process sleeps in the listener until a notification
//! or its deadline, never sleep-polling. Deadlines are bounded: a stage at depth d of the cycle
//! ([`crate::graph::depth`]) waits for its inputs at most `d` input units after it saw the tick
//! ([`input_unit`]; in a real-time run with camera people, until the schedule's [`due_after_tick`]),
//! and for each input at most one unit past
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

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use sang_drivers::can::{CandumpWriter, IpcCanBus};
use sang_drivers::stage::base::{boot_cycle_start, BootProgress, MAX_BOOT_CYCLES};
use sang_drivers::stage::{CandumpSink, DriveRig, MasterBase};
use sang_perception::people::stage::PeopleStage;
use sang_perception::stage::GroupsStage;
use sang_planner::observe::ObserveStage;
use sang_planner::stage::{PolicyStage, SafetyStage};
use sang_runtime::ipc::{IpcNode, IpcWake, Woken};
use sang_runtime::message::{ClockTick, Header, Stamped, CYCLE_NS};
use sang_runtime::stage::{Cycle, Lifecycle, StageError};
use sang_runtime::topics::{self, idx};
use sang_runtime::watchdog::Watchdog;

use crate::args::{ArgList, Usage};
use crate::base::{RobotBase, RobotBus};
use crate::config::RobotConfig;
use crate::faults::{inject_into_drive, inject_into_faults, DriveBootFault, FaultKind, Faults, OVERRUN};
use crate::graph::{self, stage, Lag, PeopleSource, NODE_STAGES};
use crate::messages::{Alone, Messages, StageMut};
use crate::replay::{self, ReplaySource};
use crate::robot::{load_policy, people_stage_with, policy_kind, scenario, GroupsMethod};
use crate::stack::{
    booted_robot_base, groups_stage, observe_stage, policy_stage, safety_stage, simulated_run,
    watchdog_stage, Source,
};
use crate::transport::{publisher, subscriber, wake_service, Input, Waiter, CLOCK_SILENCE, TICK_CHECK};

/// The nodes of a run whose people come from `people`, in run order: the people node runs only
/// when there are camera people to find.
pub fn node_stages(people: PeopleSource) -> impl Iterator<Item = &'static str> {
    NODE_STAGES.into_iter().enumerate().filter(move |&(s, _)| graph::runs(s, people)).map(|(_, n)| n)
}

/// Input units after the tick a node at `depth` waits for this cycle's message on topic `t`: one
/// past its producer's depth, and never past its own. Waiting for a silent producer until its own
/// deadline instead, the watchdog (depth 6) would publish 72 ms into a real-time cycle and leave the
/// base (84 ms) 12 ms to get its status: under load the base then missed it and stopped a cycle late.
pub(crate) fn input_budget(t: usize, depth: u32, people: PeopleSource) -> u32 {
    graph::producer(t, people).map_or(depth, |s| (graph::depth(s, people) + 1).min(depth))
}

/// The input unit of a lockstep run (generous: simulated time does not pass while a node waits, and
/// on a loaded machine a node may not be scheduled for a while).
pub const LOCKSTEP_INPUT_UNIT: Duration = Duration::from_millis(100);
/// The input unit of a real-time run: the base, deepest at 7 units, gives up 84 ms into the 100 ms
/// cycle.
pub const REALTIME_INPUT_UNIT: Duration = Duration::from_millis(12);
/// The input unit of a lockstep run with camera people: the sim renders a 640x480 depth image each
/// cycle and the people node runs two networks on it, several times their idle time with the run's
/// other processes and a loaded machine beside them; 100 ms units then made nodes miss their inputs
/// (when rendering took about 40 ms a frame).
pub const LOCKSTEP_CAMERA_INPUT_UNIT: Duration = Duration::from_millis(500);

/// The input unit of a run (see the module documentation).
pub fn input_unit(realtime: bool, people: PeopleSource) -> Duration {
    match (realtime, people) {
        (true, _) => REALTIME_INPUT_UNIT,
        (false, PeopleSource::GroundTruth) => LOCKSTEP_INPUT_UNIT,
        (false, PeopleSource::Camera) => LOCKSTEP_CAMERA_INPUT_UNIT,
    }
}

/// When the stages down to depth `n` are due after the tick, in a real-time run with camera people,
/// milliseconds (index: depth). Equal units do not fit there: the sim (depth 1) renders a 640x480
/// depth image and the people node (2) runs two networks on it, together most of the cycle's work
/// (the sim stage of `sang run`: p99 21 ms on this 2-core VM; the people stage p99 12 ms, twice that
/// beside a build), while each stage after them takes well under a millisecond (the route's replan
/// up to a few). So those two get 25 and 35 ms and the seven after them 5 ms each: the base (8) gives
/// up 90 ms into the cycle and the drives behind the shared-memory bus (9) 95 ms, inside the period.
const CAMERA_REALTIME_DUE_MS: [u64; 10] = [0, 25, 60, 65, 70, 75, 80, 85, 90, 95];

/// How long after the tick the stages down to depth `n` may take: `n` input units
/// ([`input_unit`]), or the real-time camera schedule ([`CAMERA_REALTIME_DUE_MS`]).
pub fn due_after_tick(n: u32, realtime: bool, people: PeopleSource) -> Duration {
    match (realtime, people) {
        (true, PeopleSource::Camera) => {
            let last = CAMERA_REALTIME_DUE_MS.len() - 1;
            Duration::from_millis(CAMERA_REALTIME_DUE_MS[(n as usize).min(last)])
        }
        _ => input_unit(realtime, people) * n,
    }
}

/// The node that runs the simulated drives behind the shared-memory CAN bus (with `--can-bus`).
pub const DRIVES_NODE: &str = "drives";
/// The drives node's id, after the stages'.
pub(crate) const DRIVES_ID: usize = NODE_STAGES.len();

/// Depth of the drives node: after the base, whose frames it answers.
pub(crate) fn drives_depth(people: PeopleSource) -> u32 {
    graph::depth(stage::BASE, people) + 1
}
/// The base's inputs when its drives are behind the shared-memory bus: also the drives' motion of the
/// previous cycle, so the master reads the bus only after the drives have run their period.
const MASTER_INPUTS: &[graph::Input] = &[
    graph::Input { topic: idx::SAFE_CMD, lag: Lag::ThisCycle },
    graph::Input { topic: idx::WATCHDOG, lag: Lag::ThisCycle },
    graph::Input { topic: idx::PLANT_MOTION, lag: Lag::PreviousCycle },
];
const MASTER_OUTPUTS: &[usize] = &[idx::BASE_STATE];
/// The drives run once the master has sent this cycle's frames (its state is published after).
const DRIVES_INPUTS: &[graph::Input] = &[graph::Input { topic: idx::BASE_STATE, lag: Lag::ThisCycle }];
const DRIVES_OUTPUTS: &[usize] = &[idx::PLANT_MOTION];

/// The node (by stage index, or the drives node) that injects `fault`: its stage's, or for a CAN
/// fault the drives node when the drives run there (`ipc_can`).
pub fn fault_node(fault: FaultKind, ipc_can: bool) -> usize {
    if ipc_can && fault.stage() == stage::BASE {
        DRIVES_ID
    } else {
        fault.stage()
    }
}

/// What `sang-node` runs (its command line, see [`NodeArgs::USAGE`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NodeArgs {
    /// The stage: a [`NODE_STAGES`] name, or [`DRIVES_NODE`].
    pub stage: String,
    /// Prefix of the run's iceoryx2 service names (the launcher picks one per run).
    pub prefix: String,
    /// Built-in scenario (ignored with `recording`).
    pub scenario: String,
    /// Episode seed (ignored with `recording`).
    pub seed: u64,
    /// Group detector (ignored with `recording`).
    pub groups: GroupsMethod,
    /// Where the people come from (ignored with `recording`, which says): with `camera` the sim
    /// renders the depth image and the people node finds the people in it.
    pub people: PeopleSource,
    /// Policy weights (the same file for every node).
    pub policy: PathBuf,
    /// Real-time run: short input deadlines ([`REALTIME_INPUT_UNIT`]), and a node that fell behind
    /// takes the newest tick and accepts newer inputs instead of failing.
    pub realtime: bool,
    /// Replay: the source is this recording (`sang run --record`), and every stage is configured
    /// from its metadata.
    pub recording: Option<PathBuf>,
    /// Base node: log every CAN frame in candump format to this file, stamped with the wall clock
    /// (seconds since the Unix epoch) at which the base ran the cycle.
    pub candump: Option<PathBuf>,
    /// Base and drives nodes: the base's master and the simulated drives talk over this
    /// shared-memory CAN bus (`sang/can/<NAME>`), each in its own process.
    pub can_bus: Option<String>,
    /// Fault injection: SIGUSR1 injects this fault (a `sang bench faults` name) into this node's
    /// stage and holds it. The node must run the fault's stage (the CAN faults: the base, or the
    /// drives node with `--can-bus`); a drive fault hits the left drive for an even seed, else the
    /// right; `executor_overrun` makes the policy node take [`OVERRUN`] longer every cycle.
    pub on_sigusr1: Option<FaultKind>,
    /// Drives node: the left drive (node 1) plays this fault of its side of the boot from
    /// power-on ([`DriveBootFault`]), for testing a boot that fails across processes.
    pub drive_boot_fault: Option<DriveBootFault>,
    /// The robot configuration (`robot.toml`): the base's geometry, node ids and DCFs, the
    /// networks. The run's other flags (scenario, seed, groups, people, policy) are given as flags
    /// and override it, as on `sang-robot`'s command line.
    pub config: Option<PathBuf>,
}

impl NodeArgs {
    /// The command line.
    pub const USAGE: &'static str = "\
usage: sang-node <STAGE> --prefix P --policy F [options]
  STAGE                 sim, people, groups, observe, policy, safety, watchdog, base (or drives)
  --prefix P            prefix of the run's iceoryx2 service names (the launcher picks one per run)
  --policy F            policy weights (the same file for every node)
  --scenario NAME       built-in scenario [default: synthetic]
  --seed N              episode seed [default: 0]
  --groups M            ahc, growl or igrowl [default: igrowl]
  --people P            camera or ground-truth [default: ground-truth]
  --realtime            real-time run (short input deadlines, newest tick wins)
  --recording F         replay this recording (every stage configured from its metadata)
  --candump F           base node: log the CAN bus to F (candump format, wall-clock stamps)
  --can-bus NAME        base and drives nodes: talk over this shared-memory CAN bus
  --on-sigusr1 FAULT    SIGUSR1 injects this fault (a `sang bench faults` name) into the node's stage
  --drive-boot-fault F  drives node: the left drive plays sdo-timeout, wrong-device-type or no-boot-up
  --config F            the robot configuration (robot.toml): base, DCFs, networks; flags override it";

    /// Parses the arguments after the program name.
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, Usage> {
        let mut l = ArgList::new(args);
        let mut a = Self {
            stage: String::new(),
            prefix: String::new(),
            scenario: "synthetic".into(),
            seed: 0,
            groups: GroupsMethod::Igrowl,
            people: PeopleSource::GroundTruth,
            policy: PathBuf::new(),
            realtime: false,
            recording: None,
            candump: None,
            can_bus: None,
            on_sigusr1: None,
            drive_boot_fault: None,
            config: None,
        };
        let (mut prefix, mut policy, mut stage) = (None, None, None);
        while let Some(arg) = l.next_arg()? {
            match arg.as_str() {
                "--prefix" => prefix = Some(l.value(&arg)?),
                "--policy" => policy = Some(PathBuf::from(l.value(&arg)?)),
                "--scenario" => a.scenario = l.value(&arg)?,
                "--seed" => a.seed = l.parsed(&arg, str::parse::<u64>)?,
                "--groups" => a.groups = l.parsed(&arg, GroupsMethod::parse)?,
                "--people" => a.people = l.parsed(&arg, PeopleSource::parse)?,
                "--realtime" => a.realtime = true,
                "--recording" => a.recording = Some(PathBuf::from(l.value(&arg)?)),
                "--candump" => a.candump = Some(PathBuf::from(l.value(&arg)?)),
                "--can-bus" => a.can_bus = Some(l.value(&arg)?),
                "--on-sigusr1" => a.on_sigusr1 = Some(l.parsed(&arg, parse_fault)?),
                "--drive-boot-fault" => a.drive_boot_fault = Some(l.parsed(&arg, parse_boot_fault)?),
                "--config" => a.config = Some(PathBuf::from(l.value(&arg)?)),
                s if !s.starts_with('-') && stage.is_none() => stage = Some(arg),
                _ => return Err(Usage::Unexpected(arg)),
            }
        }
        a.stage = stage.ok_or(Usage::Missing("<STAGE>"))?;
        a.prefix = prefix.ok_or(Usage::Missing("--prefix"))?;
        a.policy = policy.ok_or(Usage::Missing("--policy"))?;
        Ok(a)
    }
}

fn parse_fault(name: &str) -> Result<FaultKind, String> {
    parse_named(name, &FaultKind::ALL, FaultKind::name, "fault")
}

fn parse_boot_fault(name: &str) -> Result<DriveBootFault, String> {
    parse_named(name, &DriveBootFault::ALL, DriveBootFault::name, "drive boot fault")
}

/// The one of `all` called `name`, else an error listing their names.
fn parse_named<T: Copy>(
    name: &str,
    all: &[T],
    name_of: fn(T) -> &'static str,
    what: &str,
) -> Result<T, String> {
    all.iter().copied().find(|&t| name_of(t) == name).ok_or_else(|| {
        let names: Vec<&str> = all.iter().map(|&t| name_of(t)).collect();
        format!("unknown {what} {name:?}; one of {}", names.join(", "))
    })
}

static FAULT_SIGNALLED: AtomicBool = AtomicBool::new(false);

/// The fault a node plays from SIGUSR1 on (`--on-sigusr1`), from outside its stage: the node's loop
/// runs the stage through it.
#[derive(Debug, Default)]
struct SignalledFault {
    /// The fault to play once SIGUSR1 comes.
    fault: Option<FaultKind>,
    /// The drive a CAN fault goes to.
    side: usize,
    injected: bool,
    faults: Faults,
}

impl SignalledFault {
    /// Runs `runner`'s stage (node `id`) on `msgs` for `cycle`, with the fault injected from the
    /// first cycle after SIGUSR1: the stage's outputs corrupted before they go out, as in-process
    /// ([`crate::faults::Faulted`]), and for the executor's overrun, the cycle made too long.
    fn run(&mut self, id: usize, runner: &mut NodeStage, msgs: &mut Messages, cycle: Cycle) {
        if let (Some(f), false) = (self.fault, self.injected) {
            if FAULT_SIGNALLED.load(Ordering::Relaxed) {
                runner.inject(&mut self.faults, f, self.side);
                self.injected = true;
            }
        }
        // Errors show as FAULT headers in the outputs, exactly as in-process.
        let _ = runner.run(msgs, cycle);
        self.faults.corrupt(id, msgs);
        if self.injected && self.fault == Some(FaultKind::ExecutorOverrun) {
            std::thread::sleep(OVERRUN);
        }
    }
}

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

/// The one thing a node runs: one stage of the cycle, built alone, or one half of a base split over
/// the shared-memory CAN bus.
#[derive(Debug)]
enum NodeStage {
    Source(Source),
    People(Box<PeopleStage>),
    Groups(Box<GroupsStage>),
    Observe(Box<ObserveStage>),
    Policy(Box<PolicyStage>),
    Safety(Box<SafetyStage>),
    Watchdog(Box<Watchdog>),
    Base(Box<RobotBase>),
    /// The CANopen master on the shared-memory bus.
    Master(Box<MasterBase<RobotBus>>),
    /// The simulated drives on the shared-memory bus.
    Drives(Box<DriveRig<IpcCanBus>>),
}

impl NodeStage {
    /// Builds node `id`'s stage, and only it, for the run `a` describes.
    fn build(id: usize, a: &NodeArgs) -> anyhow::Result<(Self, PeopleSource)> {
        let robot = match &a.config {
            Some(path) => RobotConfig::load(path)?,
            None => RobotConfig::default(),
        };
        let policy = load_policy(&a.policy)?;
        let kind = policy_kind(&policy.net);
        let (info, source) = match &a.recording {
            Some(path) => {
                let run = replay::load(path)?;
                let source =
                    (id == stage::SOURCE).then(|| ReplaySource::new(&run)).transpose()?.map(Source::Replay);
                (run.info, source)
            }
            None => {
                let s = scenario(&a.scenario)?;
                let (info, sim) =
                    simulated_run(&s, a.seed, &policy, a.groups, a.people, id == stage::SOURCE)?;
                (info, Some(Source::Sim(Box::new(sim))))
            }
        };
        let people = info.people;
        if id == stage::PEOPLE && people != PeopleSource::Camera {
            bail!("the people node runs with camera people only (--people camera, or a recording of them)");
        }
        let candump = match &a.candump {
            Some(path) if id == stage::BASE => {
                let f =
                    std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
                Some(CandumpWriter::new(CandumpSink(Box::new(std::io::BufWriter::new(f))), "vcan0"))
            }
            _ => None,
        };
        let period = Duration::from_nanos(CYCLE_NS);
        // The CAN bus ports exist before the clock subscriber, so no frame is sent before every
        // port can receive it.
        let node = match (id, &a.can_bus) {
            (stage::SOURCE, _) => Self::Source(source.context("the source")?),
            (stage::PEOPLE, _) => Self::People(Box::new(people_stage_with(&robot.models)?)),
            (stage::GROUPS, _) => Self::Groups(Box::new(groups_stage(&info)?)),
            (stage::OBSERVE, _) => Self::Observe(Box::new(observe_stage(&info)?)),
            (stage::POLICY, _) => Self::Policy(Box::new(policy_stage(policy.net))),
            (stage::SAFETY, _) => Self::Safety(Box::new(safety_stage(kind)?)),
            (stage::WATCHDOG, _) => Self::Watchdog(Box::new(watchdog_stage())),
            (stage::BASE, Some(bus)) => {
                let port = RobotBus::Ipc(IpcCanBus::open(bus, 0)?);
                let mut m = MasterBase::with_driver(robot.base_driver()?, port, period);
                m.set_candump(candump);
                Self::Master(Box::new(m))
            }
            (stage::BASE, None) => {
                let mut base = booted_robot_base(&robot)?;
                if let Some(b) = info.base_boot_cycles.filter(|&b| b != base.boot_cycles()) {
                    bail!(
                        "the base booted in {} cycles, the recording's in {b}: its base is not this one",
                        base.boot_cycles()
                    );
                }
                base.set_candump(candump);
                Self::Base(Box::new(base))
            }
            (DRIVES_ID, Some(bus)) => {
                let ports = [IpcCanBus::open(bus, 1)?, IpcCanBus::open(bus, 2)?];
                let mut rig = DriveRig::new(robot.base, ports, period, 10);
                if let Some(f) = a.drive_boot_fault {
                    f.apply(&mut rig.drives_mut()[0]);
                }
                Self::Drives(Box::new(rig))
            }
            (DRIVES_ID, None) => bail!("the drives node needs --can-bus"),
            _ => bail!("no node {id}"),
        };
        Ok((node, people))
    }

    /// The stage of the cycle this node runs, if it runs one (not a half of a split base).
    fn stage(&mut self) -> Option<StageMut<'_>> {
        Some(match self {
            Self::Source(s) => StageMut::Source(s),
            Self::People(s) => StageMut::People(s),
            Self::Groups(s) => StageMut::Groups(s),
            Self::Observe(s) => StageMut::Observe(s),
            Self::Policy(s) => StageMut::Policy(s),
            Self::Safety(s) => StageMut::Safety(s),
            Self::Watchdog(s) => StageMut::Watchdog(s),
            Self::Base(s) => StageMut::Base(s),
            Self::Master(_) | Self::Drives(_) => return None,
        })
    }

    /// What the node reads and publishes, and its depth in the cycle.
    fn tables(&self, id: usize, people: PeopleSource) -> (&'static [graph::Input], Vec<usize>, u32) {
        match self {
            Self::Master(_) => (MASTER_INPUTS, MASTER_OUTPUTS.to_vec(), graph::depth(stage::BASE, people)),
            Self::Drives(_) => (DRIVES_INPUTS, DRIVES_OUTPUTS.to_vec(), drives_depth(people)),
            _ => (graph::inputs(id), graph::outputs(id, people).collect(), graph::depth(id, people)),
        }
    }

    /// Runs the node's stage on `msgs` for `cycle`. Errors show as FAULT headers in the outputs,
    /// exactly as in-process.
    fn run(&mut self, msgs: &mut Messages, cycle: Cycle) -> Result<(), StageError> {
        match self {
            Self::Master(m) => {
                let input = msgs.base_input();
                sang_runtime::stage::run(&mut **m, cycle, &input, &mut msgs.base_out.state)
            }
            Self::Drives(d) => sang_runtime::stage::run(&mut **d, cycle, &(), &mut msgs.base_out.motion),
            other => match other.stage() {
                Some(s) => msgs.run(s, &mut Alone(cycle), false),
                None => Err(StageError::Unavailable("no stage")),
            },
        }
    }

    /// What happens to the node's stage (or half of the base) between cycles.
    fn lifecycle(&mut self) -> Option<&mut dyn Lifecycle> {
        match self {
            Self::Master(m) => Some(&mut **m),
            Self::Drives(d) => Some(&mut **d),
            other => other.stage().map(StageMut::lifecycle),
        }
    }

    /// Where the mission's time zero is on the base's power-on clock (the candump log's), if this
    /// node runs the base.
    fn mission_start(&self) -> Duration {
        match self {
            Self::Base(b) => b.mission_start(),
            Self::Master(m) => m.mission_start(),
            _ => Duration::ZERO,
        }
    }

    /// Injects `fault` (see [`NodeArgs::on_sigusr1`], checked against [`fault_node`], so never
    /// into the master, whose drives are elsewhere) into what this node runs. The executor's
    /// overrun is the node loop's to play.
    fn inject(&mut self, faults: &mut Faults, fault: FaultKind, side: usize) {
        let _ = match self {
            Self::Drives(d) => inject_into_drive(&mut d.drives_mut()[side], fault),
            Self::Base(b) => b.sim_mut().is_some_and(|b| inject_into_drive(&mut b.drives_mut()[side], fault)),
            Self::Master(_) => false,
            _ => inject_into_faults(faults, fault),
        };
    }

    fn candump(&mut self) -> Option<&mut CandumpWriter<CandumpSink>> {
        match self {
            Self::Base(b) => b.candump_mut(),
            Self::Master(m) => m.candump_mut(),
            _ => None,
        }
    }
}

/// In real time (`anchor`: when the latest tick came and its stage time), when the node's stage is
/// next due between cycles ([`Lifecycle::due_between_cycles`]: the base's command lapsing); once
/// that is past, the stage's work is done now ([`Lifecycle::between_cycles`]) and this is `None`.
fn between_cycles_due(runner: &mut NodeStage, anchor: Option<(Instant, u64)>) -> Option<Instant> {
    let (at, t_ns) = anchor?;
    let stage_due = runner.lifecycle()?.due_between_cycles()?;
    let t0 = Duration::from_nanos(t_ns);
    let due = at + stage_due.saturating_sub(t0);
    let now = Instant::now();
    if now < due {
        return Some(due);
    }
    let stage_now = t0 + now.duration_since(at);
    let on_base_clock = runner.mission_start() + stage_now;
    if let Some(log) = runner.candump() {
        // Stamped with the wall clock now, as a cycle's frames are with the instant it ran.
        log.set_epoch(wall_since_epoch().saturating_sub(on_base_clock));
    }
    if runner.lifecycle().is_some_and(|s| s.between_cycles(stage_now)) {
        if let Some(log) = runner.candump() {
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
    runner: &mut NodeStage,
    node: &IpcNode,
    wake: &IpcWake,
    prefix: &str,
) -> anyhow::Result<bool> {
    let (mine, theirs) = match runner {
        NodeStage::Master(_) => ("master", "drives"),
        NodeStage::Drives(_) => ("drives", "master"),
        _ => return Ok(true),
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
        if let NodeStage::Master(m) = runner {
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
                    bail!("node {mine}: {e}; no drive was started and no wheel was commanded");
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
        if let NodeStage::Drives(d) = runner {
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

/// What the simulated drives were sent: SDO writes, RPDOs, and whether a velocity ever came.
fn drives_summary(drives: &[sang_drivers::can::SimDrive; 2]) -> String {
    let each: Vec<String> = drives
        .iter()
        .map(|d| {
            let s = d.stats();
            format!(
                "node {}: {} SDO writes, {} RPDOs ({} with a non-zero velocity), state {:?}",
                d.config().node_id,
                s.sdo_writes,
                s.rpdos,
                s.velocity_rpdos,
                d.state()
            )
        })
        .collect();
    each.join("; ")
}

/// Counters a node prints when it ends (stderr), for diagnosis.
#[derive(Debug, Default)]
struct NodeCounters {
    cycles: u64,
    skipped_ticks: u64,
    missing_inputs: u64,
}

fn wall_since_epoch() -> Duration {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default()
}

/// Runs node `a.stage` until its launcher ends the run (or SIGINT/SIGTERM).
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
    if let (Some(f), false) = (a.drive_boot_fault, id == DRIVES_ID) {
        bail!("--drive-boot-fault {}: only the drives node plays a drive's boot fault", f.name());
    }
    let (mut runner, people) = NodeStage::build(id, a)?;
    let mut msgs = Messages::new(people);
    let mut fault = SignalledFault { fault: a.on_sigusr1, side: (a.seed % 2) as usize, ..Default::default() };
    let (input_table, output_table, depth) = runner.tables(id, people);
    let node = IpcNode::new(&format!("{}-{}", a.prefix, a.stage))?;
    let wake = node.wake(&wake_service(&a.prefix))?;
    if a.on_sigusr1.is_some() {
        // After iceoryx2's signal handler is set up (it captures SIGUSR1 too, lazily, on first use).
        let _ = node.interrupted();
        install_fault_signal()?;
    }
    let inputs: Vec<_> = input_table
        .iter()
        .map(|i| Ok((i.topic, i.lag == Lag::PreviousCycle, subscriber(&node, &a.prefix, i.topic)?)))
        .collect::<anyhow::Result<_>>()?;
    let outputs: Vec<_> = output_table
        .iter()
        .map(|&t| Ok((t, publisher(&node, &a.prefix, t)?)))
        .collect::<anyhow::Result<_>>()?;
    // iceoryx2 installs its SIGINT/SIGTERM handler on first use: before the boot phase, so that a
    // node ended while it boots (a drives node whose master gave up) ends cleanly and says so.
    let _ = node.interrupted();
    let booted = boot_split_base(&mut runner, &node, &wake, &a.prefix);
    if !matches!(booted, Ok(true)) {
        // A boot that failed or was ended: the drives node says what its drives were sent, which
        // for a failed boot is SDOs and no command.
        if let NodeStage::Drives(d) = &runner {
            eprintln!("node drives: {}", drives_summary(d.drives()));
        }
        return booted.map(|_| ());
    }
    // The clock subscriber comes last: the launcher starts ticking once every node has one, by which
    // time every other port of every node exists (and a base split over two nodes has booted).
    let clock = node.subscriber::<ClockTick>(&format!("{}/{}", a.prefix, topics::CLOCK))?;
    let due = |n: u32| due_after_tick(n, a.realtime, people);
    let budget = due(depth);
    let mut buf = Vec::with_capacity(8192);
    let mut tick = Stamped::<ClockTick>::default();
    let parent = std::os::unix::process::parent_id();
    let mut last_tick = Instant::now();
    // Real time: when this node saw the latest tick and that cycle's scheduled time, which maps
    // the stage's time base to the wall clock.
    let mut anchor: Option<(Instant, u64)> = None;
    let mut n = NodeCounters::default();
    let waiter = Waiter { node: &node, wake: &wake, strict: !a.realtime };
    let result = loop {
        // A SIGINT/SIGTERM that arrived outside a wait is seen here.
        if node.interrupted() {
            break Ok(());
        }
        let pending = clock.receive_latest(&mut tick)?;
        if pending == 0 {
            let mut wait = TICK_CHECK;
            if let Some(due) = between_cycles_due(&mut runner, anchor) {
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
            let deadline = if *prev { deadline } else { last_tick + due(input_budget(*t, depth, people)) };
            // Waits in steps that end where the base's command lapses, to send that stop on time.
            let mut older_seen = false;
            let input = loop {
                let until = between_cycles_due(&mut runner, anchor).map_or(deadline, |d| d.min(deadline));
                match waiter.wait_for(sub.as_ref(), want, &mut buf, until, name)? {
                    Input::Missing { older } if until < deadline => older_seen |= older,
                    Input::Missing { older } => break Input::Missing { older: older || older_seen },
                    arrived_or_interrupted => break arrived_or_interrupted,
                }
            };
            match input {
                Input::Arrived => msgs.set_bytes(*t, &buf)?,
                Input::Missing { older } => {
                    n.missing_inputs += 1;
                    if older {
                        msgs.set_bytes(*t, &buf)?;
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
        let on_base_clock = runner.mission_start() + Duration::from_nanos(cycle.t_ns);
        if let Some(log) = runner.candump() {
            // Stamps = the wall clock now (the executor's time, not the stage's: the stage still
            // sets the scheduled time on the base's power-on clock, to which this epoch is added).
            log.set_epoch(wall_since_epoch().saturating_sub(on_base_clock));
        }
        fault.run(id, &mut runner, &mut msgs, cycle);
        for (t, p) in &outputs {
            let bytes = msgs.bytes(*t).context("output topic")?;
            p.send_bytes(bytes)?;
        }
        wake.notify()?;
        if let Some(log) = runner.candump() {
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
    if let Some(log) = runner.candump() {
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
