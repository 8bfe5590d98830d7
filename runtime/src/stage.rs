//! The stage model (after copper-rs): a stage is built once with its configuration and every buffer,
//! then called with [`Stage::process`] each cycle. No I/O, no clock reads, no allocation inside
//! `process`; the time it may use is the [`Cycle`] it is given. A stage that fails says why and
//! nothing else: whoever runs it ([`run`]) marks its output FAULT, so consumers refuse it. Between
//! cycles an executor may call its [`Lifecycle`] hooks: an operator's reset, and what a stage does
//! on time alone.

use core::time::Duration;

use crate::message::{status, Header, Payload, Stamped};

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

/// What a stage writes each cycle: one message, or several (a source's scan, people and episode),
/// each with its own header.
pub trait StageOutput {
    /// Marks every message in the output as a failed producer's in `cycle` ([`Cycle::fault_header`]),
    /// leaving the payloads as the stage left them.
    fn mark_fault(&mut self, cycle: Cycle);
}

impl<T: Payload> StageOutput for Stamped<T> {
    fn mark_fault(&mut self, cycle: Cycle) {
        self.header = cycle.fault_header();
    }
}

/// What happens to a stage between its cycles, apart from its message types (so an executor can
/// reach every stage it runs alike, as `&mut dyn Lifecycle`). Every [`Stage`] has one.
pub trait Lifecycle {
    /// An operator's reset, between cycles, e.g. once the cause of a latched stop is gone: the stage
    /// lets go of what it latched or carried over from the cycles before (a latched stop, a
    /// recurrent state, a plan), so the next cycle judges afresh. Configuration, buffers and
    /// counters stay; a cause that still holds latches again in the next cycle. No default: each
    /// stage says what it carries over, and one that carries nothing says so with an empty body.
    fn reset(&mut self);

    /// When the stage next has something to do on time alone, before a cycle gives it input
    /// ([`Lifecycle::between_cycles`]), in stage time (since the run started, as [`Cycle::t_ns`]);
    /// `None`: nothing.
    fn due_between_cycles(&self) -> Option<Duration> {
        None
    }

    /// Between two cycles at stage time `now`, at or after [`Lifecycle::due_between_cycles`]: what
    /// the stage does with no new input (the base stops drives whose command has lapsed); true if
    /// it did anything (sent something). Called by executors in which time passes between cycles
    /// (the multi-process nodes in real time); in lockstep none does. Nothing by default.
    fn between_cycles(&mut self, now: Duration) -> bool {
        let _ = now;
        false
    }
}

/// A deterministic step of the pipeline; its [`Lifecycle`] says what happens between its cycles.
pub trait Stage: Lifecycle {
    /// What the stage reads each cycle (a message or a struct of references to messages).
    type Input: ?Sized;
    /// What the stage writes each cycle; overwritten in place, never reallocated.
    type Output: StageOutput + ?Sized;

    /// Stage name, for reports and the watchdog.
    fn name(&self) -> &'static str;

    /// Computes `output` for `cycle` from `input` and the stage's own state. On an error the
    /// stage need not touch the headers: [`run`] marks the output FAULT.
    fn process(
        &mut self,
        cycle: Cycle,
        input: &Self::Input,
        output: &mut Self::Output,
    ) -> Result<(), StageError>;
}

/// Runs `stage` for `cycle`, the one way every executor calls [`Stage::process`]: a stage that
/// fails leaves its output marked FAULT ([`StageOutput::mark_fault`]), whatever it had written.
pub fn run<S: Stage + ?Sized>(
    stage: &mut S,
    cycle: Cycle,
    input: &S::Input,
    output: &mut S::Output,
) -> Result<(), StageError> {
    let r = stage.process(cycle, input, output);
    if r.is_err() {
        output.mark_fault(cycle);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::VelocityCommand;

    /// Writes a valid command, then fails on odd cycles, as a stage that gave up halfway would.
    struct HalfwayFailing;

    impl Lifecycle for HalfwayFailing {
        fn reset(&mut self) {}
    }

    impl Stage for HalfwayFailing {
        type Input = ();
        type Output = Stamped<VelocityCommand>;
        fn name(&self) -> &'static str {
            "halfway"
        }
        fn process(&mut self, cycle: Cycle, _: &(), out: &mut Self::Output) -> Result<(), StageError> {
            out.header = cycle.header();
            out.payload.v = 0.5;
            if cycle.k % 2 == 1 {
                return Err(StageError::Fault("odd cycle"));
            }
            Ok(())
        }
    }

    #[test]
    fn the_runner_marks_a_failing_stages_output_fault_and_leaves_a_good_one_valid() {
        let mut out = Stamped::<VelocityCommand>::default();
        let ok = Cycle { k: 2, t_ns: 200 };
        assert_eq!(run(&mut HalfwayFailing, ok, &(), &mut out), Ok(()));
        assert_eq!(out.header, ok.header());
        let failed = Cycle { k: 3, t_ns: 300 };
        assert_eq!(run(&mut HalfwayFailing, failed, &(), &mut out), Err(StageError::Fault("odd cycle")));
        assert_eq!(out.header, failed.fault_header(), "whatever the stage wrote in the header");
        assert!(!out.header.current(3));
        assert_eq!(out.payload.v, 0.5, "the payload is the stage's");
    }
}
