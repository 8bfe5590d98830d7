//! sang-planner: ray features, policy inference (SANG, Do et al.), rewards shared with training and the
//! safety governor. Today: [`safety`], the governor between any policy and the base.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod safety;
