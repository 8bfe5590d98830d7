//! The whole onboard cycle wired as one [`Pipeline`] for the lockstep executor, shared by `sang run`,
//! `sang replay` and `sang bench latency`:
//!
//! ```text
//! 0 sim | replay  -> scan, depth (camera people) or people (ground truth)
//! 7 people        -> people (from depth and scan; camera people only)
//! 1 groups        -> groups                          5 base (CAN master + 2 simulated drives) -> base state
//!                                                      ^ safe command      |
//! 2 observe       -> observation (uses base state k-1) |                   | wheel travel -> 0 sim (k+1)
//! 3 policy        -> command                           |                   v
//! 4 safety        -> safe command ---------------------+
//! 6 watchdog      -> watchdog status (runs after safety, before base; tripped means the base
//!                    commands zero)
//! ```
//!
//! [`Stack`] owns the stages and the messages between them; nothing in a cycle allocates (the
//! simulator's ORCA solver and tract's tensors in the people stage aside, see `sang_drivers::sim`
//! and `sang_perception::people::onnx`). In replay the source is the recording's scan and depth
//! image (or its ground-truth people), everything downstream runs again and must give the same bytes.
//!
//! The people come from one of two places ([`PeopleSource`]): the people stage, which detects them
//! in the simulated depth camera's image and the LiDAR scan (the default), or the simulator's ground
//! truth (flagged as such in every message).

pub mod faults;
pub mod foxglove;
pub mod replay;
pub mod report;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context};
use sang_drivers::can::master::{STOP_BUS_OFF, STOP_DRIVE_FAULT, STOP_HEARTBEAT_LOST};
use sang_drivers::can::BaseConfig;
use sang_drivers::sensors::DepthCameraConfig;
use sang_drivers::sim::{
    action_table, CrowdSource, Env, EnvConfig, PolicyKind, RobotLimits, RobotState, RouteConfig, World,
    WorldConfig, HUMAN_RADIUS_M, N_ACTIONS,
};
use sang_drivers::stage::{
    BaseInput, ObserveConfig, ObserveInput, ObserveStage, SimBase, SimBaseOutput, SimOutput, SimSource,
};
use sang_perception::ahc::AhcConfig;
use sang_perception::people::geometric::LegDetectorConfig;
use sang_perception::people::onnx::{OrientationEstimator, PersonDetector};
use sang_perception::people::stage::{PeopleInput, PeopleStage};
use sang_perception::stage::{GroupDetector, GroupsStage};
use sang_planner::policy::PolicyNet;
use sang_planner::safety::{RobotSafetySpec, SafetyConfig, SafetyGovernor};
use sang_planner::stage::{PolicyInput, PolicyStage, SafetyInput, SafetyStage};
use sang_runtime::executor::{CycleCtx, ExecutorConfig, Pipeline, StageSpec};
use sang_runtime::message::{
    status, Groups, Header, Observation, People, SafeCommand, Stamped, VelocityCommand, WatchdogStatus,
    CYCLE_NS,
};
use sang_runtime::topics::{self, idx};
use sang_runtime::watchdog::{StageHealth, Watchdog, WatchdogConfig, WatchdogInput};

pub use replay::ReplaySource;

/// Where `sang run` looks for the SANG policy when `--policy` is not given (resolved at compile time).
pub const DEFAULT_POLICY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/sang-synthetic.safetensors");

/// Stage indices in [`Stack`] (and in [`stage_specs`]).
pub mod stage_idx {
    /// Simulator or replay source.
    pub const SOURCE: usize = 0;
    /// Groups.
    pub const GROUPS: usize = 1;
    /// Observation.
    pub const OBSERVE: usize = 2;
    /// Policy.
    pub const POLICY: usize = 3;
    /// Safety governor.
    pub const SAFETY: usize = 4;
    /// Base (CAN).
    pub const BASE: usize = 5;
    /// Watchdog (run after safety, before base; numbered after the first six so they keep their
    /// indices).
    pub const WATCHDOG: usize = 6;
    /// People from depth and scan (run after the source; numbered last, as the watchdog).
    pub const PEOPLE: usize = 7;
}

/// Number of stages of a [`Stack`].
pub const N_STAGES: usize = 8;
/// Stages the watchdog watches by their health: indices 0..6, every stage but itself and the people
/// stage. A dead or hung people stage shows as stale people, which the watchdog checks as an input
/// (and with ground-truth people the stage does not run at all).
const WATCHED: usize = 6;

const MS: u64 = 1_000_000;

/// Deadline of the source stage without a simulated camera.
const SOURCE_BUDGET_NS: u64 = 20 * MS;
/// Deadline of a cycle without a simulated camera: half the period, leaving the rest for transport
/// and recording. Also the deadline of a lockstep cycle's onboard part (the simulator left out).
pub const CYCLE_BUDGET_NS: u64 = 50 * MS;
/// What rendering the simulated 640x480 depth image adds to the source stage's deadline, and so to
/// the cycle's: about 40 ms a frame on this machine when idle. A real camera hands its frame over;
/// this is the simulator's cost, not onboard work, so it widens the deadlines rather than counting
/// as misses of the onboard stages.
const SIM_CAMERA_NS: u64 = 45 * MS;

/// Per-stage deadlines of the 100 ms cycle (`source` is `sim` or `replay`; a live run with camera
/// people renders the depth image in the source).
pub fn stage_specs(source: &'static str, people: PeopleSource) -> [StageSpec; N_STAGES] {
    let render = if source == "sim" && people == PeopleSource::Camera { SIM_CAMERA_NS } else { 0 };
    [
        StageSpec { name: source, budget_ns: SOURCE_BUDGET_NS + render },
        StageSpec { name: "groups", budget_ns: 10 * MS },
        // A replan of the route (every tenth cycle) is at most three passes over its grid (the plan
        // and, where no way keeps the governed clearance, the widest-way pass and the fallback's
        // search): 2-3 ms each over the largest simulated halls on this machine, 7.1 ms at most
        // measured in `sang run` on a loaded machine.
        StageSpec { name: "observe", budget_ns: 10 * MS },
        StageSpec { name: "policy", budget_ns: 10 * MS },
        StageSpec { name: "safety", budget_ns: 2 * MS },
        StageSpec { name: "base", budget_ns: 5 * MS },
        StageSpec { name: "watchdog", budget_ns: MS },
        StageSpec { name: "people", budget_ns: 30 * MS },
    ]
}

/// The executor configuration for `specs`: every topic, the cycle deadline (widened by whatever the
/// source's deadline has for rendering, see [`stage_specs`]), 10 Hz.
pub fn executor_config(specs: &[StageSpec]) -> ExecutorConfig<'_> {
    let render = specs.first().map_or(0, |s| s.budget_ns.saturating_sub(SOURCE_BUDGET_NS));
    ExecutorConfig {
        stages: specs,
        topics: &topics::ALL,
        cycle_budget_ns: CYCLE_BUDGET_NS + render,
        period_ns: CYCLE_NS,
    }
}

/// Where a run's people come from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum PeopleSource {
    /// The people stage: the shipped detector and orientation networks on the simulated depth
    /// camera, LiDAR legs outside the camera's view.
    #[default]
    Camera,
    /// The simulator's ground truth (every person, exact; flagged GROUND_TRUTH).
    GroundTruth,
}

impl PeopleSource {
    /// Name in recordings and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::GroundTruth => "ground-truth",
        }
    }
    /// Parses [`PeopleSource::name`].
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        Ok(match s {
            "camera" => Self::Camera,
            "ground-truth" => Self::GroundTruth,
            _ => bail!("unknown people source {s:?} (camera, ground-truth)"),
        })
    }
    /// The topics the source stage produces (what replay feeds back in).
    pub fn input_topics(self) -> &'static [usize] {
        match self {
            Self::Camera => &[idx::SCAN, idx::DEPTH, idx::EPISODE],
            Self::GroundTruth => &[idx::SCAN, idx::PEOPLE, idx::EPISODE],
        }
    }
    /// Every topic a [`Stack`] publishes, in publish order (a cycle is complete when all are there).
    pub fn publish_order(self) -> &'static [usize] {
        match self {
            Self::Camera => &CAMERA_PUBLISH_ORDER,
            Self::GroundTruth => &PUBLISH_ORDER,
        }
    }
}

/// The people stage with the shipped networks and the default camera and LiDAR leg detector.
pub fn people_stage() -> anyhow::Result<PeopleStage> {
    use crate::detect::{SHIPPED_DETECTOR, SHIPPED_ORIENTATION};
    let detector = PersonDetector::from_bytes(SHIPPED_DETECTOR).context("loading the shipped detector")?;
    let orientation = OrientationEstimator::from_bytes(SHIPPED_ORIENTATION)
        .context("loading the shipped orientation network")?;
    Ok(PeopleStage::new(
        DepthCameraConfig::default().camera,
        detector,
        orientation,
        LegDetectorConfig::default(),
    ))
}

/// Seed of the simulated camera's noise in an episode seeded `seed`.
fn camera_seed(seed: u64) -> u64 {
    seed ^ 0xca3e_5eed
}

/// The group detector of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GroupsMethod {
    /// Agglomerative clustering (tuned configuration).
    Ahc,
    /// The shipped GROWL (one member).
    Growl,
    /// The shipped iGROWL (5-member ensemble).
    Igrowl,
}

impl GroupsMethod {
    /// Name in recordings and reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ahc => "ahc",
            Self::Growl => "growl",
            Self::Igrowl => "igrowl",
        }
    }
    /// Parses [`GroupsMethod::name`].
    pub fn parse(s: &str) -> anyhow::Result<Self> {
        Ok(match s {
            "ahc" => Self::Ahc,
            "growl" => Self::Growl,
            "igrowl" => Self::Igrowl,
            _ => bail!("unknown groups method {s:?} (ahc, growl, igrowl)"),
        })
    }
    fn detector(self) -> anyhow::Result<GroupDetector> {
        Ok(match self {
            Self::Ahc => GroupDetector::ahc(AhcConfig::default()).context("AHC configuration")?,
            Self::Growl => GroupDetector::growl(&crate::detect::shipped_growl(false)?),
            Self::Igrowl => GroupDetector::growl(&crate::detect::shipped_growl(true)?),
        })
    }
}

/// A built-in scenario: a hall around a synthetic reception crowd.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    /// Name (`--scenario`).
    pub name: &'static str,
    /// How the hall is built around the crowd.
    pub world: WorldConfig,
    /// Seed of the crowd generator (the episode seed picks the scene).
    pub generator_seed: u64,
}

/// The scenarios `sang run --scenario` knows.
pub const SCENARIOS: [Scenario; 2] = [
    Scenario { name: "synthetic", world: WorldConfig::ps(), generator_seed: 2023 },
    Scenario { name: "synthetic-cpp", world: WorldConfig::cpp(), generator_seed: 2023 },
];

/// The scenario `name`.
pub fn scenario(name: &str) -> anyhow::Result<Scenario> {
    SCENARIOS.iter().copied().find(|s| s.name == name).with_context(|| {
        let names: Vec<_> = SCENARIOS.iter().map(|s| s.name).collect();
        format!("unknown scenario {name:?}; built in: {}", names.join(", "))
    })
}

/// A loaded policy and where it came from.
#[derive(Debug, Clone)]
pub struct LoadedPolicy {
    /// The network.
    pub net: PolicyNet,
    /// The file it was read from.
    pub path: PathBuf,
    /// FNV-1a of the file's bytes (recorded, checked on replay).
    pub fnv: u64,
}

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Reads the policy at `path` (safetensors written by `sang train policy`).
pub fn load_policy(path: &Path) -> anyhow::Result<LoadedPolicy> {
    if !path.exists() {
        bail!(
            "SANG policy {} not found: the trained policy ships as models/sang-synthetic.safetensors once \
             the A2C trainer lands; until then pass --policy FILE (a file written by `sang train policy`)",
            path.display()
        );
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading policy {}", path.display()))?;
    let net = PolicyNet::from_safetensors_bytes(&bytes)
        .with_context(|| format!("loading policy {}", path.display()))?;
    Ok(LoadedPolicy { net, path: path.to_path_buf(), fnv: fnv1a(&bytes) })
}

/// The policy kind a network is for: SANG reads four ray channels (with group labels), Do et al. three.
pub fn policy_kind(net: &PolicyNet) -> PolicyKind {
    if net.arch().channels == 4 {
        PolicyKind::Sang
    } else {
        PolicyKind::Do2019
    }
}

/// The governor for `kind`'s robot: [`SafetyConfig::for_robot`] on the simulated robot
/// ([`RobotSafetySpec::SIMULATED`]) with `kind`'s footprint and turn limits and the governor's
/// own cap of 1 m/s forward. `v_min = 0`: the simulated LiDAR covers the 240 degrees in front and
/// the field only the path ahead, so nothing watches behind the robot and a reverse command
/// (SANG's action 13) becomes a stop rather than a blind drive into whatever is there (with
/// reverse allowed, an untrained policy backed into the hall's wall within seconds). The robot is
/// round, so a blocked arc stops its forward motion but lets it turn on the spot: with both
/// stopped, a policy that kept asking to drive on stood still until the episode's time limit.
/// The policy stage is shielded with this configuration (it picks an arc the field leaves open).
pub fn safety_config(kind: PolicyKind) -> SafetyConfig {
    let l = RobotLimits::of(kind);
    SafetyConfig::for_robot(&RobotSafetySpec {
        v_max: l.v_max.min(1.0),
        w_max: l.w_max,
        footprint_radius_m: l.radius,
        ..RobotSafetySpec::SIMULATED
    })
}

/// The centre distance from everyone that a governed robot must keep to pass a standing person:
/// the governor's field radius (footprint plus margin, [`safety_config`]) plus a body's radius.
/// The governor never moves the footprint within its margin of a return it sees, so a gap
/// narrower than this cannot be crossed under the governor unless people step aside.
pub fn governed_clearance_m(kind: PolicyKind) -> f32 {
    safety_config(kind).field_radius() + HUMAN_RADIUS_M
}

/// The route the governed stack heads along ([`sang_drivers::sim::route`]): the shortest way to
/// the goal that keeps [`governed_clearance_m`] from everyone, so that what the policy is steered
/// through is what the governor lets it pass.
pub fn governed_route(kind: PolicyKind) -> RouteConfig {
    RouteConfig::governed(governed_clearance_m(kind), RobotLimits::of(kind).radius)
}

/// The `(v, w)` of each of `kind`'s 14 actions, as the planner's stages and shields take them.
pub fn actions_of(kind: PolicyKind) -> [(f32, f32); N_ACTIONS] {
    let t = action_table(kind);
    core::array::from_fn(|i| (t[i].v, t[i].w))
}

/// What a run (or its replay) was configured with; written into the recording as metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// Scenario name.
    pub scenario: String,
    /// Episode seed.
    pub seed: u64,
    /// Group detector.
    pub groups: GroupsMethod,
    /// Where the people come from.
    pub people: PeopleSource,
    /// Policy file.
    pub policy_path: PathBuf,
    /// FNV-1a of the policy file.
    pub policy_fnv: u64,
    /// The observation stage's map, goal and start pose.
    pub observe: ObserveConfig,
    /// Boot cycles the base took before the mission's cycle 0 ([`SimBase::boot`]; `None` in
    /// recordings made before the boot phase). A replay boots again and must take as many.
    pub base_boot_cycles: Option<u64>,
}

/// Metadata record name of a run.
pub const RUN_METADATA: &str = "sang.run";

/// Metadata key of the checksum over the other keys of [`RunInfo::to_metadata`].
const CHECKSUM_KEY: &str = "fnv1a";

/// FNV-1a over `key=value` lines in key order.
fn metadata_checksum(m: &std::collections::BTreeMap<String, String>) -> String {
    let text: String = m.iter().map(|(k, v)| format!("{k}={v}\n")).collect();
    format!("{:016x}", fnv1a(text.as_bytes()))
}

fn bits(v: f32) -> String {
    format!("{:08x}", v.to_bits())
}

fn unbits(m: &std::collections::BTreeMap<String, String>, key: &str) -> anyhow::Result<f32> {
    let s = m.get(key).with_context(|| format!("recording metadata has no `{key}`"))?;
    let b = u32::from_str_radix(s, 16)
        .with_context(|| format!("metadata `{key}` = {s:?} is not hex f32 bits"))?;
    Ok(f32::from_bits(b))
}

impl RunInfo {
    /// As metadata key-value pairs (floats as their exact bits, so replay rebuilds the same stage).
    pub fn to_metadata(&self) -> std::collections::BTreeMap<String, String> {
        let o = &self.observe;
        let w = &o.world;
        let mut m = std::collections::BTreeMap::new();
        let mut put = |k: &str, v: String| {
            m.insert(k.to_owned(), v);
        };
        put("format", "sang-run-v1".into());
        put("scenario", self.scenario.clone());
        put("seed", self.seed.to_string());
        put("groups", self.groups.name().into());
        put("people", self.people.name().into());
        put("policy_path", self.policy_path.display().to_string());
        put("policy_fnv", format!("{:016x}", self.policy_fnv));
        put("labels", o.labels.to_string());
        if let Some(b) = self.base_boot_cycles {
            put("base_boot_cycles", b.to_string());
        }
        if let Some(r) = &o.route {
            put("route_clearance_m", bits(r.clearance_m));
            put("route_robot_radius_m", bits(r.robot_radius_m));
            put("route_lookahead_m", bits(r.lookahead_m));
            put("route_replan_steps", r.replan_steps.to_string());
            put("route_cell_m", bits(r.cell_m));
            put("route_comfort_m", bits(r.comfort_m));
            put("route_comfort_steps", bits(r.comfort_steps));
            put("route_fallback_step_m", bits(r.fallback_step_m));
            put("route_fallback_min_m", bits(r.fallback_min_m));
        }
        for (k, v) in [
            ("world_x_min", w.x_min),
            ("world_y_min", w.y_min),
            ("world_x_max", w.x_max),
            ("world_y_max", w.y_max),
            ("crowd_x_min", w.crowd[0]),
            ("crowd_y_min", w.crowd[1]),
            ("crowd_x_max", w.crowd[2]),
            ("crowd_y_max", w.crowd[3]),
            ("goal_x", o.goal[0]),
            ("goal_y", o.goal[1]),
            ("start_x", o.start.x),
            ("start_y", o.start.y),
            ("start_theta", o.start.theta),
        ] {
            put(k, bits(v));
        }
        let sum = metadata_checksum(&m);
        m.insert(CHECKSUM_KEY.to_owned(), sum);
        m
    }

    /// Reads [`RunInfo::to_metadata`] back.
    pub fn from_metadata(m: &std::collections::BTreeMap<String, String>) -> anyhow::Result<Self> {
        let get = |k: &str| m.get(k).with_context(|| format!("recording metadata has no `{k}`"));
        // Metadata records sit outside the recording's CRC-checked chunks; recordings made before
        // the checksum existed have none and are read as they are.
        if let Some(sum) = m.get(CHECKSUM_KEY) {
            let mut rest = m.clone();
            rest.remove(CHECKSUM_KEY);
            if *sum != metadata_checksum(&rest) {
                bail!("the recording's `{RUN_METADATA}` metadata is corrupt (its checksum does not match)");
            }
        }
        if get("format")? != "sang-run-v1" {
            bail!("recording metadata format {:?} is not sang-run-v1", get("format")?);
        }
        let f = |k: &str| unbits(m, k);
        // A key that older recordings lack: `absent` where they have none.
        let f_or = |k: &str, absent: f32| if m.contains_key(k) { f(k) } else { Ok(absent) };
        let world = World::new(
            f("world_x_min")?,
            f("world_y_min")?,
            f("world_x_max")?,
            f("world_y_max")?,
            [f("crowd_x_min")?, f("crowd_y_min")?, f("crowd_x_max")?, f("crowd_y_max")?],
        );
        let mut start = RobotState::new(f("start_x")?, f("start_y")?, 0.0);
        // Bit-exact: the recorded theta was already wrapped.
        start.theta = f("start_theta")?;
        Ok(Self {
            scenario: get("scenario")?.clone(),
            seed: get("seed")?.parse().context("metadata `seed`")?,
            groups: GroupsMethod::parse(get("groups")?)?,
            // Recordings made before the people stage existed had ground-truth people.
            people: m.get("people").map_or(Ok(PeopleSource::GroundTruth), |s| PeopleSource::parse(s))?,
            policy_path: PathBuf::from(get("policy_path")?),
            policy_fnv: u64::from_str_radix(get("policy_fnv")?, 16).context("metadata `policy_fnv`")?,
            observe: ObserveConfig {
                world,
                goal: [f("goal_x")?, f("goal_y")?],
                start,
                labels: get("labels")? == "true",
                // Recordings made before route guidance steered towards the goal.
                route: match m.get("route_clearance_m") {
                    None => None,
                    Some(_) => Some(RouteConfig {
                        clearance_m: f("route_clearance_m")?,
                        robot_radius_m: f("route_robot_radius_m")?,
                        lookahead_m: f("route_lookahead_m")?,
                        replan_steps: get("route_replan_steps")?
                            .parse()
                            .context("metadata `route_replan_steps`")?,
                        cell_m: f("route_cell_m")?,
                        comfort_m: f("route_comfort_m")?,
                        comfort_steps: f("route_comfort_steps")?,
                        // Recordings made before the fallback headed for the goal where no way
                        // kept the clearance.
                        fallback_step_m: f_or("route_fallback_step_m", 0.0)?,
                        fallback_min_m: f_or("route_fallback_min_m", 0.0)?,
                    }),
                },
            },
            base_boot_cycles: match m.get("base_boot_cycles") {
                None => None,
                Some(s) => Some(s.parse().context("metadata `base_boot_cycles`")?),
            },
        })
    }
}

/// The source stage of a [`Stack`].
#[derive(Debug)]
pub enum Source {
    /// The simulator.
    Sim(Box<SimSource>),
    /// A recording's inputs.
    Replay(ReplaySource),
}

/// Faults injected into a [`Stack`] (the fault-injection suite and `sang bench faults`): every field
/// applies from the cycle it is set on, until it is cleared. Deterministic and allocation-free.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Faults {
    /// Stages that no longer run (by [`stage_idx`]): a dead or hung stage; its last output stays.
    pub skip: [bool; N_STAGES],
    /// The sensors deliver nothing: scan, depth image and people go out marked NO_DATA.
    pub sensor_dropout: bool,
    /// The policy's command is replaced by this `(v, w)` (NaN, infinite, out of range).
    pub command: Option<(f32, f32)>,
}

/// The whole cycle: stages and the messages between them.
#[derive(Debug)]
pub struct Stack {
    /// Where scan and people come from.
    pub source: Source,
    people_stage: Option<Box<PeopleStage>>,
    groups: GroupsStage,
    observe: ObserveStage,
    policy: PolicyStage,
    safety: SafetyStage,
    watchdog: Watchdog,
    base: SimBase,
    /// Faults being injected (none unless a fault test sets them).
    pub faults: Faults,
    /// Feed the executor's deadline overruns to the watchdog. Off for lockstep runs on the wall
    /// clock: there simulated time does not pass while a stage computes, so a slow stage is not a
    /// missed deadline, and wall-clock timing would make the recorded watchdog status (and the
    /// digest) depend on machine load. On for fake-clock fault tests (and real-time execution
    /// once its deadlines should stop the robot).
    pub watch_overruns: bool,
    wd_in: WatchdogInput,
    /// The watchdog's status of the last cycle.
    pub wd: Stamped<WatchdogStatus>,
    base_in: BaseInput,
    /// Last cycle each watched stage's output was usable (the multi-process watchdog's view).
    seen_ok: [Option<u64>; WATCHED],
    /// The source's output of the last cycle.
    pub sim: SimOutput,
    /// The people stage's input (this cycle's depth image and scan).
    people_in: Box<PeopleInput>,
    /// The people of the last cycle (the people stage's, or the source's ground truth).
    pub people: Stamped<People>,
    /// Groups of the last cycle.
    pub groups_msg: Stamped<Groups>,
    observe_in: ObserveInput,
    /// Observation of the last cycle.
    pub obs: Stamped<Observation>,
    policy_in: Box<PolicyInput>,
    /// The policy's command of the last cycle.
    pub cmd: Stamped<VelocityCommand>,
    safety_in: SafetyInput,
    /// The governor's command of the last cycle.
    pub safe: Stamped<SafeCommand>,
    /// The base's report of the last cycle.
    pub base_out: SimBaseOutput,
}

impl Stack {
    /// A live run of `scenario` episode `seed` with `policy`, `groups` and people from `people`.
    pub fn simulated(
        scenario: &Scenario,
        seed: u64,
        policy: &LoadedPolicy,
        groups: GroupsMethod,
        people: PeopleSource,
    ) -> anyhow::Result<(Box<Self>, RunInfo)> {
        let kind = policy_kind(&policy.net);
        let mut env = EnvConfig::new(kind, scenario.world);
        env.route = Some(governed_route(kind));
        let mut sim = SimSource::new(env, CrowdSource::synthetic(scenario.generator_seed), seed)
            .with_context(|| format!("building scenario {} episode {seed}", scenario.name))?;
        if people == PeopleSource::Camera {
            sim = sim.with_depth_camera(DepthCameraConfig::default(), camera_seed(seed))?;
        }
        let observe = ObserveConfig {
            world: *sim.env().world(),
            goal: sim.env().goal(),
            start: sim.start(),
            labels: kind.sees_group_labels(),
            route: env.route,
        };
        let info = RunInfo {
            scenario: scenario.name.to_owned(),
            seed,
            groups,
            people,
            policy_path: policy.path.clone(),
            policy_fnv: policy.fnv,
            observe,
            base_boot_cycles: None,
        };
        let stack = Self::build(Source::Sim(Box::new(sim)), &info, policy.net.clone())?;
        let info = RunInfo { base_boot_cycles: Some(stack.base.boot_cycles()), ..info };
        Ok((stack, info))
    }

    /// A replay of a recording made with `info`, feeding `source`.
    pub fn replayed(source: ReplaySource, info: &RunInfo, net: PolicyNet) -> anyhow::Result<Box<Self>> {
        let stack = Self::build(Source::Replay(source), info, net)?;
        if let Some(b) = info.base_boot_cycles.filter(|&b| b != stack.base.boot_cycles()) {
            bail!(
                "the base booted in {} cycles, the recording's in {b}: its base is not this one",
                stack.base.boot_cycles()
            );
        }
        Ok(stack)
    }

    /// The stack with its base booted. The drives boot at power-on and the mission starts when
    /// the base reports ready: the boot phase runs here, before the executor's cycle 0, on the
    /// base's own clock with the world standing still (nothing is published or recorded; the
    /// recording's metadata and `sang run`'s summary say how many cycles it took). A boot that
    /// fails is this error, before any motion. The alternative, boot cycles as the mission's
    /// first cycles, stood every episode still for 2.9 s of its time limit while the crowd moved;
    /// see `sang_drivers::stage::base` for why the boot is not made faster instead.
    fn build(source: Source, info: &RunInfo, net: PolicyNet) -> anyhow::Result<Box<Self>> {
        let kind = policy_kind(&net);
        let safety = safety_config(kind);
        let gov = SafetyGovernor::new(safety).context("safety configuration")?;
        let mut base = SimBase::new(BaseConfig::default(), Duration::from_nanos(CYCLE_NS), 10)
            .context("base configuration")?;
        base.boot().context("booting the base before the mission")?;
        let people_stage = match info.people {
            PeopleSource::Camera => Some(Box::new(people_stage()?)),
            PeopleSource::GroundTruth => None,
        };
        Ok(Box::new(Self {
            source,
            people_stage,
            groups: GroupsStage::new(info.groups.detector()?),
            observe: ObserveStage::new(info.observe).context("the observation stage's route")?,
            policy: PolicyStage::new(net, actions_of(kind)).with_shield(safety),
            safety: SafetyStage::new(gov),
            watchdog: Watchdog::new(WatchdogConfig::default()),
            base,
            faults: Faults::default(),
            watch_overruns: false,
            wd_in: WatchdogInput::default(),
            wd: Stamped::default(),
            base_in: BaseInput::default(),
            seen_ok: [None; WATCHED],
            sim: SimOutput::default(),
            people_in: PeopleInput::boxed(),
            people: Stamped::default(),
            groups_msg: Stamped::default(),
            observe_in: ObserveInput::default(),
            obs: Stamped::default(),
            policy_in: Box::default(),
            cmd: Stamped::default(),
            safety_in: SafetyInput::default(),
            safe: Stamped::default(),
            base_out: SimBaseOutput::default(),
        }))
    }

    /// Name of the source stage (`sim` or `replay`), for [`stage_specs`].
    pub fn source_name(&self) -> &'static str {
        match self.source {
            Source::Sim(_) => "sim",
            Source::Replay(_) => "replay",
        }
    }

    /// The simulated episode's environment (`None` for a replay): ground truth for reports.
    pub fn sim_env(&self) -> Option<&Env> {
        match &self.source {
            Source::Sim(s) => Some(s.env()),
            Source::Replay(_) => None,
        }
    }

    /// The simulated base (driver state, drives).
    pub fn base(&self) -> &SimBase {
        &self.base
    }
    /// The simulated base, for fault injection on its bus and drives and for its candump log.
    pub fn base_mut(&mut self) -> &mut SimBase {
        &mut self.base
    }
    /// The watchdog (latched cause, trips).
    pub fn watchdog(&self) -> &Watchdog {
        &self.watchdog
    }
    /// Clears the latched stops of the watchdog and the base driver once their causes are gone.
    pub fn request_reset(&mut self) {
        self.watchdog.request_reset();
        self.base.driver_mut().request_reset();
    }

    /// Everything but stage health in the watchdog's input for cycle `k`: sensor and people headers,
    /// the drive state the base reported last cycle, and the governor's verdict on this cycle's
    /// command.
    fn fill_watchdog_input(&mut self, k: u64) {
        let i = &mut self.wd_in;
        i.sensor = self.sim.scan.header;
        i.people = self.people.header;
        let stop = self.base_out.state.payload.stop_flags;
        i.drive_heartbeat_lost = stop & STOP_HEARTBEAT_LOST != 0;
        i.drive_fault = stop & STOP_DRIVE_FAULT != 0;
        i.bus_off = stop & STOP_BUS_OFF != 0;
        i.command_rejected = self.safe.header.cycle == k
            && self.safe.payload.flags & sang_planner::safety::FLAG_NON_FINITE != 0;
        i.stage_count = WATCHED;
    }

    /// An injected sensor dropout: scan and people marked NO_DATA.
    fn apply_sensor_dropout(&mut self) {
        if self.faults.sensor_dropout {
            for h in [&mut self.sim.scan.header, &mut self.sim.people.header] {
                h.flags = (h.flags & !status::VALID) | status::NO_DATA;
            }
        }
    }

    /// An injected command replaces the policy's.
    fn apply_command_fault(&mut self) {
        if let Some((v, w)) = self.faults.command {
            self.cmd.payload.v = v;
            self.cmd.payload.w = w;
        }
    }

    /// The headers of the watched stages' outputs (the base's is last cycle's).
    fn output_headers(&self) -> [Header; WATCHED] {
        [
            self.sim.scan.header,
            self.groups_msg.header,
            self.obs.header,
            self.cmd.header,
            self.safe.header,
            self.base_out.state.header,
        ]
    }
    /// The policy stage.
    pub fn policy(&self) -> &PolicyStage {
        &self.policy
    }
    /// The safety stage.
    pub fn safety(&self) -> &SafetyStage {
        &self.safety
    }
    /// The groups stage.
    pub fn groups(&self) -> &GroupsStage {
        &self.groups
    }
    /// The people stage (camera people only).
    pub fn people_stage(&self) -> Option<&PeopleStage> {
        self.people_stage.as_deref()
    }
    /// The deadlines of this stack's stages ([`stage_specs`]).
    pub fn stage_specs(&self) -> [StageSpec; N_STAGES] {
        stage_specs(self.source_name(), self.people_source())
    }
    /// Where the people come from.
    pub fn people_source(&self) -> PeopleSource {
        if self.people_stage.is_some() {
            PeopleSource::Camera
        } else {
            PeopleSource::GroundTruth
        }
    }

    /// The people stage's input for this cycle: the source's scan and depth image (faults applied).
    fn prepare_people_input(&mut self, dropout: bool) {
        self.people_in.scan = self.sim.scan;
        let depth = match &self.source {
            Source::Sim(s) => s.depth(),
            Source::Replay(r) => r.depth(),
        };
        if let Some(d) = depth {
            self.people_in.depth.header = d.header;
            self.people_in.depth.payload = d.payload;
        }
        if dropout {
            let h = &mut self.people_in.depth.header;
            h.flags = (h.flags & !status::VALID) | status::NO_DATA;
        }
    }
}

impl Pipeline for Stack {
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>) {
        use stage_idx::*;
        // Errors are counted by the executor and show as FAULT headers, which the next stage refuses;
        // the safety stage then stops, the watchdog latches a stop, and the base's own timeout is the
        // last line.
        let f = self.faults;
        let motion = self.base_out.motion;
        if !f.skip[SOURCE] {
            let _ = match &mut self.source {
                Source::Sim(s) => ctx.stage(SOURCE, &mut **s, &motion, &mut self.sim),
                Source::Replay(r) => ctx.stage(SOURCE, r, &(), &mut self.sim),
            };
        }
        self.apply_sensor_dropout();
        // A dead stage publishes nothing; its consumers keep its last message, now stale.
        if self.people_stage.is_some() {
            if !f.skip[SOURCE] {
                self.prepare_people_input(f.sensor_dropout);
                ctx.publish(idx::SCAN, &self.sim.scan);
                ctx.publish(idx::DEPTH, &self.people_in.depth);
                ctx.publish(idx::EPISODE, &self.sim.episode);
            }
            if let (false, Some(stage)) = (f.skip[PEOPLE], &mut self.people_stage) {
                let _ = ctx.stage(PEOPLE, &mut **stage, &*self.people_in, &mut self.people);
                ctx.publish(idx::PEOPLE, &self.people);
            }
        } else if !f.skip[SOURCE] {
            self.people = self.sim.people;
            ctx.publish(idx::SCAN, &self.sim.scan);
            ctx.publish(idx::PEOPLE, &self.people);
            ctx.publish(idx::EPISODE, &self.sim.episode);
        }

        if !f.skip[GROUPS] {
            let _ = ctx.stage(GROUPS, &mut self.groups, &self.people, &mut self.groups_msg);
            ctx.publish(idx::GROUPS, &self.groups_msg);
        }

        self.observe_in.people = self.people;
        self.observe_in.groups = self.groups_msg;
        self.observe_in.base = self.base_out.state;
        if !f.skip[OBSERVE] {
            let _ = ctx.stage(OBSERVE, &mut self.observe, &self.observe_in, &mut self.obs);
            ctx.publish(idx::OBSERVATION, &self.obs);
        }

        self.policy_in.obs = self.obs;
        self.policy_in.scan = self.sim.scan;
        if !f.skip[POLICY] {
            let _ = ctx.stage(POLICY, &mut self.policy, &*self.policy_in, &mut self.cmd);
            self.apply_command_fault();
            ctx.publish(idx::CMD_VEL, &self.cmd);
        }

        self.safety_in.cmd = self.cmd;
        self.safety_in.scan = self.sim.scan;
        if !f.skip[SAFETY] {
            let _ = ctx.stage(SAFETY, &mut self.safety, &self.safety_in, &mut self.safe);
            ctx.publish(idx::SAFE_CMD, &self.safe);
        }

        let k = ctx.cycle().k;
        self.fill_watchdog_input(k);
        for i in 0..WATCHED {
            let mut h = ctx.health(i);
            h.overran &= self.watch_overruns;
            self.wd_in.stages[i] = h;
        }
        if !f.skip[WATCHDOG] {
            let _ = ctx.stage(WATCHDOG, &mut self.watchdog, &self.wd_in, &mut self.wd);
            ctx.publish(idx::WATCHDOG, &self.wd);
        }

        self.base_in.safe = self.safe;
        self.base_in.watchdog = self.wd;
        if !f.skip[BASE] {
            let _ = ctx.stage(BASE, &mut self.base, &self.base_in, &mut self.base_out);
            ctx.publish(idx::BASE_STATE, &self.base_out.state);
            ctx.publish(idx::PLANT_MOTION, &self.base_out.motion);
        }
    }
}

/// Every topic a [`Stack`] with ground-truth people publishes, in publish order.
pub const PUBLISH_ORDER: [usize; 10] = [
    idx::SCAN,
    idx::PEOPLE,
    idx::EPISODE,
    idx::GROUPS,
    idx::OBSERVATION,
    idx::CMD_VEL,
    idx::SAFE_CMD,
    idx::WATCHDOG,
    idx::BASE_STATE,
    idx::PLANT_MOTION,
];

/// Every topic a [`Stack`] with camera people publishes, in publish order.
pub const CAMERA_PUBLISH_ORDER: [usize; 11] = [
    idx::SCAN,
    idx::DEPTH,
    idx::EPISODE,
    idx::PEOPLE,
    idx::GROUPS,
    idx::OBSERVATION,
    idx::CMD_VEL,
    idx::SAFE_CMD,
    idx::WATCHDOG,
    idx::BASE_STATE,
    idx::PLANT_MOTION,
];

/// The topics stage `stage` publishes when the run's people come from `people`: the source's depend
/// on it ([`PeopleSource::input_topics`]), the other stages' are [`STAGE_OUTPUTS`].
pub fn stage_outputs(stage: usize, people: PeopleSource) -> &'static [usize] {
    if stage == stage_idx::SOURCE {
        people.input_topics()
    } else {
        STAGE_OUTPUTS[stage]
    }
}

/// The topics each stage publishes (by [`stage_idx`]) with ground-truth people, for running one
/// stage per process (see [`stage_outputs`]).
pub const STAGE_OUTPUTS: [&[usize]; N_STAGES] = [
    &[idx::SCAN, idx::PEOPLE, idx::EPISODE],
    &[idx::GROUPS],
    &[idx::OBSERVATION],
    &[idx::CMD_VEL],
    &[idx::SAFE_CMD],
    &[idx::BASE_STATE, idx::PLANT_MOTION],
    &[idx::WATCHDOG],
    &[idx::PEOPLE],
];

/// The topics each stage reads (by [`stage_idx`]) and whether from the previous cycle.
pub const STAGE_INPUTS: [&[(usize, bool)]; N_STAGES] = [
    &[(idx::PLANT_MOTION, true)],
    &[(idx::PEOPLE, false)],
    &[(idx::PEOPLE, false), (idx::GROUPS, false), (idx::BASE_STATE, true)],
    &[(idx::OBSERVATION, false), (idx::SCAN, false)],
    &[(idx::CMD_VEL, false), (idx::SCAN, false)],
    &[(idx::SAFE_CMD, false), (idx::WATCHDOG, false)],
    &[
        (idx::SCAN, false),
        (idx::PEOPLE, false),
        (idx::GROUPS, false),
        (idx::OBSERVATION, false),
        (idx::CMD_VEL, false),
        (idx::SAFE_CMD, false),
        (idx::BASE_STATE, true),
    ],
    &[(idx::SCAN, false), (idx::DEPTH, false)],
];

impl Stack {
    /// Runs stage `id` alone on the messages in this stack (one stage per process: the node has put
    /// its inputs in place with [`Stack::message_bytes_mut`]).
    ///
    /// The watchdog node has no executor beside it, so it judges stage health from the stages'
    /// outputs: the last cycle each output was usable, and a FAULT header as an error (what the
    /// in-process executor's health says for a stage that completes or fails a cycle).
    pub fn run_stage(
        &mut self,
        id: usize,
        cycle: sang_runtime::stage::Cycle,
    ) -> Result<(), sang_runtime::stage::StageError> {
        use sang_runtime::stage::{Stage, StageError};
        use stage_idx::*;
        match id {
            SOURCE => {
                let motion = self.base_out.motion;
                let r = match &mut self.source {
                    Source::Sim(s) => s.process(cycle, &motion, &mut self.sim),
                    Source::Replay(r) => r.process(cycle, &(), &mut self.sim),
                };
                self.apply_sensor_dropout();
                if self.people_stage.is_some() {
                    self.prepare_people_input(self.faults.sensor_dropout);
                } else {
                    self.people = self.sim.people;
                }
                r
            }
            PEOPLE => match &mut self.people_stage {
                Some(p) => {
                    // The scan came in on its own topic (the depth image went straight to the input).
                    self.people_in.scan = self.sim.scan;
                    p.process(cycle, &self.people_in, &mut self.people)
                }
                None => Err(StageError::Unavailable("no people stage with ground-truth people")),
            },
            GROUPS => self.groups.process(cycle, &self.people, &mut self.groups_msg),
            OBSERVE => {
                self.observe_in.people = self.people;
                self.observe_in.groups = self.groups_msg;
                self.observe_in.base = self.base_out.state;
                self.observe.process(cycle, &self.observe_in, &mut self.obs)
            }
            POLICY => {
                self.policy_in.obs = self.obs;
                self.policy_in.scan = self.sim.scan;
                let r = self.policy.process(cycle, &self.policy_in, &mut self.cmd);
                self.apply_command_fault();
                r
            }
            SAFETY => {
                self.safety_in.cmd = self.cmd;
                self.safety_in.scan = self.sim.scan;
                self.safety.process(cycle, &self.safety_in, &mut self.safe)
            }
            WATCHDOG => {
                self.fill_watchdog_input(cycle.k);
                let headers = self.output_headers();
                for (i, h) in headers.iter().enumerate() {
                    if h.usable() {
                        self.seen_ok[i] = Some(self.seen_ok[i].map_or(h.cycle, |c| c.max(h.cycle)));
                    }
                    // The base's state comes after the watchdog, the others' before it: an output
                    // older than that missed its consumers' input deadline, which is the
                    // multi-process stack's deadline overrun.
                    let due = if i == WATCHED - 1 { cycle.k.saturating_sub(1) } else { cycle.k };
                    self.wd_in.stages[i] = StageHealth {
                        last_cycle: self.seen_ok[i],
                        overran: h.cycle < due,
                        errored: h.has(status::FAULT) && h.cycle + 1 >= cycle.k,
                    };
                }
                self.watchdog.process(cycle, &self.wd_in, &mut self.wd)
            }
            BASE => {
                self.base_in.safe = self.safe;
                self.base_in.watchdog = self.wd;
                self.base.process(cycle, &self.base_in, &mut self.base_out)
            }
            _ => Err(StageError::BadInput("no such stage")),
        }
    }

    /// The bytes of the message on topic `t` (an index into [`topics::ALL`]) held by this stack.
    pub fn message_bytes(&self, t: usize) -> Option<&[u8]> {
        Some(match t {
            idx::SCAN => self.sim.scan.as_bytes(),
            idx::DEPTH => self.people_in.depth.as_bytes(),
            idx::PEOPLE => self.people.as_bytes(),
            idx::EPISODE => self.sim.episode.as_bytes(),
            idx::GROUPS => self.groups_msg.as_bytes(),
            idx::OBSERVATION => self.obs.as_bytes(),
            idx::CMD_VEL => self.cmd.as_bytes(),
            idx::SAFE_CMD => self.safe.as_bytes(),
            idx::WATCHDOG => self.wd.as_bytes(),
            idx::BASE_STATE => self.base_out.state.as_bytes(),
            idx::PLANT_MOTION => self.base_out.motion.as_bytes(),
            _ => return None,
        })
    }

    /// Overwrites the message on topic `t` with `bytes` (exactly its size).
    pub fn set_message_bytes(
        &mut self,
        t: usize,
        bytes: &[u8],
    ) -> Result<(), sang_runtime::message::SizeMismatch> {
        match t {
            idx::SCAN => self.sim.scan.copy_from_bytes(bytes),
            idx::DEPTH => self.people_in.depth.copy_from_bytes(bytes),
            idx::PEOPLE => self.people.copy_from_bytes(bytes),
            idx::EPISODE => self.sim.episode.copy_from_bytes(bytes),
            idx::GROUPS => self.groups_msg.copy_from_bytes(bytes),
            idx::OBSERVATION => self.obs.copy_from_bytes(bytes),
            idx::CMD_VEL => self.cmd.copy_from_bytes(bytes),
            idx::SAFE_CMD => self.safe.copy_from_bytes(bytes),
            idx::WATCHDOG => self.wd.copy_from_bytes(bytes),
            idx::BASE_STATE => self.base_out.state.copy_from_bytes(bytes),
            idx::PLANT_MOTION => self.base_out.motion.copy_from_bytes(bytes),
            _ => Err(sang_runtime::message::SizeMismatch { expected: 0, got: bytes.len() }),
        }
    }
}
