//! sang-planner: ray features, policy inference (SANG, Do et al.), rewards shared with training and the
//! safety governor. Today: [`reward`] (thesis Eq. 6.1/6.2 and a
//! continuous variant, shared by training and evaluation) and [`safety`], the governor between any
//! policy and the base.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod map;
pub mod observation;
pub mod policy;
pub mod reward;
pub mod robot;
pub mod safety;
pub mod shield;
pub mod stage;
