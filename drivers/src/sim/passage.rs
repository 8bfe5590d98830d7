//! How much room a crowd leaves: the widest free passage from the robot's start to its goal.
//!
//! A robot's mean minimum distance to people says little on its own: in a packed crowd no route
//! keeps 0.6 m from everyone, and the only way through is to make people step aside. The passage
//! clearance of an episode is the largest distance to people's centres that some start-to-goal path
//! keeps with the crowd frozen as it stands (the robot's disc inside the walls): an upper bound on
//! the minimum distance a robot can keep without moving anyone, a property of the scene that is
//! the same for every policy. Evaluation reports it beside the robot's minimum distance.
//!
//! Computed on a grid of `cell_m` cells as a maximin (bottleneck) path: Dijkstra's order with
//! "the smallest clearance so far" in place of a summed cost. Written here because path-finding
//! crates minimise additive costs; a bottleneck is not one. Evaluation-side code: it allocates
//! its grid per call.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use sang_perception::Person;

use super::world::World;
use super::SimError;

/// Grid cell of [`passage_clearance`] in evaluation, metres: the result is within about half a
/// cell diagonal (0.018 m) of the continuous value.
pub const PASSAGE_CELL_M: f32 = 0.025;

/// A grid cell and the smallest clearance on the best path found to it, ordered by that clearance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    clearance: f32,
    cell: usize,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // Clearances are never NaN here (checked inputs); ties broken by cell for determinism.
        self.clearance.total_cmp(&other.clearance).then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The widest passage from `start` to `goal` among `people` (finite ones; others are ignored) in
/// `world` for a robot of `robot_radius`: the largest `c` such that a path exists on which the
/// robot's centre stays at least `c` from every person's centre and its disc clear of the walls.
/// Infinite with nobody in the hall; `0.0` when the start or the goal is outside the free floor
/// (a disc touching a wall).
pub fn passage_clearance(
    world: &World,
    people: &[Person],
    start: [f32; 2],
    goal: [f32; 2],
    robot_radius: f32,
    cell_m: f32,
) -> Result<f32, SimError> {
    let finite = start.iter().chain(goal.iter()).all(|v| v.is_finite());
    if !(finite && robot_radius.is_finite() && robot_radius >= 0.0 && cell_m.is_finite() && cell_m > 0.0) {
        return Err(SimError::Config(format!(
            "passage clearance needs a finite start and goal, radius >= 0 and a cell > 0 \
             (start {start:?}, goal {goal:?}, radius {robot_radius}, cell {cell_m})"
        )));
    }
    let (w, d) = (world.width(), world.depth());
    let cols = (w / cell_m).ceil();
    let rows = (d / cell_m).ceil();
    if !(cols >= 1.0 && rows >= 1.0 && cols * rows <= 16.0e6) {
        return Err(SimError::Config(format!(
            "a {w} x {d} m hall in {cell_m} m cells is not a grid this can search"
        )));
    }
    let (cols, rows) = (cols as usize, rows as usize);
    let people: Vec<[f32; 2]> = people.iter().filter(|p| p.is_finite()).map(|p| [p.x, p.y]).collect();
    let centre = |c: usize| -> [f32; 2] {
        [world.x_min + ((c % cols) as f32 + 0.5) * cell_m, world.y_min + ((c / cols) as f32 + 0.5) * cell_m]
    };
    // Clearance of a point: distance to the nearest person, or -inf where the disc meets a wall.
    let clearance_at = |p: [f32; 2]| -> f32 {
        if world.disc_hits_wall(p[0], p[1], robot_radius) {
            return f32::NEG_INFINITY;
        }
        people.iter().map(|q| (q[0] - p[0]).hypot(q[1] - p[1])).fold(f32::INFINITY, f32::min)
    };
    let cell_of = |p: [f32; 2]| -> usize {
        let c = (((p[0] - world.x_min) / cell_m).floor().max(0.0) as usize).min(cols - 1);
        let r = (((p[1] - world.y_min) / cell_m).floor().max(0.0) as usize).min(rows - 1);
        r * cols + c
    };
    let (s, g) = (clearance_at(start), clearance_at(goal));
    if s == f32::NEG_INFINITY || g == f32::NEG_INFINITY {
        return Ok(0.0);
    }
    let field: Vec<f32> = (0..cols * rows).map(|c| clearance_at(centre(c))).collect();
    let (from, to) = (cell_of(start), cell_of(goal));
    let mut best = vec![f32::NEG_INFINITY; cols * rows];
    best[from] = s;
    let mut open = BinaryHeap::new();
    open.push(Open { clearance: s, cell: from });
    while let Some(Open { clearance, cell }) = open.pop() {
        if clearance < best[cell] {
            continue;
        }
        if cell == to {
            return Ok(clearance.min(g));
        }
        let (c, r) = ((cell % cols) as isize, (cell / cols) as isize);
        for (dc, dr) in [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)] {
            let (nc, nr) = (c + dc, r + dr);
            if nc < 0 || nr < 0 || nc >= cols as isize || nr >= rows as isize {
                continue;
            }
            let n = nr as usize * cols + nc as usize;
            let through = clearance.min(field[n]);
            if through > best[n] {
                best[n] = through;
                open.push(Open { clearance: through, cell: n });
            }
        }
    }
    // The goal's cell is walled off from the start's.
    Ok(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(x: f32, y: f32) -> Person {
        Person { id: 0, flags: 0, x, y, theta: 0.0, theta_head: 0.0 }
    }

    fn hall() -> World {
        // 10 m long, 4 m across.
        World::new(0.0, 0.0, 10.0, 4.0, [3.0, 0.0, 7.0, 4.0])
    }

    #[test]
    fn an_empty_hall_is_all_passage() {
        let c = passage_clearance(&hall(), &[], [1.0, 2.0], [9.0, 2.0], 0.25, 0.05).unwrap();
        assert_eq!(c, f32::INFINITY);
    }

    #[test]
    fn a_gap_between_two_people_is_half_its_width() {
        // People at y = 1 and y = 3: through the middle the robot keeps 1 m from both; round the
        // outside its disc must stay clear of the wall, so 1 - 0.25 m at best.
        let two = [person(5.0, 1.0), person(5.0, 3.0)];
        let c = passage_clearance(&hall(), &two, [1.0, 2.0], [9.0, 2.0], 0.25, 0.025).unwrap();
        assert!((c - 1.0).abs() < 0.02, "through the middle: {c}");
        let three = [person(5.0, 1.0), person(5.0, 2.0), person(5.0, 3.0)];
        let c = passage_clearance(&hall(), &three, [1.0, 2.0], [9.0, 2.0], 0.25, 0.025).unwrap();
        assert!((c - 0.75).abs() < 0.02, "round the outside: {c}");
    }

    #[test]
    fn a_line_of_people_leaves_the_widest_gap_in_it() {
        // Across the hall at 0.6 m spacing but for one gap of 1.4 m: the passage is 0.7 m.
        let people: Vec<Person> = [0.3, 0.9, 2.3, 2.9, 3.5].iter().map(|&y| person(5.0, y)).collect();
        let c = passage_clearance(&hall(), &people, [1.0, 2.0], [9.0, 2.0], 0.25, 0.025).unwrap();
        assert!((c - 0.7).abs() < 0.02, "{c}");
        // Closing the gap: the gaps leave 0.3 m, the way past the top person 0.45 m (wall at 4 m).
        let closed: Vec<Person> = [0.3, 0.9, 1.5, 2.1, 2.7, 3.3].iter().map(|&y| person(5.0, y)).collect();
        let c = passage_clearance(&hall(), &closed, [1.0, 2.0], [9.0, 2.0], 0.25, 0.025).unwrap();
        assert!((c - 0.45).abs() < 0.02, "{c}");
    }

    #[test]
    fn bounded_by_the_start_and_goal_and_zero_when_walled_off() {
        let people = [person(1.3, 2.0)];
        let c = passage_clearance(&hall(), &people, [1.0, 2.0], [9.0, 2.0], 0.25, 0.025).unwrap();
        assert!((c - 0.3).abs() < 1e-5, "{c}");
        // A goal inside the wall's band is not on the free floor.
        let c = passage_clearance(&hall(), &[], [1.0, 2.0], [9.9, 2.0], 0.25, 0.025).unwrap();
        assert_eq!(c, 0.0);
        assert!(passage_clearance(&hall(), &[], [f32::NAN, 2.0], [9.0, 2.0], 0.25, 0.025).is_err());
        assert!(passage_clearance(&hall(), &[], [1.0, 2.0], [9.0, 2.0], 0.25, 0.0).is_err());
    }
}
