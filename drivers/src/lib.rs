//! sang-drivers: sources and sinks of the loop. Today: the seeded synthetic crowd generator that
//! seeds the simulator and gives tests data on a fresh clone.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod synthetic;
