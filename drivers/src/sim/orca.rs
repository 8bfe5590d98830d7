//! ORCA without allocation: `dodgy_2d` 0.5.5's agent-agent avoidance (itself a port of RVO2's
//! `Agent.cc`) with its constraint lists in fixed arrays.
//!
//! `dodgy_2d::Agent::compute_avoiding_velocity` collects its constraint lines into a fresh `Vec`
//! on every call (`lib.rs`, `.collect::<Vec<Line>>()`), and its 3-D fallback for an infeasible
//! program builds another per failing constraint (`linear_programming.rs`,
//! `Vec::with_capacity(index)`). Measured in the onboard loop (`sang bench latency`, synthetic
//! scenario) that was 0.004 allocations per cycle, and up to 2 per cycle while two humans avoid the
//! robot; the design allows none. This module does the same computation for the case the crowd
//! uses (agents only, no polygon obstacles) with the lines in arrays of [`MAX_LINES`], operation
//! for operation on the same `glam` `Vec2`, so the result is the same bits as `dodgy_2d`'s
//! (`tests::matches_dodgy_2d_bit_for_bit`, and every simulator trajectory test is unchanged).
//!
//! Without obstacles `dodgy_2d`'s second pass (obstacle lines for a zero-velocity copy of the
//! agent) rebuilds exactly the first pass's lines and its first linear program can only fail
//! on a rigid (obstacle) line, of which there are none, so that pass is never taken and is not
//! ported. Where `dodgy_2d` picks a thread-random direction (two agents at exactly the same
//! place and velocity), this port takes +x: deterministic, and never reached by the crowd, which
//! hands ORCA no such pair.
//!
//! Licence: `dodgy_2d` and RVO2 are MIT OR Apache-2.0 / Apache-2.0; RVO2's notice: "RVO2 Library,
//! SPDX-FileCopyrightText: 2008 University of North Carolina at Chapel Hill; Jur van den Berg,
//! Stephen J. Guy, Jamie Snape, Ming C. Lin, Dinesh Manocha, <https://gamma.cs.unc.edu/RVO2/>".

use dodgy_2d::Vec2;
use sang_perception::MAX_PEOPLE;

/// At most this many neighbours (every other person, and the robot moving and at rest).
pub const MAX_LINES: usize = MAX_PEOPLE + 2;

const RVO_EPSILON: f32 = 0.00001;

/// An agent as ORCA sees it (`dodgy_2d::Agent`, but `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OrcaAgent {
    pub position: Vec2,
    pub velocity: Vec2,
    pub radius: f32,
    /// Share of the avoidance this agent takes on (relative to the other's).
    pub avoidance_responsibility: f32,
}

/// A half-plane of valid velocities: the counter-clockwise side of `direction` through `point`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Line {
    point: Vec2,
    /// Unit length.
    direction: Vec2,
}

/// The buffers of one ORCA evaluation, built once.
#[derive(Debug, Clone)]
pub struct Orca {
    lines: [Line; MAX_LINES],
    penetration: [Line; MAX_LINES],
}

impl Default for Orca {
    fn default() -> Self {
        Self { lines: [Line::default(); MAX_LINES], penetration: [Line::default(); MAX_LINES] }
    }
}

fn determinant(a: Vec2, b: Vec2) -> f32 {
    a.x * b.y - a.y * b.x
}

impl Orca {
    /// The velocity nearest `preferred_velocity` (at most `max_speed`) that avoids `neighbours`
    /// for `time_horizon` seconds; `dodgy_2d::Agent::compute_avoiding_velocity` with no obstacles.
    /// Neighbours past [`MAX_LINES`] are ignored (the crowd never has more).
    pub fn avoiding_velocity(
        &mut self,
        agent: &OrcaAgent,
        neighbours: &[OrcaAgent],
        preferred_velocity: Vec2,
        max_speed: f32,
        time_step: f32,
        time_horizon: f32,
    ) -> Vec2 {
        let n = neighbours.len().min(MAX_LINES);
        for (line, neighbour) in self.lines.iter_mut().zip(&neighbours[..n]) {
            *line = line_for_neighbour(agent, neighbour, time_horizon, time_step);
        }
        let lines = &self.lines[..n];
        match solve_2d(lines, max_speed, Optimal::Point(preferred_velocity)) {
            Lp2d::Feasible(v) => v,
            Lp2d::Infeasible { failed, partial } => {
                solve_3d(lines, &mut self.penetration, max_speed, failed, partial)
            }
        }
    }
}

/// `dodgy_2d::Agent::get_line_for_neighbour`.
fn line_for_neighbour(agent: &OrcaAgent, neighbour: &OrcaAgent, time_horizon: f32, time_step: f32) -> Line {
    let relative_neighbour_position = neighbour.position - agent.position;
    let relative_agent_velocity = agent.velocity - neighbour.velocity;
    let distance_squared = relative_neighbour_position.length_squared();
    let sum_radius = agent.radius + neighbour.radius;
    let sum_radius_squared = sum_radius * sum_radius;

    let vo_normal;
    let relative_velocity_projected_to_vo;
    let inside_vo;
    if distance_squared > sum_radius_squared {
        let cutoff_circle_center = relative_neighbour_position / time_horizon;
        let cutoff_circle_center_to_relative_velocity = relative_agent_velocity - cutoff_circle_center;
        let cutoff_circle_center_to_relative_velocity_length_squared =
            cutoff_circle_center_to_relative_velocity.length_squared();
        let dot = cutoff_circle_center_to_relative_velocity.dot(relative_neighbour_position);
        if dot < 0.0
            && dot * dot > sum_radius_squared * cutoff_circle_center_to_relative_velocity_length_squared
        {
            // Project on the cut-off circle.
            let cutoff_circle_radius = sum_radius / time_horizon;
            vo_normal = cutoff_circle_center_to_relative_velocity.normalize_or_zero();
            relative_velocity_projected_to_vo = vo_normal * cutoff_circle_radius + cutoff_circle_center;
            inside_vo = cutoff_circle_center_to_relative_velocity_length_squared
                < cutoff_circle_radius * cutoff_circle_radius;
        } else {
            // Project on the shadow's nearer leg.
            let tangent_triangle_leg = (distance_squared - sum_radius_squared).sqrt();
            let tangent_side =
                determinant(relative_neighbour_position, cutoff_circle_center_to_relative_velocity).signum();
            let shadow_direction = relative_neighbour_position * tangent_triangle_leg * tangent_side
                + relative_neighbour_position.perp() * sum_radius;
            let shadow_direction = shadow_direction / distance_squared;
            vo_normal = shadow_direction.perp();
            relative_velocity_projected_to_vo =
                relative_agent_velocity.project_onto_normalized(shadow_direction);
            inside_vo = determinant(relative_agent_velocity, shadow_direction) >= 0.0;
        }
    } else {
        // Already overlapping: the cut-off circle at `time_step`.
        let cutoff_circle_center = relative_neighbour_position / time_step;
        let cutoff_circle_radius = sum_radius / time_step;
        vo_normal = {
            let velocity_from_circle_center = relative_agent_velocity - cutoff_circle_center;
            let recip = velocity_from_circle_center.length_recip();
            if recip.is_finite() && recip > 0.0 {
                velocity_from_circle_center * recip
            } else {
                Vec2::X
            }
        };
        relative_velocity_projected_to_vo = vo_normal * cutoff_circle_radius + cutoff_circle_center;
        inside_vo = true;
    }
    let u = relative_velocity_projected_to_vo - relative_agent_velocity;
    let responsibility = if inside_vo {
        agent.avoidance_responsibility / (agent.avoidance_responsibility + neighbour.avoidance_responsibility)
    } else {
        1.0
    };
    Line { point: agent.velocity + u * responsibility, direction: -vo_normal.perp() }
}

#[derive(Debug, Clone, Copy)]
enum Optimal {
    Point(Vec2),
    /// Unit length.
    Direction(Vec2),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Lp2d {
    Feasible(Vec2),
    Infeasible { failed: usize, partial: Vec2 },
}

/// `dodgy_2d`'s `solve_linear_program_along_line`.
fn solve_along_line(line: &Line, radius: f32, constraints: &[Line], optimal: Optimal) -> Option<Vec2> {
    let line_dot_product = line.point.dot(line.direction);
    let discriminant = line_dot_product * line_dot_product + radius * radius - line.point.dot(line.point);
    if discriminant < 0.0 {
        return None;
    }
    let discriminant = discriminant.sqrt();
    let mut t_left = -line_dot_product - discriminant;
    let mut t_right = -line_dot_product + discriminant;
    for constraint in constraints {
        let direction_determinant = determinant(line.direction, constraint.direction);
        let numerator = determinant(constraint.direction, line.point - constraint.point);
        if direction_determinant.abs() <= RVO_EPSILON {
            if numerator < 0.0 {
                return None;
            }
            continue;
        }
        let t = numerator / direction_determinant;
        if direction_determinant >= 0.0 {
            t_right = t_right.min(t);
        } else {
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return None;
        }
    }
    let t = match optimal {
        Optimal::Direction(direction) => {
            if direction.dot(line.direction) > 0.0 {
                t_right
            } else {
                t_left
            }
        }
        Optimal::Point(point) => {
            let t = line.direction.dot(point - line.point);
            t.clamp(t_left, t_right)
        }
    };
    Some(line.point + t * line.direction)
}

/// `dodgy_2d`'s `solve_linear_program_2d`.
fn solve_2d(constraints: &[Line], radius: f32, optimal: Optimal) -> Lp2d {
    let mut best_value = match optimal {
        Optimal::Direction(direction) => direction * radius,
        Optimal::Point(point) if point.length_squared() > radius * radius => point.normalize() * radius,
        Optimal::Point(point) => point,
    };
    for (index, constraint) in constraints.iter().enumerate() {
        if determinant(constraint.direction, best_value - constraint.point) > 0.0 {
            continue;
        }
        match solve_along_line(constraint, radius, &constraints[0..index], optimal) {
            Some(v) => best_value = v,
            None => return Lp2d::Infeasible { failed: index, partial: best_value },
        }
    }
    Lp2d::Feasible(best_value)
}

/// `dodgy_2d`'s `solve_linear_program_3d` with no rigid constraints, its per-constraint `Vec` in
/// `scratch`.
fn solve_3d(
    constraints: &[Line],
    scratch: &mut [Line; MAX_LINES],
    radius: f32,
    failed: usize,
    partial: Vec2,
) -> Vec2 {
    let mut penetration = 0.0;
    let mut best_value = partial;
    for (index, constraint) in constraints.iter().enumerate().skip(failed) {
        if determinant(constraint.direction, constraint.point - best_value) <= penetration {
            continue;
        }
        let mut count = 0;
        for previous_constraint in &constraints[..index] {
            let intersection_determinant = determinant(constraint.direction, previous_constraint.direction);
            let intersection_point = if intersection_determinant.abs() <= RVO_EPSILON {
                if constraint.direction.dot(previous_constraint.direction) > 0.0 {
                    continue;
                }
                (constraint.point + previous_constraint.point) * 0.5
            } else {
                let intersection_t =
                    determinant(previous_constraint.direction, constraint.point - previous_constraint.point)
                        / intersection_determinant;
                constraint.point + intersection_t * constraint.direction
            };
            scratch[count] = Line {
                direction: (previous_constraint.direction - constraint.direction).normalize(),
                point: intersection_point,
            };
            count += 1;
        }
        if let Lp2d::Feasible(result) =
            solve_2d(&scratch[..count], radius, Optimal::Direction(constraint.direction.perp()))
        {
            best_value = result;
            penetration = determinant(constraint.direction, constraint.point - best_value);
        }
    }
    best_value
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::borrow::Cow;

    fn dodgy(a: &OrcaAgent) -> dodgy_2d::Agent {
        dodgy_2d::Agent {
            position: a.position,
            velocity: a.velocity,
            radius: a.radius,
            avoidance_responsibility: a.avoidance_responsibility,
        }
    }

    fn agent() -> impl Strategy<Value = OrcaAgent> {
        (
            -3.0f32..3.0,
            -3.0f32..3.0,
            -1.5f32..1.5,
            -1.5f32..1.5,
            0.2f32..0.35,
            prop::sample::select(vec![0.0f32, 1.0]),
        )
            .prop_map(|(x, y, vx, vy, r, resp)| OrcaAgent {
                position: Vec2::new(x, y),
                velocity: Vec2::new(vx, vy),
                radius: r,
                avoidance_responsibility: resp,
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Crowds of up to 12 around an avoiding human (closer than ORCA's horizon, often
        /// overlapping, often infeasible): the same bits as `dodgy_2d`.
        #[test]
        fn matches_dodgy_2d_bit_for_bit(
            me in agent(),
            others in prop::collection::vec(agent(), 0..12),
            pref in (-2.0f32..2.0, -2.0f32..2.0),
            max_speed in 0.2f32..1.5,
            horizon in 0.5f32..3.0,
        ) {
            let me = OrcaAgent { avoidance_responsibility: 1.0, ..me };
            // As the crowd does: no neighbour (almost) on top of the agent.
            let others: Vec<OrcaAgent> =
                others.into_iter().filter(|o| (o.position - me.position).length_squared() >= 1e-8).collect();
            let pref = Vec2::new(pref.0, pref.1);
            let mut orca = Orca::default();
            let ours = orca.avoiding_velocity(&me, &others, pref, max_speed, 0.1, horizon);
            let cows: Vec<Cow<'static, dodgy_2d::Agent>> = others.iter().map(|o| Cow::Owned(dodgy(o))).collect();
            let opts = dodgy_2d::AvoidanceOptions {
                obstacle_margin: 0.0,
                time_horizon: horizon,
                obstacle_time_horizon: horizon,
            };
            let theirs = dodgy(&me).compute_avoiding_velocity(&cows, &[], pref, max_speed, 0.1, &opts);
            prop_assert_eq!(ours.x.to_bits(), theirs.x.to_bits(), "x: {} vs {}", ours.x, theirs.x);
            prop_assert_eq!(ours.y.to_bits(), theirs.y.to_bits(), "y: {} vs {}", ours.y, theirs.y);
        }
    }

    /// Surrounded by eight people closing in: the 2-D program is infeasible and the 3-D
    /// fallback (the second `Vec` in `dodgy_2d`) gives the same bits.
    #[test]
    fn the_infeasible_fallback_matches_dodgy_2d() {
        let me = OrcaAgent { radius: 0.25, avoidance_responsibility: 1.0, ..OrcaAgent::default() };
        let ring: Vec<OrcaAgent> = (0..8)
            .map(|k| {
                let a = k as f32 * core::f32::consts::FRAC_PI_4;
                let d = Vec2::new(a.cos(), a.sin());
                OrcaAgent {
                    position: d * 0.6,
                    velocity: -d * 1.0,
                    radius: 0.25,
                    avoidance_responsibility: 0.0,
                }
            })
            .collect();
        let mut orca = Orca::default();
        for (n, line) in orca.lines.iter_mut().zip(&ring) {
            *n = line_for_neighbour(&me, line, 2.0, 0.1);
        }
        assert!(matches!(solve_2d(&orca.lines[..8], 1.0, Optimal::Point(Vec2::X)), Lp2d::Infeasible { .. }));
        let ours = orca.avoiding_velocity(&me, &ring, Vec2::X, 1.0, 0.1, 2.0);
        let cows: Vec<Cow<'static, dodgy_2d::Agent>> = ring.iter().map(|o| Cow::Owned(dodgy(o))).collect();
        let opts = dodgy_2d::AvoidanceOptions {
            obstacle_margin: 0.0,
            time_horizon: 2.0,
            obstacle_time_horizon: 2.0,
        };
        let theirs = dodgy(&me).compute_avoiding_velocity(&cows, &[], Vec2::X, 1.0, 0.1, &opts);
        assert_eq!((ours.x.to_bits(), ours.y.to_bits()), (theirs.x.to_bits(), theirs.y.to_bits()));
    }

    #[test]
    fn avoids_a_head_on_neighbour_and_keeps_a_free_path() {
        let mut orca = Orca::default();
        let me = OrcaAgent { radius: 0.25, avoidance_responsibility: 1.0, ..OrcaAgent::default() };
        let pref = Vec2::new(1.0, 0.0);
        assert_eq!(orca.avoiding_velocity(&me, &[], pref, 1.5, 0.1, 2.0), pref);
        let other = OrcaAgent {
            position: Vec2::new(1.0, 0.0),
            velocity: Vec2::new(-1.0, 0.0),
            radius: 0.25,
            avoidance_responsibility: 0.0,
        };
        let v = orca.avoiding_velocity(&me, &[other], pref, 1.5, 0.1, 2.0);
        assert!(v.y.abs() > 0.1 || v.x < 0.5, "turns or brakes: {v:?}");
    }
}
