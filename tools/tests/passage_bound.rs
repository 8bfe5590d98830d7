//! The free passage an evaluation reports (`EpisodeRecord::passage_clearance_m`) is what it claims:
//! an upper bound on the distance a robot can keep from everyone without anyone moving. People on
//! synthetic crowds stand still until the robot comes within 0.65 m, so in an episode whose minimum
//! distance stayed above that, nobody moved, and the robot's minimum cannot exceed the passage
//! (beyond the grid's 0.018 m and the sampling of the robot's path at 10 Hz).

use sang_planner::robot::PolicyKind;
use sang_tools::eval::nav::{resolve_driver, run_episodes, NavEvalOptions};
use sang_tools::train::policy::Setting;

#[test]
fn no_robot_keeps_more_distance_than_the_passage_left_it() {
    let (kind, mut driver, _) = resolve_driver("sang", true, 0).unwrap();
    assert_eq!(kind, PolicyKind::Sang);
    let opts = NavEvalOptions { episodes: 100, seed: 2, ..NavEvalOptions::new(kind, Setting::Ps) };
    let eps = run_episodes(&opts, &mut driver).unwrap();
    let mut untouched = 0;
    for e in &eps {
        assert!(e.passage_clearance_m > 0.0, "episode {} has a start or goal off the floor", e.seed);
        if e.success() && e.min_dist_humans_m > 0.7 {
            untouched += 1;
            assert!(
                e.min_dist_humans_m <= e.passage_clearance_m + 0.03,
                "episode {}: the robot kept {:.3} m from everyone but the passage was {:.3} m",
                e.seed,
                e.min_dist_humans_m,
                e.passage_clearance_m
            );
        }
    }
    println!("{untouched} of {} episodes crossed without anyone moving", eps.len());
    assert!(untouched >= 6, "only {untouched} episodes kept clear of everyone: the bound was barely tested");
}

/// The governed bound (`EpisodeRecord::passable`) never rates impassable an episode the governed
/// robot crossed, when nobody can step aside: with people who never leave their place the crowd
/// stays as it stood at the start, the governor keeps the footprint its margin from everything it
/// sees, so every governed success must have had a passage of the governor's width.
#[test]
fn the_governed_bound_admits_every_episode_the_governed_robot_crossed_among_people_who_never_move() {
    use sang_drivers::sim::CrowdParams;
    let (kind, mut driver, _) = resolve_driver("sang", true, 0).unwrap();
    let still = CrowdParams { avoid_radius_m: 0.0, ..CrowdParams::default() };
    let (mut crossed, mut rated_impassable) = (0, 0);
    for setting in [Setting::Cpp, Setting::Ps] {
        let opts = NavEvalOptions {
            episodes: 40,
            seed: 3,
            governed: true,
            crowd_params: still,
            ..NavEvalOptions::new(kind, setting)
        };
        for e in run_episodes(&opts, &mut driver).unwrap() {
            rated_impassable += usize::from(!e.passable);
            if e.success() {
                crossed += 1;
                assert!(
                    e.passable,
                    "{} episode {}: crossed governed, but its passage {:.3} m was rated impassable",
                    setting.name(),
                    e.seed,
                    e.passage_clearance_m
                );
            }
        }
    }
    println!("{crossed} of 80 episodes crossed; the bound rated {rated_impassable} impassable");
    assert!(crossed >= 20, "only {crossed} crossings: the bound was barely tested");
    assert!(rated_impassable >= 5, "only {rated_impassable} impassable scenes: the bound was barely tested");
}
