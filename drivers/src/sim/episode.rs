//! One navigation environment: reset to a seeded start and goal, step with one of 14 actions.
//!
//! # Reset
//!
//! `reset(seed)` draws, from ChaCha8 seeded with `seed`:
//! 1. the crowd: for [`CrowdSource::Synthetic`], scene `seed` of the generator (a standing crowd);
//!    for [`CrowdSource::Recording`], a start time uniform in the recording such that `t_max` steps
//!    fit (the whole recording when it is shorter; the last frame then holds);
//! 2. the robot's start: in the start zone before the crowd (`x` in `[x_min + 0.5, crowd_x_min -
//!    0.5]`), anywhere across the hall, heading within 45 degrees of +x, at least
//!    `start_clearance_m` from everyone;
//! 3. the goal: between the middle of the crowd and the far wall (`x` in `[crowd centre, x_max -
//!    0.5]`), anywhere across, at least `goal_clearance_m` from everyone and outside every group's
//!    circle (centroid, farthest member plus a body radius). The robot therefore has to approach
//!    groups to reach it, and crosses the whole crowd whenever the goal lies beyond it.
//!
//! Each is retried up to 100 times; if no draw satisfies the clearances the draw with the most
//! clearance is used (a packed crowd still gives an episode, never a panic or a hang).
//!
//! # Step
//!
//! The robot executes the action for 0.1 s (exact unicycle), the crowd advances to the next 10 Hz
//! instant reacting to the robot's new position, then the episode checks, in this order: a human
//! collision (centre distance below robot radius + 0.25 m), a wall collision (robot disc touching a
//! wall), the goal (centre within `goal_radius_m`), the time limit (`t_max_steps` = 500, Table
//! 6.1). The first that holds ends the episode ([`DoneReason`]). The step returns the observation
//! ([`sang_planner::observation`]) and a [`StepInfo`] with the geometry rewards need; people and groups are read
//! from [`Env::people`] / [`Env::grouping`] before the next reset.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_perception::{Frame, Grouping, MAX_PEOPLE};

use super::crowd::{Crowd, CrowdParams, CrowdRecording, CrowdTracks, RobotAgent};
use super::world::{World, WorldConfig};
use super::{SimError, DT_S, HUMAN_RADIUS_M};
use crate::synthetic::{CrowdConfig, CrowdGenerator};
use sang_planner::observation::{write_observation, RayCaster, RayScan, OBS_LEN};
use sang_planner::robot::{action_table, PolicyKind, RobotLimits, RobotState, Velocity, N_ACTIONS};
use sang_planner::route::{Route, RouteConfig};

/// Where an environment's humans come from.
#[derive(Debug, Clone)]
pub enum CrowdSource {
    /// A recording shared between environments (e.g. the first half of SALSA-CPP).
    Recording(Arc<CrowdTracks>),
    /// A new synthetic standing crowd every episode: scene `seed` (the reset seed) of the
    /// generator seeded with `generator_seed`.
    Synthetic { config: CrowdConfig, generator_seed: u64 },
}

impl CrowdSource {
    /// Checks and shares a recording.
    pub fn recording(rec: &CrowdRecording) -> Result<Self, SimError> {
        Ok(Self::Recording(Arc::new(CrowdTracks::from_recording(rec)?)))
    }

    /// The built-in default that needs no data: synthetic receptions.
    pub fn synthetic(generator_seed: u64) -> Self {
        Self::Synthetic { config: CrowdConfig::default(), generator_seed }
    }
}

/// Environment configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvConfig {
    pub policy: PolicyKind,
    pub world: WorldConfig,
    pub crowd: CrowdParams,
    /// Episode length limit, steps (Table 6.1: 500).
    pub t_max_steps: u32,
    /// The goal is reached when the robot's centre is this close, metres.
    pub goal_radius_m: f32,
    pub start_clearance_m: f32,
    pub goal_clearance_m: f32,
    /// Route guidance for the observation's goal bearing ([`super::route`]); `None`: the bearing
    /// points at the goal (the thesis's observation).
    pub route: Option<RouteConfig>,
}

impl EnvConfig {
    pub fn new(policy: PolicyKind, world: WorldConfig) -> Self {
        Self {
            policy,
            world,
            crowd: CrowdParams::default(),
            t_max_steps: 500,
            goal_radius_m: 0.3,
            start_clearance_m: 1.0,
            goal_clearance_m: 0.8,
            route: None,
        }
    }

    pub fn validate(&self) -> Result<(), SimError> {
        self.world.validate()?;
        self.crowd.validate()?;
        if let Some(r) = &self.route {
            r.validate()?;
        }
        let ok = |v: f32| v.is_finite() && v >= 0.0;
        if self.t_max_steps == 0
            || !(ok(self.goal_radius_m) && ok(self.start_clearance_m) && ok(self.goal_clearance_m))
        {
            return Err(SimError::Config(format!("episode parameters out of range: {self:?}")));
        }
        Ok(())
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DoneReason {
    Goal,
    HumanCollision,
    WallCollision,
    Timeout,
}

impl DoneReason {
    pub fn name(self) -> &'static str {
        match self {
            DoneReason::Goal => "goal",
            DoneReason::HumanCollision => "human_collision",
            DoneReason::WallCollision => "wall_collision",
            DoneReason::Timeout => "timeout",
        }
    }
}

/// The geometry and events of the latest step (or of the reset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// Steps taken this episode.
    pub step: u32,
    /// Crowd time, seconds.
    pub t: f64,
    pub robot: RobotState,
    pub robot_radius: f32,
    pub goal: [f32; 2],
    pub goal_distance: f32,
    /// Goal distance before this step.
    pub prev_goal_distance: f32,
    /// Smallest robot-to-human centre distance (infinite with nobody around).
    pub min_human_distance: f32,
    pub collided_human: bool,
    pub collided_wall: bool,
    pub reached_goal: bool,
}

/// What a step returns besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub done: Option<DoneReason>,
    pub info: StepInfo,
}

/// One environment.
#[derive(Debug, Clone)]
pub struct Env {
    config: EnvConfig,
    limits: RobotLimits,
    actions: [Velocity; N_ACTIONS],
    generator: Option<CrowdGenerator>,
    crowd: Crowd,
    world: World,
    robot: RobotState,
    goal: [f32; 2],
    t_start: f64,
    rays: RayCaster,
    scan: RayScan,
    route: Option<Route>,
    info: StepInfo,
    done: Option<DoneReason>,
    seed: u64,
}

fn dist(ax: f32, ay: f32, bx: f32, by: f32) -> f32 {
    ((ax - bx) * (ax - bx) + (ay - by) * (ay - by)).sqrt()
}

fn uniform(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    if hi > lo {
        lo + (hi - lo) * rng.random::<f32>()
    } else {
        lo
    }
}

impl Env {
    /// Builds an environment; call [`Env::reset`] before stepping.
    pub fn new(config: EnvConfig, source: CrowdSource) -> Result<Self, SimError> {
        config.validate()?;
        let (generator, tracks) = match source {
            CrowdSource::Recording(tracks) => (None, tracks),
            CrowdSource::Synthetic { config: cc, generator_seed } => {
                let g =
                    CrowdGenerator::new(cc, generator_seed).map_err(|e| SimError::Config(e.to_string()))?;
                let scene = g.scene(0);
                let mut tracks = CrowdTracks::from_recording(&CrowdRecording::from_scene(&scene))?;
                tracks.set_static(&scene.frame, &scene.grouping, scene.floor())?;
                (Some(g), Arc::new(tracks))
            }
        };
        let crowd = Crowd::new(tracks, config.crowd)?;
        let limits = RobotLimits::of(config.policy);
        let world = World::around(crowd.tracks().bbox(), &config.world);
        let robot = RobotState::new(world.x_min + 1.0, 0.5 * (world.y_min + world.y_max), 0.0);
        let info = StepInfo {
            step: 0,
            t: 0.0,
            robot,
            robot_radius: limits.radius,
            goal: [robot.x, robot.y],
            goal_distance: 0.0,
            prev_goal_distance: 0.0,
            min_human_distance: f32::INFINITY,
            collided_human: false,
            collided_wall: false,
            reached_goal: false,
        };
        Ok(Self {
            config,
            limits,
            actions: action_table(config.policy),
            generator,
            crowd,
            world,
            robot,
            goal: info.goal,
            t_start: 0.0,
            rays: RayCaster::new(),
            scan: RayScan::default(),
            route: config.route.map(Route::new).transpose()?,
            info,
            // Not reset yet: stepping is refused until `reset`.
            done: Some(DoneReason::Timeout),
            seed: 0,
        })
    }

    /// Starts episode `seed` and writes its first observation into `obs[..OBS_LEN]`.
    pub fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), SimError> {
        check_obs(obs)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.seed = seed;
        if let Some(g) = &self.generator {
            let scene = g.scene(seed);
            self.crowd.tracks_mut().set_static(&scene.frame, &scene.grouping, scene.floor())?;
        }
        let (t0, t1) = (self.crowd.tracks().start_time(), self.crowd.tracks().end_time());
        let span = f64::from(self.config.t_max_steps) * f64::from(DT_S);
        let latest = (t1 - span).max(t0);
        self.t_start = t0 + (latest - t0) * f64::from(rng.random::<f32>());
        self.crowd.reset(self.t_start);
        self.world = World::around(self.crowd.tracks().bbox(), &self.config.world);
        let w = self.world;
        let [cx0, _, cx1, _] = w.crowd;
        let (ylo, yhi) = (w.y_min + 0.5, w.y_max - 0.5);

        // Start.
        let mut best = (f32::NEG_INFINITY, RobotState::new(w.x_min + 0.5, 0.5 * (ylo + yhi), 0.0));
        for _ in 0..100 {
            let x = uniform(&mut rng, w.x_min + 0.5, cx0 - 0.5);
            let y = uniform(&mut rng, ylo, yhi);
            let th = uniform(&mut rng, -0.25 * core::f32::consts::PI, 0.25 * core::f32::consts::PI);
            let c = self.clearance(x, y, 0.0);
            if c > best.0 {
                best = (c, RobotState::new(x, y, th));
            }
            if c >= self.config.start_clearance_m {
                break;
            }
        }
        self.robot = best.1;

        // Goal.
        let mut gbest = (f32::NEG_INFINITY, [w.x_max - 0.5, 0.5 * (ylo + yhi)]);
        for _ in 0..100 {
            let x = uniform(&mut rng, 0.5 * (cx0 + cx1), w.x_max - 0.5);
            let y = uniform(&mut rng, ylo, yhi);
            let c = self.clearance(x, y, HUMAN_RADIUS_M);
            if c > gbest.0 {
                gbest = (c, [x, y]);
            }
            if c >= self.config.goal_clearance_m {
                break;
            }
        }
        self.goal = gbest.1;
        self.begin(obs);
        Ok(())
    }

    /// Starts an episode from a given start, goal and crowd time instead of drawing them
    /// (hand-built scenes, teleoperation, replaying an evaluation). For a synthetic source the
    /// crowd is scene `seed`.
    pub fn reset_at(
        &mut self,
        seed: u64,
        start: RobotState,
        goal: [f32; 2],
        t_start: f64,
        obs: &mut [f32],
    ) -> Result<(), SimError> {
        check_obs(obs)?;
        let finite = start.x.is_finite() && start.y.is_finite() && start.theta.is_finite();
        if !(finite && goal[0].is_finite() && goal[1].is_finite() && t_start.is_finite()) {
            return Err(SimError::Config("reset_at needs a finite start, goal and time".into()));
        }
        self.seed = seed;
        if let Some(g) = &self.generator {
            let scene = g.scene(seed);
            self.crowd.tracks_mut().set_static(&scene.frame, &scene.grouping, scene.floor())?;
        }
        self.t_start = t_start;
        self.crowd.reset(t_start);
        self.world = World::around(self.crowd.tracks().bbox(), &self.config.world);
        self.robot = RobotState::new(start.x, start.y, start.theta);
        self.goal = goal;
        self.begin(obs);
        Ok(())
    }

    fn begin(&mut self, obs: &mut [f32]) {
        self.done = None;
        if let Some(r) = self.route.as_mut() {
            r.reset();
        }
        let gd = dist(self.robot.x, self.robot.y, self.goal[0], self.goal[1]);
        self.info = StepInfo {
            step: 0,
            t: self.t_start,
            robot: self.robot,
            robot_radius: self.limits.radius,
            goal: self.goal,
            goal_distance: gd,
            prev_goal_distance: gd,
            min_human_distance: self.min_human_distance(),
            collided_human: false,
            collided_wall: false,
            reached_goal: false,
        };
        self.observe(obs);
    }

    /// Distance from `(x, y)` to the nearest person and, when `group_margin` > 0, to the outside of
    /// every group's circle grown by `group_margin` (negative inside), whichever is smaller.
    fn clearance(&self, x: f32, y: f32, group_margin: f32) -> f32 {
        let people = self.crowd.people().people();
        let mut c = f32::INFINITY;
        for p in people {
            c = c.min(dist(x, y, p.x, p.y));
        }
        if group_margin > 0.0 {
            let g = self.crowd.grouping();
            let labels = g.labels();
            for l in 0..g.group_count().min(MAX_PEOPLE) {
                let (mut n, mut sx, mut sy) = (0.0f32, 0.0f32, 0.0f32);
                for (i, p) in people.iter().enumerate() {
                    if usize::from(labels[i]) == l {
                        n += 1.0;
                        sx += p.x;
                        sy += p.y;
                    }
                }
                if n < 2.0 {
                    continue;
                }
                let (gx, gy) = (sx / n, sy / n);
                let mut r = 0.0f32;
                for (i, p) in people.iter().enumerate() {
                    if usize::from(labels[i]) == l {
                        r = r.max(dist(gx, gy, p.x, p.y));
                    }
                }
                // Signed: negative inside the grown circle.
                c = c.min(dist(x, y, gx, gy) - r - group_margin);
            }
        }
        c
    }

    fn min_human_distance(&self) -> f32 {
        let mut m = f32::INFINITY;
        for p in self.crowd.people().people() {
            m = m.min(dist(self.robot.x, self.robot.y, p.x, p.y));
        }
        m
    }

    /// The widest free passage from the robot to the goal with the crowd frozen as it stands now
    /// ([`super::passage`]), on the evaluation grid.
    pub fn passage_clearance(&self) -> Result<f32, SimError> {
        super::passage::passage_clearance(
            &self.world,
            self.crowd.people().people(),
            [self.robot.x, self.robot.y],
            self.goal,
            self.limits.radius,
            super::passage::PASSAGE_CELL_M,
        )
    }

    /// Executes action `action` (an index into [`Env::actions`]).
    pub fn step(&mut self, action: usize, obs: &mut [f32]) -> Result<StepOutcome, SimError> {
        let cmd = *self.actions.get(action).ok_or(SimError::InvalidAction { action })?;
        self.step_velocity(cmd, obs)
    }

    /// Executes a velocity command directly, clamped to the policy's limits (teleoperation).
    pub fn step_velocity(&mut self, cmd: Velocity, obs: &mut [f32]) -> Result<StepOutcome, SimError> {
        check_obs(obs)?;
        if self.done.is_some() {
            return Err(SimError::EpisodeOver);
        }
        let cmd = self.limits.clamp(cmd.v, cmd.w);
        let prev_goal_distance = self.info.goal_distance;
        self.robot.step(cmd, DT_S);
        let step = self.info.step + 1;
        let t = self.t_start + f64::from(step) * f64::from(DT_S);
        let (vx, vy) = self.robot.velocity_xy();
        let agent = RobotAgent { x: self.robot.x, y: self.robot.y, vx, vy, radius: self.limits.radius };
        self.crowd.step(t, &agent, &self.world);

        let min_h = self.min_human_distance();
        let collided_human = min_h < self.limits.radius + HUMAN_RADIUS_M;
        let collided_wall = self.world.disc_hits_wall(self.robot.x, self.robot.y, self.limits.radius);
        let gd = dist(self.robot.x, self.robot.y, self.goal[0], self.goal[1]);
        let reached_goal = gd < self.config.goal_radius_m;
        let done = if collided_human {
            Some(DoneReason::HumanCollision)
        } else if collided_wall {
            Some(DoneReason::WallCollision)
        } else if reached_goal {
            Some(DoneReason::Goal)
        } else if step >= self.config.t_max_steps {
            Some(DoneReason::Timeout)
        } else {
            None
        };
        self.info = StepInfo {
            step,
            t,
            robot: self.robot,
            robot_radius: self.limits.radius,
            goal: self.goal,
            goal_distance: gd,
            prev_goal_distance,
            min_human_distance: min_h,
            collided_human,
            collided_wall,
            reached_goal,
        };
        self.done = done;
        self.observe(obs);
        Ok(StepOutcome { done, info: self.info })
    }

    /// Writes the current observation.
    fn observe(&mut self, obs: &mut [f32]) {
        let labels = self.config.policy.sees_group_labels();
        let map = self.world.map();
        self.rays.scan(&self.robot, &map, self.crowd.people(), self.crowd.grouping(), labels, &mut self.scan);
        let toward = self.heading_target();
        write_observation(&self.scan, &self.robot, &map, self.goal, toward, obs);
    }

    /// Where the observation's goal bearing points: along the route when there is one.
    fn heading_target(&mut self) -> [f32; 2] {
        match self.route.as_mut() {
            Some(r) => r.steer(
                self.info.step,
                &self.world.map(),
                self.crowd.people().people(),
                self.crowd.grouping(),
                [self.robot.x, self.robot.y],
                self.goal,
            ),
            None => self.goal,
        }
    }

    /// The route planner, when the configuration asks for one.
    pub fn route(&self) -> Option<&Route> {
        self.route.as_ref()
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    pub fn limits(&self) -> &RobotLimits {
        &self.limits
    }
    pub fn actions(&self) -> &[Velocity; N_ACTIONS] {
        &self.actions
    }
    pub fn robot(&self) -> &RobotState {
        &self.robot
    }
    pub fn goal(&self) -> [f32; 2] {
        self.goal
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn people(&self) -> &Frame {
        self.crowd.people()
    }
    pub fn grouping(&self) -> &Grouping {
        self.crowd.grouping()
    }
    pub fn crowd(&self) -> &Crowd {
        &self.crowd
    }
    /// The latest scan in metres.
    pub fn scan(&self) -> &RayScan {
        &self.scan
    }
    pub fn info(&self) -> &StepInfo {
        &self.info
    }
    /// Why the current episode ended, `None` while it runs.
    pub fn done(&self) -> Option<DoneReason> {
        self.done
    }
    /// Seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }
}

fn check_obs(obs: &[f32]) -> Result<(), SimError> {
    if obs.len() < OBS_LEN {
        return Err(SimError::ObservationLength { got: obs.len(), expected: OBS_LEN });
    }
    Ok(())
}
