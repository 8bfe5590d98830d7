//! `sang-robot` and `sang run`: one simulated episode through the whole onboard cycle, in-process
//! and in lockstep (simulated 10 Hz time, as fast as the machine goes) or as one process per stage
//! ([`crate::launcher`]), optionally recorded to MCAP; the summary it prints.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use anyhow::Context;
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::{CycleReport, LockstepExecutor, MessageSink};
use sang_runtime::message::{status, CYCLE_NS};
use sang_runtime::realtime::RealtimeExecutor;
use serde_json::json;

use crate::args::{ArgList, Usage};
use crate::config::{BaseBus, RobotConfig};
use crate::foxglove::RunRecorder;
use crate::graph::{stage, PeopleSource, CYCLE_BUDGET_NS};
use crate::report::LatencyReport;
use crate::robot::{
    governed_passage_m, load_policy, resolve_policy, scenario, GroupsMethod, PASSAGE_TOLERANCE_M,
};
use crate::run_info::RunInfo;
use crate::stack::{executor_config, Stack};

/// What a run is (the command line of `sang-robot` and `sang run`, see [`RunArgs::USAGE`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RunArgs {
    /// Longest run, seconds of simulated time (the episode may end earlier: goal, collision or its
    /// 50 s limit).
    pub duration: f64,
    /// Built-in scenario: `synthetic` (room to pass around the crowd) or `synthetic-cpp` (walls close).
    pub scenario: String,
    /// Episode seed (start, goal and crowd scene).
    pub seed: u64,
    /// Group detector.
    pub groups: GroupsMethod,
    /// Where the people come from: `camera` (the people stage on the simulated depth camera and
    /// LiDAR, with the shipped networks) or `ground-truth` (the simulator's, exact).
    pub people: PeopleSource,
    /// Policy weights (safetensors from `sang train policy`); default models/sang-synthetic.safetensors.
    pub policy: Option<PathBuf>,
    /// Record every topic (and Foxglove views) to this MCAP file.
    pub record: Option<PathBuf>,
    /// Print the summary as one JSON object on the last line of stdout.
    pub json: bool,
    /// No live status line, even on a terminal.
    pub quiet: bool,
    /// Run every stage as its own process (`sang-node <stage>`) over iceoryx2, lockstep on the clock
    /// topic; prints the digest, which equals the in-process run's. With `--realtime` the launcher
    /// ticks by the wall clock and counts cycles not complete by the next release.
    pub multiprocess: bool,
    /// With `--multiprocess`: the simulated drives run in their own process behind a shared-memory
    /// CAN bus (iceoryx2) to the base's CANopen master, as hardware would; same digest.
    pub ipc_can: bool,
    /// Release cycles by the wall clock at 10 Hz (a 50 s episode takes 50 s) instead of as fast as
    /// possible; stages see the same scheduled times, so the digest is the lockstep run's.
    pub realtime: bool,
    /// The robot configuration file (`--config robot.toml`), passed on to the nodes of a
    /// multi-process run.
    pub config: Option<PathBuf>,
    /// What it says (the defaults without one): the base, the networks, and the defaults of the
    /// flags above, which override it.
    pub robot: RobotConfig,
}

impl Default for RunArgs {
    fn default() -> Self {
        Self {
            duration: 60.0,
            scenario: "synthetic".into(),
            seed: 0,
            groups: GroupsMethod::Igrowl,
            people: PeopleSource::Camera,
            policy: None,
            record: None,
            json: false,
            quiet: false,
            multiprocess: false,
            ipc_can: false,
            realtime: false,
            config: None,
            robot: RobotConfig::default(),
        }
    }
}

impl RunArgs {
    /// The command line.
    pub const USAGE: &'static str = "\
usage: sang-robot [--config robot.toml] [options]     (also `sang run [options]`)
       sang-robot node <STAGE> ...  (one stage as its own process, as `sang-node`)
  --config F          the robot configuration (docs/robot_config.md): base, sensors, perception,
                      models; the options below override it, their defaults are the file's
  --duration S        longest run, seconds of simulated time [default: 60]
  --scenario NAME     synthetic (room to pass around the crowd) or synthetic-cpp (walls close) [default: synthetic]
  --seed N            episode seed (start, goal and crowd scene) [default: 0]
  --groups M          group detector: ahc, growl or igrowl [default: igrowl]
  --people P          camera (the people stage on the simulated depth camera and LiDAR) or
                      ground-truth (the simulator's, exact) [default: camera]
  --policy F          policy weights [default: models/sang-synthetic.safetensors beside the binary
                      or in the repository, else the copy built in]
  --record F          record every topic (and Foxglove views) to this MCAP file
  --json              print the summary as one JSON object on the last line of stdout
  --quiet             no live status line, even on a terminal
  --multiprocess      every stage as its own process over iceoryx2, lockstep on the clock topic;
                      prints the digest, which equals the in-process run's
  --ipc-can           with --multiprocess: the simulated drives in their own process behind a
                      shared-memory CAN bus to the base's CANopen master; same digest
  --realtime          release cycles by the wall clock at 10 Hz; same digest as lockstep";

    /// Parses the arguments after the program name (or after `run`).
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, Usage> {
        let args: Vec<String> = args.into_iter().collect();
        let mut a = Self::default();
        // The file first: it is the base, and the flags override it wherever they stand.
        if let Some(path) = config_flag(&args)? {
            let robot = RobotConfig::load(&path).map_err(|e| Usage::Config(e.to_string()))?;
            (a.scenario, a.seed, a.groups, a.people) =
                (robot.scenario.clone(), robot.seed, robot.groups, robot.people);
            if robot.bus == BaseBus::Ipc {
                (a.multiprocess, a.ipc_can) = (true, true);
            }
            (a.config, a.robot) = (Some(path), robot);
        }
        let mut l = ArgList::new(args);
        while let Some(arg) = l.next_arg()? {
            match arg.as_str() {
                "--config" => {
                    l.value(&arg)?;
                }
                "--duration" => a.duration = l.parsed(&arg, str::parse::<f64>)?,
                "--scenario" => a.scenario = l.value(&arg)?,
                "--seed" => a.seed = l.parsed(&arg, str::parse::<u64>)?,
                "--groups" => a.groups = l.parsed(&arg, GroupsMethod::parse)?,
                "--people" => a.people = l.parsed(&arg, PeopleSource::parse)?,
                "--policy" => a.policy = Some(PathBuf::from(l.value(&arg)?)),
                "--record" => a.record = Some(PathBuf::from(l.value(&arg)?)),
                "--json" => a.json = true,
                "--quiet" => a.quiet = true,
                "--multiprocess" => a.multiprocess = true,
                "--ipc-can" => a.ipc_can = true,
                "--realtime" => a.realtime = true,
                _ => return Err(Usage::Unexpected(arg)),
            }
        }
        if a.ipc_can && !a.multiprocess {
            return Err(Usage::Missing("--multiprocess (--ipc-can runs the drives as a node of it)"));
        }
        Ok(a)
    }
}

/// The value of `--config` (or `--config=F`), if given.
fn config_flag(args: &[String]) -> Result<Option<PathBuf>, Usage> {
    let mut found = None;
    for (i, a) in args.iter().enumerate() {
        if a == "--config" {
            let v = args.get(i + 1).ok_or_else(|| Usage::NoValue(a.clone()))?;
            found = Some(PathBuf::from(v));
        } else if let Some(v) = a.strip_prefix("--config=") {
            found = Some(PathBuf::from(v));
        }
    }
    Ok(found)
}

impl RunArgs {
    /// The policy file of the run and why that one ([`resolve_policy`]): `--policy`, else the
    /// configuration's `models.policy`, else the shipped policy.
    pub fn policy_file(&self) -> (PathBuf, String) {
        let by_config = self.config.as_ref().map(|c| format!("models.policy in {}", c.display()));
        let named = match (&self.policy, &self.robot.models.policy, &by_config) {
            (Some(p), _, _) => Some((p.as_path(), "--policy")),
            (None, Some(p), Some(by)) => Some((p.as_path(), by.as_str())),
            (None, Some(p), None) => Some((p.as_path(), "models.policy")),
            _ => None,
        };
        resolve_policy(named)
    }

    /// Release cycles by the wall clock: `--realtime`, and always with real drives (a SocketCAN
    /// base), which must not be commanded faster than 10 Hz.
    pub fn wall_clock(&self) -> bool {
        self.realtime || matches!(self.robot.bus, BaseBus::SocketCan(_))
    }
}

/// Wall-clock figures of a `--realtime` run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealtimeReport {
    /// Release lateness p50, µs.
    pub lateness_p50_us: f64,
    /// Release lateness p99, µs.
    pub lateness_p99_us: f64,
    /// Largest release lateness, µs.
    pub lateness_max_us: f64,
    /// Cycles that ended after the next release.
    pub period_misses: u64,
    /// Releases that were more than a period late.
    pub late_releases: u64,
}

enum Exec {
    Lockstep(Box<LockstepExecutor<MonotonicClock>>),
    Realtime(Box<RealtimeExecutor<MonotonicClock>>),
}

impl Exec {
    fn step(&mut self, stack: &mut Stack, sink: Option<&mut dyn MessageSink>) -> CycleReport {
        match self {
            Self::Lockstep(e) => e.step(stack, sink),
            Self::Realtime(e) => e.step(stack, sink),
        }
    }
    fn inner(&self) -> &LockstepExecutor<MonotonicClock> {
        match self {
            Self::Lockstep(e) => e,
            Self::Realtime(e) => e.executor(),
        }
    }
    fn realtime(&self) -> Option<RealtimeReport> {
        let Self::Realtime(e) = self else { return None };
        let h = e.lateness();
        let c = e.counters();
        Some(RealtimeReport {
            lateness_p50_us: h.value_at_quantile(0.5) as f64 / 1e3,
            lateness_p99_us: h.value_at_quantile(0.99) as f64 / 1e3,
            lateness_max_us: h.max() as f64 / 1e3,
            period_misses: c.period_misses,
            late_releases: c.late_releases,
        })
    }
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// Configuration.
    pub info: RunInfo,
    /// How the episode ended (`None`: the duration ran out first).
    pub done: Option<&'static str>,
    /// Latency and allocation figures.
    pub latency: LatencyReport,
    /// Final digest of every published message.
    pub digest: u64,
    /// Messages published.
    pub messages: u64,
    /// Closest approach to a human (centre to centre), m.
    pub min_human_distance_m: f32,
    /// Distance to the goal at the end, m.
    pub goal_distance_m: f32,
    /// Cycles the base was stopped for any reason.
    pub stopped_cycles: u64,
    /// Raw messages recorded.
    pub recorded: Option<u64>,
    /// Wall-clock figures (with `--realtime`).
    pub realtime: Option<RealtimeReport>,
    /// The watchdog's latched stop at the end of the run: cause, stage name (for stage causes) and
    /// the cycle it tripped.
    pub watchdog: Option<WatchdogTrip>,
    /// What the scene allowed and what held the robot, to explain the ending.
    pub ending: Ending,
}

/// Why a run ended as it did, in an operator's terms: what the crowd left open and how often the
/// safety governor stopped what the policy asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ending {
    /// The free passage from start to goal in the crowd as it stood at the start
    /// (`sang_drivers::sim::passage`, the simulator's ground truth), m; NaN with nobody there.
    pub passage_clearance_m: f32,
    /// The passage the governed robot needs ([`governed_passage_m`]), m.
    pub passage_needed_m: f64,
    /// The bound of `sang eval nav`: that passage admits the governed robot.
    pub passable: bool,
    /// Cycles in which the policy asked to move forward and the governor stopped the robot.
    pub governor_held_cycles: u64,
    /// The same over the last [`Ending::RECENT`] cycles.
    pub governor_held_recent: u32,
}

impl Ending {
    /// The window the recent count looks back over, cycles (10 s).
    pub const RECENT: usize = 100;

    /// One sentence for the summary.
    pub fn explain(&self, done: Option<&str>) -> String {
        let need = self.passage_needed_m;
        match done {
            Some("goal") => "reached the goal".into(),
            Some("human_collision") => "touched a person".into(),
            Some("wall_collision") => "touched a wall".into(),
            Some("timeout") if !self.passable => format!(
                "timed out: the crowd as it stood left {:.2} m of free passage, less than the {need:.2} m \
                 the governed robot needs, and nobody made way",
                self.passage_clearance_m
            ),
            Some("timeout") if 2 * self.governor_held_recent as usize >= Self::RECENT => format!(
                "timed out: the safety governor stopped the robot in {} of the last {} cycles (someone \
                 inside its protective field)",
                self.governor_held_recent,
                Self::RECENT
            ),
            Some("timeout") => format!(
                "timed out: a way existed ({:.2} m of free passage at the start) but the policy did not \
                 find it",
                self.passage_clearance_m
            ),
            Some(other) => other.to_owned(),
            None => "the run's duration ran out before the episode ended".into(),
        }
    }
}

/// A latched watchdog stop, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogTrip {
    /// The cause.
    pub cause: sang_runtime::watchdog::TripCause,
    /// The stage that caused it, if the cause is a stage's.
    pub stage: Option<&'static str>,
    /// The cycle it tripped.
    pub cycle: u64,
}

impl WatchdogTrip {
    /// The stack's latched trip, if any.
    pub fn of(stack: &Stack) -> Option<Self> {
        let (cause, slot, cycle) = stack.watchdog().tripped()?;
        // The watchdog names a stage by its slot in its status: the watched stages in run order.
        let specs = stack.stage_specs();
        let stage = crate::graph::WATCHED.get(slot as usize).map(|&s| specs[s].name);
        Some(Self { cause, stage, cycle })
    }
    /// `cause` or `cause (stage)`.
    pub fn describe(&self) -> String {
        match self.stage {
            Some(s) => format!("{} ({s})", self.cause.name()),
            None => self.cause.name().to_owned(),
        }
    }
}

impl RunReport {
    /// Was the goal reached?
    pub fn goal_reached(&self) -> bool {
        self.done == Some("goal")
    }

    /// The `--json` object.
    pub fn json(&self) -> serde_json::Value {
        let l = &self.latency;
        let mut v = json!({
            "scenario": self.info.scenario, "seed": self.info.seed, "groups": self.info.groups.name(),
            "policy": self.info.policy_path.display().to_string(), "people_source": self.info.people.name(),
            "cycles": l.cycles, "done": self.done, "goal_reached": self.goal_reached(),
            "ending": self.ending.explain(self.done), "passage_clearance_m": self.ending.passage_clearance_m,
            "passable": self.ending.passable, "governor_held_cycles": self.ending.governor_held_cycles,
            "min_human_distance_m": self.min_human_distance_m, "goal_distance_m": self.goal_distance_m,
            "base_stopped_cycles": self.stopped_cycles, "base_boot_cycles": self.info.base_boot_cycles,
            "overruns": l.deadline_misses, "deadline_misses": l.deadline_misses,
            "allocs_per_cycle": l.allocs_per_cycle, "stages": l.stages_json(),
            "e2e_p50_us": l.e2e_p50_us, "e2e_p99_us": l.e2e_p99_us,
            "digest": format!("{:016x}", self.digest), "messages": self.messages,
            "recording": self.info_recording(),
            "watchdog": match self.watchdog {
                Some(t) => json!({"tripped": true, "cause": t.cause.name(), "cause_code": t.cause as u32,
                                  "stage": t.stage, "cycle": t.cycle}),
                None => json!({"tripped": false}),
            },
            "realtime": self.realtime.map(|r| json!({
                "lateness_p50_us": r.lateness_p50_us, "lateness_p99_us": r.lateness_p99_us,
                "lateness_max_us": r.lateness_max_us, "period_misses": r.period_misses,
                "late_releases": r.late_releases
            })),
        });
        // `sim_p50_us` and the like in a lockstep run, beside the stable fields (which count
        // onboard work only).
        if let Some(m) = v.as_object_mut() {
            m.extend(l.offboard_json());
        }
        v
    }

    fn info_recording(&self) -> serde_json::Value {
        match self.recorded {
            Some(n) => json!({"messages": n}),
            None => serde_json::Value::Null,
        }
    }
}

/// Runs one episode in-process; `status` is called after every cycle with the stack and the cycle's duration.
pub fn execute(args: &RunArgs, mut status: impl FnMut(&Stack, u64, u64)) -> anyhow::Result<RunReport> {
    let scenario = scenario(&args.scenario)?;
    let (path, _) = args.policy_file();
    let policy = load_policy(&path)?;
    let (mut stack, info) =
        Stack::simulated_on(&scenario, args.seed, &policy, args.groups, args.people, &args.robot)?;
    let realtime = args.wall_clock();
    let specs = stack.stage_specs();
    let mut lockstep = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default())
        .context("building the executor")?;
    if !realtime {
        // In lockstep the simulator stands in for the world: its rendering is no onboard work, so
        // its time, overruns and allocations are reported apart from the onboard stack's.
        lockstep.set_offboard(stage::SOURCE, CYCLE_BUDGET_NS);
    }
    let mut exec = if realtime {
        // Spin the last 2 ms before each release: the sleep's wake-up latency stays out of the loop.
        Exec::Realtime(Box::new(RealtimeExecutor::new(lockstep, CYCLE_NS, 2_000_000)?))
    } else {
        Exec::Lockstep(Box::new(lockstep))
    };
    let mut recorder = match &args.record {
        Some(p) => Some(RunRecorder::create(p, &info)?),
        None => None,
    };
    if !(args.duration.is_finite() && args.duration >= 0.0) {
        anyhow::bail!("--duration must be a finite number of seconds >= 0, got {}", args.duration);
    }
    let max_cycles = (args.duration * 10.0).round() as u64;
    let mut ending = start_of_ending(&stack)?;
    // Which of the last `Ending::RECENT` cycles the governor held the robot in.
    let mut held = [false; Ending::RECENT];
    let mut min_h = f32::INFINITY;
    let mut stopped = 0;
    let mut done = None;
    for k in 0..max_cycles {
        let sink = recorder.as_mut().map(|r| r as &mut dyn MessageSink);
        let rep = exec.step(&mut stack, sink);
        min_h = min_h.min(stack.msgs.sim.truth.min_human_distance);
        if stack.msgs.base_out.state.payload.stop_flags != 0 {
            stopped += 1;
        }
        let h = stack.msgs.cmd.payload.v > HELD_SPEED_MPS && stack.msgs.safe.payload.v < HELD_SPEED_MPS;
        ending.governor_held_cycles += u64::from(h);
        held[(k % Ending::RECENT as u64) as usize] = h;
        status(&stack, rep.cycle.k, rep.duration_ns);
        if let Some(d) = stack.msgs.sim.truth.done {
            done = Some(d.name());
            break;
        }
    }
    let recorded = match recorder {
        Some(r) => {
            let n = r.messages();
            r.finish()?;
            Some(n)
        }
        None => None,
    };
    ending.governor_held_recent = held.iter().filter(|&&h| h).count() as u32;
    let realtime = exec.realtime();
    let exec = exec.inner();
    Ok(RunReport {
        ending,
        watchdog: WatchdogTrip::of(&stack),
        info,
        done,
        realtime,
        latency: LatencyReport::of(exec),
        digest: exec.digest().value(),
        messages: exec.digest().messages(),
        min_human_distance_m: min_h,
        goal_distance_m: stack.msgs.sim.truth.goal_distance,
        stopped_cycles: stopped,
        recorded,
    })
}

/// Below this forward speed, m/s, a command counts as standing (the governor "held" the robot when
/// the policy asked for more and got less).
const HELD_SPEED_MPS: f32 = 0.05;

/// The scene's side of [`Ending`], measured before the first cycle.
fn start_of_ending(stack: &Stack) -> anyhow::Result<Ending> {
    let (passage, kind) = match stack.sim_env() {
        Some(env) => (env.passage_clearance().context("measuring the free passage")?, env.config().policy),
        None => (f32::NAN, sang_planner::robot::PolicyKind::Sang),
    };
    let need = governed_passage_m(kind);
    Ok(Ending {
        passage_clearance_m: passage,
        passage_needed_m: need,
        passable: passage.is_nan() || f64::from(passage) >= need - PASSAGE_TOLERANCE_M,
        governor_held_cycles: 0,
        governor_held_recent: 0,
    })
}

/// The live one-line status.
fn status_line(stack: &Stack, k: u64, ns: u64) -> String {
    let p = &stack.msgs.people;
    let gt = if p.header.has(status::GROUND_TRUTH) {
        " (ground truth)".to_owned()
    } else {
        format!(" of {:2}", stack.msgs.sim.people.payload.count)
    };
    let s = &stack.msgs.safe.payload;
    format!(
        "cycle {k:4}  t {:5.1} s  people {:2}{gt}  groups {:2}  cmd v {:+.2} w {:+.2}  safe v {:+.2} w {:+.2}  goal {:4.1} m  cycle {:6.0} us",
        k as f64 * 0.1,
        p.payload.count,
        stack.msgs.groups_msg.payload.n_groups,
        stack.msgs.cmd.payload.v,
        stack.msgs.cmd.payload.w,
        s.v,
        s.w,
        stack.msgs.sim.truth.goal_distance,
        ns as f64 / 1e3
    )
}

/// Runs `args` and prints the summary (what `sang-robot` and `sang run` print).
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let (policy, why) = args.policy_file();
    eprintln!("policy: {} ({why})", policy.display());
    if let Some(c) = &args.config {
        eprintln!(
            "robot: {}: base on {}, {}",
            c.display(),
            args.robot.bus.name(),
            crate::robot::describe_models(&args.robot.models)
        );
    }
    if args.multiprocess {
        return run_multiprocess(args);
    }
    let live = !args.quiet && std::io::stderr().is_terminal();
    let report = execute(args, |stack, k, ns| {
        if live {
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r{}", status_line(stack, k, ns));
            let _ = e.flush();
        }
    })?;
    if live {
        eprintln!();
    }
    let l = &report.latency;
    println!(
        "scenario {} seed {}  groups {} on {} people  policy {}",
        report.info.scenario,
        report.info.seed,
        report.info.groups.name(),
        report.info.people.name(),
        report.info.policy_path.display()
    );
    println!(
        "episode: {}  goal reached: {}  cycles {} ({:.1} s)  closest human {:.2} m  goal {:.2} m away  base stopped {} cycles",
        report.done.unwrap_or("duration elapsed"),
        if report.goal_reached() { "yes" } else { "no" },
        l.cycles,
        l.cycles as f64 * 0.1,
        report.min_human_distance_m,
        report.goal_distance_m,
        report.stopped_cycles
    );
    if let Some(b) = report.info.base_boot_cycles {
        println!(
            "base: booted over SDO in {b} cycles ({:.1} s) before the mission's cycle 0, the world standing still",
            b as f64 * 0.1
        );
    }
    println!(
        "why: {}; the governor stopped the robot in {} cycles",
        report.ending.explain(report.done),
        report.ending.governor_held_cycles
    );
    match report.watchdog {
        Some(t) => println!(
            "watchdog: tripped at cycle {}: {} (base commanded to zero, latched)",
            t.cycle,
            t.describe()
        ),
        None => println!("watchdog: no trip"),
    }
    print!("{}", l.table());
    for s in l.offboard() {
        println!(
            "simulator {} (not onboard): p50 {:.1} us  p99 {:.1} us  max {:.1} us  overruns {}  allocations per cycle {:.3}",
            s.name, s.p50_us, s.p99_us, s.max_us, s.overruns, s.allocs_per_cycle
        );
    }
    println!(
        "overruns {}  allocations per cycle {:.3}  digest {:016x} over {} messages",
        l.deadline_misses, l.allocs_per_cycle, report.digest, report.messages
    );
    if let Some(r) = report.realtime {
        println!(
            "real time: release lateness p50 {:.1} us p99 {:.1} us max {:.1} us, {} cycles past their period, {} late releases",
            r.lateness_p50_us, r.lateness_p99_us, r.lateness_max_us, r.period_misses, r.late_releases
        );
    }
    if let (Some(p), Some(n)) = (&args.record, report.recorded) {
        println!("recorded {n} messages to {}", p.display());
    }
    if args.json {
        println!("{}", report.json());
    }
    Ok(())
}

fn run_multiprocess(args: &RunArgs) -> anyhow::Result<()> {
    if !(args.duration.is_finite() && args.duration >= 0.0) {
        anyhow::bail!("--duration must be a finite number of seconds >= 0, got {}", args.duration);
    }
    let (path, _) = args.policy_file();
    let t0 = std::time::Instant::now();
    let mut cfg = crate::launcher::MultiprocessConfig::new(
        &args.scenario,
        args.seed,
        args.groups,
        &path,
        (args.duration * 10.0).round() as u64,
    );
    cfg.people = args.people;
    cfg.record = args.record.as_deref();
    cfg.realtime = args.wall_clock();
    cfg.ipc_can = args.ipc_can;
    cfg.config = args.config.as_deref();
    let r = crate::launcher::run_multiprocess_with(&cfg, &mut |_, _, _| Ok(true), None)?;
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "multi-process run: {} cycles in {wall:.2} s wall ({:.0} us per cycle), episode: {}{}",
        r.cycles,
        1e6 * wall / r.cycles.max(1) as f64,
        r.done.unwrap_or("duration elapsed"),
        if r.interrupted { " (interrupted)" } else { "" }
    );
    let h = &r.cycle_ns;
    let q = |x: f64| h.value_at_quantile(x) as f64 / 1e3;
    println!(
        "cycle (clock tick to last message) p50 {:.1} us  p99 {:.1} us  max {:.1} us",
        q(0.5),
        q(0.99),
        h.max() as f64 / 1e3
    );
    println!("digest {:016x} over {} messages", r.digest, r.messages);
    if cfg.realtime {
        println!(
            "real time: {} cycles not complete by the next release, tick lateness max {:.1} us",
            r.incomplete_cycles,
            r.release_lateness_max_ns as f64 / 1e3
        );
    }
    if let Some(p) = &args.record {
        println!("recorded {} messages to {} ({} refused)", r.messages, p.display(), r.record_errors);
    }
    if args.json {
        println!(
            "{}",
            json!({
                "multiprocess": true, "cycles": r.cycles, "done": r.done, "goal_reached": r.done == Some("goal"),
                "digest": format!("{:016x}", r.digest), "messages": r.messages, "interrupted": r.interrupted,
                "wall_s": wall, "realtime": args.realtime, "incomplete_cycles": r.incomplete_cycles,
                "release_lateness_max_us": r.release_lateness_max_ns as f64 / 1e3, "cycle_p50_us": q(0.5), "cycle_p99_us": q(0.99), "cycle_max_us": h.max() as f64 / 1e3
            })
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::Ending;

    fn ending(passage: f32, passable: bool, recent: u32) -> Ending {
        Ending {
            passage_clearance_m: passage,
            passage_needed_m: 0.54,
            passable,
            governor_held_cycles: u64::from(recent),
            governor_held_recent: recent,
        }
    }

    #[test]
    fn a_timeout_is_blamed_on_the_crowd_the_governor_or_the_policy() {
        let crowd = ending(0.41, false, 90).explain(Some("timeout"));
        assert!(crowd.contains("0.41 m of free passage") && crowd.contains("nobody made way"), "{crowd}");
        let governor = ending(0.8, true, 60).explain(Some("timeout"));
        assert!(governor.contains("stopped the robot in 60 of the last 100"), "{governor}");
        let policy = ending(0.8, true, 10).explain(Some("timeout"));
        assert!(policy.contains("policy did not find it"), "{policy}");
        assert_eq!(ending(0.8, true, 0).explain(Some("goal")), "reached the goal");
        assert!(ending(0.8, true, 0).explain(None).contains("duration ran out"));
    }
}
