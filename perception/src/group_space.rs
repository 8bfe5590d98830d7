//! The space a group keeps: its members' positions, their centroid and convex hull, and the
//! o-space a robot should not cross (the hull of three or more; for a pair, the disc on the
//! segment between them). The reward's social terms, the route's group-aware cost and the
//! evaluation's breach count all read the group's space from here, so they agree on where it is.
//! Fixed capacity ([`MAX_PEOPLE`]); nothing here allocates.

use crate::scene::{Grouping, Person, MAX_PEOPLE};

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Calls `f` with the member positions of every group of two or more (finite people only).
pub fn for_each_group(people: &[Person], grouping: &Grouping, mut f: impl FnMut(&[[f32; 2]])) {
    let labels = grouping.labels();
    let n = people.len().min(labels.len());
    let mut members = [[0.0f32; 2]; MAX_PEOPLE];
    for g in 0..grouping.group_count().min(MAX_PEOPLE) {
        let mut k = 0;
        for i in 0..n {
            if usize::from(labels[i]) == g && people[i].is_finite() && k < MAX_PEOPLE {
                members[k] = [people[i].x, people[i].y];
                k += 1;
            }
        }
        if k >= 2 {
            f(&members[..k]);
        }
    }
}

/// Centroid of `members`.
pub fn centroid(members: &[[f32; 2]]) -> [f32; 2] {
    let n = members.len().max(1) as f32;
    let (sx, sy) = members.iter().fold((0.0, 0.0), |(a, b), m| (a + m[0], b + m[1]));
    [sx / n, sy / n]
}

fn cross(o: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull of `points` (Andrew's monotone chain) into `out`, counter-clockwise, collinear
/// points dropped; returns the vertex count (1 for one point, 2 for a segment). `points` beyond
/// `MAX_PEOPLE` are ignored. No allocation.
pub fn convex_hull(points: &[[f32; 2]], out: &mut [[f32; 2]; MAX_PEOPLE + 1]) -> usize {
    let n = points.len().min(MAX_PEOPLE);
    if n == 0 {
        return 0;
    }
    let mut p = [[0.0f32; 2]; MAX_PEOPLE];
    p[..n].copy_from_slice(&points[..n]);
    let p = &mut p[..n];
    p.sort_unstable_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    if n == 1 || p[0] == p[n - 1] {
        out[0] = p[0];
        return 1;
    }
    let mut k = 0;
    for &q in p.iter() {
        while k >= 2 && cross(out[k - 2], out[k - 1], q) <= 0.0 {
            k -= 1;
        }
        out[k] = q;
        k += 1;
    }
    let lower = k + 1;
    for &q in p.iter().rev().skip(1) {
        while k >= lower && cross(out[k - 2], out[k - 1], q) <= 0.0 {
            k -= 1;
        }
        out[k] = q;
        k += 1;
    }
    // The last point repeats the first.
    (k - 1).max(1)
}

fn segment_distance(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    dist(p, [a[0] + t * dx, a[1] + t * dy])
}

/// Signed distance from `p` to the convex polygon `hull` (counter-clockwise, as
/// [`convex_hull`] gives): positive outside, negative inside, 0 on the boundary. A one-vertex hull
/// is a point, a two-vertex hull a segment (never "inside").
pub fn signed_distance_to_hull(p: [f32; 2], hull: &[[f32; 2]]) -> f32 {
    match hull.len() {
        0 => f32::INFINITY,
        1 => dist(p, hull[0]),
        n => {
            let mut d = f32::INFINITY;
            let mut inside = n >= 3;
            for i in 0..n {
                let (a, b) = (hull[i], hull[(i + 1) % n]);
                d = d.min(segment_distance(p, a, b));
                if cross(a, b, p) < 0.0 {
                    inside = false;
                }
            }
            if inside {
                -d
            } else {
                d
            }
        }
    }
}

/// Whether `p` lies in the o-space of a group with `members`: the convex hull of three or more;
/// for a pair (whose hull is a segment with no inside) the disc with the pair's segment as its
/// diameter, the space between two people talking. People alone have none.
pub fn in_ospace(p: [f32; 2], members: &[[f32; 2]]) -> bool {
    match members.len() {
        0 | 1 => false,
        2 => {
            let c = centroid(members);
            (p[0] - c[0]).hypot(p[1] - c[1]) < 0.5 * dist(members[0], members[1])
        }
        _ => {
            let mut hull = [[0.0f32; 2]; MAX_PEOPLE + 1];
            let n = convex_hull(members, &mut hull);
            signed_distance_to_hull(p, &hull[..n]) < 0.0
        }
    }
}

/// The axis-aligned box `[x_min, y_min, x_max, y_max]` holding the o-space of `members`
/// ([`in_ospace`]): the members' box (a pair's disc lies within it in the direction of the pair
/// and reaches half their distance to either side).
pub fn ospace_bounds(members: &[[f32; 2]]) -> [f32; 4] {
    let mut b = [f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY];
    for m in members {
        b = [b[0].min(m[0]), b[1].min(m[1]), b[2].max(m[0]), b[3].max(m[1])];
    }
    if members.len() == 2 {
        let c = centroid(members);
        let r = 0.5 * dist(members[0], members[1]);
        b = [c[0] - r, c[1] - r, c[0] + r, c[1] + r];
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn convex_hull_and_signed_distance() {
        let mut hull = [[0.0f32; 2]; MAX_PEOPLE + 1];
        let n =
            convex_hull(&[[0.0, 0.0], [2.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 2.0], [1.0, 0.0]], &mut hull);
        assert_eq!(n, 4, "{:?}", &hull[..n]);
        let h = &hull[..n];
        assert!((signed_distance_to_hull([1.0, 1.0], h) + 1.0).abs() < 1e-6);
        assert!((signed_distance_to_hull([1.0, 0.5], h) + 0.5).abs() < 1e-6);
        assert!((signed_distance_to_hull([3.0, 1.0], h) - 1.0).abs() < 1e-6);
        assert!((signed_distance_to_hull([3.0, 3.0], h) - 2f32.sqrt()).abs() < 1e-6);
        assert_eq!(signed_distance_to_hull([2.0, 1.0], h), 0.0);
        // Collinear members: a segment, never inside.
        let n = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], &mut hull);
        assert_eq!(n, 2);
        assert!((signed_distance_to_hull([1.0, 0.5], &hull[..n]) - 0.5).abs() < 1e-6);
        assert_eq!(convex_hull(&[[1.0, 1.0], [1.0, 1.0]], &mut hull), 1);
        assert_eq!(convex_hull(&[], &mut hull), 0);
    }

    #[test]
    fn ospace_is_the_hull_or_the_pair_disc() {
        let tri = [[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]];
        assert!(in_ospace([1.0, 0.5], &tri));
        assert!(!in_ospace([1.0, -0.1], &tri));
        let pair = [[0.0, 0.0], [2.0, 0.0]];
        assert!(in_ospace([1.0, 0.9], &pair));
        assert!(!in_ospace([1.0, 1.1], &pair));
        assert!(!in_ospace([0.0, 0.0], &[[0.0, 0.0]]));
    }

    #[test]
    fn the_bounds_hold_the_ospace() {
        let groups: [&[[f32; 2]]; 3] =
            [&[[0.0, 0.0], [2.0, 0.0]], &[[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]], &[[1.0, 1.0], [1.5, 3.0]]];
        for members in groups {
            let b = ospace_bounds(members);
            for i in 0..=40 {
                for j in 0..=40 {
                    let p = [-1.0 + 0.1 * i as f32, -1.0 + 0.125 * j as f32];
                    let inside_box = p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3];
                    assert!(!in_ospace(p, members) || inside_box, "{p:?} {members:?} {b:?}");
                }
            }
        }
    }
}
