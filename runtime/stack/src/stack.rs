//! The whole onboard cycle wired as one [`Stack`] for the lockstep executor, shared by `sang run`,
//! `sang replay`, `sang bench latency` and `sang-robot`: the stages of [`crate::graph::CYCLE`], run in
//! its order on [`Messages`], each stage's outputs published as it completes.
//!
//! Nothing in a cycle allocates (the simulator's ORCA solver and tract's tensors in the people
//! stage aside, see `sang_drivers::sim` and `sang_perception::people::onnx`). In replay the source
//! is the recording's scan and depth image (or its ground-truth people), everything downstream runs
//! again and must give the same bytes.
//!
//! The people come from one of two places ([`PeopleSource`]): the people stage, which detects them
//! in the simulated depth camera's image and the LiDAR scan (the default), or the simulator's ground
//! truth (flagged as such in every message).

use std::time::Duration;

use anyhow::{bail, Context};
use sang_drivers::sensors::DepthCameraConfig;
use sang_drivers::sim::{CrowdSource, Env, EnvConfig};
use sang_drivers::stage::{SimBase, SimSource};
use sang_perception::people::stage::PeopleStage;
use sang_perception::stage::GroupsStage;
use sang_planner::observe::{ObserveConfig, ObserveStage};
use sang_planner::policy::PolicyNet;
use sang_planner::robot::PolicyKind;
use sang_planner::safety::SafetyGovernor;
use sang_planner::stage::{PolicyStage, SafetyStage};
use sang_runtime::executor::{CycleCtx, ExecutorConfig, Pipeline, StageSpec};
use sang_runtime::message::{DepthImage, Stamped, CYCLE_NS};
use sang_runtime::stage::Lifecycle;
use sang_runtime::topics;
use sang_runtime::watchdog::{Watchdog, WatchdogConfig};

use crate::base::{RobotBase, RobotBus};
use crate::config::{BaseBus, RobotConfig};
use crate::graph::{self, stage, stage_specs, PeopleSource, CYCLE_BUDGET_NS, N_STAGES, SOURCE_BUDGET_NS};
use crate::messages::{Messages, StageMut};
use crate::replay::ReplaySource;
use crate::robot::{
    actions_of, camera_seed, governed_route, people_stage_with, policy_kind, safety_config, LoadedPolicy,
    Scenario,
};
use crate::run_info::RunInfo;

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

/// The source stage of a [`Stack`].
#[derive(Debug)]
pub enum Source {
    /// The simulator.
    Sim(Box<SimSource>),
    /// A recording's inputs.
    Replay(ReplaySource),
}

impl Source {
    /// The depth image of the last cycle (camera people).
    pub fn depth(&self) -> Option<&Stamped<DepthImage>> {
        match self {
            Self::Sim(s) => s.depth(),
            Self::Replay(r) => r.depth(),
        }
    }
    /// Name of the source stage (`sim` or `replay`), for [`stage_specs`].
    pub fn name(&self) -> &'static str {
        match self {
            Self::Sim(_) => "sim",
            Self::Replay(_) => "replay",
        }
    }
    /// The source stage's lifecycle, whichever it is.
    pub fn lifecycle(&mut self) -> &mut dyn Lifecycle {
        match self {
            Self::Sim(s) => &mut **s,
            Self::Replay(r) => r,
        }
    }
}

/// The simulated source of `scenario` episode `seed` for `kind`'s robot, and the observation
/// stage's configuration of that episode. `camera`: render the depth camera (for camera people).
pub fn simulated_source(
    scenario: &Scenario,
    seed: u64,
    kind: PolicyKind,
    camera: bool,
) -> anyhow::Result<(SimSource, ObserveConfig)> {
    let mut env = EnvConfig::new(kind, scenario.world);
    env.route = Some(governed_route(kind));
    let mut sim = SimSource::new(env, CrowdSource::synthetic(scenario.generator_seed), seed)
        .with_context(|| format!("building scenario {} episode {seed}", scenario.name))?;
    if camera {
        sim = sim.with_depth_camera(DepthCameraConfig::default(), camera_seed(seed))?;
    }
    let observe = ObserveConfig {
        map: sim.env().world().map(),
        goal: sim.env().goal(),
        start: sim.start(),
        labels: kind.sees_group_labels(),
        route: env.route,
    };
    Ok((sim, observe))
}

/// What a live run of `scenario` episode `seed` is configured with (the boot cycles left for the
/// base to say), and its simulated source (rendering the camera only if `camera` and the run has
/// camera people).
pub fn simulated_run(
    scenario: &Scenario,
    seed: u64,
    policy: &LoadedPolicy,
    groups: crate::robot::GroupsMethod,
    people: PeopleSource,
    camera: bool,
) -> anyhow::Result<(RunInfo, SimSource)> {
    let kind = policy_kind(&policy.net);
    let (sim, observe) = simulated_source(scenario, seed, kind, camera && people == PeopleSource::Camera)?;
    let info = RunInfo {
        scenario: scenario.name.to_owned(),
        seed,
        groups,
        people,
        policy_path: policy.path.clone(),
        policy_fnv: policy.fnv,
        observe,
        crowd: sim.env().world().crowd,
        base_boot_cycles: None,
    };
    Ok((info, sim))
}

/// The simulated base, booted. The drives boot at power-on and the mission starts when the base
/// reports ready: the boot phase runs here, before the executor's cycle 0, on the base's own clock
/// with the world standing still (nothing is published or recorded; the recording's metadata and
/// `sang run`'s summary say how many cycles it took). A boot that fails is this error, before any
/// motion. The alternative, boot cycles as the mission's first cycles, stood every episode still
/// for 2.9 s of its time limit while the crowd moved; see `sang_drivers::stage::base` for why the
/// boot is not made faster instead.
pub fn booted_base() -> anyhow::Result<SimBase> {
    booted_sim_base(&RobotConfig::default())
}

/// [`booted_base`] with `robot`'s base configuration and DCFs.
pub fn booted_sim_base(robot: &RobotConfig) -> anyhow::Result<SimBase> {
    let driver = robot.base_driver()?;
    let mut base = SimBase::with_driver(driver, Duration::from_nanos(CYCLE_NS), 10);
    base.boot().context("booting the base before the mission")?;
    Ok(base)
}

/// The base `robot.bus` names, booted: the simulated one ([`booted_sim_base`]), or the master on a
/// SocketCAN interface, booted in real time ([`crate::base::boot_in_real_time`]). The shared-memory
/// bus (`ipc`) has its drives in a node of the multi-process run, which boots it there.
pub fn booted_robot_base(robot: &RobotConfig) -> anyhow::Result<RobotBase> {
    match &robot.bus {
        BaseBus::Sim => Ok(RobotBase::Sim(Box::new(booted_sim_base(robot)?))),
        BaseBus::Ipc => {
            bail!("base.bus = \"ipc\": the simulated drives run as a node of the multi-process run (--multiprocess)")
        }
        bus @ BaseBus::SocketCan(_) => {
            let mut m = crate::base::master_on(robot.base_driver()?, RobotBus::open(bus, "")?);
            crate::base::boot_in_real_time(&mut m)?;
            Ok(RobotBase::Master(Box::new(m)))
        }
    }
}

/// The policy stage of `net`, shielded with its robot's governor configuration.
pub fn policy_stage(net: PolicyNet) -> PolicyStage {
    let kind = policy_kind(&net);
    PolicyStage::new(net, actions_of(kind)).with_shield(safety_config(kind))
}

/// The safety stage of `kind`'s robot.
pub fn safety_stage(kind: PolicyKind) -> anyhow::Result<SafetyStage> {
    Ok(SafetyStage::new(SafetyGovernor::new(safety_config(kind)).context("safety configuration")?))
}

/// The watchdog stage.
pub fn watchdog_stage() -> Watchdog {
    Watchdog::new(WatchdogConfig::default())
}

/// The observation stage of a run configured with `info`.
pub fn observe_stage(info: &RunInfo) -> anyhow::Result<ObserveStage> {
    ObserveStage::new(info.observe).context("the observation stage's route")
}

/// The groups stage of a run configured with `info`.
pub fn groups_stage(info: &RunInfo) -> anyhow::Result<GroupsStage> {
    Ok(GroupsStage::new(info.groups.detector()?))
}

/// The stages of a [`Stack`].
#[derive(Debug)]
struct Stages {
    source: Source,
    people: Option<Box<PeopleStage>>,
    groups: GroupsStage,
    observe: ObserveStage,
    policy: PolicyStage,
    safety: SafetyStage,
    watchdog: Watchdog,
    base: RobotBase,
}

impl Stages {
    /// Stage `id`, if the stack has it (the people stage only with camera people).
    fn get(&mut self, id: usize) -> Option<StageMut<'_>> {
        Some(match id {
            stage::SOURCE => StageMut::Source(&mut self.source),
            stage::PEOPLE => StageMut::People(self.people.as_deref_mut()?),
            stage::GROUPS => StageMut::Groups(&mut self.groups),
            stage::OBSERVE => StageMut::Observe(&mut self.observe),
            stage::POLICY => StageMut::Policy(&mut self.policy),
            stage::SAFETY => StageMut::Safety(&mut self.safety),
            stage::WATCHDOG => StageMut::Watchdog(&mut self.watchdog),
            stage::BASE => StageMut::Base(&mut self.base),
            _ => return None,
        })
    }
}

/// The whole cycle: stages and the messages between them.
#[derive(Debug)]
pub struct Stack {
    stages: Stages,
    /// The messages of the last cycle.
    pub msgs: Messages,
    /// Feed the executor's deadline overruns to the watchdog. Off for lockstep runs on the wall
    /// clock: there simulated time does not pass while a stage computes, so a slow stage is not a
    /// missed deadline, and wall-clock timing would make the recorded watchdog status (and the
    /// digest) depend on machine load. On for fake-clock fault tests (and real-time execution
    /// once its deadlines should stop the robot).
    pub watch_overruns: bool,
}

impl Stack {
    /// A live run of `scenario` episode `seed` with `policy`, `groups` and people from `people`.
    pub fn simulated(
        scenario: &Scenario,
        seed: u64,
        policy: &LoadedPolicy,
        groups: crate::robot::GroupsMethod,
        people: PeopleSource,
    ) -> anyhow::Result<(Box<Self>, RunInfo)> {
        Self::simulated_on(scenario, seed, policy, groups, people, &RobotConfig::default())
    }

    /// [`Stack::simulated`] on `robot`'s base (bus, geometry, DCFs) with `robot`'s networks.
    pub fn simulated_on(
        scenario: &Scenario,
        seed: u64,
        policy: &LoadedPolicy,
        groups: crate::robot::GroupsMethod,
        people: PeopleSource,
        robot: &RobotConfig,
    ) -> anyhow::Result<(Box<Self>, RunInfo)> {
        let (info, sim) = simulated_run(scenario, seed, policy, groups, people, true)?;
        let stack = Self::build(Source::Sim(Box::new(sim)), &info, policy.net.clone(), robot)?;
        let info = RunInfo { base_boot_cycles: Some(stack.stages.base.boot_cycles()), ..info };
        Ok((stack, info))
    }

    /// A replay of a recording made with `info`, feeding `source`.
    pub fn replayed(source: ReplaySource, info: &RunInfo, net: PolicyNet) -> anyhow::Result<Box<Self>> {
        let stack = Self::build(Source::Replay(source), info, net, &RobotConfig::default())?;
        let booted = stack.stages.base.boot_cycles();
        if let Some(b) = info.base_boot_cycles.filter(|&b| b != booted) {
            bail!("the base booted in {booted} cycles, the recording's in {b}: its base is not this one");
        }
        Ok(stack)
    }

    /// The stack with its base booted ([`booted_robot_base`]).
    fn build(
        source: Source,
        info: &RunInfo,
        net: PolicyNet,
        robot: &RobotConfig,
    ) -> anyhow::Result<Box<Self>> {
        let kind = policy_kind(&net);
        let people = match info.people {
            PeopleSource::Camera => Some(Box::new(people_stage_with(&robot.models)?)),
            PeopleSource::GroundTruth => None,
        };
        let stages = Stages {
            source,
            people,
            groups: groups_stage(info)?,
            observe: observe_stage(info)?,
            policy: policy_stage(net),
            safety: safety_stage(kind)?,
            watchdog: watchdog_stage(),
            base: booted_robot_base(robot)?,
        };
        Ok(Box::new(Self { stages, msgs: Messages::new(info.people), watch_overruns: false }))
    }

    /// Where scan and people come from.
    pub fn source(&self) -> &Source {
        &self.stages.source
    }
    /// Name of the source stage (`sim` or `replay`), for [`stage_specs`].
    pub fn source_name(&self) -> &'static str {
        self.stages.source.name()
    }
    /// The simulated episode's environment (`None` for a replay): ground truth for reports.
    pub fn sim_env(&self) -> Option<&Env> {
        match &self.stages.source {
            Source::Sim(s) => Some(s.env()),
            Source::Replay(_) => None,
        }
    }
    /// The base (driver state; the simulated drives with [`RobotBase::sim`]).
    pub fn base(&self) -> &RobotBase {
        &self.stages.base
    }
    /// The base, for fault injection on the simulated bus and drives and for its candump log.
    pub fn base_mut(&mut self) -> &mut RobotBase {
        &mut self.stages.base
    }
    /// The watchdog (latched cause, trips).
    pub fn watchdog(&self) -> &Watchdog {
        &self.stages.watchdog
    }
    /// An operator's reset, between cycles: every stage's [`Lifecycle::reset`]. The watchdog's and
    /// the base's latched stops clear once their causes are gone, the policy's recurrent state, the
    /// governor's rate limits and the route's plan start afresh.
    pub fn request_reset(&mut self) {
        for id in 0..N_STAGES {
            if let Some(s) = self.stages.get(id) {
                s.lifecycle().reset();
            }
        }
    }
    /// The policy stage.
    pub fn policy(&self) -> &PolicyStage {
        &self.stages.policy
    }
    /// The safety stage.
    pub fn safety(&self) -> &SafetyStage {
        &self.stages.safety
    }
    /// The groups stage.
    pub fn groups(&self) -> &GroupsStage {
        &self.stages.groups
    }
    /// The people stage (camera people only).
    pub fn people_stage(&self) -> Option<&PeopleStage> {
        self.stages.people.as_deref()
    }
    /// The deadlines of this stack's stages ([`stage_specs`]).
    pub fn stage_specs(&self) -> [StageSpec; N_STAGES] {
        stage_specs(self.source_name(), self.people_source())
    }
    /// Where the people come from.
    pub fn people_source(&self) -> PeopleSource {
        self.msgs.people_source()
    }
    /// Runs stage `id` of the cycle on [`Stack::msgs`]; false if the stack has no such stage (the
    /// people stage with ground-truth people).
    pub fn run_stage(&mut self, id: usize, ctx: &mut CycleCtx<'_>) -> bool {
        let Some(s) = self.stages.get(id) else { return false };
        // Errors are counted by the executor and show as FAULT headers, which the next stage
        // refuses; the safety stage then stops, the watchdog latches a stop, and the base's own
        // timeout is the last line.
        let _ = self.msgs.run(s, ctx, self.watch_overruns);
        true
    }
    /// Publishes what stage `id` wrote this cycle ([`graph::outputs`]).
    pub fn publish_outputs(&self, id: usize, ctx: &mut CycleCtx<'_>) {
        for t in graph::outputs(id, self.people_source()) {
            self.msgs.publish(t, ctx);
        }
    }
}

impl Pipeline for Stack {
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>) {
        for id in 0..N_STAGES {
            if self.run_stage(id, ctx) {
                self.publish_outputs(id, ctx);
            }
        }
    }
}
