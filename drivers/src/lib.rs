//! sang-drivers: sources and sinks of the loop: [`synthetic`] (seeded reception crowds that seed the
//! simulator and give tests data on a fresh clone) and [`can`] (the CANopen CiA 402 base driver, its
//! buses and a simulated drive), [`sim`] (the real-to-sim crowd world the policies train and are
//! evaluated in) and [`sensors`] (the LiDAR and depth camera rendered from that world).
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod can;
pub mod sensors;
pub mod sim;
pub mod stage;
pub mod synthetic;
