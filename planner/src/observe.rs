//! The observation stage: people, groups and odometry of a cycle -> the policy's 965-float
//! [`Observation`], built by the ray caster and layout of [`crate::observation`], the code the
//! simulator builds its observations with, so the policy sees onboard exactly the features it was
//! trained on. The goal bearing follows [`crate::route`] when the configuration asks for a route,
//! as in the environment the policy was evaluated in.
//!
//! Onboard the stage knows the hall as a map ([`KnownMap`]), the goal and the start pose (initial
//! localisation); the pose at cycle k is the start pose composed with the base's odometry of cycle
//! k-1. People arrive in the robot's frame and are placed in the map with that same pose, so their
//! position relative to the robot is exact while odometry drift only shifts walls and goal, as it
//! would on a robot.

use sang_perception::{Frame, Grouping, Person, MAX_PEOPLE};
use sang_runtime::message::{status, BaseState, Groups, Observation, People, Stamped, MAX_OBSERVATION};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};

use crate::map::KnownMap;
use crate::observation::{write_observation, RayCaster, RayScan, OBS_LEN};
use crate::robot::RobotState;
use crate::route::{Route, RouteConfig, RouteError};

const _: () = assert!(OBS_LEN <= MAX_OBSERVATION, "the observation must fit its message");

/// What the observation stage knows before the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserveConfig {
    /// The map of the hall the robot drives in.
    pub map: KnownMap,
    /// Goal in the map.
    pub goal: [f32; 2],
    /// Pose at the start, where odometry is zero.
    pub start: RobotState,
    /// Fill the group-label channel (SANG; the Do et al. baseline does not see labels).
    pub labels: bool,
    /// Route guidance for the goal bearing, as in the environment the policy was evaluated in.
    pub route: Option<RouteConfig>,
}

/// What the observation stage reads.
#[derive(Debug, Clone, Copy, Default)]
pub struct ObserveInput {
    /// This cycle's people (robot frame).
    pub people: Stamped<People>,
    /// This cycle's groups, parallel to `people`.
    pub groups: Stamped<Groups>,
    /// The base's report of the previous cycle.
    pub base: Stamped<BaseState>,
}

/// People + groups + odometry -> observation.
#[derive(Debug)]
pub struct ObserveStage {
    cfg: ObserveConfig,
    rays: RayCaster,
    scan: Box<RayScan>,
    frame: Frame,
    grouping: Grouping,
    labels: [usize; MAX_PEOPLE],
    first: bool,
    pose: RobotState,
    route: Option<Route>,
}

impl ObserveStage {
    /// The stage for one episode; refuses a route configuration out of range.
    pub fn new(cfg: ObserveConfig) -> Result<Self, RouteError> {
        let route = cfg.route.map(Route::new).transpose()?;
        Ok(Self {
            cfg,
            rays: RayCaster::new(),
            scan: Box::default(),
            frame: Frame::new(0.0),
            grouping: Grouping::default(),
            labels: [0; MAX_PEOPLE],
            first: true,
            pose: cfg.start,
            route,
        })
    }
    /// The configuration.
    pub fn config(&self) -> &ObserveConfig {
        &self.cfg
    }
    /// The pose estimate used last cycle (map frame).
    pub fn pose(&self) -> RobotState {
        self.pose
    }

    fn estimate(&self, cycle: Cycle, base: &Stamped<BaseState>) -> Result<RobotState, StageError> {
        if !base.header.has(status::VALID) {
            // Before the base has reported once, the robot is where it started.
            return if self.first { Ok(self.cfg.start) } else { Err(StageError::Unavailable("odometry")) };
        }
        if base.header.cycle.saturating_add(1) != cycle.k {
            return Err(StageError::Stale("odometry"));
        }
        let o = &base.payload;
        if !(o.x.is_finite() && o.y.is_finite() && o.heading.is_finite()) {
            return Err(StageError::BadInput("non-finite odometry"));
        }
        let s = self.cfg.start;
        let (sn, cs) = s.theta.sin_cos();
        Ok(RobotState::new(s.x + cs * o.x - sn * o.y, s.y + sn * o.x + cs * o.y, s.theta + o.heading))
    }
}

impl Lifecycle for ObserveStage {
    /// Forgets the route's plan ([`Route::reset`]): the next cycle plans from where the robot is.
    /// The pose is not history (it comes from the base's odometry each cycle) and stays.
    fn reset(&mut self) {
        if let Some(r) = &mut self.route {
            r.reset();
        }
    }
}

impl Stage for ObserveStage {
    type Input = ObserveInput;
    type Output = Stamped<Observation>;

    fn name(&self) -> &'static str {
        "observe"
    }

    fn process(
        &mut self,
        cycle: Cycle,
        input: &ObserveInput,
        out: &mut Self::Output,
    ) -> Result<(), StageError> {
        let r = self.build(cycle, input, out);
        self.first = false;
        if r.is_err() {
            out.payload = Observation::default();
        }
        r
    }
}

impl ObserveStage {
    fn build(
        &mut self,
        cycle: Cycle,
        input: &ObserveInput,
        out: &mut Stamped<Observation>,
    ) -> Result<(), StageError> {
        let (p, g) = (&input.people, &input.groups);
        if !p.header.current(cycle.k) {
            return Err(StageError::Unavailable("people"));
        }
        if !g.header.current(cycle.k) {
            return Err(StageError::Unavailable("groups"));
        }
        if g.payload.count != p.payload.count || g.payload.n_groups > g.payload.count {
            return Err(StageError::BadInput("groups do not match the people"));
        }
        let pose = self.estimate(cycle, &input.base)?;
        self.pose = pose;
        let (sn, cs) = pose.theta.sin_cos();
        self.frame.clear();
        self.frame.t = cycle.t_ns as f64 * 1e-9;
        for m in p.payload.as_slice() {
            if !(m.x.is_finite() && m.y.is_finite() && m.theta.is_finite()) {
                return Err(StageError::BadInput("non-finite person"));
            }
            let q = Person::new(
                m.id,
                pose.x + cs * m.x - sn * m.y,
                pose.y + sn * m.x + cs * m.y,
                sang_perception::wrap_angle(m.theta + pose.theta),
            );
            // Capacities match (64 people), so a refusal cannot happen; it would be reported.
            if self.frame.push(q).is_err() {
                return Err(StageError::BadInput("more people than fit"));
            }
        }
        let n = self.frame.len();
        for (l, &gl) in self.labels.iter_mut().zip(g.payload.labels()) {
            *l = gl as usize;
        }
        if self.grouping.set_from_labels(&self.labels[..n]).is_err() {
            return Err(StageError::BadInput("more labels than fit"));
        }
        self.rays.scan(&pose, &self.cfg.map, &self.frame, &self.grouping, self.cfg.labels, &mut self.scan);
        let toward = match self.route.as_mut() {
            // Cycle k of a run is step k of its episode: the same replanning instants.
            Some(r) => r.steer(
                u32::try_from(cycle.k).unwrap_or(u32::MAX),
                &self.cfg.map,
                self.frame.people(),
                &self.grouping,
                [pose.x, pose.y],
                self.cfg.goal,
            ),
            None => self.cfg.goal,
        };
        out.payload.values[OBS_LEN..].fill(0.0);
        write_observation(
            &self.scan,
            &pose,
            &self.cfg.map,
            self.cfg.goal,
            toward,
            &mut out.payload.values[..OBS_LEN],
        );
        out.payload.count = OBS_LEN as u32;
        out.payload.reserved = 0;
        out.header = cycle.header();
        out.header.t_source_ns = p.header.t_source_ns;
        Ok(())
    }
}
