//! sang-planner: from what the robot perceives to a safe velocity command.
//!
//! | module | holds |
//! | --- | --- |
//! | [`robot`] | the robot the policies drive: per-policy limits, the two 14-action tables, unicycle kinematics |
//! | [`map`] | the known map ([`map::KnownMap`]): the hall's walls, as the observation and the route read them |
//! | [`observation`] | ray casting and the 965-float observation layout (the simulator builds its observations with it too) |
//! | [`route`] | route guidance: the shortest way the governed robot can drive, as a point to head for |
//! | [`observe`] | the observation stage: people, groups and odometry -> observation |
//! | [`policy`] | the Fig. 6.4 actor-critic (SANG, Do et al.) with allocation-free inference |
//! | [`shield`] | the clearance shield over the policy's actions |
//! | [`stage`] | the policy and safety stages |
//! | [`safety`] | the safety governor between any policy and the base |
//! | [`reward`] | thesis Eq. 6.1/6.2 and a continuous variant, shared by training and evaluation |
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod map;
pub mod observation;
pub mod observe;
pub mod policy;
pub mod reward;
pub mod robot;
pub mod route;
pub mod safety;
pub mod shield;
pub mod stage;
