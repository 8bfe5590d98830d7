//! The observation stage (`sang_planner::observe`) against the simulator: at the start pose with the
//! ground-truth grouping it rebuilds the simulator's own observation, with and without route
//! guidance.

use sang_drivers::sim::{CrowdSource, Env, EnvConfig, WorldConfig};
use sang_drivers::stage::{SimOutput, SimSource};
use sang_planner::observation::OBS_LEN;
use sang_planner::observe::{ObserveConfig, ObserveInput, ObserveStage};
use sang_planner::robot::PolicyKind;
use sang_planner::route::RouteConfig;
use sang_runtime::message::Stamped;
use sang_runtime::stage::{Cycle, Stage, StageError};

/// With odometry equal to the truth (here: none yet, at the start pose) and the ground-truth
/// grouping, the stage rebuilds the simulator's own observation bit for bit, with and without
/// route guidance.
#[test]
fn at_the_start_the_observation_equals_the_simulators_own() {
    let governed = RouteConfig::governed(0.56, 0.3);
    for (seed, route) in [(5, None), (5, Some(governed)), (11, Some(governed))] {
        let mut cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
        cfg.route = route;
        let mut sim = SimSource::new(cfg, CrowdSource::synthetic(seed), 2).unwrap();
        let mut so = SimOutput::default();
        let c = Cycle { k: 0, t_ns: 0 };
        sim.process(c, &Stamped::default(), &mut so).unwrap();
        let env: &Env = sim.env();
        let mut input = ObserveInput { people: so.people, ..Default::default() };
        input.groups.header = c.header();
        let gt = env.grouping().labels();
        for (o, &l) in input.groups.payload.labels.iter_mut().zip(gt) {
            *o = u32::from(l);
        }
        input.groups.payload.count = gt.len() as u32;
        input.groups.payload.n_groups = env.grouping().group_count() as u32;
        let mut st = ObserveStage::new(ObserveConfig {
            map: env.world().map(),
            goal: env.goal(),
            start: sim.start(),
            labels: true,
            route,
        })
        .unwrap();
        let mut out = Stamped::default();
        st.process(c, &input, &mut out).unwrap();
        let want = sim.ground_truth_observation();
        let got = out.payload.as_slice();
        let worst = got.iter().zip(want.iter()).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        // People go robot frame and back, which rounds; everything else is the same arithmetic.
        assert!(worst < 1e-4, "seed {seed}, route {route:?}: largest difference {worst}");
        // Mismatched groups are refused.
        input.groups.payload.count += 1;
        let r = sang_runtime::stage::run(&mut st, c, &input, &mut out);
        assert!(matches!(r, Err(StageError::BadInput(_))));
        assert!(!out.header.usable(), "a refused observation goes out FAULT");
    }
}

/// The route turns the goal bearing where the crowd stands in the way (else the test above
/// proves nothing about it).
#[test]
fn route_guidance_changes_the_bearing_somewhere() {
    let mut turned = 0;
    for seed in 0..20 {
        let mut cfg = EnvConfig::new(PolicyKind::Sang, WorldConfig::cpp());
        let plain = SimSource::new(cfg, CrowdSource::synthetic(1), seed).unwrap();
        cfg.route = Some(RouteConfig::governed(0.56, 0.3));
        let routed = SimSource::new(cfg, CrowdSource::synthetic(1), seed).unwrap();
        let (a, b) = (plain.ground_truth_observation(), routed.ground_truth_observation());
        assert_eq!(a[..OBS_LEN - 2], b[..OBS_LEN - 2], "only the bearing may differ");
        if (a[OBS_LEN - 1] - b[OBS_LEN - 1]).abs() > 0.05 {
            turned += 1;
        }
    }
    assert!(turned > 0, "the route never turned the bearing in 20 CPP episodes");
}
