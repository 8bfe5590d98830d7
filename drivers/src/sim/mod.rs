//! The real-to-sim crowd simulator of thesis chapter 6: a rectangular hall, humans replaying a
//! recorded (or synthetic) crowd who dodge the robot with ORCA, a unicycle robot with 14 discrete
//! actions per policy, 240 rays over the 240 degrees in front, and episodes that end at the goal, on
//! a collision or after 500 steps.
//!
//! # Pieces
//!
//! | module | holds |
//! | --- | --- |
//! | [`world`] | the hall's walls, built around the crowd with a configurable navigation width |
//! | [`crowd`] | recordings ([`CrowdRecording`]), their 10 Hz interpolation ([`CrowdTracks`]), ORCA humans ([`Crowd`]) |
//! | [`orca`] | ORCA velocities without allocation (`dodgy_2d`'s, bit for bit) |
//! | [`passage`] | the widest free passage a frozen crowd leaves between start and goal (evaluation) |
//! | [`episode`] | one environment ([`Env`]): `reset(seed)`, `step(action)` |
//! | [`vec_env`] | a fixed number of environments stepped together ([`VecEnv`]) |
//!
//! The robot itself (unicycle kinematics, per-policy limits and the two 14-action tables) is the
//! planner's model of the robot it drives ([`sang_planner::robot`]), and the observation (ray
//! casting and its layout) is the planner's too ([`sang_planner::observation`]): the simulator
//! builds the observation with the same code the onboard observation stage runs, and steers its goal
//! bearing with the same route guidance ([`sang_planner::route`]). The hall hands its walls to both
//! as the robot's known map ([`World::map`]).
//!
//! # Rewards live in the planner
//!
//! The simulator computes no reward: it is the world, and what is rewarded is the learner's choice.
//! After each step an [`Env`] exposes the raw geometry and events the
//! reward needs ([`StepInfo`] plus [`Env::people`], [`Env::grouping`]); `sang_planner::reward`
//! defines a `RewardInput` of exactly those fields and pure reward functions over it. The training
//! and evaluation loops (in `sang-tools`) copy one into the other; the same functions therefore
//! score training and evaluation.
//!
//! # Time, units, determinism
//!
//! Metres, radians counter-clockwise from +x, one step = [`DT_S`] = 0.1 s. Every random draw comes
//! from a ChaCha8 generator seeded by `reset(seed)`; nothing reads a clock. `dodgy_2d`'s ORCA
//! drew a thread-local random direction when two agents sit exactly on top of each other with
//! equal velocities ([`orca`] takes +x there); the crowd never hands it such a pair (see
//! [`crowd`]), so the same seed gives the same trajectory bit for bit on the same binary.
//!
//! # Allocation
//!
//! `step` and `reset` allocate nothing (after an environment's first reset). The humans' ORCA is
//! [`orca`], a fixed-capacity port of `dodgy_2d` 0.5.5's agent avoidance that gives the same bits:
//! `dodgy_2d::Agent::compute_avoiding_velocity` collected its constraint lines into a fresh `Vec`
//! on every call and built another per constraint in its infeasible-case fallback, which the
//! onboard loop measured as 0.09 allocations per cycle (`sang bench latency --cycles 20000`,
//! synthetic scenario, shipped SANG policy; 0 since).

pub mod crowd;
pub mod episode;
pub mod orca;
pub mod passage;
pub mod vec_env;
pub mod world;

pub use crowd::{
    Crowd, CrowdParams, CrowdRecording, CrowdTracks, Human, HumanMode, RecordedFrame, TrackSample,
};
pub use episode::{CrowdSource, DoneReason, Env, EnvConfig, StepInfo, StepOutcome};
pub use passage::{passage_clearance, PASSAGE_CELL_M};
pub use vec_env::VecEnv;
pub use world::{World, WorldConfig};

/// Control period: the loop's 10 Hz.
pub const DT_S: f32 = 0.1;
// The simulated humans' torso discs are the discs the observation draws people as.
use sang_planner::observation::HUMAN_RADIUS_M;

/// Bad input to the simulator: a recording it cannot replay, a configuration it cannot build, a
/// call it cannot serve. Nothing in the simulator panics on input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("crowd recording has no frames")]
    EmptyRecording,
    #[error("frame {index}: time {t} is not finite or not later than the previous frame's")]
    FrameTime { index: usize, t: f64 },
    #[error("frame {index}: person {id} has a non-finite coordinate")]
    NonFinite { index: usize, id: u32 },
    #[error("frame {index}: person id {id} appears twice")]
    DuplicateId { index: usize, id: u32 },
    #[error("frame {index}: grouping covers {grouping} people but the frame has {people}")]
    GroupingMismatch { index: usize, grouping: usize, people: usize },
    #[error("frame {index} overflowed its capacity of {capacity} people")]
    FrameOverflow { index: usize, capacity: usize },
    #[error("the recording has more than {capacity} distinct people")]
    TooManyTracks { capacity: usize },
    #[error("invalid simulator configuration: {0}")]
    Config(String),
    #[error("invalid simulator configuration: {0}")]
    Route(#[from] sang_planner::route::RouteError),
    #[error("action {action} is not in 0..{}", sang_planner::robot::N_ACTIONS)]
    InvalidAction { action: usize },
    #[error("observation buffer has {got} floats, expected {expected}")]
    ObservationLength { got: usize, expected: usize },
    #[error("step called on a finished episode; call reset first")]
    EpisodeOver,
}
