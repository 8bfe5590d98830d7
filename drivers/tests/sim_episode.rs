//! Episodes: determinism, termination reasons, reset placement, and VecEnv = N single Envs.

use sang_drivers::sim::{
    CrowdParams, CrowdRecording, CrowdSource, DoneReason, Env, EnvConfig, RecordedFrame, SimError,
    StepOutcome, VecEnv, WorldConfig,
};
use sang_drivers::synthetic::{CrowdConfig, CrowdGenerator};
use sang_perception::{Frame, Grouping, Person};
use sang_planner::observation::OBS_LEN;
use sang_planner::robot::{PolicyKind, RobotState};

/// Drives a fixed pseudo-random action sequence (a function of the step only).
fn action(k: u32) -> usize {
    ((k.wrapping_mul(2_654_435_761) >> 7) % 14) as usize
}

fn run(env: &mut Env, seed: u64, steps: u32) -> (Vec<u32>, Vec<Option<DoneReason>>) {
    let mut obs = vec![0.0f32; OBS_LEN];
    let mut bits = Vec::new();
    let mut dones = Vec::new();
    env.reset(seed, &mut obs).unwrap();
    bits.extend(obs.iter().map(|v| v.to_bits()));
    for k in 0..steps {
        if env.done().is_some() {
            break;
        }
        let o = env.step(action(k), &mut obs).unwrap();
        bits.extend(obs.iter().map(|v| v.to_bits()));
        let r = env.robot();
        bits.extend([r.x.to_bits(), r.y.to_bits(), r.theta.to_bits()]);
        for p in env.people().people() {
            bits.extend([p.x.to_bits(), p.y.to_bits()]);
        }
        dones.push(o.done);
    }
    (bits, dones)
}

#[test]
fn same_seed_gives_bitwise_identical_episodes() {
    for policy in [PolicyKind::Sang, PolicyKind::Do2019] {
        let cfg = EnvConfig::new(policy, WorldConfig::cpp());
        let mut a = Env::new(cfg, CrowdSource::synthetic(7)).unwrap();
        let mut b = Env::new(cfg, CrowdSource::synthetic(7)).unwrap();
        for seed in [0u64, 1, 99] {
            let ra = run(&mut a, seed, 500);
            // Run something else in between: no state may leak from one episode into the next.
            let _ = run(&mut b, seed + 1000, 50);
            let rb = run(&mut b, seed, 500);
            assert_eq!(ra, rb, "{policy:?} seed {seed}");
        }
        let r0 = run(&mut a, 0, 20);
        let r1 = run(&mut a, 1, 20);
        assert_ne!(r0.0, r1.0, "different seeds give different episodes");
    }
}

#[test]
fn resets_place_start_before_the_crowd_and_goal_beyond_its_middle() {
    let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::ps());
    let mut env = Env::new(cfg, CrowdSource::synthetic(3)).unwrap();
    let mut obs = vec![0.0; OBS_LEN];
    for seed in 0..50 {
        env.reset(seed, &mut obs).unwrap();
        let w = *env.world();
        let r = *env.robot();
        let g = env.goal();
        assert!(r.x < w.crowd[0] && r.x > w.x_min, "seed {seed}");
        assert!(g[0] >= 0.5 * (w.crowd[0] + w.crowd[2]) - 1e-4 && g[0] < w.x_max, "seed {seed}");
        assert!(g[1] > w.y_min && g[1] < w.y_max && r.y > w.y_min && r.y < w.y_max);
        assert!(r.theta.abs() <= core::f32::consts::FRAC_PI_4 + 1e-6);
        assert!(env.info().min_human_distance > 0.5, "seed {seed}: start touches a person");
        assert_eq!(env.done(), None);
        assert!(obs.iter().all(|v| v.is_finite()));
    }
    // CPP is narrower than PS around the same crowd.
    let mut cpp =
        Env::new(EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp()), CrowdSource::synthetic(3)).unwrap();
    cpp.reset(5, &mut obs).unwrap();
    env.reset(5, &mut obs).unwrap();
    assert!(cpp.world().depth() + 2.0 < env.world().depth());
}

#[test]
fn synthetic_halls_hold_the_crowd_at_its_drawn_level_of_service() {
    // Built around where the people of a draw happen to stand, the CPP hall was a level denser
    // than drawn; around the floor they may stand on, it covers the generator's hall.
    let generator = CrowdGenerator::new(CrowdConfig::default(), 3).unwrap();
    let mut env =
        Env::new(EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp()), CrowdSource::synthetic(3)).unwrap();
    let mut obs = vec![0.0; OBS_LEN];
    for seed in 0..50 {
        env.reset(seed, &mut obs).unwrap();
        let scene = generator.scene(seed);
        let (w, f) = (*env.world(), scene.floor());
        assert!(
            w.crowd[0] <= f[0] && w.crowd[1] <= f[1] && w.crowd[2] >= f[2] && w.crowd[3] >= f[3],
            "seed {seed}"
        );
        for p in scene.frame.people() {
            assert!(p.x >= w.crowd[0] && p.x <= w.crowd[2] && p.y >= w.crowd[1] && p.y <= w.crowd[3]);
        }
        // The crowd's part of the hall (its x extent, the full width) holds at least the drawn area
        // per person less the half bodies at the ends along x.
        let (width, depth) = scene.hall;
        let area = (w.crowd[2] - w.crowd[0]) * w.depth();
        assert!(area >= (width - 0.5) * depth - 1e-3, "seed {seed}: {area} m² for a {width} x {depth} hall");
    }
}

fn one_person(x: f32, y: f32) -> CrowdSource {
    let rec = CrowdRecording {
        name: "one".into(),
        frames: vec![RecordedFrame {
            t: 0.0,
            people: Frame::from_people(
                0.0,
                &[Person::new(1, x, y, 0.0), Person::new(2, x + 3.0, y + 3.0, 0.0)],
            )
            .unwrap(),
            grouping: Grouping::singletons(2).unwrap(),
        }],
    };
    CrowdSource::recording(&rec).unwrap()
}

fn until_done(env: &mut Env, a: usize) -> StepOutcome {
    let mut obs = vec![0.0; OBS_LEN];
    loop {
        let o = env.step(a, &mut obs).unwrap();
        if o.done.is_some() {
            return o;
        }
    }
}

#[test]
fn episodes_end_for_the_documented_reasons() {
    let mut obs = vec![0.0; OBS_LEN];
    // Hall around the people: x in [5 - 2.5, 8 + 2.5], y in [5 - 1.5, 8 + 1.5].
    let mut cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::ps());
    // Humans that never step aside, so driving at one is a collision.
    cfg.crowd = CrowdParams { avoid_radius_m: 0.0, release_radius_m: 0.0, ..CrowdParams::default() };
    let mut env = Env::new(cfg, one_person(5.0, 5.0)).unwrap();

    // Straight at the person from 2 m: action 2 = full speed, no turn.
    env.reset_at(0, RobotState::new(3.0, 5.0, 0.0), [10.0, 9.0], 0.0, &mut obs).unwrap();
    let o = until_done(&mut env, 2);
    assert_eq!(o.done, Some(DoneReason::HumanCollision));
    assert!(o.info.collided_human && o.info.min_human_distance < 0.5);
    assert!(matches!(env.step(2, &mut obs), Err(SimError::EpisodeOver)));

    // Backwards (SANG's action 13) into the wall behind: x_min = 2.5.
    env.reset_at(0, RobotState::new(3.2, 4.0, 0.0), [10.0, 9.0], 0.0, &mut obs).unwrap();
    let o = until_done(&mut env, 13);
    assert_eq!(o.done, Some(DoneReason::WallCollision));
    // 0.05 m per step from 3.2 m until the body (0.25 m) touches x = 2.5: the 9th or 10th step.
    assert!(o.info.robot.x <= 2.75 + 1e-5 && (9..=10).contains(&o.info.step), "{:?}", o.info);

    // To a goal 1 m ahead in free floor.
    env.reset_at(0, RobotState::new(3.0, 4.0, 0.0), [4.0, 4.0], 0.0, &mut obs).unwrap();
    let o = until_done(&mut env, 2);
    assert_eq!(o.done, Some(DoneReason::Goal));
    assert!(o.info.goal_distance < 0.3 && o.info.reached_goal);
    assert!(o.info.prev_goal_distance > o.info.goal_distance);

    // Standing still until the limit.
    cfg.t_max_steps = 7;
    let mut env = Env::new(cfg, one_person(5.0, 5.0)).unwrap();
    env.reset_at(0, RobotState::new(3.0, 4.0, 0.0), [9.0, 4.0], 0.0, &mut obs).unwrap();
    let o = until_done(&mut env, 12);
    assert_eq!((o.done, o.info.step), (Some(DoneReason::Timeout), 7));

    // Bad calls are errors, not panics.
    env.reset(1, &mut obs).unwrap();
    assert_eq!(env.step(14, &mut obs), Err(SimError::InvalidAction { action: 14 }));
    assert!(matches!(env.step(0, &mut obs[..10]), Err(SimError::ObservationLength { .. })));
    assert!(env.reset_at(0, RobotState::new(f32::NAN, 0.0, 0.0), [0.0, 0.0], 0.0, &mut obs).is_err());
    let mut bad = cfg;
    bad.t_max_steps = 0;
    assert!(Env::new(bad, one_person(5.0, 5.0)).is_err());
}

#[test]
fn humans_step_aside_for_a_slow_robot() {
    // Same scene with default (avoiding) humans: creeping at the person at half speed ends without
    // a collision more often than not; here the person dodges and the robot passes.
    let mut obs = vec![0.0; OBS_LEN];
    let cfg = EnvConfig::new(PolicyKind::Do2019, WorldConfig::ps());
    let mut env = Env::new(cfg, one_person(5.0, 5.0)).unwrap();
    env.reset_at(0, RobotState::new(3.0, 5.05, 0.0), [7.0, 5.0], 0.0, &mut obs).unwrap();
    let o = until_done(&mut env, 13); // Do et al.'s creep: 0.3 m/s
    assert_ne!(o.done, Some(DoneReason::HumanCollision), "{:?}", o.info);
    assert!(env.crowd().orca_calls() > 0);
}

/// Steps a `VecEnv` of `n` over `kinds` and, beside it, `n` single environments, environment `i`
/// on `kinds[i % len]` reset with the `VecEnv`'s seeds: every outcome and observation must agree.
fn assert_vec_env_equals_single_envs(kinds: &[(EnvConfig, CrowdSource)], n: usize, steps: u32) {
    let mut venv = VecEnv::mixed(kinds, n, 42).unwrap();
    let mut obs = vec![0.0; n * OBS_LEN];
    let mut out = vec![StepOutcome { done: None, info: *venv.env(0).unwrap().info() }; n];
    venv.reset_all(&mut obs).unwrap();
    let mut singles: Vec<Env> = (0..n)
        .map(|i| {
            let (config, source) = &kinds[i % kinds.len()];
            Env::new(*config, source.clone()).unwrap()
        })
        .collect();
    let mut sobs = vec![vec![0.0; OBS_LEN]; n];
    let mut episodes = vec![0u64; n];
    for (i, e) in singles.iter_mut().enumerate() {
        e.reset(VecEnv::episode_seed(42, i, 0), &mut sobs[i]).unwrap();
    }
    let mut resets = 0;
    for k in 0..steps {
        let actions: Vec<usize> = (0..n).map(|i| action(k + 31 * i as u32)).collect();
        venv.step(&actions, &mut obs, &mut out).unwrap();
        for i in 0..n {
            let o = singles[i].step(actions[i], &mut sobs[i]).unwrap();
            assert_eq!(o, out[i], "env {i} step {k}");
            assert_eq!(&obs[i * OBS_LEN..(i + 1) * OBS_LEN], &sobs[i][..], "env {i} step {k}");
        }
        resets += venv.reset_done(&mut obs).unwrap();
        for i in 0..n {
            if singles[i].done().is_some() {
                episodes[i] += 1;
                singles[i].reset(VecEnv::episode_seed(42, i, episodes[i]), &mut sobs[i]).unwrap();
                assert_eq!(&obs[i * OBS_LEN..(i + 1) * OBS_LEN], &sobs[i][..]);
            }
            assert_eq!(venv.episode(i), episodes[i]);
        }
    }
    assert!(resets > 0, "no episode ended in {steps} steps");
    assert!(venv.step(&[0; 3], &mut obs, &mut out).is_err());
}

#[test]
fn vec_env_equals_n_single_envs() {
    let cpp = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    assert_vec_env_equals_single_envs(&[(cpp, CrowdSource::synthetic(11))], 4, 800);
}

#[test]
fn mixed_vec_env_runs_both_settings_side_by_side() {
    let cpp = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    let ps = EnvConfig::new(PolicyKind::Sang, WorldConfig::ps());
    let kinds = [(cpp, CrowdSource::synthetic(11)), (ps, CrowdSource::synthetic(11))];
    assert_vec_env_equals_single_envs(&kinds, 4, 600);
    let venv = VecEnv::mixed(&kinds, 4, 1).unwrap();
    // Same crowds, so the PS hall is the CPP hall with 1.2 m more on each side.
    let depth = |i: usize| venv.env(i).unwrap().world().depth();
    assert_eq!(depth(0), depth(2));
    assert!((depth(1) - depth(0) - 2.4).abs() < 1e-4, "{} vs {}", depth(1), depth(0));
}

/// A standing synthetic reception as a recording (groups of two and more).
fn reception() -> CrowdRecording {
    let scene = CrowdGenerator::new(CrowdConfig::default(), 3).unwrap().scene(5);
    CrowdRecording::from_scene(&scene)
}

#[test]
fn mixed_vec_env_runs_environment_i_on_source_i_mod_len() {
    let rec = reception();
    let sources: Vec<CrowdSource> =
        [rec.clone(), rec.mirrored(false, true)].iter().map(|r| CrowdSource::recording(r).unwrap()).collect();
    let cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
    let kinds: Vec<(EnvConfig, CrowdSource)> = sources.iter().map(|s| (cfg, s.clone())).collect();
    assert_vec_env_equals_single_envs(&kinds, 4, 600);
    // Environments 0 and 2 hold the recording, 1 and 3 its image.
    let venv = VecEnv::mixed(&kinds, 4, 1).unwrap();
    let ys = |i: usize| -> Vec<f32> {
        let t = venv.env(i).unwrap().crowd().tracks();
        let b = t.bbox();
        vec![b[1], b[3]]
    };
    assert_eq!(ys(0), ys(2));
    assert_eq!(ys(1), ys(3));
    assert_eq!(ys(1), vec![-ys(0)[1], -ys(0)[0]]);
    assert!(VecEnv::mixed(&[], 4, 1).is_err());
}

#[test]
fn mirrored_recordings_reflect_people_and_keep_their_groups() {
    let rec = reception();
    let people = rec.frames[0].people.people();
    assert!(rec.frames[0].grouping.group_count() < people.len(), "the scene should hold a group");
    let close = |a: f32, b: f32| (a - b).abs() < 1e-5;
    let same_heading = |a: f32, b: f32| close(a.cos(), b.cos()) && close(a.sin(), b.sin());
    for (fx, fy) in [(true, false), (false, true), (true, true)] {
        let m = rec.mirrored(fx, fy);
        assert_eq!(m.frames.len(), rec.frames.len());
        let f = &m.frames[0];
        assert_eq!(f.t, rec.frames[0].t);
        assert_eq!(f.grouping, rec.frames[0].grouping);
        assert_eq!(f.people.len(), people.len());
        let (sx, sy) = (if fx { -1.0 } else { 1.0 }, if fy { -1.0 } else { 1.0 });
        for (q, p) in f.people.people().iter().zip(people) {
            assert_eq!(q.id, p.id);
            assert!(close(q.x, sx * p.x) && close(q.y, sy * p.y), "{fx} {fy}: {q:?} from {p:?}");
            // A heading's unit vector reflects with the positions: someone facing their partner
            // still faces them.
            assert!(
                same_heading(q.theta, (sy * p.theta.sin()).atan2(sx * p.theta.cos())),
                "{q:?} from {p:?}"
            );
            assert!(q.theta > -core::f32::consts::PI - 1e-6 && q.theta <= core::f32::consts::PI + 1e-6);
        }
        if fx && fy {
            for (q, p) in f.people.people().iter().zip(people) {
                assert!(
                    same_heading(q.theta, p.theta + core::f32::consts::PI),
                    "half turn: {q:?} from {p:?}"
                );
            }
        }
        // Mirroring twice gives the recording back.
        let back = m.mirrored(fx, fy);
        for (q, p) in back.frames[0].people.people().iter().zip(people) {
            assert!(close(q.x, p.x) && close(q.y, p.y) && same_heading(q.theta, p.theta));
        }
    }
    assert_eq!(rec.mirrored(false, false), rec, "no flip is the recording itself");
}

#[test]
fn recordings_replay_with_a_random_start_time() {
    // A 100 s recording of a person walking back and forth: episodes start at different times.
    let frames: Vec<RecordedFrame> = (0..34)
        .map(|k| {
            let x = if k % 2 == 0 { 0.0 } else { 4.0 };
            RecordedFrame {
                t: 3.0 * k as f64,
                people: Frame::from_people(
                    0.0,
                    &[Person::new(1, x, 0.0, 0.0), Person::new(2, 2.0, 3.0, 0.0)],
                )
                .unwrap(),
                grouping: Grouping::singletons(2).unwrap(),
            }
        })
        .collect();
    let src = CrowdSource::recording(&CrowdRecording { name: "walk".into(), frames }).unwrap();
    let mut env = Env::new(EnvConfig::new(PolicyKind::Sang, WorldConfig::ps()), src).unwrap();
    let mut obs = vec![0.0; OBS_LEN];
    let mut starts = Vec::new();
    for seed in 0..5 {
        env.reset(seed, &mut obs).unwrap();
        let t = env.info().t;
        assert!((0.0..=99.0 - 50.0 + 1e-6).contains(&t), "start {t}");
        starts.push(t);
    }
    starts.dedup();
    assert!(starts.len() > 1);
}
