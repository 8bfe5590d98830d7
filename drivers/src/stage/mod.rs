//! The drivers' stages of the 10 Hz cycle (see DESIGN.md "One cycle"):
//!
//! | stage | reads | writes |
//! | --- | --- | --- |
//! | [`SimSource`] (`sim`) | the motion the simulated drives produced last period ([`PlantMotion`]) | [`LidarScan`], ground-truth [`People`], [`EpisodeStatus`] |
//! | [`ObserveStage`] (`observe`) | [`People`], [`Groups`], [`BaseState`] | the policy's [`Observation`] |
//! | [`SimBase`] (`base`) | [`SafeCommand`] | wheel commands on a simulated CAN bus; [`BaseState`] (odometry), [`PlantMotion`] |
//!
//! The loop is closed through CAN: [`SimBase`] runs the real CANopen master ([`crate::can::BaseDriver`])
//! against two simulated CiA 402 drives on an in-memory bus, and the simulator moves the robot by the
//! wheel travel those drives actually produced, not by the command.
//!
//! [`ObserveStage`] builds the observation with the planner's ray caster and layout
//! ([`sang_planner::observation`]) over the robot's known map ([`sang_planner::map::KnownMap`]); it
//! lives here because its route guidance is still the simulator's ([`crate::sim::route`]).
//!
//! [`LidarScan`]: sang_runtime::message::LidarScan
//! [`People`]: sang_runtime::message::People
//! [`Groups`]: sang_runtime::message::Groups
//! [`BaseState`]: sang_runtime::message::BaseState
//! [`Observation`]: sang_runtime::message::Observation
//! [`SafeCommand`]: sang_runtime::message::SafeCommand
//! [`PlantMotion`]: sang_runtime::message::PlantMotion
//! [`EpisodeStatus`]: sang_runtime::message::EpisodeStatus

pub mod base;
pub mod observe;
pub mod sim_source;

pub use base::{BaseInput, CandumpSink, DriveRig, MasterBase, SimBase, SimBaseOutput};
pub use observe::{ObserveConfig, ObserveInput, ObserveStage};
pub use sim_source::{SimOutput, SimSource, SimTruth};
