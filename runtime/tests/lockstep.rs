//! The lockstep executor: zero allocations per cycle, determinism, overrun counting.

mod common;

use common::{ToyPipeline, STAGES};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::clock::{FakeClock, FakeClockHandle, MonotonicClock};
use sang_runtime::executor::{CycleCtx, ExecutorConfig, LockstepExecutor, Pipeline, StageSpec};
use sang_runtime::message::{SafeCommand, Stamped, CYCLE_NS};
use sang_runtime::stage::{Cycle, Lifecycle, Stage, StageError};
use sang_runtime::topics::{self, idx};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn config() -> ExecutorConfig<'static> {
    ExecutorConfig { stages: &STAGES, topics: &topics::ALL, cycle_budget_ns: 50_000_000, period_ns: CYCLE_NS }
}

#[test]
fn a_cycle_allocates_nothing_over_thousands_of_cycles() {
    let mut pipeline = ToyPipeline::new(42);
    let mut exec = LockstepExecutor::new(config(), MonotonicClock::default()).unwrap();
    exec.step(&mut *pipeline, None); // warm-up (lazy statics, first histogram touch)
    let (_, allocs) = count_allocations(|| {
        for _ in 0..5_000 {
            exec.step(&mut *pipeline, None);
        }
    });
    assert_eq!(allocs, 0, "allocations in 5000 cycles");
    assert_eq!(exec.counters().cycles, 5_001);
    assert_eq!(exec.counters().published, 5_001 * 5);
    assert_eq!(exec.counters().bad_publishes, 0);
    for s in exec.stages() {
        assert_eq!(s.runs, 5_001, "{}", s.name);
        assert_eq!(s.histogram.len(), 5_001);
        assert_eq!(s.errors, 0, "{}: {:?}", s.name, s.last_error);
        assert_eq!(s.allocations, 0, "{}", s.name);
    }
    // Capacity overflows were reported in the messages (every 7th scan), not lost.
    assert!(pipeline.scan.payload.count as usize <= sang_runtime::message::MAX_BEAMS);
}

fn run(seed: u64, cycles: u64) -> (u64, u64) {
    let mut pipeline = ToyPipeline::new(seed);
    let mut exec = LockstepExecutor::new(config(), MonotonicClock::default()).unwrap();
    let last = exec.run(&mut *pipeline, cycles).unwrap();
    assert_eq!(last.cycle, Cycle { k: cycles - 1, t_ns: (cycles - 1) * CYCLE_NS });
    (last.digest, exec.digest().messages())
}

#[test]
fn two_runs_give_identical_digests_and_a_different_seed_does_not() {
    let a = run(7, 2_000);
    let b = run(7, 2_000);
    assert_eq!(a, b);
    assert_eq!(a.1, 2_000 * 5);
    let c = run(8, 2_000);
    assert_ne!(a.0, c.0);
}

/// "Takes" a scripted time per cycle on the fake clock, or fails on cycles divisible by 5.
#[derive(Debug)]
struct Sleeper {
    name: &'static str,
    clock: FakeClockHandle,
    script_ns: [u64; 4],
}

impl Lifecycle for Sleeper {
    fn reset(&mut self) {}
}

impl Stage for Sleeper {
    type Input = ();
    type Output = Stamped<SafeCommand>;
    fn name(&self) -> &'static str {
        self.name
    }
    fn process(&mut self, cycle: Cycle, _: &(), out: &mut Self::Output) -> Result<(), StageError> {
        self.clock.advance(self.script_ns[(cycle.k % 4) as usize]);
        out.header = cycle.header();
        if self.name == "a" && cycle.k.is_multiple_of(10) {
            // A misbehaving stage: the executor attributes the allocation to it.
            std::hint::black_box(Box::new(cycle.k));
        }
        if self.name == "b" && cycle.k.is_multiple_of(5) {
            return Err(StageError::Fault("scripted"));
        }
        Ok(())
    }
}

#[derive(Debug)]
struct Two {
    a: Sleeper,
    b: Sleeper,
    out_a: Stamped<SafeCommand>,
    out_b: Stamped<SafeCommand>,
}

impl Pipeline for Two {
    fn run_cycle(&mut self, ctx: &mut CycleCtx<'_>) {
        let _ = ctx.stage(0, &mut self.a, &(), &mut self.out_a);
        ctx.publish(idx::SAFE_CMD, &self.out_a);
        let _ = ctx.stage(1, &mut self.b, &(), &mut self.out_b);
        ctx.publish(idx::SAFE_CMD, &self.out_b);
        // Wrong topic for the payload: counted and dropped.
        ctx.publish(idx::SCAN, &self.out_b);
    }
}

#[test]
fn overruns_are_counted_per_stage_and_per_cycle_with_a_fake_clock() {
    const MS: u64 = 1_000_000;
    let (clock, handle) = FakeClock::new();
    let stages = [StageSpec { name: "a", budget_ns: 2 * MS }, StageSpec { name: "b", budget_ns: 5 * MS }];
    let cfg = ExecutorConfig {
        stages: &stages,
        topics: &topics::ALL,
        cycle_budget_ns: 8 * MS,
        period_ns: CYCLE_NS,
    };
    let mut exec = LockstepExecutor::new(cfg, clock).unwrap();
    let mut p = Two {
        // a: 1, 3, 1, 3 ms -> overruns on k % 4 == 1, 3
        a: Sleeper { name: "a", clock: handle.clone(), script_ns: [MS, 3 * MS, MS, 3 * MS] },
        // b: 4, 4, 6, 6 ms -> overruns on k % 4 == 2, 3
        b: Sleeper { name: "b", clock: handle, script_ns: [4 * MS, 4 * MS, 6 * MS, 6 * MS] },
        out_a: Stamped::default(),
        out_b: Stamped::default(),
    };
    let mut reports = Vec::new();
    for _ in 0..100 {
        reports.push(exec.step(&mut p, None));
    }
    let [a, b] = exec.stages() else { panic!("two stages") };
    assert_eq!((a.runs, a.overruns, a.errors), (100, 50, 0));
    assert_eq!((b.runs, b.overruns, b.errors), (100, 50, 20));
    assert_eq!(b.last_error, Some(StageError::Fault("scripted")));
    assert_eq!(b.last_ok_cycle, Some(99));
    // Cycle totals 5, 7, 7, 9 ms against 8 ms: one overrun in four.
    assert_eq!(exec.counters().cycle_overruns, 25);
    assert_eq!(reports[3].duration_ns, 9 * MS);
    assert!(reports[3].overrun && !reports[2].overrun);
    assert_eq!((reports[3].stage_overruns, reports[0].stage_errors), (2, 1));
    assert_eq!(a.max_ns(), 3 * MS);
    assert!(b.quantile_ns(0.5) >= 4 * MS - 4 * MS / 1000);
    assert_eq!(exec.counters().bad_publishes, 100);
    assert_eq!(exec.stage_overruns(), 100);
    assert_eq!((a.allocations, b.allocations), (10, 0));
}
