//! The in-process lockstep executor: every stage in one thread, cycle by cycle, on simulated time.
//!
//! A [`Pipeline`] owns its stages and the message buffers between them and says, once per cycle, in
//! which order they run ([`CycleCtx::stage`]) and which messages go out on which topic
//! ([`CycleCtx::publish`]). The executor owns time: it hands every stage the cycle's simulated time,
//! measures each stage with its own [`TimeSource`] into a preallocated latency histogram, counts
//! deadline overruns against per-stage and per-cycle budgets, folds every published message into a
//! running [`Digest`] and forwards it to an optional [`MessageSink`] (the recorder). Nothing in a cycle
//! allocates once the executor is built.

use crate::alloc_counter::allocations;
use crate::clock::{LockstepClock, TimeSource};
use crate::message::{Payload, Stamped, MAX_STAGES};
use crate::stage::{Cycle, Stage, StageError};
use crate::topics::TopicInfo;
use crate::watchdog::StageHealth;
use hdrhistogram::Histogram;

/// Highest duration the histograms resolve, ns (10 s); longer durations are recorded as this.
pub const HISTOGRAM_MAX_NS: u64 = 10_000_000_000;

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// A running 64-bit FNV-1a digest over (topic index as u16 LE, message bytes) of every published
/// message, in publish order. Written out (eight lines) rather than taken from the `fnv` crate because
/// that crate's hasher is neither `Copy` nor `Debug`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Digest {
    h: u64,
    messages: u64,
}

impl Default for Digest {
    fn default() -> Self {
        Self { h: FNV_OFFSET, messages: 0 }
    }
}

impl Digest {
    fn write(&mut self, bytes: &[u8]) {
        let mut h = self.h;
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(FNV_PRIME);
        }
        self.h = h;
    }
    /// Folds one message in.
    pub fn add(&mut self, topic: u16, bytes: &[u8]) {
        self.write(&topic.to_le_bytes());
        self.write(bytes);
        self.messages += 1;
    }
    /// The digest so far.
    pub fn value(&self) -> u64 {
        self.h
    }
    /// Messages folded in.
    pub fn messages(&self) -> u64 {
        self.messages
    }
}

/// Receives every published message (the recorder; a transport bridge).
pub trait MessageSink {
    /// `bytes` of one message on `topic` (index into the executor's topic table) in `cycle`.
    /// An error is counted by the executor and the run goes on.
    fn on_message(&mut self, topic: &TopicInfo, cycle: Cycle, bytes: &[u8]) -> Result<(), SinkError>;
}

/// A sink failed to take a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("message sink failed: {0}")]
pub struct SinkError(pub &'static str);

/// A stage's name and deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StageSpec {
    /// Name (must match [`Stage::name`] of the stage run at this index, checked in debug builds).
    pub name: &'static str,
    /// Deadline for one `process` call, ns.
    pub budget_ns: u64,
}

/// Configuration of an executor.
#[derive(Debug, Clone, Copy)]
pub struct ExecutorConfig<'a> {
    /// The stages, in the order the pipeline runs them (at most [`MAX_STAGES`]).
    pub stages: &'a [StageSpec],
    /// Topics the pipeline publishes on (indices are [`CycleCtx::publish`]'s `topic`).
    pub topics: &'static [TopicInfo],
    /// Deadline for a whole cycle (every stage plus the executor's bookkeeping), ns.
    pub cycle_budget_ns: u64,
    /// Simulated cycle period, ns.
    pub period_ns: u64,
}

/// Measurements of one stage.
#[derive(Debug, Clone)]
pub struct StageStats {
    /// Name.
    pub name: &'static str,
    /// Deadline, ns.
    pub budget_ns: u64,
    /// `process` calls.
    pub runs: u64,
    /// Calls that returned an error.
    pub errors: u64,
    /// Calls that took longer than the budget.
    pub overruns: u64,
    /// Last cycle the stage completed without error.
    pub last_ok_cycle: Option<u64>,
    /// Last error.
    pub last_error: Option<StageError>,
    /// Cycle of the most recent call, and whether that call overran / returned an error (what the
    /// watchdog reads through [`CycleCtx::health`]).
    pub last_run_cycle: Option<u64>,
    /// The most recent call overran its budget.
    pub last_overran: bool,
    /// The most recent call returned an error.
    pub last_errored: bool,
    /// Heap allocations made inside `process` since start (counted only when the binary installs
    /// [`crate::alloc_counter::CountingAllocator`]; otherwise 0).
    pub allocations: u64,
    /// Duration of the last call, ns (exact).
    pub last_ns: u64,
    /// Longest call, ns (exact; the histogram rounds to 3 significant digits).
    pub worst_ns: u64,
    /// Durations, ns.
    pub histogram: Histogram<u64>,
    /// Onboard work (the default). A simulator stage in a lockstep run is not: see
    /// [`LockstepExecutor::set_offboard`].
    pub onboard: bool,
}

impl StageStats {
    /// Duration at quantile `q` (0..=1), ns.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        self.histogram.value_at_quantile(q)
    }
    /// Longest duration, ns (exact).
    pub fn max_ns(&self) -> u64 {
        self.worst_ns
    }
}

/// The executor could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ExecutorError {
    /// More stages than [`MAX_STAGES`].
    #[error("{0} stages configured, at most {MAX_STAGES} supported")]
    TooManyStages(usize),
    /// More topics than fit the digest's u16 topic index.
    #[error("{0} topics configured, at most 65535 supported")]
    TooManyTopics(usize),
    /// The histogram could not be created.
    #[error("latency histogram: {0}")]
    Histogram(String),
}

/// What one cycle did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleReport {
    /// The cycle.
    pub cycle: Cycle,
    /// Measured duration, ns.
    pub duration_ns: u64,
    /// Whether the cycle exceeded its budget.
    pub overrun: bool,
    /// Stage errors this cycle.
    pub stage_errors: u32,
    /// Stage overruns this cycle.
    pub stage_overruns: u32,
    /// Digest after the cycle.
    pub digest: u64,
}

/// A fixed pipeline of stages: runs them in order for one cycle through `ctx`.
pub trait Pipeline {
    /// One cycle: call [`CycleCtx::stage`] for every stage in the configured order and
    /// [`CycleCtx::publish`] for every message that goes out.
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>);
}

/// The executor's services during one cycle.
pub struct CycleCtx<'a> {
    cycle: Cycle,
    timer: &'a mut dyn TimeSource,
    stats: &'a mut [StageStats],
    topics: &'static [TopicInfo],
    digest: &'a mut Digest,
    sink: Option<&'a mut dyn MessageSink>,
    counters: &'a mut Counters,
    errors: u32,
    overruns: u32,
}

impl core::fmt::Debug for CycleCtx<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CycleCtx").field("cycle", &self.cycle).finish_non_exhaustive()
    }
}

impl CycleCtx<'_> {
    /// The cycle being run.
    pub fn cycle(&self) -> Cycle {
        self.cycle
    }

    /// Runs `stage` (configured at index `id`) on `input` into `output`, timing it.
    /// An unknown `id` is counted in [`Counters::bad_stage_ids`] and the stage still runs, untimed.
    pub fn stage<S: Stage + ?Sized>(
        &mut self,
        id: usize,
        stage: &mut S,
        input: &S::Input,
        output: &mut S::Output,
    ) -> Result<(), StageError> {
        let a0 = allocations();
        let t0 = self.timer.now_ns();
        let r = crate::stage::run(stage, self.cycle, input, output);
        let dt = self.timer.now_ns().saturating_sub(t0);
        let allocs = allocations() - a0;
        let Some(st) = self.stats.get_mut(id) else {
            self.counters.bad_stage_ids += 1;
            return r;
        };
        debug_assert_eq!(st.name, stage.name(), "stage {id} run out of configured order");
        st.runs += 1;
        st.allocations += allocs;
        st.last_ns = dt;
        st.worst_ns = st.worst_ns.max(dt);
        st.histogram.saturating_record(dt.clamp(1, HISTOGRAM_MAX_NS));
        st.last_run_cycle = Some(self.cycle.k);
        st.last_overran = dt > st.budget_ns;
        st.last_errored = r.is_err();
        if st.last_overran {
            st.overruns += 1;
            self.overruns += 1;
        }
        match r {
            Ok(()) => st.last_ok_cycle = Some(self.cycle.k),
            Err(e) => {
                st.errors += 1;
                st.last_error = Some(e);
                self.errors += 1;
            }
        }
        r
    }

    /// Stage `id`'s health as the watchdog wants it: the last cycle it completed, and whether its most
    /// recent call (this cycle's, or the previous one's for a stage that runs after the asker) overran
    /// or failed. An unknown `id` reads as a stage that never ran.
    pub fn health(&self, id: usize) -> StageHealth {
        let Some(st) = self.stats.get(id) else { return StageHealth::default() };
        let recent = st.last_run_cycle.is_some_and(|c| c + 1 >= self.cycle.k);
        StageHealth {
            last_cycle: st.last_ok_cycle,
            overran: recent && st.last_overran,
            errored: recent && st.last_errored,
        }
    }

    /// Publishes `msg` on topic `topic` (index into the configured topics): folds it into the digest
    /// and hands it to the sink. A wrong index or a payload whose schema does not match the topic is
    /// counted in [`Counters::bad_publishes`] and dropped.
    pub fn publish<T: Payload>(&mut self, topic: usize, msg: &Stamped<T>) {
        let Some(info) = self.topics.get(topic) else {
            self.counters.bad_publishes += 1;
            return;
        };
        if info.schema != T::SCHEMA {
            self.counters.bad_publishes += 1;
            return;
        }
        let bytes = msg.as_bytes();
        self.digest.add(topic as u16, bytes);
        self.counters.published += 1;
        if let Some(sink) = self.sink.as_deref_mut() {
            if sink.on_message(info, self.cycle, bytes).is_err() {
                self.counters.sink_errors += 1;
            }
        }
    }
}

/// Executor-wide counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles over the cycle budget.
    pub cycle_overruns: u64,
    /// Messages published.
    pub published: u64,
    /// Publishes dropped (unknown topic or schema mismatch).
    pub bad_publishes: u64,
    /// Stage calls with an unconfigured index.
    pub bad_stage_ids: u64,
    /// Messages the sink failed to take.
    pub sink_errors: u64,
    /// Cycles whose onboard time (the cycle less its off-board stages) was over the onboard cycle
    /// budget; equal to `cycle_overruns` when every stage is onboard.
    pub onboard_cycle_overruns: u64,
}

/// Runs a [`Pipeline`] cycle by cycle on a [`LockstepClock`].
pub struct LockstepExecutor<T: TimeSource> {
    clock: LockstepClock,
    timer: T,
    stats: Vec<StageStats>,
    topics: &'static [TopicInfo],
    cycle_budget_ns: u64,
    cycle_hist: Histogram<u64>,
    /// Deadline and durations of a cycle's onboard part (the cycle less its off-board stages).
    onboard_budget_ns: u64,
    onboard_hist: Histogram<u64>,
    digest: Digest,
    counters: Counters,
}

impl<T: TimeSource> core::fmt::Debug for LockstepExecutor<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LockstepExecutor")
            .field("next_cycle", &self.clock.peek())
            .field("counters", &self.counters)
            .field("digest", &self.digest.value())
            .finish_non_exhaustive()
    }
}

fn histogram() -> Result<Histogram<u64>, ExecutorError> {
    Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, 3).map_err(|e| ExecutorError::Histogram(e.to_string()))
}

impl<T: TimeSource> LockstepExecutor<T> {
    /// Builds the executor (all allocation happens here).
    pub fn new(config: ExecutorConfig<'_>, timer: T) -> Result<Self, ExecutorError> {
        if config.stages.len() > MAX_STAGES {
            return Err(ExecutorError::TooManyStages(config.stages.len()));
        }
        if config.topics.len() > usize::from(u16::MAX) {
            return Err(ExecutorError::TooManyTopics(config.topics.len()));
        }
        let mut stats = Vec::with_capacity(config.stages.len());
        for s in config.stages {
            stats.push(StageStats {
                name: s.name,
                budget_ns: s.budget_ns,
                runs: 0,
                errors: 0,
                overruns: 0,
                last_ok_cycle: None,
                last_error: None,
                last_run_cycle: None,
                last_overran: false,
                last_errored: false,
                allocations: 0,
                last_ns: 0,
                worst_ns: 0,
                histogram: histogram()?,
                onboard: true,
            });
        }
        Ok(Self {
            clock: LockstepClock::new(config.period_ns),
            timer,
            stats,
            topics: config.topics,
            cycle_budget_ns: config.cycle_budget_ns,
            cycle_hist: histogram()?,
            onboard_budget_ns: config.cycle_budget_ns,
            onboard_hist: histogram()?,
            digest: Digest::default(),
            counters: Counters::default(),
        })
    }

    /// Runs one cycle of `pipeline`, optionally feeding every published message to `sink`.
    pub fn step(&mut self, pipeline: &mut impl Pipeline, sink: Option<&mut dyn MessageSink>) -> CycleReport {
        let cycle = self.clock.tick();
        let t0 = self.timer.now_ns();
        let (errors, overruns) = {
            let mut ctx = CycleCtx {
                cycle,
                timer: &mut self.timer,
                stats: &mut self.stats,
                topics: self.topics,
                digest: &mut self.digest,
                sink: match sink {
                    Some(s) => Some(s as &mut dyn MessageSink),
                    None => None,
                },
                counters: &mut self.counters,
                errors: 0,
                overruns: 0,
            };
            pipeline.run_cycle(&mut ctx);
            (ctx.errors, ctx.overruns)
        };
        let dt = self.timer.now_ns().saturating_sub(t0);
        self.cycle_hist.saturating_record(dt.clamp(1, HISTOGRAM_MAX_NS));
        let overrun = dt > self.cycle_budget_ns;
        self.counters.cycles += 1;
        if overrun {
            self.counters.cycle_overruns += 1;
        }
        let offboard_ns: u64 = self
            .stats
            .iter()
            .filter(|s| !s.onboard && s.last_run_cycle == Some(cycle.k))
            .map(|s| s.last_ns)
            .sum();
        let onboard_dt = dt.saturating_sub(offboard_ns);
        self.onboard_hist.saturating_record(onboard_dt.clamp(1, HISTOGRAM_MAX_NS));
        if onboard_dt > self.onboard_budget_ns {
            self.counters.onboard_cycle_overruns += 1;
        }
        CycleReport {
            cycle,
            duration_ns: dt,
            overrun,
            stage_errors: errors,
            stage_overruns: overruns,
            digest: self.digest.value(),
        }
    }

    /// Runs `n` cycles without a sink; returns the last report (`None` when `n == 0`).
    pub fn run(&mut self, pipeline: &mut impl Pipeline, n: u64) -> Option<CycleReport> {
        let mut last = None;
        for _ in 0..n {
            last = Some(self.step(pipeline, None));
        }
        last
    }

    /// Per-stage measurements, in configured order.
    pub fn stages(&self) -> &[StageStats] {
        &self.stats
    }
    /// Whole-cycle durations, ns.
    pub fn cycle_histogram(&self) -> &Histogram<u64> {
        &self.cycle_hist
    }

    /// Marks stage `id` as off-board: a simulator that stands in for the world (rendering a camera
    /// image, say) in a lockstep run, whose time is no part of what the robot's computer would
    /// spend. Its time is taken out of each cycle's onboard time, which is judged against
    /// `onboard_cycle_budget_ns`; its overruns and allocations are kept in its [`StageStats`] but
    /// left out of [`Self::onboard_deadline_misses`]. Nothing a stage computes changes. Returns
    /// `false` for an unknown `id`.
    pub fn set_offboard(&mut self, id: usize, onboard_cycle_budget_ns: u64) -> bool {
        let Some(st) = self.stats.get_mut(id) else { return false };
        st.onboard = false;
        self.onboard_budget_ns = onboard_cycle_budget_ns;
        true
    }

    /// Durations of each cycle's onboard part (the whole cycle less its off-board stages), ns.
    pub fn onboard_cycle_histogram(&self) -> &Histogram<u64> {
        &self.onboard_hist
    }

    /// Deadline misses of onboard work: onboard stages' overruns plus cycles whose onboard part
    /// overran (all deadline misses when every stage is onboard).
    pub fn onboard_deadline_misses(&self) -> u64 {
        let stages: u64 = self.stats.iter().filter(|s| s.onboard).map(|s| s.overruns).sum();
        stages + self.counters.onboard_cycle_overruns
    }
    /// The running digest.
    pub fn digest(&self) -> &Digest {
        &self.digest
    }
    /// Executor-wide counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    /// The cycle the next [`Self::step`] runs.
    pub fn next_cycle(&self) -> Cycle {
        self.clock.peek()
    }
    /// Stage overruns summed over stages.
    pub fn stage_overruns(&self) -> u64 {
        self.stats.iter().map(|s| s.overruns).sum()
    }
}
