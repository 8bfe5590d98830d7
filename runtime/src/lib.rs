//! sang-runtime: what every stage shares — allocation accounting today; message types, executors,
//! clocks, the watchdog and the MCAP recorder as the runtime issue lands.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod alloc_counter;
