//! A scripted go-to-goal controller must reach the goal: if it cannot, the simulator's start,
//! goal, kinematics or termination are wrong and no learner can succeed either.

use sang_drivers::sim::{CrowdSource, DoneReason, Env, EnvConfig, WorldConfig};
use sang_drivers::synthetic::CrowdConfig;
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::{PolicyKind, Velocity};

/// Proportional controller on the goal bearing read from the observation (robot frame).
fn p_control(obs: &[f32], v_max: f32, w_max: f32) -> Velocity {
    let (c, s) = (obs[OBS_LEN - 2], obs[OBS_LEN - 1]);
    let e = s.atan2(c);
    let w = (2.0 * e).clamp(-w_max, w_max);
    let v = if e.abs() < 0.6 { v_max * c.max(0.0) } else { 0.0 };
    Velocity { v, w }
}

/// Index of the discrete action nearest to `cmd` (v and w normalised by the limits).
fn nearest(env: &Env, cmd: Velocity) -> usize {
    let l = env.limits();
    let mut best = (f32::INFINITY, 0);
    for (i, a) in env.actions().iter().enumerate() {
        let d = ((a.v - cmd.v) / l.v_max).powi(2) + ((a.w - cmd.w) / l.w_max).powi(2);
        if d < best.0 {
            best = (d, i);
        }
    }
    best.1
}

fn success(policy: PolicyKind, world: WorldConfig, crowd: CrowdConfig, discrete: bool, n: u64) -> [usize; 4] {
    let cfg = EnvConfig::new(policy, world);
    let mut env = Env::new(cfg, CrowdSource::Synthetic { config: crowd, generator_seed: 11 }).unwrap();
    let mut obs = vec![0.0f32; OBS_LEN];
    let mut counts = [0usize; 4];
    for seed in 0..n {
        env.reset(seed, &mut obs).unwrap();
        let l = *env.limits();
        loop {
            let cmd = p_control(&obs, l.v_max, l.w_max);
            let o = if discrete {
                let a = nearest(&env, cmd);
                env.step(a, &mut obs).unwrap()
            } else {
                env.step_velocity(cmd, &mut obs).unwrap()
            };
            if let Some(d) = o.done {
                counts[match d {
                    DoneReason::Goal => 0,
                    DoneReason::HumanCollision => 1,
                    DoneReason::WallCollision => 2,
                    DoneReason::Timeout => 3,
                }] += 1;
                break;
            }
        }
    }
    counts
}

/// Sparse synthetic crowds: one small group (2-4 people) per scene.
fn sparse() -> CrowdConfig {
    CrowdConfig { people_min: 2, people_max: 4, ..CrowdConfig::default() }
}

#[test]
fn go_to_goal_controller_reaches_the_goal_unless_a_group_is_in_the_way() {
    for policy in [PolicyKind::Sang, PolicyKind::Do2019] {
        for (wn, world) in [("ps", WorldConfig::ps()), ("cpp", WorldConfig::cpp())] {
            for discrete in [false, true] {
                let [goal, human, wall, timeout] = success(policy, world, sparse(), discrete, 200);
                println!("{policy:?} {wn} discrete={discrete}: goal {goal} human {human} wall {wall} timeout {timeout}");
                // A blind straight line only fails by walking into the group between start and goal:
                // never by the clock, and (the goal being inside the hall) never on a wall.
                assert_eq!(timeout, 0, "{policy:?} {wn}: the goal is out of reach in time");
                assert!(wall <= 1, "{policy:?} {wn}: {wall} wall collisions");
                assert!(
                    goal >= 80,
                    "{policy:?} {wn} discrete={discrete}: only {goal} of 200 reached the goal"
                );
            }
        }
    }
}

#[test]
fn a_stopped_robot_is_never_run_into() {
    let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    let mut env =
        Env::new(cfg, CrowdSource::Synthetic { config: CrowdConfig::default(), generator_seed: 11 }).unwrap();
    let mut obs = vec![0.0f32; OBS_LEN];
    for seed in 0..50 {
        env.reset(seed, &mut obs).unwrap();
        let stop = env.actions().iter().position(|a| a.v == 0.0 && a.w == 0.0).unwrap();
        let done = loop {
            if let Some(d) = env.step(stop, &mut obs).unwrap().done {
                break d;
            }
        };
        assert_eq!(done, DoneReason::Timeout, "seed {seed}");
    }
}
