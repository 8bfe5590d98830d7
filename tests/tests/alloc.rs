//! The counting allocator over the whole in-process stack: no stage of the onboard cycle and nothing
//! in the executor allocates per cycle, over thousands of cycles after warm-up. Live, the simulator's
//! ORCA solver (`dodgy_2d`, outside the onboard code) may allocate while a human avoids the robot, so
//! the live run checks every other stage and the executor; the replay run, whose source is the
//! recording, checks the whole pipeline end to end.

mod common;

use common::{policy_file, run_args, temp_dir};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::clock::MonotonicClock;
use sang_runtime::executor::LockstepExecutor;
use sang_tools::cli::run_cmd;
use sang_tools::pipeline::replay::{self, ReplaySource};
use sang_tools::pipeline::{self, executor_config, stage_specs, GroupsMethod, PeopleSource, Stack};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const CYCLES: u64 = 3_000;

#[test]
fn the_live_stack_allocates_nothing_per_cycle_outside_the_simulators_orca() {
    let dir = temp_dir("alloc-live");
    let policy = pipeline::load_policy(&policy_file(&dir, 11)).unwrap();
    let scenario = pipeline::scenario("synthetic").unwrap();
    let specs = stage_specs("sim");
    let mut exec = LockstepExecutor::new(executor_config(&specs), MonotonicClock::default()).unwrap();
    // Warm-up: one whole episode (first touches of histograms, lazy statics).
    let (mut stack, _) =
        Stack::simulated(&scenario, 0, &policy, GroupsMethod::Igrowl, PeopleSource::GroundTruth).unwrap();
    for _ in 0..600 {
        exec.step(&mut *stack, None);
        if stack.sim.truth.done.is_some() {
            break;
        }
    }
    let before: Vec<u64> = exec.stages().iter().map(|s| s.allocations).collect();
    let start = exec.counters().cycles;
    let mut in_steps = 0;
    let mut episode = 1;
    while exec.counters().cycles - start < CYCLES {
        let (mut stack, _) =
            Stack::simulated(&scenario, episode, &policy, GroupsMethod::Igrowl, PeopleSource::GroundTruth)
                .unwrap();
        episode += 1;
        let (_, n) = count_allocations(|| {
            while exec.counters().cycles - start < CYCLES {
                exec.step(&mut *stack, None);
                if stack.sim.truth.done.is_some() {
                    break;
                }
            }
        });
        in_steps += n;
    }
    let delta: Vec<(&str, u64)> =
        exec.stages().iter().zip(&before).map(|(s, b)| (s.name, s.allocations - b)).collect();
    let sim = delta[0].1;
    for &(name, n) in &delta[1..] {
        assert_eq!(n, 0, "stage {name} allocated {n} times in {CYCLES} cycles");
    }
    assert_eq!(in_steps, sim, "the executor and publishing allocated {} times", in_steps - sim);
    eprintln!(
        "{CYCLES} live cycles over {} episodes: the simulator's ORCA allocated {sim} times",
        episode - 1
    );
}

#[test]
fn the_replayed_stack_allocates_nothing_per_cycle_end_to_end() {
    let dir = temp_dir("alloc-replay");
    let policy_path = policy_file(&dir, 12);
    let mut recordings = Vec::new();
    for seed in 0..3 {
        let file = dir.join(format!("r{seed}.mcap"));
        run_cmd::execute(&run_args(&policy_path, seed, 50.0, Some(file.clone())), |_, _, _| {}).unwrap();
        recordings.push(replay::load(&file).unwrap());
    }
    let policy = pipeline::load_policy(&policy_path).unwrap();
    let mut total = 0u64;
    let mut rounds = 0;
    while total < CYCLES {
        for run in &recordings {
            let source = ReplaySource::new(run).unwrap();
            let n = source.len() as u64;
            let mut stack = Stack::replayed(source, &run.info, policy.net.clone()).unwrap();
            let specs = stage_specs("replay");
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
