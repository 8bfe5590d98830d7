//! `sang bench faults --multiprocess`: faults injected into the real multi-process stack running in
//! real time (10 Hz wall clock), timed on the wall clock.
//!
//! One run: `sang run --multiprocess --realtime`'s seven nodes on a seeded episode with the cruise
//! policy (the wheels turn), the base node logging the CAN bus in candump format stamped with the wall
//! clock. From a seeded random cycle on, once the log shows both wheels commanded to move, the fault
//! is injected at a seeded random instant within the cycle, as an operating-system event on a
//! process:
//!
//! - `planner_killed`: SIGKILL to the policy node;
//! - `perception_hung`: SIGSTOP to the groups node (continued at the end so it can exit cleanly);
//! - `watchdog_killed`: SIGKILL to the watchdog node: the base driver's own 250 ms command timeout is
//!   the only stop path left;
//! - the simulated suite's other faults, by SIGUSR1 to the node started with `--on-sigusr1` for it,
//!   which injects the fault into its stage from then on: `sensor_dropout` (sim node: scan and people
//!   NO_DATA), `nan_command` (policy node), `corrupted_frames`, `dropped_frames`, `heartbeat_lost`,
//!   `drive_fault`, `bus_off` and `silent_drive` (one of the simulated drives, in the base node:
//!   its TPDOs stop, its heartbeats go on), `executor_overrun`
//!   (the policy node takes 80 ms longer every cycle, past its consumers' input deadlines).
//!
//! The stop time is read back from the candump log: from the injection (wall clock) to the first
//! cycle whose RPDO1 frames command target velocity 0 to both drives and after which no non-zero
//! target is sent. Stamps are the wall-clock instant the base node began that cycle (the frames go
//! out microseconds later). After every run the launcher has reaped every node and removed the shared
//! memory of the killed ones; the run checks that no iceoryx2 node of its prefix is left.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use anyhow::Context;
use sang_drivers::can::BaseConfig;

use sang_stack::faults::{rpdo_targets, FaultKind};
use sang_stack::graph::NODE_STAGES;
use sang_stack::launcher::{run_multiprocess_with, signal, sleep_until, MultiprocessConfig, NodePids};
use sang_stack::GroupsMethod;

/// The faults injected into the multi-process stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MpFault {
    /// SIGKILL to the policy node.
    PlannerKilled,
    /// SIGSTOP to the groups node.
    PerceptionHung,
    /// SIGKILL to the watchdog node.
    WatchdogKilled,
    /// SIGUSR1 to the node that runs the fault's stage, started with `--on-sigusr1`: the fault of
    /// the simulated suite, injected there.
    Signalled(FaultKind),
}

impl MpFault {
    /// Every fault, in report order (also the order the seeds' randomness is drawn by). The
    /// out-of-range command is not here: it is clamped, not stopped, and its check (no target above
    /// the limits) is the simulated suite's and the governor's proptest.
    pub const ALL: [MpFault; 12] = [
        Self::PlannerKilled,
        Self::PerceptionHung,
        Self::WatchdogKilled,
        Self::Signalled(FaultKind::SensorDropout),
        Self::Signalled(FaultKind::NanCommand),
        Self::Signalled(FaultKind::CorruptedFrames),
        Self::Signalled(FaultKind::DroppedFrames),
        Self::Signalled(FaultKind::HeartbeatLost),
        Self::Signalled(FaultKind::DriveFault),
        Self::Signalled(FaultKind::BusOff),
        Self::Signalled(FaultKind::ExecutorOverrun),
        Self::Signalled(FaultKind::SilentDrive),
    ];

    /// Name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::PlannerKilled => "planner_killed",
            Self::PerceptionHung => "perception_hung",
            Self::WatchdogKilled => "watchdog_killed",
            Self::Signalled(f) => f.name(),
        }
    }

    fn index(self) -> u64 {
        Self::ALL.iter().position(|&f| f == self).unwrap_or(0) as u64
    }

    fn inject(self, pids: &NodePids) -> anyhow::Result<()> {
        let (stage, sig) = match self {
            Self::PlannerKilled => ("policy", libc::SIGKILL),
            Self::PerceptionHung => ("groups", libc::SIGSTOP),
            Self::WatchdogKilled => ("watchdog", libc::SIGKILL),
            Self::Signalled(f) => (NODE_STAGES[f.stage()], libc::SIGUSR1),
        };
        let pid = pids.of(stage).context("no such node")?;
        signal(pid, sig).with_context(|| format!("injecting {} into node {stage}", self.name()))
    }
}

/// What one multi-process injection did.
#[derive(Debug, Clone)]
pub struct MpFaultRun {
    /// The fault.
    pub fault: MpFault,
    /// The seed (episode, injection cycle and phase).
    pub seed: u64,
    /// The fault was injected during cycle `fault_cycle`.
    pub fault_cycle: Option<u64>,
    /// The seeded instant of the injection within that cycle, ms after its release.
    pub phase_ms: f64,
    /// Both wheels were commanded to move in the last cycle before the injection.
    pub moving_before: bool,
    /// Wall-clock ms from the injection to the first of the final run of zero-target RPDO pairs.
    pub stop_ms: Option<f64>,
    /// The last RPDO pair of the run commanded zero to both drives.
    pub ended_at_zero: bool,
    /// RPDO pairs logged after the injection.
    pub pairs_after: usize,
    /// Cycles whose messages were not all there by the next release.
    pub incomplete_cycles: u64,
    /// Killed nodes whose shared memory the launcher removed.
    pub dead_nodes_cleaned: u64,
    /// iceoryx2 nodes of the run still listed after it, alive or dead: should be none.
    pub leftover_nodes: usize,
    /// SIGINT/SIGTERM ended the run early: its figures mean nothing.
    pub interrupted: bool,
}

/// splitmix64.
fn mix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Cycles run after the injection.
pub const MP_POST_FAULT_CYCLES: u64 = 10;
/// Cycles the run waits at most, past the earliest injection cycle, for the wheels to move.
const MAX_WAIT_CYCLES: u64 = 50;

fn wall() -> Duration {
    SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).unwrap_or_default()
}

/// The last RPDO pair of the log at `path` (left, right targets), if any.
fn last_pair(path: &Path, nodes: [u8; 2]) -> Option<[Option<i32>; 2]> {
    let text = std::fs::read_to_string(path).ok()?;
    // The base may be mid-line: parse whole lines only.
    let whole = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    rpdo_targets(whole, nodes).ok()?.last().map(|(_, v)| *v)
}

/// Injects `fault` into a real-time multi-process run of episode `seed` with the policy in
/// `policy` (a file the nodes read); the candump log goes to `dir`.
pub fn run_mp_fault(policy: &Path, fault: MpFault, seed: u64, dir: &Path) -> anyhow::Result<MpFaultRun> {
    let log = dir.join(format!("{}-{seed}.candump", fault.name()));
    let base = BaseConfig::default();
    let nodes = [base.left_node, base.right_node];
    let mut rng = seed ^ (fault.index() + 1).wrapping_mul(0xA076_1D64_78BD_642F);
    let earliest = 12 + mix(&mut rng) % 10;
    let phase = Duration::from_micros(mix(&mut rng) % 100_000);
    let mut cfg = MultiprocessConfig::new("synthetic", seed, GroupsMethod::Ahc, policy, u64::MAX);
    cfg.realtime = true;
    cfg.faults = true;
    if let MpFault::Signalled(f) = fault {
        cfg.on_sigusr1 = Some(f);
    }
    cfg.candump = Some(&log);
    let when: Arc<Mutex<Option<Duration>>> = Arc::default();
    // Set when the run ended (or failed) before the injector fired: then it must not signal pids
    // that may already be reaped.
    let cancel = Arc::new(AtomicBool::new(false));
    let mut injector: Option<(u64, std::thread::JoinHandle<anyhow::Result<()>>)> = None;
    let mut hook = |k: u64, release: Instant, pids: &NodePids| -> anyhow::Result<bool> {
        if let Some((kf, _)) = &injector {
            return Ok(k < kf + MP_POST_FAULT_CYCLES);
        }
        if k < earliest {
            return Ok(true);
        }
        let moving = last_pair(&log, nodes).is_some_and(|v| v.iter().all(|x| x.is_some_and(|t| t != 0)));
        if moving || k >= earliest + MAX_WAIT_CYCLES {
            // At the seeded phase within cycle k, from a thread: the launcher goes on ticking.
            let (pids, when, cancel) = (*pids, Arc::clone(&when), Arc::clone(&cancel));
            let at = release + phase;
            let handle = std::thread::spawn(move || {
                sleep_until(at);
                if cancel.load(Ordering::SeqCst) {
                    return Ok(());
                }
                let t = wall();
                fault.inject(&pids)?;
                *when.lock().map_err(|_| anyhow::anyhow!("poisoned"))? = Some(t);
                Ok(())
            });
            injector = Some((k, handle));
        }
        Ok(true)
    };
    let report = run_multiprocess_with(&cfg, &mut hook, None);
    cancel.store(true, Ordering::SeqCst);
    let fault_cycle = match injector {
        Some((k, h)) => {
            h.join().map_err(|_| anyhow::anyhow!("the injector thread panicked"))??;
            Some(k)
        }
        None => None,
    };
    let report = report?;
    let t_fault = when.lock().map_err(|_| anyhow::anyhow!("poisoned"))?.unwrap_or(Duration::MAX);
    let text = std::fs::read_to_string(&log).with_context(|| format!("reading {}", log.display()))?;
    let targets = rpdo_targets(&text, nodes)?;
    let zero = |v: &[Option<i32>; 2]| v.iter().all(|x| *x == Some(0));
    let moving_before = targets
        .iter()
        .rev()
        .find(|(t, _)| *t < t_fault)
        .is_some_and(|(_, v)| v.iter().all(|x| x.is_some_and(|t| t != 0)));
    let mut stop = None;
    for (t, v) in targets.iter().rev() {
        if *t < t_fault || !zero(v) {
            break;
        }
        stop = Some(*t);
    }
    Ok(MpFaultRun {
        fault,
        seed,
        fault_cycle,
        phase_ms: phase.as_secs_f64() * 1e3,
        moving_before,
        stop_ms: stop.map(|t| (t - t_fault).as_secs_f64() * 1e3),
        ended_at_zero: targets.last().is_some_and(|(_, v)| zero(v)),
        pairs_after: targets.iter().filter(|(t, _)| *t >= t_fault).count(),
        incomplete_cycles: report.incomplete_cycles,
        dead_nodes_cleaned: report.dead_nodes_cleaned,
        leftover_nodes: report.leftover_nodes,
        interrupted: report.interrupted,
    })
}

/// A temporary directory for the bench's policy file and candump logs, removed when dropped.
#[derive(Debug)]
pub struct BenchDir(pub PathBuf);

impl BenchDir {
    /// Creates `sang-faults-mp-<pid>` under the temporary directory.
    pub fn new() -> anyhow::Result<Self> {
        let d = std::env::temp_dir().join(format!("sang-faults-mp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        Ok(Self(d))
    }
}

impl Drop for BenchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Files under the iceoryx2 shared-memory and state directories (`/dev/shm/iox2_*`,
/// `/tmp/iceoryx2`), counted before and after the bench: a rough machine-wide check (other
/// processes' iceoryx2 files count too); the per-run node check is the exact one.
pub fn iceoryx2_files() -> usize {
    let shm = std::fs::read_dir("/dev/shm")
        .map(|d| d.flatten().filter(|e| e.file_name().to_string_lossy().starts_with("iox2_")).count())
        .unwrap_or(0);
    fn count(p: &Path) -> usize {
        std::fs::read_dir(p)
            .map(|d| d.flatten().map(|e| if e.path().is_dir() { count(&e.path()) } else { 1 }).sum())
            .unwrap_or(0)
    }
    shm + count(Path::new("/tmp/iceoryx2"))
}
