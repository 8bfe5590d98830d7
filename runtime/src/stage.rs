//! The stage model (after copper-rs): a stage is built once with its configuration and every buffer,
//! then called with [`Stage::process`] each cycle. No I/O, no clock reads, no allocation inside
//! `process`; the time it may use is the [`Cycle`] it is given.

use crate::message::{status, Header};

/// The cycle being executed: its number and its (executor-owned) time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Cycle {
    /// Cycle number k, from 0.
    pub k: u64,
    /// Time of the cycle, ns since the run started (simulated in lockstep, monotonic in real time).
    pub t_ns: u64,
}

impl Cycle {
    /// A valid [`Header`] for a message produced in this cycle.
    pub const fn header(&self) -> Header {
        Header::valid(self.k, self.t_ns)
    }
    /// A header for this cycle carrying `flags` instead of just [`status::VALID`].
    pub const fn header_with(&self, flags: u32) -> Header {
        let mut h = Header::valid(self.k, self.t_ns);
        h.flags = flags;
        h
    }
    /// A [`status::FAULT`] header for this cycle (the producer failed).
    pub const fn fault_header(&self) -> Header {
        self.header_with(status::FAULT)
    }
}

/// Why a stage could not produce its output this cycle. Static strings only, so reporting an error
/// never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StageError {
    /// An input was malformed (NaN, wrong count, out of order...).
    #[error("bad input: {0}")]
    BadInput(&'static str),
    /// An input was older than the stage accepts.
    #[error("stale input: {0}")]
    Stale(&'static str),
    /// An input was marked FAULT or missing.
    #[error("input unavailable: {0}")]
    Unavailable(&'static str),
    /// The stage itself failed (e.g. a numerical problem).
    #[error("stage fault: {0}")]
    Fault(&'static str),
}

/// A deterministic step of the pipeline.
pub trait Stage {
    /// What the stage reads each cycle (a message or a struct of references to messages).
    type Input: ?Sized;
    /// What the stage writes each cycle; overwritten in place, never reallocated.
    type Output: ?Sized;

    /// Stage name, for reports and the watchdog.
    fn name(&self) -> &'static str;

    /// Computes `output` for `cycle` from `input` and the stage's own state.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        output: &mut Self::Output,
    ) -> Result<(), StageError>;
}
