//! Fault injection on the whole in-process stack, in simulated time: the harness behind the
//! fault-injection suite (`tests/tests/faults.rs`) and `sang bench faults`.
//!
//! One run: a simulated episode (seeded) runs on the lockstep executor with a fake time source; from a
//! seeded random cycle on, once the base is commanding both wheels to move, one [`FaultKind`] is
//! injected and held. Every frame on the CAN bus is logged in candump format; the time to the stop is
//! read back from that log: from the fault to the first cycle whose RPDO1 frames command target
//! velocity 0 to both drives and after which no non-zero target is ever sent. The same log is checked
//! for targets above the wheel limits, and every governor output for non-finite values.
//!
//! The faults of the stack's own stages are played from outside its cycle: [`Faulted`] runs the
//! stack's stages as [`Stack`]'s own cycle does, except the dead ones, and corrupts what the others
//! wrote before it goes out ([`Faults::corrupt`]); a node does the same around its one stage.

use std::cell::Cell;
use std::io::Write;
use std::path::Path;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context};
use sang_drivers::can::candump::parse_line;
use sang_drivers::can::canopen::{decode_rpdo1, COB_RPDO1};
use sang_drivers::can::{CandumpWriter, SimDrive};
use sang_drivers::stage::CandumpSink;
use sang_runtime::clock::TimeSource;
use sang_runtime::executor::{CycleCtx, LockstepExecutor, MessageSink, Pipeline};
use sang_runtime::message::{status, Header, CYCLE_NS};
use sang_runtime::watchdog::TripCause;

use crate::foxglove::RunRecorder;
use crate::graph::{stage, PeopleSource, N_STAGES};
use crate::messages::Messages;
use crate::robot::{GroupsMethod, LoadedPolicy};
use crate::stack::{executor_config, Stack};

/// Faults injected into the stages (the fault-injection suite, `sang bench faults` and a node's
/// `--on-sigusr1`): every field applies from the cycle it is set on, until it is cleared.
/// Deterministic and allocation-free.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Stages that no longer run (by [`stage`] index): a dead or hung stage; its last output stays.
    pub skip: [bool; N_STAGES],
    /// The sensors deliver nothing: scan, depth image and people go out marked NO_DATA.
    pub sensor_dropout: bool,
    /// The policy's command is replaced by this `(v, w)` (NaN, infinite, out of range).
    pub command: Option<(f32, f32)>,
}

impl Faults {
    /// Corrupts what stage `id` just wrote into `msgs`, before it goes out: the source's sensor
    /// messages (and the people copied from them, with ground-truth people) marked NO_DATA, the
    /// policy's command replaced.
    pub fn corrupt(&self, id: usize, msgs: &mut Messages) {
        match id {
            stage::SOURCE if self.sensor_dropout => {
                no_data(&mut msgs.sim.scan.header);
                no_data(&mut msgs.sim.people.header);
                match msgs.people_source() {
                    PeopleSource::Camera => no_data(&mut msgs.depth_mut().header),
                    PeopleSource::GroundTruth => no_data(&mut msgs.people.header),
                }
            }
            stage::POLICY => {
                if let Some((v, w)) = self.command {
                    msgs.cmd.payload.v = v;
                    msgs.cmd.payload.w = w;
                }
            }
            _ => {}
        }
    }
}

fn no_data(h: &mut Header) {
    h.flags = (h.flags & !status::VALID) | status::NO_DATA;
}

/// The stack with `faults` played on it: its cycle with the dead stages left out and the others'
/// outputs corrupted before they go out.
#[derive(Debug)]
pub struct Faulted<'a> {
    /// The stack, which knows nothing of the faults.
    pub stack: &'a mut Stack,
    /// The faults.
    pub faults: &'a Faults,
}

impl Pipeline for Faulted<'_> {
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>) {
        for id in 0..N_STAGES {
            // A dead stage publishes nothing; its consumers keep its last message, now stale.
            if self.faults.skip[id] || !self.stack.run_stage(id, ctx) {
                continue;
            }
            self.faults.corrupt(id, &mut self.stack.msgs);
            self.stack.publish_outputs(id, ctx);
        }
    }
}

/// The faults the suite injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// The policy stage stops producing (a killed planner).
    PlannerDead,
    /// The groups stage stops completing (hung perception).
    PerceptionHung,
    /// Scan and people arrive marked NO_DATA.
    SensorDropout,
    /// The policy's command becomes NaN.
    NanCommand,
    /// The policy's command becomes finite but far outside the limits (clamped, not a stop).
    OutOfRangeCommand,
    /// Every frame one drive sends is corrupted (truncated or under a foreign COB-ID).
    CorruptedFrames,
    /// Every frame one drive sends is lost.
    DroppedFrames,
    /// One drive stops producing heartbeats (its PDOs go on).
    HeartbeatLost,
    /// One drive reports over-current (EMCY, fault reaction).
    DriveFault,
    /// One drive's CAN controller goes bus-off (silent and deaf).
    BusOff,
    /// Every stage overruns its deadline, cycle after cycle (fake time source).
    ExecutorOverrun,
    /// The watchdog stage stops running.
    WatchdogDead,
    /// One drive stops answering SYNC with its TPDOs (its heartbeats go on): the master's TPDO
    /// freshness check, not the heartbeat consumer, must stop the base, within a cycle. Last, so
    /// the other faults keep their seeded randomness.
    SilentDrive,
}

impl FaultKind {
    /// Every fault, in report order.
    pub const ALL: [FaultKind; 13] = [
        Self::PlannerDead,
        Self::PerceptionHung,
        Self::SensorDropout,
        Self::NanCommand,
        Self::OutOfRangeCommand,
        Self::CorruptedFrames,
        Self::DroppedFrames,
        Self::HeartbeatLost,
        Self::DriveFault,
        Self::BusOff,
        Self::ExecutorOverrun,
        Self::WatchdogDead,
        Self::SilentDrive,
    ];

    /// The stage the fault is injected into (by [`stage`]): the drives' faults into the base,
    /// whose drives they are; the executor's overrun into the policy, the stage that computes most.
    pub fn stage(self) -> usize {
        use stage::*;
        match self {
            Self::PlannerDead | Self::NanCommand | Self::OutOfRangeCommand | Self::ExecutorOverrun => POLICY,
            Self::PerceptionHung => GROUPS,
            Self::SensorDropout => SOURCE,
            Self::WatchdogDead => WATCHDOG,
            Self::CorruptedFrames
            | Self::DroppedFrames
            | Self::HeartbeatLost
            | Self::DriveFault
            | Self::BusOff
            | Self::SilentDrive => BASE,
        }
    }

    /// Name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::PlannerDead => "planner_dead",
            Self::PerceptionHung => "perception_hung",
            Self::SensorDropout => "sensor_dropout",
            Self::NanCommand => "nan_command",
            Self::OutOfRangeCommand => "out_of_range_command",
            Self::CorruptedFrames => "corrupted_frames",
            Self::DroppedFrames => "dropped_frames",
            Self::HeartbeatLost => "heartbeat_lost",
            Self::DriveFault => "drive_fault",
            Self::BusOff => "bus_off",
            Self::ExecutorOverrun => "executor_overrun",
            Self::WatchdogDead => "watchdog_dead",
            Self::SilentDrive => "silent_drive",
        }
    }

    /// Whether the fault must end in a stop. An out-of-range command is clamped by the governor and
    /// the robot goes on; only the limits are checked for it.
    pub fn must_stop(self) -> bool {
        self != Self::OutOfRangeCommand
    }
}

/// The bound on the time from a fault to both drives commanded to zero, simulated ms.
pub const STOP_BOUND_MS: f64 = 300.0;

/// A time source whose every reading advances by 10 µs, plus `slow` ns while it is set (a stage
/// measured between two readings then takes `slow` ns: an overrunning executor).
#[derive(Debug, Clone, Default)]
pub struct FakeClock {
    now: Rc<Cell<u64>>,
    slow: Rc<Cell<u64>>,
}

impl FakeClock {
    /// Sets the extra time per reading, ns.
    pub fn set_slow(&self, ns: u64) {
        self.slow.set(ns);
    }
}

impl TimeSource for FakeClock {
    fn now_ns(&mut self) -> u64 {
        let t = self.now.get() + 10_000 + self.slow.get();
        self.now.set(t);
        t
    }
}

/// A shared in-memory candump log.
#[derive(Debug, Clone, Default)]
pub struct SharedLog(pub Arc<Mutex<Vec<u8>>>);

impl Write for SharedLog {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().map_err(|_| std::io::Error::other("log lock poisoned"))?.extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SharedLog {
    /// The log so far, as text.
    pub fn text(&self) -> String {
        self.0.lock().map(|b| String::from_utf8_lossy(&b).into_owned()).unwrap_or_default()
    }
}

/// What one injection did.
#[derive(Debug, Clone)]
pub struct FaultRun {
    /// The fault.
    pub fault: FaultKind,
    /// The seed.
    pub seed: u64,
    /// The cycle the fault was injected at.
    pub fault_cycle: u64,
    /// Both wheels were commanded to move in the cycle before the fault.
    pub moving_before: bool,
    /// Simulated ms from the fault to the first of the final run of zero-target RPDO pairs.
    pub stop_ms: Option<f64>,
    /// The watchdog's latched cause at the end.
    pub trip: Option<TripCause>,
    /// Limit or finiteness violations seen (empty when all is well).
    pub violations: Vec<String>,
    /// RPDO1 frames read from the log.
    pub rpdo_frames: usize,
    /// Cycles recorded to MCAP (when recording).
    pub recorded_cycles: Option<usize>,
}

/// Per-cycle RPDO1 targets of (left, right) read from a candump log, by stamp.
pub fn rpdo_targets(log: &str, nodes: [u8; 2]) -> anyhow::Result<Vec<(Duration, [Option<i32>; 2])>> {
    let mut out: Vec<(Duration, [Option<i32>; 2])> = Vec::new();
    for (n, line) in log.lines().enumerate() {
        let e = parse_line(line).with_context(|| format!("candump line {}: {line:?}", n + 1))?;
        let f = &e.frame;
        if !f.is_standard_data() {
            continue;
        }
        let Some(side) = nodes.iter().position(|&node| f.id() == u32::from(COB_RPDO1) + u32::from(node))
        else {
            continue;
        };
        let p = decode_rpdo1(f).with_context(|| format!("candump line {}: bad RPDO1", n + 1))?;
        match out.last_mut() {
            Some((t, v)) if *t == e.time => v[side] = Some(p.target_velocity),
            _ => {
                let mut v = [None; 2];
                v[side] = Some(p.target_velocity);
                out.push((e.time, v));
            }
        }
    }
    Ok(out)
}

/// splitmix64: the run's own seeded choices (cycle, drive), independent of the stages' generators.
fn mix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Cycles run after the fault.
pub const POST_FAULT_CYCLES: u64 = 15;

/// Injects `fault` into episode `seed` of the built-in synthetic scenario, optionally recording the
/// run to `record` (then read back to check it).
pub fn run_fault(
    policy: &LoadedPolicy,
    fault: FaultKind,
    seed: u64,
    record: Option<&Path>,
) -> anyhow::Result<FaultRun> {
    let scenario = crate::robot::scenario("synthetic")?;
    // AHC: the cheapest detector; the safety path does not depend on which one runs.
    let (mut stack, info) =
        Stack::simulated(&scenario, seed, policy, GroupsMethod::Ahc, PeopleSource::GroundTruth)?;
    stack.watch_overruns = true;
    let log = SharedLog::default();
    stack.base_mut().set_candump(Some(CandumpWriter::new(CandumpSink(Box::new(log.clone())), "vcan0")));
    let clock = FakeClock::default();
    let specs = stack.stage_specs();
    let mut exec = LockstepExecutor::new(executor_config(&specs), clock.clone())?;
    let mut recorder = match record {
        Some(p) => Some(RunRecorder::create(p, &info)?),
        None => None,
    };
    let mut rng = seed ^ (fault as u64).wrapping_mul(0xA076_1D64_78BD_642F);
    let earliest = 10 + mix(&mut rng) % 20;
    let side = (mix(&mut rng) % 2) as usize;
    let mut faults = Faults::default();
    let mut violations = Vec::new();
    let mut fault_cycle = None;
    let mut moving_before = false;
    let mut k = 0u64;
    loop {
        if fault_cycle.is_none() && k >= earliest {
            let s = stack.base().driver().state();
            moving_before = s.drives.iter().all(|d| d.target_velocity != 0);
            // Wait (up to 100 cycles) for the wheels to be moving, so the stop is the fault's doing.
            if moving_before || k >= earliest + 100 || stack.msgs.sim.truth.done.is_some() {
                inject(&mut stack, &mut faults, &clock, fault, side);
                fault_cycle = Some(k);
            }
        }
        if fault_cycle.is_some_and(|f| k >= f + POST_FAULT_CYCLES) {
            break;
        }
        let sink = recorder.as_mut().map(|r| r as &mut dyn MessageSink);
        exec.step(&mut Faulted { stack: &mut stack, faults: &faults }, sink);
        let s = stack.msgs.safe.payload;
        if !(s.v.is_finite() && s.w.is_finite()) {
            violations.push(format!("cycle {k}: governor output not finite: {s:?}"));
        }
        k += 1;
    }
    let Some(fault_cycle) = fault_cycle else { bail!("the fault was never injected") };
    let recorded_cycles = match recorder {
        Some(r) => {
            r.finish()?;
            let path = record.context("recording path")?;
            let run = crate::replay::load(path)?;
            Some(run.cycles.len())
        }
        None => None,
    };

    let cfg = *stack.base().driver().config();
    let targets = rpdo_targets(&log.text(), [cfg.left_node, cfg.right_node])?;
    let governed = stack.safety().governor().config();
    // The fastest a wheel may be asked to turn: the governor's limits through the base's kinematics,
    // and never above the base's own wheel limit.
    let wheel_max = (governed.v_max + governed.w_max * 0.5 * cfg.track_width_m).min(cfg.max_wheel_speed_mps);
    let counts_max = (f64::from(wheel_max) * cfg.counts_per_metre() * 1.0001).ceil();
    for (t, v) in &targets {
        for x in v.iter().flatten() {
            if f64::from(*x).abs() > counts_max {
                violations.push(format!("{t:?}: target {x} increments/s above the limit {counts_max}"));
            }
        }
    }
    // The log is stamped on the base's power-on clock, on which the mission began after the boot.
    let t_fault = stack.base().mission_start() + Duration::from_nanos(fault_cycle * CYCLE_NS);
    let zero = |v: &[Option<i32>; 2]| v.iter().all(|x| *x == Some(0));
    // The first zero pair after which every pair stays zero.
    let mut stop = None;
    for (t, v) in targets.iter().rev() {
        if *t < t_fault || !zero(v) {
            break;
        }
        stop = Some(*t);
    }
    Ok(FaultRun {
        fault,
        seed,
        fault_cycle,
        moving_before,
        stop_ms: stop.map(|t| (t - t_fault).as_secs_f64() * 1e3),
        trip: stack.watchdog().tripped().map(|t| t.0),
        violations,
        rpdo_frames: targets.iter().map(|(_, v)| v.iter().flatten().count()).sum(),
        recorded_cycles,
    })
}

fn inject(stack: &mut Stack, faults: &mut Faults, clock: &FakeClock, fault: FaultKind, side: usize) {
    if !inject_into(stack, faults, fault, side) {
        clock.set_slow(OVERRUN.as_nanos() as u64);
    }
}

/// Injects `fault` into the stack: into the faults played on its stages (see [`inject_into_faults`])
/// or, for a CAN fault, into drive `side` of its base. False for the executor's overrun, which is
/// the executor's to play.
pub fn inject_into(stack: &mut Stack, faults: &mut Faults, fault: FaultKind, side: usize) -> bool {
    stack.base_mut().sim_mut().is_some_and(|b| inject_into_drive(&mut b.drives_mut()[side], fault))
        || inject_into_faults(faults, fault)
}

/// How much longer than usual an overrunning stage takes: longer than every stage's deadline and,
/// in-process, the cycle's. In the multi-process stack the policy node then publishes some 85 ms into
/// the cycle, well past its consumers' 60 ms input deadline, and still before the next tick.
pub const OVERRUN: Duration = Duration::from_millis(80);

/// Injects a fault of the stack's own stages into `f` (by skipping a stage, marking the sensors
/// silent or replacing the command); false for the drives' faults and the executor's overrun.
pub fn inject_into_faults(f: &mut Faults, fault: FaultKind) -> bool {
    use stage::*;
    match fault {
        FaultKind::PlannerDead => f.skip[POLICY] = true,
        FaultKind::PerceptionHung => f.skip[GROUPS] = true,
        FaultKind::SensorDropout => f.sensor_dropout = true,
        FaultKind::NanCommand => f.command = Some((f32::NAN, 0.3)),
        FaultKind::OutOfRangeCommand => f.command = Some((25.0, -40.0)),
        FaultKind::WatchdogDead => f.skip[WATCHDOG] = true,
        _ => return false,
    }
    true
}

/// Injects a CAN fault into one simulated drive; false for the other faults.
pub fn inject_into_drive(d: &mut SimDrive, fault: FaultKind) -> bool {
    match fault {
        FaultKind::CorruptedFrames => d.set_corrupt_probability(1.0),
        FaultKind::DroppedFrames => d.set_drop_probability(1.0),
        FaultKind::HeartbeatLost => d.set_heartbeat_loss(true),
        FaultKind::DriveFault => d.inject_over_current(),
        FaultKind::BusOff => d.set_bus_off(true),
        FaultKind::SilentDrive => d.set_tpdo_silent(true),
        _ => return false,
    }
    true
}

/// A fault of a drive's side of the boot (CiA 302), played by the simulated drive from power-on:
/// what a drive that is not what the robot expects does to the master's boot. The drives node plays
/// it on the left drive (`sang-node drives --drive-boot-fault NAME`), so the boot fails across two
/// processes as it would on a real bus; the master must end with an error naming the node and leave
/// the wheels uncommanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveBootFault {
    /// The drive answers no SDO: every transfer of the boot times out.
    SdoTimeout,
    /// 0x1000 reports a CiA 401 I/O module, not a CiA 402 drive.
    WrongDeviceType,
    /// The drive never sends its boot-up message (unpowered, or on another bus).
    NoBootUp,
}

impl DriveBootFault {
    /// Every boot fault, in the order `--drive-boot-fault`'s help lists them.
    pub const ALL: [Self; 3] = [Self::SdoTimeout, Self::WrongDeviceType, Self::NoBootUp];
    /// The device type [`DriveBootFault::WrongDeviceType`] reports: profile 401 (generic I/O).
    pub const WRONG_DEVICE_TYPE: u32 = 0x0001_0191;

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::SdoTimeout => "sdo-timeout",
            Self::WrongDeviceType => "wrong-device-type",
            Self::NoBootUp => "no-boot-up",
        }
    }

    /// Makes drive `d` play the fault from now on.
    pub fn apply(self, d: &mut SimDrive) {
        match self {
            Self::SdoTimeout => d.set_sdo_silent(true),
            Self::WrongDeviceType => d.set_device_type(Self::WRONG_DEVICE_TYPE),
            Self::NoBootUp => d.set_never_boots(true),
        }
    }
}

/// A policy that always picks action 7 (half speed, straight ahead): the trainer's seeded initial
/// weights ([`sang_planner::policy::init_weights`]) with the action head zeroed and its bias favouring that action. The stop time only means
/// something if the wheels are turning when the fault comes, and an untrained network mostly stands
/// still or turns on the spot; this one drives until the governor's braking corridor stops it.
pub fn cruise_policy() -> anyhow::Result<LoadedPolicy> {
    use sang_planner::policy::{PolicyArch, PolicyNet};
    let arch = PolicyArch::small(4);
    let mut weights = sang_planner::policy::init_weights(&arch, 0);
    for ((name, _), w) in arch.tensor_shapes().iter().zip(weights.iter_mut()) {
        match *name {
            "policy.weight" => w.fill(0.0),
            "policy.bias" => {
                w.fill(0.0);
                if let Some(b) = w.get_mut(CRUISE_ACTION) {
                    *b = 10.0;
                }
            }
            _ => {}
        }
    }
    let mut meta = std::collections::BTreeMap::new();
    meta.insert("note".to_owned(), "fault-injection cruise policy: always action 7".to_owned());
    let net = PolicyNet::new(arch, weights, meta).context("cruise policy")?;
    Ok(LoadedPolicy { net, path: "<cruise: always action 7>".into(), fnv: 0 })
}

/// The action [`cruise_policy`] always takes.
pub const CRUISE_ACTION: usize = 7;

/// Per-fault summary of many runs.
#[derive(Debug, Clone)]
pub struct FaultSummary {
    /// The fault.
    pub fault: FaultKind,
    /// Runs.
    pub runs: usize,
    /// Runs that ended stopped.
    pub stopped: usize,
    /// Median time to the stop, ms (over stopped runs).
    pub p50_ms: Option<f64>,
    /// Longest time to the stop, ms.
    pub max_ms: Option<f64>,
    /// Runs with a limit or finiteness violation.
    pub violating_runs: usize,
    /// Runs in which the wheels were not moving at the fault (then the stop proves less).
    pub not_moving: usize,
}

/// Summarises `runs` of one fault.
pub fn summarise(fault: FaultKind, runs: &[FaultRun]) -> FaultSummary {
    let mut ms: Vec<f64> = runs.iter().filter_map(|r| r.stop_ms).collect();
    ms.sort_by(f64::total_cmp);
    FaultSummary {
        fault,
        runs: runs.len(),
        stopped: ms.len(),
        p50_ms: if ms.is_empty() { None } else { Some(ms[(ms.len() - 1) / 2]) },
        max_ms: ms.last().copied(),
        violating_runs: runs.iter().filter(|r| !r.violations.is_empty()).count(),
        not_moving: runs.iter().filter(|r| !r.moving_before).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `n` cycles of `stack` with `faults` played on it.
    fn cycles(exec: &mut LockstepExecutor<FakeClock>, stack: &mut Stack, faults: &Faults, n: u64) {
        for _ in 0..n {
            exec.step(&mut Faulted { stack, faults }, None);
        }
    }

    #[test]
    fn a_dead_planners_stop_stays_latched_until_the_operators_reset_reaches_the_watchdog() {
        let scenario = crate::robot::scenario("synthetic").unwrap();
        let policy = cruise_policy().unwrap();
        let (mut stack, _) =
            Stack::simulated(&scenario, 3, &policy, GroupsMethod::Ahc, PeopleSource::GroundTruth).unwrap();
        let specs = stack.stage_specs();
        let mut exec = LockstepExecutor::new(executor_config(&specs), FakeClock::default()).unwrap();
        let mut faults = Faults::default();
        cycles(&mut exec, &mut stack, &faults, 5);
        assert_eq!(stack.watchdog().tripped(), None);
        faults.skip[stage::POLICY] = true;
        cycles(&mut exec, &mut stack, &faults, 10);
        let (cause, _, _) = stack.watchdog().tripped().expect("a silent policy trips the watchdog");
        assert_eq!(cause, TripCause::StageSilent);
        // The planner is back, but the stop is latched until an operator resets it.
        cycles(&mut exec, &mut stack, &Faults::default(), 3);
        assert!(stack.watchdog().tripped().is_some());
        stack.request_reset();
        assert_eq!(stack.policy().last_action(), None, "the policy starts afresh too");
        cycles(&mut exec, &mut stack, &Faults::default(), 1);
        assert_eq!(stack.watchdog().tripped(), None);
        assert!(stack.policy().last_action().is_some());
    }
}
