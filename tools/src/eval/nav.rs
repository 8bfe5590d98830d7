//! Navigation evaluation (thesis section 6.4, Table 6.2) and the crowd arguments shared with
//! `sang train policy`.
//!
//! # Crowds
//!
//! `--crowd` is `synthetic` (the built-in generator, a fresh standing crowd every episode; the
//! default) or a dataset argument (`salsa-cpp`, a folder, a frames JSON-lines file; see
//! `data::resolve`) whose annotated frames are replayed ([`CrowdRecording`], 3 s key frames
//! interpolated to 10 Hz). [`CrowdPart`] picks the thesis's split: SANG trains on the first half of
//! SALSA-CPP (by time) and is evaluated on the second half and on SALSA-PS.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use anyhow::{ensure, Context};
use sang_drivers::sim::{CrowdParams, CrowdRecording, RecordedFrame};
use sang_perception::{Frame, Grouping, Person, MAX_PEOPLE};

use super::episode_log::{EpisodeHeader, EpisodeLog, StepLog};

use crate::data;
use crate::governed::Governed;
use crate::train::policy::Setting;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_drivers::sim::{CrowdSource, DoneReason, Env, EnvConfig, StepInfo, VecEnv};
use sang_drivers::synthetic::CrowdConfig;
use sang_perception::group_space::{centroid, for_each_group, in_ospace};
use sang_planner::observation::OBS_LEN;
use sang_planner::policy::{LstmState, PolicyNet};
use sang_planner::reward::{reward, RewardInput, RewardParams};
use sang_planner::robot::{PolicyKind, RobotState, Velocity, N_ACTIONS};
use sang_planner::route::RouteConfig;
use sang_planner::shield::ClearanceShield;
use sang_stack::robot::{actions_of, governed_route};
pub use sang_stack::robot::{governed_passage_m, PASSAGE_TOLERANCE_M};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Which part of a recording, by time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum CrowdPart {
    All,
    FirstHalf,
    SecondHalf,
}

impl CrowdPart {
    pub fn name(self) -> &'static str {
        match self {
            CrowdPart::All => "all",
            CrowdPart::FirstHalf => "first-half",
            CrowdPart::SecondHalf => "second-half",
        }
    }
}

/// `None` for `synthetic`, else the recording of `spec`'s annotated frames (part `part`).
pub fn load_crowd(spec: &str, part: CrowdPart) -> anyhow::Result<Option<CrowdRecording>> {
    if spec == "synthetic" {
        return Ok(None);
    }
    let ds = data::load(spec)?;
    let mut frames = Vec::new();
    for f in ds.frames.iter() {
        let Some(groups) = &f.groups else { continue };
        ensure!(
            f.people.len() <= MAX_PEOPLE,
            "{}: frame at t = {} has more than {MAX_PEOPLE} people",
            ds.name,
            f.t
        );
        let people = Frame::from_people(f.t, &f.people).context("frame capacity")?;
        let mut labels = vec![usize::MAX; f.people.len()];
        for (g, ids) in groups.iter().enumerate() {
            for id in ids {
                if let Some(i) = f.people.iter().position(|p| p.id == *id) {
                    labels[i] = g;
                }
            }
        }
        // Loaders complete the groups; anyone still unlabelled stands alone.
        for (next, l) in (groups.len()..).zip(labels.iter_mut().filter(|l| **l == usize::MAX)) {
            *l = next;
        }
        let grouping = Grouping::from_labels(&labels).context("grouping capacity")?;
        frames.push(RecordedFrame { t: f.t, people, grouping });
    }
    ensure!(!frames.is_empty(), "{} has no annotated frames to replay", ds.name);
    frames.sort_by(|a, b| a.t.total_cmp(&b.t));
    frames.dedup_by(|b, a| b.t <= a.t);
    let rec = CrowdRecording { name: ds.name.clone(), frames };
    let (t0, t1) = (rec.frames[0].t, rec.frames[rec.frames.len() - 1].t);
    let mid = 0.5 * (t0 + t1);
    let out = match part {
        CrowdPart::All => rec,
        CrowdPart::FirstHalf => rec.slice_time(t0, mid),
        CrowdPart::SecondHalf => rec.slice_time(mid, t1 + 1.0),
    };
    ensure!(!out.frames.is_empty(), "the {} of {} is empty", part.name(), ds.name);
    Ok(Some(CrowdRecording { name: format!("{} ({})", ds.name, part.name()), ..out }))
}

/// Hall's intimate zone, metres (person's centre to the robot's body).
pub const INTIMATE_M: f32 = 0.45;
/// Hall's personal zone, metres (person's centre to the robot's body).
pub const PERSONAL_M: f32 = 1.2;
/// The distance target: a scene whose free passage ([`sang_drivers::sim::passage`]) is
/// narrower than this cannot be crossed at this distance from everyone without people moving.
pub const ROOMY_PASSAGE_M: f64 = 0.6;

/// What drives the robot.
#[derive(Debug)]
pub enum Driver {
    /// A trained network, greedy (largest logit).
    Net(Box<PolicyNet>),
    /// Uniformly random actions (the reference a learner must beat), seeded.
    Random(u64),
}

/// One evaluated episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub seed: u64,
    pub outcome: &'static str,
    pub steps: u32,
    pub path_length_m: f64,
    pub angle_turned_rad: f64,
    /// Smallest robot-to-person centre distance over the episode.
    pub min_dist_humans_m: f64,
    /// Smallest robot-to-centroid distance over the groups of two or more (NaN without groups).
    pub min_dist_group_centroids_m: f64,
    /// The widest free passage from start to goal in the crowd as it stood at the start
    /// ([`sang_drivers::sim::passage`]): a property of the scene, not of the driver (NaN with
    /// nobody there).
    pub passage_clearance_m: f64,
    /// The bound: the free passage admits the governed robot ([`governed_passage_m`], less the
    /// grid's tolerance), or nobody was there. Independent of the driver.
    pub passable: bool,
    /// Steps inside some group's o-space (see [`in_ospace`]).
    pub ospace_breaches: u32,
    /// Steps with someone's centre within [`INTIMATE_M`] of the robot's body.
    pub intimate_intrusions: u32,
    /// Steps with someone's centre within [`PERSONAL_M`] of the robot's body.
    pub personal_intrusions: u32,
    /// Sum of the evaluation reward.
    pub episode_return: f64,
}

impl EpisodeRecord {
    /// The scene left a passage of at least [`ROOMY_PASSAGE_M`] (or nobody was there).
    pub fn has_room(&self) -> bool {
        self.passage_clearance_m >= ROOMY_PASSAGE_M || self.passage_clearance_m.is_nan()
    }
    pub fn success(&self) -> bool {
        self.outcome == DoneReason::Goal.name()
    }
    pub fn collision(&self) -> bool {
        self.outcome == DoneReason::HumanCollision.name() || self.outcome == DoneReason::WallCollision.name()
    }
    /// Angle turned per metre travelled (rad/m; see [`NavSummary::smoothness`]), NaN when the robot
    /// did not move.
    pub fn smoothness(&self) -> f64 {
        if self.path_length_m > 1e-6 {
            self.angle_turned_rad / self.path_length_m
        } else {
            f64::NAN
        }
    }
}

/// What an evaluation runs on.
#[derive(Debug, Clone)]
pub struct NavEvalOptions {
    pub policy: PolicyKind,
    pub setting: Setting,
    /// `None`: synthetic crowds.
    pub crowd: Option<CrowdRecording>,
    pub synthetic: CrowdConfig,
    pub episodes: usize,
    /// Seeds the episodes (and, for synthetic crowds, the generator) — disjoint from training's
    /// seeds by construction (see [`eval_seeds`]).
    pub seed: u64,
    pub t_max_steps: u32,
    /// The robot drives through the onboard safety governor and the policy through its shield, as
    /// in `sang run` ([`Governed`]).
    pub governed: bool,
    /// The clearance shield between the policy's choice and the robot.
    pub shield: ShieldChoice,
    /// How the simulated people behave (default: they step aside within 0.65 m).
    pub crowd_params: CrowdParams,
    /// Governed, the goal bearing follows the route the governor lets the robot drive
    /// ([`governed_route`]), as in `sang run`; off, it points at the goal.
    pub route: bool,
    /// For a policy that sees groups (SANG), the route's extra cost of a cell inside a group's
    /// o-space, in straight cell steps ([`sang_planner::route::RouteConfig::ospace_steps`]) instead
    /// of the stack's ([`governed_route`]; `None`: as in `sang run`).
    pub route_ospace_steps: Option<f32>,
    /// The route's comfort margin, metres ([`sang_planner::route::RouteConfig::comfort_m`];
    /// `None`: the stack's), for every policy.
    pub route_comfort_m: Option<f32>,
    /// The comfort margin's most extra cost, straight cell steps
    /// ([`sang_planner::route::RouteConfig::comfort_steps`]; `None`: the stack's).
    pub route_comfort_steps: Option<f32>,
    /// For a policy that sees groups, [`sang_planner::route::RouteConfig::linger_steps`] instead of
    /// the stack's.
    pub route_linger_steps: Option<u32>,
}

impl NavEvalOptions {
    pub fn new(policy: PolicyKind, setting: Setting) -> Self {
        Self {
            policy,
            setting,
            crowd: None,
            synthetic: CrowdConfig::default(),
            episodes: 100,
            seed: 0,
            t_max_steps: 500,
            governed: false,
            shield: ShieldChoice::Stack,
            crowd_params: CrowdParams::default(),
            route: true,
            route_ospace_steps: None,
            route_comfort_m: None,
            route_comfort_steps: None,
            route_linger_steps: None,
        }
    }
}

/// Which clearance shield ([`ClearanceShield`]) masks a network's actions in an evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShieldChoice {
    /// The one the policy runs behind onboard ([`ClearanceShield::for_policy`]: its file's, else
    /// the default).
    Stack,
    /// None: the network's greedy action as it is.
    Off,
    /// This one, whatever the file says.
    On(ClearanceShield),
}

impl ShieldChoice {
    /// The shield for `net`.
    pub fn resolve(self, net: &PolicyNet) -> Option<ClearanceShield> {
        match self {
            ShieldChoice::Stack => Some(ClearanceShield::for_policy(net.metadata())),
            ShieldChoice::Off => None,
            ShieldChoice::On(s) => Some(s),
        }
    }
}

/// Generator seed and episode base seed of an evaluation with `seed`. Training uses the run seed
/// itself as the generator seed and mixed run seeds for episodes; evaluation offsets both by a
/// large constant so no evaluation scene is a training scene for seeds below 2^32.
pub fn eval_seeds(seed: u64) -> (u64, u64) {
    (seed.wrapping_add(0x4556_414C_0000_0000), seed.wrapping_add(0x4556_414C_4E41_5600))
}

/// What a driver asks the robot to do for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// One of the robot's 14 actions.
    Action(usize),
    /// A velocity, clamped to the robot's limits by the simulator (teleoperation).
    Velocity(Velocity),
}

/// Accumulates one episode's metrics step by step. The evaluation loop, the teleoperation loop
/// and the scoring of recorded episode files ([`super::episode_log::score_log`]) all feed it the
/// same [`StepInfo`] and people, so they score with the same code.
#[derive(Debug, Clone)]
pub struct EpisodeScorer {
    rec: EpisodeRecord,
    prev: RobotState,
    params: RewardParams,
}

impl EpisodeScorer {
    /// A new episode `seed` of the `kind` robot, starting at `start` with `passage_clearance_m`
    /// of free passage ([`EpisodeRecord::passage_clearance_m`]).
    pub fn new(seed: u64, kind: PolicyKind, start: RobotState, passage_clearance_m: f32) -> Self {
        let params = match kind {
            PolicyKind::Sang => RewardParams::sang(),
            PolicyKind::Do2019 => RewardParams::do2019(),
        };
        let rec = EpisodeRecord {
            seed,
            outcome: DoneReason::Timeout.name(),
            steps: 0,
            path_length_m: 0.0,
            angle_turned_rad: 0.0,
            min_dist_humans_m: f64::INFINITY,
            min_dist_group_centroids_m: f64::INFINITY,
            passage_clearance_m: f64::from(passage_clearance_m),
            passable: passage_clearance_m.is_nan()
                || f64::from(passage_clearance_m) >= governed_passage_m(kind) - PASSAGE_TOLERANCE_M,
            ospace_breaches: 0,
            intimate_intrusions: 0,
            personal_intrusions: 0,
            episode_return: 0.0,
        };
        Self { rec, prev: start, params }
    }

    /// Scores one step: `info` after it, the people and grouping then, and how it ended.
    pub fn step(
        &mut self,
        info: &StepInfo,
        people: &[Person],
        grouping: &Grouping,
        done: Option<DoneReason>,
    ) {
        let rec = &mut self.rec;
        let r = info.robot;
        let prev = self.prev;
        rec.steps = info.step;
        rec.path_length_m += f64::from((r.x - prev.x).hypot(r.y - prev.y));
        rec.angle_turned_rad += f64::from(sang_perception::scene::wrap_angle(r.theta - prev.theta).abs());
        self.prev = r;
        let p = [r.x, r.y];
        let body = info.robot_radius;
        let mut intimate = false;
        let mut personal = false;
        for q in people.iter().filter(|q| q.is_finite()) {
            let d = (q.x - p[0]).hypot(q.y - p[1]);
            rec.min_dist_humans_m = rec.min_dist_humans_m.min(f64::from(d));
            intimate |= d - body < INTIMATE_M;
            personal |= d - body < PERSONAL_M;
        }
        rec.intimate_intrusions += u32::from(intimate);
        rec.personal_intrusions += u32::from(personal);
        let mut breach = false;
        for_each_group(people, grouping, |members| {
            let c = centroid(members);
            rec.min_dist_group_centroids_m =
                rec.min_dist_group_centroids_m.min(f64::from((c[0] - p[0]).hypot(c[1] - p[1])));
            breach |= in_ospace(p, members);
        });
        rec.ospace_breaches += u32::from(breach);
        let input = RewardInput {
            robot: p,
            people,
            grouping,
            goal_distance: info.goal_distance,
            prev_goal_distance: info.prev_goal_distance,
            collided_obstacle: info.collided_wall,
            collided_human: info.collided_human,
            reached_goal: info.reached_goal,
        };
        rec.episode_return += f64::from(reward(&self.params, &input).total());
        if let Some(d) = done {
            rec.outcome = d.name();
        }
    }

    /// The episode's record (distances NaN when nobody / no group was ever there).
    pub fn finish(self) -> EpisodeRecord {
        let mut rec = self.rec;
        if !rec.min_dist_humans_m.is_finite() {
            rec.min_dist_humans_m = f64::NAN;
        }
        if !rec.min_dist_group_centroids_m.is_finite() {
            rec.min_dist_group_centroids_m = f64::NAN;
        }
        if !rec.passage_clearance_m.is_finite() {
            rec.passage_clearance_m = f64::NAN;
        }
        rec
    }
}

/// Drives one episode of `env` (already reset) to its end with `control`, scoring every step and,
/// when `log` is given, appending every step to it (its header is the caller's). `control`
/// returning `None` stops the episode early (a person quitting teleoperation); the record's
/// outcome then stays `timeout` and the log's last step has no `done`.
pub fn drive_episode(
    env: &mut Env,
    obs: &mut [f32],
    mut control: impl FnMut(&Env, &[f32]) -> anyhow::Result<Option<Command>>,
    mut log: Option<&mut EpisodeLog>,
) -> anyhow::Result<EpisodeRecord> {
    let passage = env.passage_clearance().context("measuring the episode's free passage")?;
    let mut scorer = EpisodeScorer::new(env.seed(), env.config().policy, *env.robot(), passage);
    if let Some(l) = log.as_deref_mut() {
        l.steps.push(StepLog::capture(env, env.info(), Velocity::default(), None, None));
    }
    while let Some(c) = control(env, obs)? {
        let (o, cmd, action) = match c {
            Command::Action(a) => {
                let cmd = *env.actions().get(a).with_context(|| format!("action {a} out of range"))?;
                (env.step(a, obs)?, cmd, Some(a))
            }
            Command::Velocity(v) => (env.step_velocity(v, obs)?, env.limits().clamp(v.v, v.w), None),
        };
        scorer.step(&o.info, env.people().people(), env.grouping(), o.done);
        if let Some(l) = log.as_deref_mut() {
            l.steps.push(StepLog::capture(env, &o.info, cmd, action, o.done));
        }
        if o.done.is_some() {
            break;
        }
    }
    Ok(scorer.finish())
}

/// The environment of an evaluation (its crowd source seeded as [`eval_seeds`] says).
pub fn eval_env(opts: &NavEvalOptions) -> anyhow::Result<Env> {
    let mut config = EnvConfig::new(opts.policy, opts.setting.world());
    config.t_max_steps = opts.t_max_steps;
    config.crowd = opts.crowd_params;
    config.route = (opts.governed && opts.route).then(|| {
        let stack = governed_route(opts.policy);
        // The group terms only for a policy that sees groups; Do et al. keeps the plain route.
        let groups = opts.policy.sees_group_labels();
        RouteConfig {
            comfort_m: opts.route_comfort_m.unwrap_or(stack.comfort_m),
            comfort_steps: opts.route_comfort_steps.unwrap_or(stack.comfort_steps),
            ospace_steps: opts.route_ospace_steps.filter(|_| groups).unwrap_or(stack.ospace_steps),
            linger_steps: opts.route_linger_steps.filter(|_| groups).unwrap_or(stack.linger_steps),
            ..stack
        }
    });
    let (gen_seed, _) = eval_seeds(opts.seed);
    let source = match &opts.crowd {
        Some(rec) => CrowdSource::recording(rec).context("preparing the crowd recording")?,
        None => CrowdSource::Synthetic { config: opts.synthetic.clone(), generator_seed: gen_seed },
    };
    Ok(Env::new(config, source)?)
}

/// The reset seed of evaluation episode `k` of `opts`.
pub fn eval_episode_seed(opts: &NavEvalOptions, k: usize) -> u64 {
    VecEnv::episode_seed(eval_seeds(opts.seed).1, 0, k as u64)
}

/// Runs the evaluation episodes with `driver`.
pub fn run_episodes(opts: &NavEvalOptions, driver: &mut Driver) -> anyhow::Result<Vec<EpisodeRecord>> {
    Ok(run_episodes_logged(opts, driver, None)?.0)
}

/// Runs the evaluation episodes with `driver`, and logs episode `log_k` (when given) with every
/// step's robot pose, command and people.
pub fn run_episodes_logged(
    opts: &NavEvalOptions,
    driver: &mut Driver,
    log_k: Option<(usize, &str)>,
) -> anyhow::Result<(Vec<EpisodeRecord>, Option<EpisodeLog>)> {
    if let Driver::Net(net) = driver {
        let want = if opts.policy.sees_group_labels() { 4 } else { 3 };
        ensure!(
            net.arch().channels == want,
            "the network reads {} ray channels but the {} robot's observation has {want}",
            net.arch().channels,
            opts.policy.name()
        );
    }
    let mut env = eval_env(opts)?;
    let mut obs = vec![0.0f32; OBS_LEN];
    let mut governed = opts.governed.then(|| Governed::new(opts.policy)).transpose()?;
    let table = actions_of(opts.policy);
    // Resolved once, not per step: it reads the file's metadata.
    let shield = match driver {
        // Governed, the stack's shield keeps no more than the governor's field, as onboard
        // (`PolicyStage::with_shield`); one given on the command line is taken as it is.
        Driver::Net(net) => match (opts.shield, governed.as_ref()) {
            (ShieldChoice::Stack, Some(g)) => {
                opts.shield.resolve(net).map(|s| s.within_field(g.field_radius()))
            }
            _ => opts.shield.resolve(net),
        },
        Driver::Random(_) => None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(match driver {
        Driver::Random(s) => *s,
        Driver::Net(_) => 0,
    });
    let mut out = Vec::with_capacity(opts.episodes);
    let mut logged = None;
    for k in 0..opts.episodes {
        let seed = eval_episode_seed(opts, k);
        env.reset(seed, &mut obs)?;
        let mut state = LstmState::default();
        if let Some(g) = governed.as_mut() {
            g.reset();
        }
        let mut control = |env: &Env, obs: &[f32]| -> anyhow::Result<Option<Command>> {
            let action = match driver {
                Driver::Net(net) => {
                    let out = net.act(obs, &mut state)?;
                    let chosen = match shield {
                        Some(sh) => sh.choose(obs, &out.logits, &table, out.action),
                        None => out.action,
                    };
                    match governed.as_mut() {
                        Some(g) => g.shield(env, &out.logits, chosen),
                        None => chosen,
                    }
                }
                Driver::Random(_) => rng.random_range(0..N_ACTIONS),
            };
            Ok(Some(match governed.as_mut() {
                Some(g) => {
                    let v = *env.actions().get(action).context("action out of range")?;
                    Command::Velocity(g.command(env, v))
                }
                None => Command::Action(action),
            }))
        };
        match log_k {
            Some((lk, label)) if lk == k => {
                let mut log = EpisodeLog::new(EpisodeHeader::of_env(
                    &env,
                    label,
                    opts.setting,
                    opts.crowd.as_ref().map_or("synthetic", |c| c.name.as_str()),
                    Some((opts.seed, k)),
                ));
                out.push(drive_episode(&mut env, &mut obs, &mut control, Some(&mut log))?);
                logged = Some(log);
            }
            _ => out.push(drive_episode(&mut env, &mut obs, &mut control, None)?),
        }
    }
    Ok((out, logged))
}

/// Mean of the finite values (NaN when none).
fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v.filter(|x| x.is_finite()) {
        s += x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The aggregate of a set of episodes; the first ten fields are `sang eval nav --json`'s
/// contract (DESIGN.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NavSummary {
    pub episodes: usize,
    pub success_rate: f64,
    /// Human or wall collisions.
    pub collision_rate: f64,
    pub timeout_rate: f64,
    /// Mean over successful episodes, seconds.
    pub time_to_goal_s: f64,
    /// Mean over successful episodes, metres.
    pub path_length_m: f64,
    /// Mean over episodes of angle turned / distance travelled, rad/m (lower is smoother; see
    /// the module documentation of `docs/nav_results.md` for why not distance / angle).
    pub smoothness: f64,
    /// Mean over episodes of the episode's smallest robot-to-person centre distance.
    pub min_dist_humans_m: f64,
    /// Mean over episodes (with groups) of the smallest robot-to-centroid distance.
    pub min_dist_group_centroids_m: f64,
    /// Mean over episodes of the steps spent inside a group's o-space.
    pub ospace_breaches: f64,
    pub human_collision_rate: f64,
    /// Mean steps per episode with someone within 0.45 m / 1.2 m of the robot's body.
    pub intimate_intrusions: f64,
    pub personal_intrusions: f64,
    /// Fraction of episodes with at least one such step.
    pub intimate_intrusion_rate: f64,
    pub personal_intrusion_rate: f64,
    pub mean_return: f64,
    /// Mean over episodes of the scene's free passage ([`EpisodeRecord::passage_clearance_m`]).
    pub passage_clearance_m: f64,
    /// Fraction of episodes whose passage is narrower than [`ROOMY_PASSAGE_M`].
    pub narrow_passage_rate: f64,
    /// [`NavSummary::min_dist_humans_m`] over the episodes whose passage is at least
    /// [`ROOMY_PASSAGE_M`] (or with nobody there): how close the robot comes where the crowd leaves
    /// it room.
    pub min_dist_humans_roomy_m: f64,
    /// Fraction of episodes the bound rates passable for the governed robot
    /// ([`EpisodeRecord::passable`]).
    pub passable_rate: f64,
    /// Success rate over the passable episodes (NaN with none).
    pub success_rate_passable: f64,
    /// Success rate over the others, which only people stepping aside can open (NaN with none).
    pub success_rate_impassable: f64,
}

pub fn summarise(eps: &[EpisodeRecord]) -> NavSummary {
    let n = eps.len().max(1) as f64;
    let frac = |f: &dyn Fn(&EpisodeRecord) -> bool| eps.iter().filter(|e| f(e)).count() as f64 / n;
    let succ = || eps.iter().filter(|e| e.success());
    NavSummary {
        episodes: eps.len(),
        success_rate: frac(&|e| e.success()),
        collision_rate: frac(&|e| e.collision()),
        timeout_rate: frac(&|e| e.outcome == DoneReason::Timeout.name()),
        time_to_goal_s: mean(succ().map(|e| f64::from(e.steps) * f64::from(sang_drivers::sim::DT_S))),
        path_length_m: mean(succ().map(|e| e.path_length_m)),
        smoothness: mean(eps.iter().map(|e| e.smoothness())),
        min_dist_humans_m: mean(eps.iter().map(|e| e.min_dist_humans_m)),
        min_dist_group_centroids_m: mean(eps.iter().map(|e| e.min_dist_group_centroids_m)),
        ospace_breaches: mean(eps.iter().map(|e| f64::from(e.ospace_breaches))),
        human_collision_rate: frac(&|e| e.outcome == DoneReason::HumanCollision.name()),
        intimate_intrusions: mean(eps.iter().map(|e| f64::from(e.intimate_intrusions))),
        personal_intrusions: mean(eps.iter().map(|e| f64::from(e.personal_intrusions))),
        intimate_intrusion_rate: frac(&|e| e.intimate_intrusions > 0),
        personal_intrusion_rate: frac(&|e| e.personal_intrusions > 0),
        mean_return: mean(eps.iter().map(|e| e.episode_return)),
        passage_clearance_m: mean(eps.iter().map(|e| e.passage_clearance_m)),
        narrow_passage_rate: frac(&|e| !e.has_room()),
        min_dist_humans_roomy_m: mean(eps.iter().filter(|e| e.has_room()).map(|e| e.min_dist_humans_m)),
        passable_rate: frac(&|e| e.passable),
        success_rate_passable: mean(
            eps.iter().filter(|e| e.passable).map(|e| f64::from(u8::from(e.success()))),
        ),
        success_rate_impassable: mean(
            eps.iter().filter(|e| !e.passable).map(|e| f64::from(u8::from(e.success()))),
        ),
    }
}

/// Welch's unequal-variance t-test of two samples (non-finite values dropped).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Welch {
    pub mean_a: f64,
    pub mean_b: f64,
    pub t: f64,
    pub df: f64,
    /// Two-sided p-value (NaN when either sample has fewer than two values or both are constant).
    pub p: f64,
}

pub fn welch(a: &[f64], b: &[f64]) -> Welch {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    let stats = |v: &[f64]| {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let n = f.len() as f64;
        let m = f.iter().sum::<f64>() / n.max(1.0);
        let var =
            if f.len() > 1 { f.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0) } else { f64::NAN };
        (n, m, var)
    };
    let (na, ma, va) = stats(a);
    let (nb, mb, vb) = stats(b);
    let (sa, sb) = (va / na, vb / nb);
    let se2 = sa + sb;
    let t = (ma - mb) / se2.sqrt();
    let df = se2 * se2 / (sa * sa / (na - 1.0) + sb * sb / (nb - 1.0));
    let p = if t.is_finite() && df.is_finite() && df > 0.0 {
        StudentsT::new(0.0, 1.0, df).map(|d| 2.0 * (1.0 - d.cdf(t.abs()))).unwrap_or(f64::NAN)
    } else {
        f64::NAN
    };
    Welch { mean_a: ma, mean_b: mb, t, df, p }
}

/// Per-episode values of the metrics the t-tests compare, by name.
pub fn metric_columns(eps: &[EpisodeRecord]) -> Vec<(&'static str, Vec<f64>)> {
    let col = |f: fn(&EpisodeRecord) -> f64| eps.iter().map(f).collect::<Vec<f64>>();
    vec![
        ("success", col(|e| f64::from(u8::from(e.success())))),
        ("collision", col(|e| f64::from(u8::from(e.collision())))),
        ("time_to_goal_s", col(|e| if e.success() { f64::from(e.steps) * 0.1 } else { f64::NAN })),
        ("path_length_m", col(|e| if e.success() { e.path_length_m } else { f64::NAN })),
        ("smoothness", col(|e| e.smoothness())),
        ("min_dist_humans_m", col(|e| e.min_dist_humans_m)),
        ("min_dist_group_centroids_m", col(|e| e.min_dist_group_centroids_m)),
        ("ospace_breaches", col(|e| f64::from(e.ospace_breaches))),
        ("intimate_intrusions", col(|e| f64::from(e.intimate_intrusions))),
        ("personal_intrusions", col(|e| f64::from(e.personal_intrusions))),
    ]
}

/// The `models/` folder of this workspace (shipped policies), or `models` in the current
/// directory when run from elsewhere.
pub fn models_dir() -> PathBuf {
    let here = PathBuf::from("models");
    if here.is_dir() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// The shipped file for `--policy sang|do2019` on a crowd: trained on synthetic crowds for a
/// synthetic evaluation, on the first half of SALSA-CPP for a recorded one.
pub fn shipped_policy(kind: PolicyKind, synthetic: bool) -> PathBuf {
    let data = if synthetic { "synthetic" } else { "salsa-cpp" };
    models_dir().join(format!("{}-{data}.safetensors", kind.name()))
}

/// A `--policy` argument: `sang` / `do2019` (the shipped file for the crowd, see
/// [`shipped_policy`]), `random` (uniform actions on the SANG robot; `random-do2019` on Do et
/// al.'s), or a policy file, whose `policy` metadata names its robot.
pub fn resolve_driver(
    spec: &str,
    synthetic: bool,
    seed: u64,
) -> anyhow::Result<(PolicyKind, Driver, String)> {
    let path = match spec {
        "random" => return Ok((PolicyKind::Sang, Driver::Random(seed), "random".into())),
        "random-do2019" => {
            return Ok((PolicyKind::Do2019, Driver::Random(seed), "random (Do et al. robot)".into()))
        }
        "sang" => shipped_policy(PolicyKind::Sang, synthetic),
        "do2019" => shipped_policy(PolicyKind::Do2019, synthetic),
        file => PathBuf::from(file),
    };
    let net = PolicyNet::from_file(&path).with_context(|| format!("loading policy {}", path.display()))?;
    let kind = match net.metadata().get("policy").map(String::as_str) {
        Some("do2019") => PolicyKind::Do2019,
        Some("sang") | None => PolicyKind::Sang,
        Some(other) => anyhow::bail!("{}: unknown policy kind {other:?} in the metadata", path.display()),
    };
    Ok((kind, Driver::Net(Box::new(net)), path.display().to_string()))
}

/// Formats one metric of a summary for the report.
type RowFn = fn(&NavSummary) -> String;

/// One row group of the report: a policy on a setting and crowd.
#[derive(Debug, Clone)]
pub struct ReportCell {
    pub policy: String,
    pub setting: Setting,
    pub crowd: String,
    pub summary: NavSummary,
    pub episodes: Vec<EpisodeRecord>,
}

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.1} %", 100.0 * x)
    } else {
        "–".into()
    }
}

fn fmt(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "–".into()
    }
}

/// Evaluates `random`, `do2019` and `sang` on both settings, on synthetic crowds and (when the
/// shared data is there) on the thesis's held-out real crowds (CPP setting: second half of
/// SALSA-CPP; PS setting: SALSA-PS), and writes the Table-6.2-style markdown.
pub fn report_markdown(episodes: usize, seed: u64, command: &str) -> anyhow::Result<String> {
    let mut crowds: Vec<(String, Setting, Option<CrowdRecording>)> =
        vec![("synthetic".into(), Setting::Cpp, None), ("synthetic".into(), Setting::Ps, None)];
    if data::shared_data_available() {
        crowds.push((
            "salsa-cpp (second half)".into(),
            Setting::Cpp,
            load_crowd("salsa-cpp", CrowdPart::SecondHalf)?,
        ));
        crowds.push(("salsa-ps".into(), Setting::Ps, load_crowd("salsa-ps", CrowdPart::All)?));
    }
    let mut cells = Vec::new();
    let mut missing = Vec::new();
    for (cname, setting, rec) in &crowds {
        // The governed stack first (what `sang run` drives), so the t-tests below compare the
        // governed policies; then each network behind its clearance shield alone, and SANG's
        // network without even that.
        for (spec, governed, shield) in [
            ("sang", true, ShieldChoice::Stack),
            ("do2019", true, ShieldChoice::Stack),
            ("random", true, ShieldChoice::Stack),
            ("sang", false, ShieldChoice::Stack),
            ("do2019", false, ShieldChoice::Stack),
            ("sang", false, ShieldChoice::Off),
        ] {
            let (kind, mut driver, label) = match resolve_driver(spec, rec.is_none(), seed) {
                Ok(d) => d,
                Err(e) => {
                    missing.push(format!("{spec} on {cname}: {e:#}"));
                    continue;
                }
            };
            let opts = NavEvalOptions {
                crowd: rec.clone(),
                episodes,
                seed,
                governed,
                shield,
                ..NavEvalOptions::new(kind, *setting)
            };
            let eps = run_episodes(&opts, &mut driver)?;
            let label = match (spec, governed, shield) {
                ("random", _, _) => "random, governed".to_string(),
                (_, false, ShieldChoice::Off) => format!("{spec}, network alone (no shield)"),
                (_, false, _) => format!("{spec}, ungoverned"),
                (_, true, _) => format!("{spec}, governed (`{label}`)"),
            };
            cells.push(ReportCell {
                policy: label,
                setting: *setting,
                crowd: cname.clone(),
                summary: summarise(&eps),
                episodes: eps,
            });
        }
    }
    let mut md = String::new();
    md.push_str("# Navigation results (Table 6.2 style)\n\n");
    md.push_str(&format!(
        "Generated by `{command}` ({episodes} episodes per cell, evaluation seed {seed}; the same episodes \
         for every policy in a column). Do not edit by hand.\n\n"
    ));
    md.push_str(
        "Metrics (`tools/src/eval/nav.rs`): success = goal reached without touching a person or a wall \
         within 500 steps (50 s). Time to goal and path length: mean over successful episodes. \
         Smoothness: angle turned / distance travelled, rad/m, lower is smoother — the thesis's text \
         says \"distance travelled divided by the angle turned\", but its Table 6.2 marks the metric \
         \"lower is better\" and its discussion reads low values as turning less per distance, which \
         only the inverse ratio gives. Minimum distances: mean over episodes of the episode's minimum, \
         centre to centre. Free passage: the distance from everyone that the widest start-to-goal \
         path keeps in the crowd as it stands at the start (`sang_drivers::sim::passage`), the same \
         for every policy; where it is under 0.6 m no robot keeps 0.6 m without people stepping \
         aside (a moving recorded crowd may open or close gaps later). O-space breaches: steps \
         inside a group's convex hull (a pair: the disc on the segment between them). Intrusions: steps with a person's centre within 0.45 m \
         (intimate) / 1.2 m (personal) of the robot's body, mean per episode, and the share of \
         episodes with any. *Governed* columns are the stack `sang run` drives and `sang eval nav` \
         scores by default: the policy behind its clearance shield (`sang_planner::shield`: the one its \
         file names, else the default, 0.3 m) and the governor's shield, the robot driving through \
         the onboard safety governor (`sang_planner::safety`: at most 1 m/s, no reverse, the \
         acceleration bound, slowing and stopping for what its protective field along the commanded \
         arc holds), its goal bearing pointed 1 m along the shortest way that keeps the governed \
         clearance from everyone (`sang_planner::route`). *Passable*: the scene's free passage admits the governed robot (at least the \
         governor's field radius plus a body, 0.54 m, less the grid's 0.018 m), the bound that does \
         not depend on the policy; elsewhere only people stepping aside let a robot through. \
         *Ungoverned*: the same file behind its clearance shield only, heading for the goal \
         (`--ungoverned`); *network \
         alone*: its greedy actions without any shield.\n\n",
    );
    for (cname, setting, _) in &crowds {
        let col: Vec<&ReportCell> =
            cells.iter().filter(|c| &c.crowd == cname && c.setting == *setting).collect();
        if col.is_empty() {
            continue;
        }
        md.push_str(&format!("## {} setting, {} crowds\n\n", setting.name().to_uppercase(), cname));
        md.push_str("| metric |");
        for c in &col {
            md.push_str(&format!(" {} |", c.policy));
        }
        md.push_str("\n| --- |");
        for _ in &col {
            md.push_str(" --- |");
        }
        md.push('\n');
        let rows: [(&str, RowFn); 17] = [
            ("success rate ↑", |s| format!("{:.1} %", 100.0 * s.success_rate)),
            ("passable episodes (the bound) / success there ↑", |s| {
                format!("{:.1} % / {}", 100.0 * s.passable_rate, pct(s.success_rate_passable))
            }),
            ("success where the bound says impassable", |s| pct(s.success_rate_impassable)),
            ("collision rate (people + walls) ↓", |s| format!("{:.1} %", 100.0 * s.collision_rate)),
            ("human collision rate ↓", |s| format!("{:.1} %", 100.0 * s.human_collision_rate)),
            ("timeout rate", |s| format!("{:.1} %", 100.0 * s.timeout_rate)),
            ("time to goal, s", |s| fmt(s.time_to_goal_s, 2)),
            ("path length, m", |s| fmt(s.path_length_m, 2)),
            ("smoothness, rad/m ↓", |s| fmt(s.smoothness, 2)),
            ("min. distance to humans, m ↑", |s| fmt(s.min_dist_humans_m, 2)),
            ("min. distance to humans where the scene's passage is >= 0.6 m, m ↑", |s| {
                fmt(s.min_dist_humans_roomy_m, 2)
            }),
            ("free passage at the start, m (the scene's) / episodes under 0.6 m", |s| {
                format!("{} / {:.0} %", fmt(s.passage_clearance_m, 2), 100.0 * s.narrow_passage_rate)
            }),
            ("min. distance to group centroids, m ↑", |s| fmt(s.min_dist_group_centroids_m, 2)),
            ("o-space breaches, steps ↓", |s| fmt(s.ospace_breaches, 2)),
            ("intimate (0.45 m) intrusions, steps / episodes", |s| {
                format!("{} / {:.0} %", fmt(s.intimate_intrusions, 2), 100.0 * s.intimate_intrusion_rate)
            }),
            ("personal (1.2 m) intrusions, steps / episodes", |s| {
                format!("{} / {:.0} %", fmt(s.personal_intrusions, 2), 100.0 * s.personal_intrusion_rate)
            }),
            ("mean return (own reward)", |s| fmt(s.mean_return, 1)),
        ];
        for (name, f) in rows {
            md.push_str(&format!("| {name} |"));
            for c in &col {
                md.push_str(&format!(" {} |", f(&c.summary)));
            }
            md.push('\n');
        }
        md.push('\n');
        let sang = col.iter().find(|c| c.policy.starts_with("sang"));
        let dox = col.iter().find(|c| c.policy.starts_with("do2019"));
        if let (Some(a), Some(b)) = (sang, dox) {
            md.push_str(
                "Welch t-tests, SANG vs Do et al., both governed (per-episode values; two-sided p):\n\n",
            );
            md.push_str("| metric | SANG mean | Do et al. mean | t | df | p |\n| --- | --- | --- | --- | --- | --- |\n");
            for ((name, va), (_, vb)) in
                metric_columns(&a.episodes).iter().zip(metric_columns(&b.episodes).iter())
            {
                let w = welch(va, vb);
                md.push_str(&format!(
                    "| {name} | {} | {} | {} | {} | {} |\n",
                    fmt(w.mean_a, 3),
                    fmt(w.mean_b, 3),
                    fmt(w.t, 2),
                    fmt(w.df, 1),
                    if w.p.is_finite() { format!("{:.3}", w.p) } else { "–".into() }
                ));
            }
            md.push('\n');
        }
    }
    md.push_str(
        "## Reading\n\n\
         The thesis's Table 6.2 (Unity, SALSA crowds): SANG 35 % (CPP) / 39 % (PS) success, Do et al. \
         46 % / 36 %, people driving 93 % / 97 %. The issue asks for at least 90 % success with at most \
         2 % collisions with people, a mean minimum distance to humans of at least 0.6 m and fewer \
         o-space breaches than Do et al.; the tables above say where the shipped policies stand. \
         The policies are `PolicyArch::tiny` networks trained with A2C (t_update 20, lr 0.001) plus \
         GAE 0.95, standardised advantages and a gain of 10 on the scalar inputs; how each file was \
         trained, and the 1000-episode figures behind the shipped SANG file, are in models/README.md. \
         100 episodes per cell leave a few points of noise on every rate (a 95 % interval of about \
         +-5 points at 90 %).\n\n\
         How the files evaluated were trained, from their metadata (their last training run; the runs \
         they resumed from are in models/README.md):\n\n",
    );
    for synthetic in [true, false] {
        for kind in [PolicyKind::Do2019, PolicyKind::Sang] {
            let path = shipped_policy(kind, synthetic);
            if let Ok(net) = PolicyNet::from_file(&path) {
                md.push_str(&format!("- `{}`: {}\n", path.display(), training_recipe(net.metadata())));
            }
        }
    }
    md.push('\n');
    if !missing.is_empty() {
        md.push_str("Not evaluated:\n\n");
        for m in &missing {
            md.push_str(&format!("- {m}\n"));
        }
        md.push('\n');
    }
    Ok(md)
}

/// One line on how a policy file was trained: crowd, augmentation, reward terms changed from
/// Table 6.1, discount, shield and updates, as its metadata records them.
pub fn training_recipe(meta: &std::collections::BTreeMap<String, String>) -> String {
    let get = |k: &str| meta.get(k).map(String::as_str);
    let mut parts = vec![format!("trained on {}", get("crowd").unwrap_or("an unrecorded crowd"))];
    if let Some(a) = get("crowd_augmentation") {
        parts.push(a.to_owned());
    }
    parts.push(match get("reward_overrides") {
        Some(o) => format!("rewards {o}"),
        None => "Table 6.1 rewards".to_owned(),
    });
    // The discount sits in the `training` summary ("..., gamma 0.995, ...").
    if let Some(g) = get("training").and_then(|t| t.split(", ").find_map(|f| f.strip_prefix("gamma "))) {
        parts.push(format!("gamma {g}"));
    }
    parts.push(match get(sang_planner::shield::CLEARANCE_KEY) {
        Some(c) => format!("behind the clearance shield ({c} m)"),
        None => "without the shield".to_owned(),
    });
    if let Some(u) = get("updates") {
        parts.push(format!("{u} updates in all"));
    }
    parts.join("; ")
}

/// Runs evaluation episode `k` of `opts` (the same episode [`run_episodes`] runs as its `k`-th:
/// episodes `0..k` run first, so a random driver's draws match) and logs it; `label` names the
/// driver in the log's header.
pub fn trace_episode(
    opts: &NavEvalOptions,
    driver: &mut Driver,
    k: usize,
    label: &str,
) -> anyhow::Result<EpisodeLog> {
    let one = NavEvalOptions { episodes: k + 1, ..opts.clone() };
    run_episodes_logged(&one, driver, Some((k, label)))?.1.context("episode not logged")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_recipe_reads_the_metadata() {
        let meta: std::collections::BTreeMap<String, String> = [
            ("crowd", "salsa-cpp (first-half)"),
            ("crowd_augmentation", "mirror images"),
            ("reward_overrides", "collision_human -50"),
            ("training", "A2C (candle 0.11 CPU): envs 16, t_update 20, gamma 0.995, GAE lambda 0.95"),
            ("shield_clearance_m", "0.3"),
            ("updates", "32000"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect();
        assert_eq!(
            training_recipe(&meta),
            "trained on salsa-cpp (first-half); mirror images; rewards collision_human -50; gamma 0.995; \
             behind the clearance shield (0.3 m); 32000 updates in all"
        );
        assert_eq!(
            training_recipe(&Default::default()),
            "trained on an unrecorded crowd; Table 6.1 rewards; without the shield"
        );
    }

    #[test]
    fn welch_matches_scipy() {
        // scipy.stats.ttest_ind(a, b, equal_var=False)
        let w = welch(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0, 8.0, 10.0]);
        assert!((w.t + 1.897_366_596_101_027_5).abs() < 1e-9, "{w:?}");
        assert!((w.df - 5.882_352_941_176_471).abs() < 1e-9, "{w:?}");
        assert!((w.p - 0.107_531_194_930_627_18).abs() < 1e-6, "{w:?}");
        let w = welch(&[0.2, 0.5, 0.1, 0.9, 0.4, 0.3, f64::NAN], &[1.2, 0.8, 1.5, 1.1]);
        assert!((w.t + 4.057_513_356_003_445_5).abs() < 1e-9, "{w:?}");
        assert!((w.p - 0.005_679_927_940_888_946).abs() < 1e-6, "{w:?}");
        assert!(welch(&[1.0], &[2.0, 3.0]).p.is_nan());
    }
}
