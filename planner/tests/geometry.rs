//! Unicycle kinematics, action tables and ray casting on hand-built scenes.

use core::f32::consts::PI;

use sang_perception::{Frame, Grouping, Person};
use sang_planner::map::KnownMap;
use sang_planner::observation::{
    ray_angle, wall_distance, write_observation, GROUP_DISC_RADIUS_M, OBS_GOAL, OBS_GROUP_LABEL, OBS_ROBOT,
};
use sang_planner::observation::{RayCaster, RayScan, N_RAYS, OBS_LEN, RAY_RANGE_M};
use sang_planner::robot::{
    action_table, PolicyKind, RobotLimits, RobotState, Velocity, N_ACTIONS, ROBOT_RADIUS_M,
};

fn hall() -> KnownMap {
    KnownMap::new(0.0, 0.0, 10.0, 6.0)
}

#[test]
fn unicycle_straight_and_arc_are_exact() {
    let mut r = RobotState::new(1.0, 2.0, 0.0);
    for _ in 0..10 {
        r.step(Velocity { v: 1.0, w: 0.0 }, 0.1);
    }
    assert!((r.x - 2.0).abs() < 1e-5 && (r.y - 2.0).abs() < 1e-6 && r.theta == 0.0);

    // A quarter circle of radius v / w = 1 m in 1 s from (0, 0) heading +x ends at (1, 1).
    let mut r = RobotState::new(0.0, 0.0, 0.0);
    for _ in 0..10 {
        r.step(Velocity { v: PI / 2.0, w: PI / 2.0 }, 0.1);
    }
    assert!((r.x - 1.0).abs() < 1e-4 && (r.y - 1.0).abs() < 1e-4, "{r:?}");
    assert!((r.theta - PI / 2.0).abs() < 1e-5);

    // Turning on the spot moves nothing; a full turn wraps the heading.
    let mut r = RobotState::new(3.0, 4.0, 3.0);
    r.step(Velocity { v: 0.0, w: 1.0 }, 0.5);
    assert_eq!((r.x, r.y), (3.0, 4.0));
    assert!(r.theta > -PI && r.theta <= PI && (r.theta - (3.5 - 2.0 * PI)).abs() < 1e-5);

    // Reverse goes backwards.
    let mut r = RobotState::new(0.0, 0.0, PI / 2.0);
    r.step(Velocity { v: -0.5, w: 0.0 }, 0.1);
    assert!(r.x.abs() < 1e-6 && (r.y + 0.05).abs() < 1e-6);
}

#[test]
fn action_tables_stay_within_limits_and_reach_them() {
    for kind in [PolicyKind::Sang, PolicyKind::Do2019] {
        let l = RobotLimits::of(kind);
        let t = action_table(kind);
        assert_eq!(t.len(), N_ACTIONS);
        for a in &t {
            assert!(a.v >= l.v_min && a.v <= l.v_max && a.w.abs() <= l.w_max + 1e-6, "{kind:?} {a:?}");
        }
        assert!(t.iter().any(|a| a.v == l.v_max && a.w == l.w_max));
        assert!(t.iter().any(|a| a.v == l.v_max && a.w == -l.w_max));
        assert!(t.iter().any(|a| a.v == 0.0 && a.w == 0.0));
        for i in 0..N_ACTIONS {
            for j in i + 1..N_ACTIONS {
                assert_ne!(t[i], t[j], "{kind:?} actions {i} and {j} coincide");
            }
        }
    }
    assert_eq!(action_table(PolicyKind::Sang)[13], Velocity { v: -0.5, w: 0.0 });
    assert!(action_table(PolicyKind::Do2019).iter().all(|a| a.v >= 0.0));
    assert_eq!(RobotLimits::SANG.w_max, PI / 3.0);
    assert_eq!(RobotLimits::DO2019.w_max, PI / 6.0);
    assert_eq!(RobotLimits::SANG.clamp(f32::NAN, 9.0), Velocity { v: 0.0, w: PI / 3.0 });
}

#[test]
fn ray_angles_fan_over_240_degrees() {
    assert!((ray_angle(0) - (-119.5f32).to_radians()).abs() < 1e-6);
    assert!((ray_angle(N_RAYS - 1) - 119.5f32.to_radians()).abs() < 1e-5);
    assert!((ray_angle(120) - 0.5f32.to_radians()).abs() < 1e-6);
    assert_eq!(OBS_LEN, 4 * 240 + 2 + 3);
}

#[test]
fn walls_are_hit_at_exact_distances() {
    let w = hall();
    let (x, y) = (4.0, 3.0);
    // Heading +x: ray i at angle a hits x = 10 at 6 / cos a, or y = 6 / y = 0 at 3 / |sin a|.
    let robot = RobotState::new(x, y, 0.0);
    let caster = RayCaster::new();
    let mut scan = RayScan::default();
    let people = Frame::new(0.0);
    caster.scan(&robot, &w, &people, &Grouping::default(), true, &mut scan);
    for i in 0..N_RAYS {
        let a = ray_angle(i);
        let (c, s) = (a.cos(), a.sin());
        let tx = if c > 0.0 {
            (10.0 - x) / c
        } else if c < 0.0 {
            (0.0 - x) / c
        } else {
            f32::INFINITY
        };
        let ty = if s > 0.0 { (6.0 - y) / s } else { (0.0 - y) / s };
        let want = tx.min(ty).min(RAY_RANGE_M);
        assert!((scan.obstacle[i] - want).abs() < 1e-4, "ray {i}: {} vs {want}", scan.obstacle[i]);
    }
    assert!(scan.people.iter().all(|&d| d == RAY_RANGE_M));
    assert!(scan.group_centre.iter().all(|&d| d == RAY_RANGE_M));
    // Straight along an axis.
    assert!((wall_distance(&w, 4.0, 3.0, [0.0, 1.0]) - 3.0).abs() < 1e-6);
    assert!((wall_distance(&w, 4.0, 3.0, [-1.0, 0.0]) - 4.0).abs() < 1e-6);
    assert_eq!(wall_distance(&w, -1.0, 3.0, [1.0, 0.0]), 0.0);
}

#[test]
fn people_and_group_centres_are_hit_at_exact_distances() {
    let w = KnownMap::new(-20.0, -20.0, 20.0, 20.0);
    // Robot at the origin facing +y (rays then measured from +y).
    let robot = RobotState::new(0.0, 0.0, PI / 2.0);
    // A pair 3 m ahead, 1 m apart: (-0.5, 3) and (0.5, 3); their centroid (0, 3). One person alone
    // on the right at (2, 0), one behind at (0, -2) (outside the field of view).
    let people = Frame::from_people(
        0.0,
        &[
            Person::new(1, -0.5, 3.0, 0.0),
            Person::new(2, 0.5, 3.0, PI),
            Person::new(3, 2.0, 0.0, 0.0),
            Person::new(4, 0.0, -2.0, 0.0),
        ],
    )
    .unwrap();
    let grouping = Grouping::from_labels(&[0, 0, 1, 2]).unwrap();
    let caster = RayCaster::new();
    let mut scan = RayScan::default();
    caster.scan(&robot, &w, &people, &grouping, true, &mut scan);
    let circle = |i: usize, cx: f32, cy: f32, r: f32| -> f32 {
        let a = PI / 2.0 + ray_angle(i);
        let (dx, dy) = (a.cos(), a.sin());
        let b = dx * cx + dy * cy;
        let disc = b * b - (cx * cx + cy * cy - r * r);
        if b > 0.0 && disc >= 0.0 {
            b - disc.sqrt()
        } else {
            RAY_RANGE_M
        }
    };
    let mut hits = 0;
    for i in 0..N_RAYS {
        let want_people = [(-0.5, 3.0), (0.5, 3.0), (2.0, 0.0), (0.0, -2.0)]
            .iter()
            .map(|&(x, y)| circle(i, x, y, 0.25))
            .fold(RAY_RANGE_M, f32::min);
        assert!((scan.people[i] - want_people).abs() < 1e-4, "ray {i}: {} vs {want_people}", scan.people[i]);
        let want_g = circle(i, 0.0, 3.0, GROUP_DISC_RADIUS_M);
        assert!(
            (scan.group_centre[i] - want_g).abs() < 1e-4,
            "ray {i}: {} vs {want_g}",
            scan.group_centre[i]
        );
        if want_people < RAY_RANGE_M {
            hits += 1;
        }
    }
    assert!(hits > 10);
    // The rays straight ahead (0.5 degrees either side) pass between the pair and hit the centre
    // disc at 3 - 0.3 m, approximately.
    assert!((scan.group_centre[120] - 2.7).abs() < 2e-3, "{}", scan.group_centre[120]);
    // Ray pointing at the person alone (-90 degrees: ray 30) hits at 1.75 m with label 0.
    assert!((scan.people[30] - 1.75).abs() < 1e-3);
    assert_eq!(scan.group_label[30], 0.0);
    // A ray hitting the pair carries their label (group 0 -> 1/64).
    let pair_ray = (0..N_RAYS).find(|&i| scan.people[i] < 3.5 && scan.people[i] > 2.5).unwrap();
    assert_eq!(scan.group_label[pair_ray], 1.0 / 64.0);
    // Without labels (Do et al.) the channel is empty and the distances are identical.
    let mut scan_do = RayScan::default();
    caster.scan(&robot, &w, &people, &grouping, false, &mut scan_do);
    assert!(scan_do.group_label.iter().all(|&l| l == 0.0));
    assert_eq!(scan_do.people, scan.people);

    let mut obs = vec![0.0; OBS_LEN];
    write_observation(&scan, &robot, &w, [0.0, 5.0], [0.0, 5.0], &mut obs);
    assert_eq!(obs[OBS_GROUP_LABEL + pair_ray], 1.0 / 64.0);
    assert!((obs[OBS_ROBOT] - 0.5).abs() < 1e-6 && (obs[OBS_ROBOT + 1] - 0.5).abs() < 1e-6);
    assert!((obs[OBS_GOAL] - 0.5).abs() < 1e-6, "goal 5 m away / 10 m");
    assert!((obs[OBS_GOAL + 1] - 1.0).abs() < 1e-6 && obs[OBS_GOAL + 2].abs() < 1e-6, "goal dead ahead");
    assert!(obs.iter().all(|v| v.is_finite()));
    let _ = ROBOT_RADIUS_M;
}

#[test]
fn a_disc_around_the_robot_reads_zero_and_a_disc_behind_wraps_correctly() {
    let w = KnownMap::new(-20.0, -20.0, 20.0, 20.0);
    let caster = RayCaster::new();
    let mut scan = RayScan::default();
    // Facing -x (theta = pi): a person at (-2, 0) is dead ahead although atan2 gives pi.
    let robot = RobotState::new(0.0, 0.0, PI);
    let people = Frame::from_people(0.0, &[Person::new(1, -2.0, 0.0, 0.0)]).unwrap();
    caster.scan(&robot, &w, &people, &Grouping::singletons(1).unwrap(), true, &mut scan);
    assert!((scan.people[119] - 1.75).abs() < 1e-3 && (scan.people[120] - 1.75).abs() < 1e-3);
    let people = Frame::from_people(0.0, &[Person::new(1, 0.1, 0.0, 0.0)]).unwrap();
    caster.scan(&robot, &w, &people, &Grouping::singletons(1).unwrap(), true, &mut scan);
    assert!(scan.people.iter().all(|&d| d == 0.0));
}
