//! Allocation count of the simulator's step (counting global allocator, this thread only).
//!
//! `Env::step` allocates nothing, also in steps where humans avoid the robot with ORCA (the
//! simulator's own fixed-capacity port, `sim::orca`; `dodgy_2d` allocated its constraint list on
//! every call). The test counts both kinds of steps and requires zero allocations in each, with
//! route guidance on (`sang_planner::route` replans every tenth step on its fixed grid).

use sang_drivers::sim::{CrowdSource, Env, EnvConfig, StepOutcome, VecEnv, WorldConfig};
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::{PolicyKind, RobotLimits};
use sang_planner::route::RouteConfig;
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn steps_allocate_nothing_with_or_without_orca() {
    let mut cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    // The group-aware route (o-space cost on, leading out of o-spaces it lingers in) does the most
    // work per replan.
    let governed = RouteConfig::governed(0.56, RobotLimits::of(PolicyKind::Sang).radius);
    cfg.route = Some(RouteConfig { ospace_steps: 4.0, linger_steps: 30, ..governed });
    let mut env = Env::new(cfg, CrowdSource::synthetic(5)).unwrap();
    let mut obs = vec![0.0f32; OBS_LEN];
    let (mut plain_steps, mut orca_steps, mut orca_calls) = (0u64, 0u64, 0u64);
    let mut reset_allocs = 0u64;
    let mut episodes = 0u64;
    let mut k = 0u32;
    while plain_steps + orca_steps < 20_000 {
        let (r, a) = count_allocations(|| env.reset(episodes, &mut obs));
        r.unwrap();
        reset_allocs += a;
        episodes += 1;
        while env.done().is_none() {
            let action = ((k.wrapping_mul(2_654_435_761) >> 9) % 14) as usize;
            k += 1;
            let before = env.crowd().orca_calls();
            let (r, a) = count_allocations(|| env.step(action, &mut obs));
            r.unwrap();
            let calls = env.crowd().orca_calls() - before;
            if calls == 0 {
                assert_eq!(a, 0, "step without ORCA allocated {a} times");
                plain_steps += 1;
            } else {
                assert_eq!(a, 0, "step with {calls} ORCA calls allocated {a} times");
                orca_steps += 1;
                orca_calls += calls;
            }
        }
    }
    println!(
        "{plain_steps} steps without ORCA and {orca_steps} steps with {orca_calls} ORCA calls: 0 allocations; \
         {episodes} resets: {reset_allocs} allocations"
    );
    // Both kinds of step must be exercised in numbers (about half each with random actions).
    assert!(plain_steps > 5_000, "only {plain_steps} steps without ORCA");
    assert!(orca_steps > 5_000, "only {orca_steps} steps exercised ORCA");
}

#[test]
fn vec_env_steps_and_resets_allocate_nothing_without_orca() {
    let mut cfg = EnvConfig::new(PolicyKind::Do2019, WorldConfig::ps());
    cfg.route = Some(RouteConfig::governed(0.56, RobotLimits::of(PolicyKind::Do2019).radius));
    let n = 8;
    let mut venv = VecEnv::new(cfg, CrowdSource::synthetic(9), n, 1).unwrap();
    let mut obs = vec![0.0f32; n * OBS_LEN];
    let mut out = vec![StepOutcome { done: None, info: *venv.env(0).unwrap().info() }; n];
    // Warm-up: the first reset of each clone copies its shared synthetic tracks once.
    venv.reset_all(&mut obs).unwrap();
    let actions = vec![12usize; n]; // everyone stands still, far from the crowd: no ORCA
    let (r, a) = count_allocations(|| {
        for _ in 0..600 {
            venv.step(&actions, &mut obs, &mut out)?;
            venv.reset_done(&mut obs)?;
        }
        Ok::<_, sang_drivers::sim::SimError>(())
    });
    r.unwrap();
    assert!(venv.episode(0) >= 1, "timeouts should have reset every environment");
    assert_eq!(a, 0, "600 vec steps (with resets) allocated {a} times");
}
