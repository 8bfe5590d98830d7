//! Navigation rewards, shared by training and evaluation: thesis Eq. 6.1 with the Table 6.1 values,
//! the two social terms the thesis compares (Do et al.'s circle, SANG's Eq. 6.2) and a continuous,
//! density-aware social term (the future work of the thesis's chapter 7).
//!
//! # Why a `RewardInput`
//!
//! The simulator (`sang-drivers`) may not depend on the planner, and the planner need not know the
//! simulator. So the reward is a pure function of a small [`RewardInput`]: robot position, the
//! people and their grouping (`sang-perception` types), the goal distance now and one step before,
//! and the three events the simulator detects (obstacle collision, human collision, goal). The
//! training and evaluation loops fill it from the simulator's `StepInfo`, `Env::people` and
//! `Env::grouping`; nothing here allocates.
//!
//! # Eq. 6.1 and its terms
//!
//! `r = r_o + r_h + r_s + r_g`, per step:
//!
//! | term | value | source |
//! | --- | --- | --- |
//! | `r_o` | [`R_COLLISION_OBSTACLE`] = -5 on a wall collision, else 0 | Table 6.1 `r^o_collision` |
//! | `r_h` | [`R_COLLISION_HUMAN`] = -10 on a human collision; else [`R_PERSONAL_SPACE`] = -0.2 when a person's centre is within [`PERSONAL_SPACE_M`] = 0.9 m of the robot's centre (once per step, however many); else 0 | Table 6.1 `r^h_collision`, `r^PS_collision`, `r^PS_0` |
//! | `r_s` | [`R_SOCIAL`] = -0.2 once per step when the robot breaches any group of two or more (circle or Eq. 6.2); the continuous variant scales it smoothly | Table 6.1 `r^s_collision` |
//! | `r_g` | [`GOAL_PROGRESS_GAIN`] x (previous goal distance - goal distance), plus the arrival reward on reaching the goal: [`R_ARRIVAL_DO2019`] = 10 (Do et al.), [`R_ARRIVAL_SANG`] = 100 (SANG and the continuous variant) | Table 6.1 `r^h_arrival`; thesis 6.3 (100 for SANG) |
//!
//! **Goal progress.** Table 6.1 lists `r_tgoal = 0.1` as "reward for getting closer to the goal"
//! and the thesis describes `r_g` as rewarding getting closer than at the previous step; Do et
//! al.'s code could not be found. This module makes the progress term proportional to the
//! decrease of the goal distance with gain 2.5 per metre, the gain of Long et al. (ICRA 2018,
//! "Towards optimally decentralized multi-robot collision avoidance via deep reinforcement
//! learning", `w_g = 2.5`), whose reward structure (progress, arrival, collision) Do et al.'s
//! follows. At the robots' top speeds a step earns at most 2.5 x 0.125 = 0.31, comparable to the
//! -0.2 penalties. The literal reading of Table 6.1, a flat +0.1 on every step that gets closer, is
//! available as [`GoalProgress::Flat`].
//!
//! # The social terms
//!
//! Groups are the grouping's groups of two or more; people alone have no o-space.
//!
//! - **Do et al.** ([`in_group_circle`]): the robot is inside the circle centred on the group's
//!   centroid with radius the farthest member's distance from it (strictly inside).
//! - **SANG, Eq. 6.2** ([`eq62_breach`]): `sum_i |robot - m_i| <= sum_{i<j} |m_i - m_j|`. For a pair
//!   this holds only on the segment between them (the triangle inequality), so crossing *between*
//!   two people is penalised and passing beside them is not (Fig. 6.1 a). For three or more the
//!   region is a "multi-focal ellipse" containing the hull; note that it bulges beyond the hull,
//!   past the members (at a vertex the sum is the two adjacent sides, less than the perimeter), and
//!   for the triangles tested it contains Do et al.'s whole circle: Eq. 6.2 is looser than the
//!   circle only for pairs, stricter for three or more (so Fig. 6.1 (b)'s robot B, inside the
//!   circle but outside the triangle, *is* penalised by Eq. 6.2 as written).
//! - **Continuous** ([`continuous_social`]): `r_s = R_SOCIAL x sum_g psi(s_g / w)`, with `s_g` the
//!   signed distance from the robot to group `g`'s convex hull (negative inside; a pair's hull is
//!   the segment between them), `psi(u) = 2 / (1 + exp(u))` (smooth, decreasing, 1 on the hull's
//!   boundary, tending to 2 deep inside and to 0 far outside), and the width
//!   `w = CONT_WIDTH_M / (1 + rho / CONT_DENSITY_REF)` shrinking with the local crowd density
//!   `rho` (people per m², a Gaussian kernel estimate of bandwidth [`CONT_DENSITY_SIGMA_M`] around
//!   the robot). In a sparse room (the PS setting) approaching a group is penalised from further
//!   away; in a packed one (CPP) the robot may pass close to a group's edge, while the hull itself
//!   grows firmer (inside, `-s/w` grows as `w` shrinks) — the trade-off between gracefulness and
//!   efficiency the thesis's future work asks for. It is continuous in the robot's position and
//!   smooth wherever the hull distance is.

use sang_perception::group_space::{centroid, convex_hull, for_each_group, signed_distance_to_hull};
use sang_perception::{Grouping, Person, MAX_PEOPLE};

/// Table 6.1 `r^o_collision`.
pub const R_COLLISION_OBSTACLE: f32 = -5.0;
/// Table 6.1 `r^h_collision`.
pub const R_COLLISION_HUMAN: f32 = -10.0;
/// Table 6.1 `r^PS_collision`.
pub const R_PERSONAL_SPACE: f32 = -0.2;
/// Table 6.1 `r^PS_0`, centre to centre, metres.
pub const PERSONAL_SPACE_M: f32 = 0.9;
/// Table 6.1 `r^s_collision`.
pub const R_SOCIAL: f32 = -0.2;
/// Table 6.1 `r^h_arrival` (Do et al.).
pub const R_ARRIVAL_DO2019: f32 = 10.0;
/// Thesis section 6.3: SANG's arrival reward.
pub const R_ARRIVAL_SANG: f32 = 100.0;
/// Goal-progress gain per metre (Long et al. 2018; see the module documentation).
pub const GOAL_PROGRESS_GAIN: f32 = 2.5;
/// Table 6.1 `r_tgoal`, for [`GoalProgress::Flat`].
pub const R_TGOAL: f32 = 0.1;
/// Continuous social term: width of the soft boundary in an empty room, metres.
pub const CONT_WIDTH_M: f32 = 0.5;
/// Continuous social term: density at which the width halves, people per m² (about RICA's 0.48,
/// Fruin level C).
pub const CONT_DENSITY_REF: f32 = 0.5;
/// Continuous social term: bandwidth of the local density estimate, metres.
pub const CONT_DENSITY_SIGMA_M: f32 = 1.0;

/// How getting closer to the goal is rewarded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GoalProgress {
    /// `gain x (previous distance - distance)` (may be negative when moving away).
    Proportional { gain: f32 },
    /// `reward` on every step that ends closer to the goal than the previous one.
    Flat { reward: f32 },
}

/// Which social term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SocialTerm {
    /// Do et al.: inside the circle around the centroid through the farthest member.
    Do2019Circle,
    /// SANG: thesis Eq. 6.2.
    SangEq62,
    /// Smooth, hull-based, density-aware.
    Continuous,
}

/// The reward's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    pub collision_obstacle: f32,
    pub collision_human: f32,
    pub personal_space: f32,
    pub personal_space_m: f32,
    pub social: f32,
    pub social_term: SocialTerm,
    pub arrival: f32,
    pub progress: GoalProgress,
    pub cont_width_m: f32,
    pub cont_density_ref: f32,
    pub cont_density_sigma_m: f32,
}

impl RewardParams {
    fn base(social_term: SocialTerm, arrival: f32) -> Self {
        Self {
            collision_obstacle: R_COLLISION_OBSTACLE,
            collision_human: R_COLLISION_HUMAN,
            personal_space: R_PERSONAL_SPACE,
            personal_space_m: PERSONAL_SPACE_M,
            social: R_SOCIAL,
            social_term,
            arrival,
            progress: GoalProgress::Proportional { gain: GOAL_PROGRESS_GAIN },
            cont_width_m: CONT_WIDTH_M,
            cont_density_ref: CONT_DENSITY_REF,
            cont_density_sigma_m: CONT_DENSITY_SIGMA_M,
        }
    }

    /// Do et al.'s reward (Table 6.1, circle social term, arrival 10).
    pub fn do2019() -> Self {
        Self::base(SocialTerm::Do2019Circle, R_ARRIVAL_DO2019)
    }

    /// SANG's reward (Eq. 6.2, arrival 100).
    pub fn sang() -> Self {
        Self::base(SocialTerm::SangEq62, R_ARRIVAL_SANG)
    }

    /// SANG's reward with the continuous density-aware social term.
    pub fn continuous() -> Self {
        Self::base(SocialTerm::Continuous, R_ARRIVAL_SANG)
    }

    /// By command-line name: `sang`, `do2019`, `continuous`.
    pub fn by_name(name: &str) -> Option<Self> {
        match name {
            "sang" => Some(Self::sang()),
            "do2019" => Some(Self::do2019()),
            "continuous" => Some(Self::continuous()),
            _ => None,
        }
    }
}

/// Everything one step's reward depends on.
#[derive(Debug, Clone, Copy)]
pub struct RewardInput<'a> {
    /// Robot centre, metres.
    pub robot: [f32; 2],
    pub people: &'a [Person],
    /// Over `people` indices.
    pub grouping: &'a Grouping,
    pub goal_distance: f32,
    pub prev_goal_distance: f32,
    pub collided_obstacle: bool,
    pub collided_human: bool,
    pub reached_goal: bool,
}

/// The four terms of Eq. 6.1.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    pub obstacle: f32,
    pub human: f32,
    pub social: f32,
    pub goal: f32,
}

impl RewardTerms {
    pub fn total(&self) -> f32 {
        self.obstacle + self.human + self.social + self.goal
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1])).sqrt()
}

/// Eq. 6.1 for one step. Non-finite inputs contribute nothing (people with a non-finite coordinate
/// are skipped, a non-finite goal distance gives no progress term).
pub fn reward(params: &RewardParams, input: &RewardInput<'_>) -> RewardTerms {
    let obstacle = if input.collided_obstacle { params.collision_obstacle } else { 0.0 };
    let human = if input.collided_human {
        params.collision_human
    } else if min_person_distance(input.robot, input.people) < params.personal_space_m {
        params.personal_space
    } else {
        0.0
    };
    let social = social_reward(params, input.robot, input.people, input.grouping);
    let progress = input.prev_goal_distance - input.goal_distance;
    let mut goal = if progress.is_finite() {
        match params.progress {
            GoalProgress::Proportional { gain } => gain * progress,
            GoalProgress::Flat { reward } => {
                if progress > 0.0 {
                    reward
                } else {
                    0.0
                }
            }
        }
    } else {
        0.0
    };
    if input.reached_goal {
        goal += params.arrival;
    }
    RewardTerms { obstacle, human, social, goal }
}

/// Smallest robot-to-person centre distance (infinite with nobody).
pub fn min_person_distance(robot: [f32; 2], people: &[Person]) -> f32 {
    people.iter().filter(|p| p.is_finite()).map(|p| dist(robot, [p.x, p.y])).fold(f32::INFINITY, f32::min)
}

/// The social term `r_s` alone.
pub fn social_reward(params: &RewardParams, robot: [f32; 2], people: &[Person], grouping: &Grouping) -> f32 {
    match params.social_term {
        SocialTerm::Do2019Circle | SocialTerm::SangEq62 => {
            let mut breached = false;
            for_each_group(people, grouping, |members| {
                breached |= match params.social_term {
                    SocialTerm::Do2019Circle => in_group_circle(robot, members),
                    _ => eq62_breach(robot, members),
                };
            });
            if breached {
                params.social
            } else {
                0.0
            }
        }
        SocialTerm::Continuous => params.social * continuous_social(params, robot, people, grouping),
    }
}

/// Do et al.: strictly inside the circle around the centroid through the farthest member.
pub fn in_group_circle(robot: [f32; 2], members: &[[f32; 2]]) -> bool {
    if members.len() < 2 {
        return false;
    }
    let c = centroid(members);
    let radius = members.iter().map(|&m| dist(c, m)).fold(0.0, f32::max);
    dist(robot, c) < radius
}

/// Thesis Eq. 6.2: the robot's summed distance to the members is at most the members' summed
/// pairwise distance.
pub fn eq62_breach(robot: [f32; 2], members: &[[f32; 2]]) -> bool {
    if members.len() < 2 {
        return false;
    }
    let (dg, dh) = eq62_sums(robot, members);
    dg <= dh
}

/// `(d_g, d_h)` of Eq. 6.2: robot-to-member sum and pairwise member sum.
pub fn eq62_sums(robot: [f32; 2], members: &[[f32; 2]]) -> (f32, f32) {
    let dg = members.iter().map(|&m| dist(robot, m)).sum();
    let mut dh = 0.0;
    for i in 0..members.len() {
        for j in i + 1..members.len() {
            dh += dist(members[i], members[j]);
        }
    }
    (dg, dh)
}

/// Local crowd density at `p`, people per m²: a Gaussian kernel estimate with bandwidth `sigma`
/// (a uniform crowd of density `rho` gives about `rho`).
pub fn local_density(p: [f32; 2], people: &[Person], sigma: f32) -> f32 {
    let s2 = sigma * sigma;
    // NaN fails the comparison too.
    if s2.partial_cmp(&0.0) != Some(core::cmp::Ordering::Greater) {
        return 0.0;
    }
    let sum: f32 = people
        .iter()
        .filter(|q| q.is_finite())
        .map(|q| {
            let d = dist(p, [q.x, q.y]);
            (-d * d / (2.0 * s2)).exp()
        })
        .sum();
    sum / (2.0 * core::f32::consts::PI * s2)
}

/// The continuous term's magnitude, `sum_g psi(s_g / w(rho))` (multiply by `R_SOCIAL`).
pub fn continuous_social(
    params: &RewardParams,
    robot: [f32; 2],
    people: &[Person],
    grouping: &Grouping,
) -> f32 {
    let rho = local_density(robot, people, params.cont_density_sigma_m);
    let w = (params.cont_width_m / (1.0 + rho / params.cont_density_ref)).max(1e-3);
    let mut total = 0.0;
    let mut hull = [[0.0f32; 2]; MAX_PEOPLE + 1];
    for_each_group(people, grouping, |members| {
        let n = convex_hull(members, &mut hull);
        let s = signed_distance_to_hull(robot, &hull[..n]);
        total += soft_inside(s / w);
    });
    total
}

/// `2 / (1 + exp(u))`: 2 deep inside (u -> -inf), 1 on the boundary, 0 far outside.
pub fn soft_inside(u: f32) -> f32 {
    if u.is_nan() {
        return 0.0;
    }
    2.0 / (1.0 + u.exp())
}
