//! The counting allocator over the whole in-process stack: no stage of the onboard cycle and nothing
//! in the executor allocates per cycle, over thousands of cycles after warm-up, live (the
//! simulator included: its ORCA is the fixed-capacity `sang_drivers::sim::orca`, where `dodgy_2d`
//! allocated about 0.09 times per cycle) and replayed, end to end.

mod common;

use common::{policy_file, run_args, temp_dir};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::LockstepExecutor;
use sang_stack::graph::stage_specs;
use sang_stack::replay::{self, ReplaySource};
use sang_stack::robot;
use sang_stack::run;
use sang_stack::{executor_config, GroupsMethod, PeopleSource, Stack};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const CYCLES: u64 = 3_000;

#[test]
fn the_live_stack_allocates_nothing_per_cycle() {
    // The shipped policy, which drives into the crowd so that people avoid it (ORCA runs); the
    // untrained test fixture mostly turns on the spot far from everyone.
    let shipped = sang_tools::eval::nav::shipped_policy(sang_planner::robot::PolicyKind::Sang, true);
    let policy = robot::load_policy(&shipped).unwrap();
    let scenario = robot::scenario("synthetic").unwrap();
    let specs = stage_specs("sim", PeopleSource::GroundTruth);
    let mut exec = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default()).unwrap();
    // Warm-up: one whole episode (first touches of histograms, lazy statics).
    let (mut stack, _) =
        Stack::simulated(&scenario, 0, &policy, GroupsMethod::Igrowl, PeopleSource::GroundTruth).unwrap();
    for _ in 0..600 {
        exec.step(&mut *stack, None);
        if stack.msgs.sim.truth.done.is_some() {
            break;
        }
    }
    let before: Vec<u64> = exec.stages().iter().map(|s| s.allocations).collect();
    let start = exec.counters().cycles;
    let mut in_steps = 0;
    let mut orca_calls = 0;
    let mut episode = 1;
    // At least CYCLES cycles, and on until some human has avoided the robot (in most episodes the
    // robot stops short of the crowd; about one in ten brings it close), at most 10 x CYCLES.
    let enough = |cycles: u64, orca_calls: u64| cycles >= 10 * CYCLES || (cycles >= CYCLES && orca_calls > 0);
    while !enough(exec.counters().cycles - start, orca_calls) {
        let (mut stack, _) =
            Stack::simulated(&scenario, episode, &policy, GroupsMethod::Igrowl, PeopleSource::GroundTruth)
                .unwrap();
        episode += 1;
        let (_, n) = count_allocations(|| {
            while exec.counters().cycles - start < 10 * CYCLES {
                exec.step(&mut *stack, None);
                if stack.msgs.sim.truth.done.is_some() {
                    break;
                }
            }
        });
        in_steps += n;
        if let sang_stack::Source::Sim(sim) = stack.source() {
            orca_calls += sim.env().crowd().orca_calls();
        }
    }
    let delta: Vec<(&str, u64)> =
        exec.stages().iter().zip(&before).map(|(s, b)| (s.name, s.allocations - b)).collect();
    let cycles = exec.counters().cycles - start;
    for &(name, n) in &delta {
        assert_eq!(n, 0, "stage {name} allocated {n} times in {cycles} cycles");
    }
    assert_eq!(in_steps, 0, "the executor and publishing allocated {in_steps} times");
    assert!(orca_calls > 0, "no human avoided the robot: ORCA was not exercised");
    eprintln!("{cycles} live cycles over {} episodes, {orca_calls} ORCA calls: no allocation", episode - 1);
}

#[test]
fn the_replayed_stack_allocates_nothing_per_cycle_end_to_end() {
    let scratch = temp_dir("alloc-replay");
    let dir = scratch.path().to_path_buf();
    let policy_path = policy_file(&dir, 12);
    let mut recordings = Vec::new();
    for seed in 0..3 {
        let file = dir.join(format!("r{seed}.mcap"));
        run::execute(&run_args(&policy_path, seed, 50.0, Some(file.clone())), |_, _, _| {}).unwrap();
        recordings.push(replay::load(&file).unwrap());
    }
    let policy = robot::load_policy(&policy_path).unwrap();
    let mut total = 0u64;
    let mut rounds = 0;
    while total < CYCLES {
        for run in &recordings {
            let source = ReplaySource::new(run).unwrap();
            let n = source.len() as u64;
            let mut stack = Stack::replayed(source, &run.info, policy.net.clone()).unwrap();
            let specs = stage_specs("replay", PeopleSource::GroundTruth);
            let mut exec = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default()).unwrap();
            exec.step(&mut *stack, None); // warm-up cycle
            let (_, allocs) = count_allocations(|| {
                for _ in 1..n {
                    exec.step(&mut *stack, None);
                }
            });
            assert_eq!(allocs, 0, "replay round {rounds}: {allocs} allocations in {} cycles", n - 1);
            assert_eq!(exec.stages().iter().map(|s| s.errors).sum::<u64>(), 0);
            total += n - 1;
        }
        rounds += 1;
    }
    assert!(total >= CYCLES);
}
