//! Reward terms on hand-built scenes: thesis Fig. 6.1 and 6.5, Table 6.1 values, goal and
//! collision cases, and the continuous term's monotonicity.

use sang_perception::{Grouping, Person};
use sang_planner::reward::{
    continuous_social, eq62_breach, eq62_sums, in_group_circle, local_density, reward, social_reward,
    GoalProgress, RewardInput, RewardParams, RewardTerms, SocialTerm, R_ARRIVAL_DO2019, R_ARRIVAL_SANG,
    R_COLLISION_HUMAN, R_COLLISION_OBSTACLE, R_PERSONAL_SPACE, R_SOCIAL,
};

fn people(pts: &[(f32, f32)]) -> Vec<Person> {
    pts.iter().enumerate().map(|(i, &(x, y))| Person::new(i as u32 + 1, x, y, 0.0)).collect()
}

fn input<'a>(robot: [f32; 2], p: &'a [Person], g: &'a Grouping) -> RewardInput<'a> {
    RewardInput {
        robot,
        people: p,
        grouping: g,
        goal_distance: 5.0,
        prev_goal_distance: 5.0,
        collided_obstacle: false,
        collided_human: false,
        reached_goal: false,
    }
}

#[test]
fn table_6_1_values() {
    assert_eq!(R_COLLISION_OBSTACLE, -5.0);
    assert_eq!(R_COLLISION_HUMAN, -10.0);
    assert_eq!(R_PERSONAL_SPACE, -0.2);
    assert_eq!(R_SOCIAL, -0.2);
    assert_eq!(R_ARRIVAL_DO2019, 10.0);
    assert_eq!(R_ARRIVAL_SANG, 100.0);
    let d = RewardParams::do2019();
    assert_eq!((d.personal_space_m, d.arrival, d.social_term), (0.9, 10.0, SocialTerm::Do2019Circle));
    assert_eq!(RewardParams::sang().social_term, SocialTerm::SangEq62);
    assert_eq!(RewardParams::by_name("continuous"), Some(RewardParams::continuous()));
    assert_eq!(RewardParams::by_name("nope"), None);
}

/// Thesis Fig. 6.5: three people H1, H2, H3; robot A outside the group, robot B inside.
#[test]
fn fig_6_5_robot_a_outside_is_free_robot_b_inside_is_penalised() {
    let h = [[0.0, 0.0], [1.6, 0.0], [0.8, 1.3]];
    let (dg_a, dh) = eq62_sums([0.8, -1.5], &h);
    assert!(dg_a > dh, "A: {dg_a} vs {dh}");
    assert!(!eq62_breach([0.8, -1.5], &h));
    let (dg_b, _) = eq62_sums([0.8, 0.5], &h);
    assert!(dg_b < dh, "B: {dg_b} vs {dh}");
    assert!(eq62_breach([0.8, 0.5], &h));
    // d_h = d12 + d13 + d23.
    let d = |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    assert!((dh - (d(h[0], h[1]) + d(h[0], h[2]) + d(h[1], h[2]))).abs() < 1e-5);

    // Through the full reward: r_s = -0.2 for B, 0 for A (A is also clear of personal space, so
    // its whole reward is 0).
    let p = people(&[(0.0, 0.0), (1.6, 0.0), (0.8, 1.3)]);
    let g = Grouping::from_labels(&[0, 0, 0]).unwrap();
    let sang = RewardParams::sang();
    assert_eq!(reward(&sang, &input([0.8, -1.5], &p, &g)).social, 0.0);
    assert_eq!(reward(&sang, &input([0.8, 0.5], &p, &g)).social, R_SOCIAL);
    assert_eq!(reward(&sang, &input([0.8, -1.5], &p, &g)), RewardTerms::default());
}

/// Thesis Fig. 6.1 (a), an L-shaped pair: robot B stands inside Do et al.'s circle (centroid,
/// farthest member) but outside the conversation space, beside the pair rather than between them;
/// robot C stands between them; robot A is outside.
#[test]
fn fig_6_1_the_circle_penalises_robot_b_and_eq_6_2_does_not() {
    // L-shape: H1 at (0, 0) facing +x, H2 at (1, 1) facing -y; they look at (1, 0), the o-space
    // is on the (1, 0) side of their line, the circle's centre is (0.5, 0.5), radius 0.707.
    let pair = [[0.0, 0.0], [1.0, 1.0]];
    let a = [2.0, -1.0];
    let b = [0.1, 0.8]; // inside the circle, on the side away from the o-space
    let c = [0.5, 0.5]; // on the line between them
    assert!(!in_group_circle(a, &pair) && !eq62_breach(a, &pair));
    assert!(in_group_circle(b, &pair), "Do et al. penalise B");
    assert!(!eq62_breach(b, &pair), "Eq. 6.2 does not");
    assert!(in_group_circle(c, &pair) && eq62_breach(c, &pair), "both penalise C");

    let p = people(&[(0.0, 0.0), (1.0, 1.0), (5.0, 5.0)]);
    let g = Grouping::from_labels(&[0, 0, 1]).unwrap();
    assert_eq!(social_reward(&RewardParams::do2019(), b, &p, &g), R_SOCIAL);
    assert_eq!(social_reward(&RewardParams::sang(), b, &p, &g), 0.0);
    // The continuous term ranks them C (inside the segment) > B (beside) > A (far).
    let cp = RewardParams::continuous();
    let (ca, cb, cc) = (
        continuous_social(&cp, a, &p, &g),
        continuous_social(&cp, b, &p, &g),
        continuous_social(&cp, c, &p, &g),
    );
    assert!(cc > cb && cb > ca && ca >= 0.0, "{cc} {cb} {ca}");
}

/// Fig. 6.1 (b) claims the same for a triangle. Eq. 6.2 cannot reproduce it: for three members the
/// region `sum |r - m_i| <= perimeter` contains Do et al.'s whole circle (checked on a grid here),
/// so it is *stricter* than the circle for triangles and looser only for pairs.
#[test]
fn for_triangles_eq_6_2_contains_the_do_circle() {
    for tri in [
        [[0.0f32, 0.0], [1.2, 0.0], [0.0, 1.2]],
        [[0.0, 0.0], [1.0, 0.0], [0.5, 0.866]],
        [[0.0, 0.0], [4.0, 0.0], [2.0, 0.3]],
    ] {
        let mut inside = 0;
        for i in -60..=60 {
            for j in -60..=60 {
                let p = [i as f32 * 0.05, j as f32 * 0.05];
                if in_group_circle(p, &tri) {
                    inside += 1;
                    assert!(eq62_breach(p, &tri), "{tri:?} {p:?}");
                }
            }
        }
        assert!(inside > 50);
    }
}

#[test]
fn people_alone_have_no_social_space() {
    let p = people(&[(0.0, 0.0), (1.0, 0.0)]);
    let g = Grouping::singletons(2).unwrap();
    for params in [RewardParams::sang(), RewardParams::do2019(), RewardParams::continuous()] {
        assert_eq!(social_reward(&params, [0.5, 0.0], &p, &g), 0.0, "{:?}", params.social_term);
    }
    assert!(!eq62_breach([0.0, 0.0], &[[0.0, 0.0]]) && !in_group_circle([0.0, 0.0], &[[0.0, 0.0]]));
}

#[test]
fn collision_personal_space_and_goal_terms() {
    let p = people(&[(0.0, 0.0)]);
    let g = Grouping::singletons(1).unwrap();
    let sang = RewardParams::sang();
    let do19 = RewardParams::do2019();
    // Personal space: within 0.9 m of a centre -> -0.2, once however many people.
    assert_eq!(reward(&sang, &input([0.8, 0.0], &p, &g)).human, -0.2);
    assert_eq!(reward(&sang, &input([0.95, 0.0], &p, &g)).human, 0.0);
    let two = people(&[(0.0, 0.0), (1.0, 0.0)]);
    assert_eq!(reward(&sang, &input([0.5, 0.0], &two, &Grouping::singletons(2).unwrap())).human, -0.2);
    // Human collision replaces the personal-space penalty.
    let mut i = input([0.3, 0.0], &p, &g);
    i.collided_human = true;
    assert_eq!(reward(&sang, &i).human, -10.0);
    // Obstacle collision.
    let mut i = input([5.0, 5.0], &p, &g);
    i.collided_obstacle = true;
    assert_eq!(reward(&sang, &i), RewardTerms { obstacle: -5.0, ..RewardTerms::default() });
    // Goal progress: 2.5 per metre closer, negative when moving away; arrival 100 / 10.
    let mut i = input([5.0, 5.0], &p, &g);
    i.prev_goal_distance = 3.0;
    i.goal_distance = 2.9;
    assert!((reward(&sang, &i).goal - 0.25).abs() < 1e-5);
    i.goal_distance = 3.1;
    assert!((reward(&sang, &i).goal + 0.25).abs() < 1e-5);
    i.goal_distance = 0.2;
    i.prev_goal_distance = 0.3;
    i.reached_goal = true;
    assert!((reward(&sang, &i).goal - 100.25).abs() < 1e-4);
    assert!((reward(&do19, &i).goal - 10.25).abs() < 1e-4);
    // Table 6.1's literal r_tgoal: +0.1 when closer, 0 otherwise.
    let flat = RewardParams { progress: GoalProgress::Flat { reward: 0.1 }, ..sang };
    i.reached_goal = false;
    assert_eq!(reward(&flat, &i).goal, 0.1);
    i.goal_distance = 0.4;
    assert_eq!(reward(&flat, &i).goal, 0.0);
    // Total is the sum of Eq. 6.1's terms.
    let t = RewardTerms { obstacle: -5.0, human: -0.2, social: -0.2, goal: 0.3 };
    assert!((t.total() - (-5.1)).abs() < 1e-6);
}

#[test]
fn non_finite_input_contributes_nothing_and_does_not_panic() {
    let p = people(&[(f32::NAN, 0.0), (1.0, 0.0), (1.0, 1.0)]);
    let g = Grouping::from_labels(&[0, 0, 0]).unwrap();
    for params in [RewardParams::sang(), RewardParams::do2019(), RewardParams::continuous()] {
        let mut i = input([0.0, 0.0], &p, &g);
        i.goal_distance = f32::NAN;
        let r = reward(&params, &i);
        assert!(r.total().is_finite(), "{r:?}");
        assert_eq!(r.goal, 0.0);
    }
}

#[test]
fn continuous_term_is_monotone_stronger_inside_and_density_aware() {
    // A circle of four, radius 1 m around (0, 0).
    let p = people(&[(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]);
    let g = Grouping::from_labels(&[0, 0, 0, 0]).unwrap();
    let cp = RewardParams::continuous();
    // From the centre outwards along +x+y (through the hull edge at 0.707): strictly decreasing.
    let mut last = f32::INFINITY;
    for k in 0..60 {
        let s = k as f32 * 0.05;
        let v = continuous_social(&cp, [s, s], &p, &g);
        assert!(v < last, "not decreasing at {s}: {v} after {last}");
        assert!(v.is_finite() && v >= 0.0);
        last = v;
    }
    // Inside > on the boundary (= 1) > outside; the reward is R_SOCIAL times it.
    let inside = continuous_social(&cp, [0.0, 0.0], &p, &g);
    let edge = continuous_social(&cp, [0.5, 0.5], &p, &g);
    let out = continuous_social(&cp, [1.5, 1.5], &p, &g);
    assert!(inside > 1.0 && (edge - 1.0).abs() < 1e-3 && out < 0.1, "{inside} {edge} {out}");
    assert!(inside <= 2.0);
    assert!((social_reward(&cp, [0.5, 0.5], &p, &g) - R_SOCIAL * edge).abs() < 1e-6);
    // Continuity: tiny moves give tiny changes, across the hull boundary too.
    for &q in &[[0.5f32, 0.5], [0.7, 0.0], [1.2, 0.3]] {
        let a = continuous_social(&cp, q, &p, &g);
        let b = continuous_social(&cp, [q[0] + 1e-3, q[1]], &p, &g);
        assert!((a - b).abs() < 1e-2, "{q:?}: {a} vs {b}");
    }
    // Denser surroundings (bystanders around the robot, alone): outside the hull the penalty
    // shrinks (closer approach tolerated), inside it grows (the hull is firmer).
    let mut dense = p.clone();
    let mut labels = vec![0usize; 4];
    for (k, &(x, y)) in [(2.2, 0.6), (0.6, 2.2), (2.4, 2.0), (1.6, -0.6), (-0.6, 1.6)].iter().enumerate() {
        dense.push(Person::new(10 + k as u32, x, y, 0.0));
        labels.push(1 + k);
    }
    let gd = Grouping::from_labels(&labels).unwrap();
    assert!(local_density([1.0, 1.0], &dense, 1.0) > local_density([1.0, 1.0], &p, 1.0));
    let out_sparse = continuous_social(&cp, [0.9, 0.9], &p, &g);
    let out_dense = continuous_social(&cp, [0.9, 0.9], &dense, &gd);
    assert!(out_dense < out_sparse, "{out_dense} vs {out_sparse}");
    let in_sparse = continuous_social(&cp, [0.3, 0.3], &p, &g);
    let in_dense = continuous_social(&cp, [0.3, 0.3], &dense, &gd);
    assert!(in_dense > in_sparse, "{in_dense} vs {in_sparse}");
    // Density of a uniform grid of spacing 1 m (1 person per m²) is about 1.
    let grid: Vec<Person> =
        (-10..=10).flat_map(|i| (-10..=10).map(move |j| Person::new(0, i as f32, j as f32, 0.0))).collect();
    assert!((local_density([0.0, 0.0], &grid, 1.0) - 1.0).abs() < 0.02);
}
