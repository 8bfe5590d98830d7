//! sang-runtime: what every stage shares — message types and topic names, the stage trait, clocks,
//! the lockstep executor with latency histograms and a replay digest, the MCAP recorder/replayer,
//! iceoryx2 transport helpers, the watchdog and the allocation counter.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod affinity;
pub mod alloc_counter;
pub mod clock;
pub mod executor;
pub mod ipc;
pub mod message;
pub mod realtime;
pub mod record;
pub mod stage;
pub mod topics;
pub mod watchdog;
