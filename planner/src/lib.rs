//! sang-planner: ray features, policy inference (SANG, Do et al.), rewards shared with training and the
//! safety governor. Filled in by the navigation and safety issues.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
