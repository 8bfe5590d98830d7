//! The drivers' stages of the 10 Hz cycle (see DESIGN.md "One cycle"):
//!
//! | stage | reads | writes |
//! | --- | --- | --- |
//! | [`SimSource`] (`sim`) | the motion the simulated drives produced last period ([`PlantMotion`]) | [`LidarScan`], ground-truth [`People`], [`EpisodeStatus`] |
//! | [`SimBase`] (`base`) | [`SafeCommand`] | wheel commands on a simulated CAN bus; [`BaseState`] (odometry), [`PlantMotion`] |
//!
//! The loop is closed through CAN: [`SimBase`] runs the real CANopen master ([`crate::can::BaseDriver`])
//! against two simulated CiA 402 drives on an in-memory bus, and the simulator moves the robot by the
//! wheel travel those drives actually produced, not by the command.
//!
//! Between them the observation stage (`sang_planner::observe`) turns people, groups and odometry
//! into the policy's observation.
//!
//! [`LidarScan`]: sang_runtime::message::LidarScan
//! [`People`]: sang_runtime::message::People
//! [`BaseState`]: sang_runtime::message::BaseState
//! [`SafeCommand`]: sang_runtime::message::SafeCommand
//! [`PlantMotion`]: sang_runtime::message::PlantMotion
//! [`EpisodeStatus`]: sang_runtime::message::EpisodeStatus

pub mod base;
pub mod sim_source;

pub use base::{BaseInput, CandumpSink, DriveRig, MasterBase, SimBase, SimBaseOutput};
pub use sim_source::{SimOutput, SimSource, SimTruth};
