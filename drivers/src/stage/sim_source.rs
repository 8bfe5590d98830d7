//! The simulator as a source stage: each cycle it moves the robot by the body motion the simulated
//! drives produced ([`PlantMotion`], from [`super::SimBase`]), steps the ORCA crowd, and publishes
//! what the sensors see: a 240-beam [`LidarScan`] rendered by the simulator's ray caster (walls and
//! people together) and the people in the robot's frame.
//!
//! The people are the simulator's **ground truth** (flagged [`status::GROUND_TRUTH`]). With a depth
//! camera attached ([`SimSource::with_depth_camera`]) the source also renders what the robot's head
//! camera sees ([`crate::sensors::DepthCamera`]), for the people stage that finds them itself.
//!
//! Allocation: none per cycle, the crowd's ORCA included (see [`crate::sim`]).

use sang_runtime::message::{
    status, DepthImage, EpisodeStatus, LidarScan, People, PersonMsg, PlantMotion, Stamped, DEPTH_HEIGHT,
    DEPTH_WIDTH,
};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError, StageOutput};

use crate::sensors::{DepthCamera, DepthCameraConfig, Pose2, SensorConfigError, SensorScene};
use crate::sim::{CrowdSource, DoneReason, Env, EnvConfig, SimError};
use sang_planner::observation::{ray_angle, RAY_STEP_RAD};
use sang_planner::observation::{N_RAYS, OBS_LEN, RAY_RANGE_M};
use sang_planner::robot::{RobotState, Velocity};

/// What the simulator knows and a robot would not (for the run's summary and visualisation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimTruth {
    /// The robot's true pose in the hall.
    pub robot: RobotState,
    /// The goal in the hall.
    pub goal: [f32; 2],
    /// Steps taken this episode.
    pub step: u32,
    /// Why the episode ended (`None` while it runs).
    pub done: Option<DoneReason>,
    /// Distance from the robot's centre to the closest human's, m.
    pub min_human_distance: f32,
    /// Distance to the goal, m.
    pub goal_distance: f32,
}

/// What [`SimSource`] writes each cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SimOutput {
    /// The LiDAR scan.
    pub scan: Stamped<LidarScan>,
    /// The people (ground truth, robot frame).
    pub people: Stamped<People>,
    /// The episode's status as a message (ground truth).
    pub episode: Stamped<EpisodeStatus>,
    /// The simulator's truth.
    pub truth: SimTruth,
}

impl StageOutput for SimOutput {
    /// Every message; the truth is no message and stays as it was.
    fn mark_fault(&mut self, cycle: Cycle) {
        self.scan.mark_fault(cycle);
        self.people.mark_fault(cycle);
        self.episode.mark_fault(cycle);
    }
}

/// The simulated head camera: the camera, the scene it renders and the message it fills.
#[derive(Debug)]
struct SimCamera {
    camera: DepthCamera,
    scene: SensorScene,
    msg: Box<Stamped<DepthImage>>,
}

/// One simulated episode as a source stage.
#[derive(Debug)]
pub struct SimSource {
    env: Env,
    obs: Box<[f32; OBS_LEN]>,
    start: RobotState,
    started: bool,
    camera: Option<SimCamera>,
}

impl SimSource {
    /// Builds the environment and starts episode `seed` (the robot waits at its start pose until the
    /// first cycle).
    pub fn new(config: EnvConfig, source: CrowdSource, seed: u64) -> Result<Self, SimError> {
        let mut env = Env::new(config, source)?;
        let mut obs = Box::new([0.0; OBS_LEN]);
        env.reset(seed, &mut obs[..])?;
        let start = *env.robot();
        Ok(Self { env, obs, start, started: false, camera: None })
    }

    /// Also renders a depth image each cycle with a camera configured as `cfg` (noise seeded by
    /// `seed`); its resolution must fit a [`DepthImage`].
    pub fn with_depth_camera(mut self, cfg: DepthCameraConfig, seed: u64) -> Result<Self, SensorConfigError> {
        let cam = cfg.camera;
        if cam.width > DEPTH_WIDTH || cam.height > DEPTH_HEIGHT {
            return Err(SensorConfigError(format!(
                "a {}x{} camera does not fit the {DEPTH_WIDTH}x{DEPTH_HEIGHT} depth message",
                cam.width, cam.height
            )));
        }
        let mut msg: Box<Stamped<DepthImage>> = bytemuck::zeroed_box();
        msg.payload.width = cam.width as u32;
        msg.payload.height = cam.height as u32;
        msg.payload.fx = cam.fx;
        msg.payload.fy = cam.fy;
        msg.payload.cx = cam.cx;
        msg.payload.cy = cam.cy;
        self.camera =
            Some(SimCamera { camera: DepthCamera::new(cfg, seed)?, scene: SensorScene::default(), msg });
        Ok(self)
    }
    /// The depth image of the last cycle (with a camera attached).
    pub fn depth(&self) -> Option<&Stamped<DepthImage>> {
        self.camera.as_ref().map(|c| &*c.msg)
    }
    /// The environment.
    pub fn env(&self) -> &Env {
        &self.env
    }
    /// The robot's pose at the start of the episode.
    pub fn start(&self) -> RobotState {
        self.start
    }
    /// The simulator's own observation of the current state (ground truth; for comparison only).
    pub fn ground_truth_observation(&self) -> &[f32; OBS_LEN] {
        &self.obs
    }

    /// The depth image marked FAULT for `cycle`: the image lives in the stage, not in the output
    /// that the runner marks when the stage fails.
    fn camera_fault(&mut self, cycle: Cycle) {
        if let Some(cam) = &mut self.camera {
            cam.msg.mark_fault(cycle);
        }
    }

    fn fill(&mut self, cycle: Cycle, out: &mut SimOutput) {
        let rays = self.env.scan();
        out.scan.header = cycle.header();
        let scan = &mut out.scan.payload;
        for i in 0..N_RAYS {
            // A LiDAR sees the nearest of wall and person.
            scan.ranges[i] = rays.obstacle[i].min(rays.people[i]);
        }
        scan.ranges[N_RAYS..].fill(0.0);
        scan.count = N_RAYS as u32;
        scan.angle_min = ray_angle(0);
        scan.angle_increment = RAY_STEP_RAD;
        scan.range_min = 0.0;
        scan.range_max = RAY_RANGE_M;

        let r = self.env.robot();
        let (s, c) = r.theta.sin_cos();
        out.people.header = cycle.header_with(status::VALID | status::GROUND_TRUTH);
        out.people.payload.clear();
        let mut dropped = 0;
        for p in self.env.people().people() {
            let (dx, dy) = (p.x - r.x, p.y - r.y);
            let head = p.has_head();
            let m = PersonMsg {
                id: p.id,
                flags: if head { PersonMsg::HAS_HEAD } else { 0 },
                x: c * dx + s * dy,
                y: -s * dx + c * dy,
                theta: sang_perception::wrap_angle(p.theta - r.theta),
                theta_head: if head { sang_perception::wrap_angle(p.theta_head - r.theta) } else { 0.0 },
            };
            if !out.people.payload.push(m) {
                dropped += 1;
            }
        }
        out.people.header.add_dropped(dropped);

        if let Some(cam) = &mut self.camera {
            let w = self.env.world();
            cam.scene.set([w.x_min, w.y_min, w.x_max, w.y_max], self.env.people().people());
            cam.camera.render(&cam.scene, Pose2 { x: r.x, y: r.y, heading: r.theta });
            let px = cam.camera.depth_mm();
            cam.msg.payload.depth_mm[..px.len()].copy_from_slice(px);
            cam.msg.header = cycle.header();
        }

        let info = self.env.info();
        out.episode.header = cycle.header_with(status::VALID | status::GROUND_TRUTH);
        out.episode.payload = EpisodeStatus {
            step: info.step,
            done: match self.env.done() {
                None => EpisodeStatus::RUNNING,
                Some(DoneReason::Goal) => EpisodeStatus::GOAL,
                Some(DoneReason::HumanCollision) => EpisodeStatus::HUMAN_COLLISION,
                Some(DoneReason::WallCollision) => EpisodeStatus::WALL_COLLISION,
                Some(DoneReason::Timeout) => EpisodeStatus::TIMEOUT,
            },
            goal_distance: info.goal_distance,
            min_human_distance: info.min_human_distance,
        };
        out.truth = SimTruth {
            robot: *r,
            goal: self.env.goal(),
            step: info.step,
            done: self.env.done(),
            min_human_distance: info.min_human_distance,
            goal_distance: info.goal_distance,
        };
    }
}

impl Lifecycle for SimSource {
    /// Nothing: the world goes on; an operator's reset does not move the crowd or the robot.
    fn reset(&mut self) {}
}

impl Stage for SimSource {
    type Input = Stamped<PlantMotion>;
    type Output = SimOutput;

    fn name(&self) -> &'static str {
        "sim"
    }

    /// The first call publishes the start state; every later one first advances the world by one
    /// period with the previous cycle's `motion`. After the episode has ended, or without that
    /// motion, it fails (the runner stops there).
    fn process(
        &mut self,
        cycle: Cycle,
        motion: &Stamped<PlantMotion>,
        out: &mut SimOutput,
    ) -> Result<(), StageError> {
        if self.started {
            if !motion.header.usable() || motion.header.cycle.saturating_add(1) != cycle.k {
                self.camera_fault(cycle);
                return Err(StageError::Stale("plant motion"));
            }
            let cmd = Velocity { v: motion.payload.v, w: motion.payload.w };
            if let Err(e) = self.env.step_velocity(cmd, &mut self.obs[..]) {
                self.camera_fault(cycle);
                return Err(match e {
                    SimError::EpisodeOver => StageError::Fault("the episode is over"),
                    _ => StageError::Fault("simulator step failed"),
                });
            }
        }
        self.started = true;
        self.fill(cycle, out);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::WorldConfig;
    use sang_planner::robot::PolicyKind;

    #[test]
    fn people_are_published_in_the_robot_frame_as_ground_truth() {
        let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::ps());
        let mut sim = SimSource::new(cfg, CrowdSource::synthetic(3), 11).unwrap();
        let mut out = SimOutput::default();
        sim.process(Cycle { k: 0, t_ns: 0 }, &Stamped::default(), &mut out).unwrap();
        assert_eq!(out.episode.payload.done, EpisodeStatus::RUNNING);
        assert!(out.people.header.has(status::GROUND_TRUTH | status::VALID));
        let n = sim.env().people().len();
        assert!(n > 0);
        assert_eq!(out.people.payload.count as usize, n);
        let r = *sim.env().robot();
        for (m, p) in out.people.payload.as_slice().iter().zip(sim.env().people().people()) {
            let (s, c) = r.theta.sin_cos();
            let (x, y) = (r.x + c * m.x - s * m.y, r.y + s * m.x + c * m.y);
            assert!((x - p.x).abs() < 1e-4 && (y - p.y).abs() < 1e-4);
        }
        assert_eq!(out.scan.payload.count as usize, N_RAYS);
        assert!(out.scan.payload.ranges().iter().all(|r| (0.0..=RAY_RANGE_M).contains(r)));
        // Driving forward for a second moves the robot about a metre along its heading.
        for k in 1..=10 {
            let m = Stamped::new(Cycle { k: k - 1, t_ns: 0 }.header(), PlantMotion { v: 1.0, w: 0.0 });
            sim.process(Cycle { k, t_ns: k * 100_000_000 }, &m, &mut out).unwrap();
        }
        let moved = ((out.truth.robot.x - r.x).powi(2) + (out.truth.robot.y - r.y).powi(2)).sqrt();
        assert!((moved - 1.0).abs() < 1e-3 || out.truth.done.is_some(), "moved {moved}");
        // A stale motion (not the previous cycle's) is refused, not guessed.
        let stale = Stamped::new(Cycle { k: 3, t_ns: 0 }.header(), PlantMotion::default());
        assert_eq!(
            sim.process(Cycle { k: 11, t_ns: 0 }, &stale, &mut out),
            Err(StageError::Stale("plant motion"))
        );
    }
}
