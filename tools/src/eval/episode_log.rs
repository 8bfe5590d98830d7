//! Episode files: one navigation episode step by step, as JSON lines, whoever drove it.
//!
//! `sang render episode --save F`, `sang teleop --out F` write them; `sang render episode --from F`
//! draws them and `sang eval nav --episodes-from F` scores them with the metrics of a live
//! evaluation ([`score_log`] feeds the recorded steps to the same [`EpisodeScorer`]).
//!
//! # Format (`sang-episode/1`)
//!
//! A file holds one or more episodes. Each starts with a header line (it has a `format` field):
//!
//! ```json
//! {"format": "sang-episode/1", "driver": "teleop", "robot": "sang", "setting": "cpp",
//!  "crowd": "synthetic", "seed": 123, "eval": [0, 4], "world": [x_min, y_min, x_max, y_max],
//!  "goal": [x, y], "robot_radius": 0.25, "t_max_steps": 500}
//! ```
//!
//! `eval` is `[eval seed, episode index]` when the episode is `sang eval nav --seed S`'s `k`-th
//! (else null). Then one line per step, the first for the reset (step 0):
//!
//! ```json
//! {"step": 1, "t": 0.1, "robot": [x, y, theta], "cmd": [v, w], "action": 3,
//!  "goal_distance": 4.1, "prev_goal_distance": 4.2, "collided_human": false,
//!  "collided_wall": false, "reached_goal": false, "done": null,
//!  "people": [[id, x, y, theta, group], ...],
//!  "route": {"toward": [x, y], "clearance_m": 0.56, "leaving": false}}
//! ```
//!
//! `cmd` is the (clamped) velocity executed during the step that led here, `action` its index
//! when the driver chose one of the 14 actions (null for a velocity command), `done` the
//! outcome on the last step (`goal`, `human_collision`, `wall_collision`, `timeout`); an
//! episode whose last step has no `done` was stopped early (teleoperation quit) and is not
//! scored. `group` is the canonical group label of the person at that step. `route` (absent for
//! a robot without route guidance, and in files written before it was added) is the point the
//! observation's goal bearing heads for, the clearance the route's plan keeps (lower than
//! configured where the fallback had to lower it) and whether it is leading the robot out of an
//! o-space it lingered in ([`sang_planner::route`]). Metres, radians, seconds.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{bail, ensure, Context};
use sang_drivers::sim::{passage_clearance, DoneReason, Env, StepInfo, World, PASSAGE_CELL_M};
use sang_perception::{Grouping, Person, MAX_PEOPLE};
use sang_planner::robot::{PolicyKind, RobotState, Velocity};
use serde::{Deserialize, Serialize};

use super::nav::{EpisodeRecord, EpisodeScorer};
use crate::train::policy::Setting;

/// The `format` of the header line.
pub const FORMAT: &str = "sang-episode/1";

/// One person at one step: id, x, y, body orientation, canonical group label.
pub type PersonLog = (u32, f32, f32, f32, u8);

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeHeader {
    pub format: String,
    /// Who drove: a policy label, `random`, `teleop (...)`.
    pub driver: String,
    /// The robot's kinematics and reward: `sang` or `do2019`.
    pub robot: String,
    pub setting: String,
    pub crowd: String,
    /// The environment's reset seed.
    pub seed: u64,
    /// `(evaluation seed, episode index)` when this is an evaluation episode.
    pub eval: Option<(u64, usize)>,
    pub world: [f32; 4],
    pub goal: [f32; 2],
    pub robot_radius: f32,
    pub t_max_steps: u32,
}

impl EpisodeHeader {
    /// The header of the episode `env` was just reset to.
    pub fn of_env(
        env: &Env,
        driver: &str,
        setting: Setting,
        crowd: &str,
        eval: Option<(u64, usize)>,
    ) -> Self {
        let w = env.world();
        Self {
            format: FORMAT.into(),
            driver: driver.into(),
            robot: env.config().policy.name().into(),
            setting: setting.name().into(),
            crowd: crowd.into(),
            seed: env.seed(),
            eval,
            world: [w.x_min, w.y_min, w.x_max, w.y_max],
            goal: env.goal(),
            robot_radius: env.limits().radius,
            t_max_steps: env.config().t_max_steps,
        }
    }

    pub fn robot_kind(&self) -> anyhow::Result<PolicyKind> {
        match self.robot.as_str() {
            "sang" => Ok(PolicyKind::Sang),
            "do2019" => Ok(PolicyKind::Do2019),
            other => bail!("unknown robot {other:?} (sang or do2019)"),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepLog {
    pub step: u32,
    pub t: f64,
    pub robot: [f32; 3],
    pub cmd: [f32; 2],
    pub action: Option<u8>,
    pub goal_distance: f32,
    pub prev_goal_distance: f32,
    pub collided_human: bool,
    pub collided_wall: bool,
    pub reached_goal: bool,
    pub done: Option<String>,
    pub people: Vec<PersonLog>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route: Option<RouteLog>,
}

/// What the route guidance did at one step (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RouteLog {
    pub toward: [f32; 2],
    pub clearance_m: f32,
    pub leaving: bool,
}

impl StepLog {
    /// The state of `env` after a step (or the reset) whose info is `info`.
    pub fn capture(
        env: &Env,
        info: &StepInfo,
        cmd: Velocity,
        action: Option<usize>,
        done: Option<DoneReason>,
    ) -> Self {
        let labels = env.grouping().labels();
        let people = env
            .people()
            .people()
            .iter()
            .enumerate()
            .map(|(i, p)| (p.id, p.x, p.y, p.theta, labels.get(i).copied().unwrap_or(0)))
            .collect();
        let r = info.robot;
        Self {
            step: info.step,
            t: info.t,
            robot: [r.x, r.y, r.theta],
            cmd: [cmd.v, cmd.w],
            action: action.and_then(|a| u8::try_from(a).ok()),
            goal_distance: info.goal_distance,
            prev_goal_distance: info.prev_goal_distance,
            collided_human: info.collided_human,
            collided_wall: info.collided_wall,
            reached_goal: info.reached_goal,
            done: done.map(|d| d.name().to_string()),
            people,
            route: env.route().map(|route| RouteLog {
                toward: route.waypoint([r.x, r.y]),
                clearance_m: route.clearance(),
                leaving: route.leaving(),
            }),
        }
    }

    pub fn xy(&self) -> [f32; 2] {
        [self.robot[0], self.robot[1]]
    }

    /// This step's people and their group labels, into `people` and `labels` (cleared first).
    fn people_into(&self, people: &mut Vec<Person>, labels: &mut Vec<usize>) {
        people.clear();
        labels.clear();
        for &(id, x, y, theta, g) in &self.people {
            people.push(Person::new(id, x, y, theta));
            labels.push(usize::from(g));
        }
    }
}

/// One episode: its header and its steps (`steps[0]` is the reset).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeLog {
    pub header: EpisodeHeader,
    pub steps: Vec<StepLog>,
}

impl EpisodeLog {
    pub fn new(header: EpisodeHeader) -> Self {
        Self { header, steps: Vec::new() }
    }

    /// How it ended, `None` when stopped early.
    pub fn outcome(&self) -> Option<&str> {
        self.steps.last().and_then(|s| s.done.as_deref())
    }

    pub fn write_to(&self, w: &mut impl Write) -> anyhow::Result<()> {
        serde_json::to_writer(&mut *w, &self.header)?;
        writeln!(w)?;
        for s in &self.steps {
            serde_json::to_writer(&mut *w, s)?;
            writeln!(w)?;
        }
        Ok(())
    }
}

/// Writes `logs` to `path` (one file, episodes one after another).
pub fn save(path: &Path, logs: &[EpisodeLog]) -> anyhow::Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    for l in logs {
        l.write_to(&mut w).with_context(|| format!("writing {}", path.display()))?;
    }
    w.flush().with_context(|| format!("writing {}", path.display()))
}

/// Reads every episode of an episode file.
pub fn load(path: &Path) -> anyhow::Result<Vec<EpisodeLog>> {
    let f = std::fs::File::open(path).with_context(|| format!("opening episode file {}", path.display()))?;
    let mut out: Vec<EpisodeLog> = Vec::new();
    for (i, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", path.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let at = || format!("{}:{}", path.display(), i + 1);
        let v: serde_json::Value =
            serde_json::from_str(&line).with_context(|| format!("{}: not JSON", at()))?;
        if v.get("format").is_some() {
            let h: EpisodeHeader =
                serde_json::from_value(v).with_context(|| format!("{}: bad episode header", at()))?;
            ensure!(h.format == FORMAT, "{}: format {:?}, expected {FORMAT:?}", at(), h.format);
            h.robot_kind().with_context(at)?;
            out.push(EpisodeLog::new(h));
        } else {
            let s: StepLog = serde_json::from_value(v).with_context(|| format!("{}: bad step line", at()))?;
            ensure!(s.people.len() <= MAX_PEOPLE, "{}: more than {MAX_PEOPLE} people", at());
            let log =
                out.last_mut().with_context(|| format!("{}: a step before any episode header", at()))?;
            ensure!(
                s.step as usize == log.steps.len(),
                "{}: step {} where step {} was expected",
                at(),
                s.step,
                log.steps.len()
            );
            ensure!(log.outcome().is_none(), "{}: a step after the episode ended", at());
            if let Some(d) = &s.done {
                outcome_name(d).with_context(at)?;
            }
            log.steps.push(s);
        }
    }
    ensure!(!out.is_empty(), "{} holds no episode", path.display());
    Ok(out)
}

/// The outcome `name` as the static name [`EpisodeRecord`] carries.
fn outcome_name(name: &str) -> anyhow::Result<&'static str> {
    [DoneReason::Goal, DoneReason::HumanCollision, DoneReason::WallCollision, DoneReason::Timeout]
        .into_iter()
        .map(DoneReason::name)
        .find(|n| *n == name)
        .with_context(|| format!("unknown outcome {name:?}"))
}

/// Scores a recorded episode with the evaluation's metrics; `None` when it was stopped early.
pub fn score_log(log: &EpisodeLog) -> anyhow::Result<Option<EpisodeRecord>> {
    let Some(outcome) = log.outcome() else { return Ok(None) };
    let done = [DoneReason::Goal, DoneReason::HumanCollision, DoneReason::WallCollision, DoneReason::Timeout]
        .into_iter()
        .find(|d| d.name() == outcome);
    let kind = log.header.robot_kind()?;
    let first = log.steps.first().context("episode without steps")?;
    let mut people: Vec<Person> = Vec::with_capacity(MAX_PEOPLE);
    let mut labels: Vec<usize> = Vec::with_capacity(MAX_PEOPLE);
    first.people_into(&mut people, &mut labels);
    let [x_min, y_min, x_max, y_max] = log.header.world;
    let world = World::new(x_min, y_min, x_max, y_max, log.header.world);
    let passage = passage_clearance(
        &world,
        &people,
        first.xy(),
        log.header.goal,
        log.header.robot_radius,
        PASSAGE_CELL_M,
    )?;
    let mut scorer = EpisodeScorer::new(
        log.header.seed,
        kind,
        RobotState::new(first.robot[0], first.robot[1], first.robot[2]),
        passage,
    );
    let last = log.steps.len() - 1;
    for (k, s) in log.steps.iter().enumerate().skip(1) {
        s.people_into(&mut people, &mut labels);
        let grouping = Grouping::from_labels(&labels).context("grouping capacity")?;
        let mut robot = RobotState::new(s.robot[0], s.robot[1], s.robot[2]);
        robot.v = s.cmd[0];
        robot.w = s.cmd[1];
        let info = StepInfo {
            step: s.step,
            t: s.t,
            robot,
            robot_radius: log.header.robot_radius,
            goal: log.header.goal,
            goal_distance: s.goal_distance,
            prev_goal_distance: s.prev_goal_distance,
            min_human_distance: f32::NAN,
            collided_human: s.collided_human,
            collided_wall: s.collided_wall,
            reached_goal: s.reached_goal,
        };
        scorer.step(&info, &people, &grouping, if k == last { done } else { None });
    }
    let mut rec = scorer.finish();
    rec.outcome = outcome_name(outcome)?;
    Ok(Some(rec))
}
