//! The model-free fallback detector: people from leg-sized clusters in the planar LiDAR scan, put
//! into the depth image as boxes through the camera model. No learnt weights, so it still works when
//! the network is missing or distrusted; it finds standing people only (legs at scan height).
//!
//! A scan is cut into segments wherever neighbouring ranges jump by more than `jump_m` (or a beam is
//! invalid). A segment as wide as a leg is a leg; two legs closer than `pair_max_m` are a person at
//! their midpoint, and a single segment as wide as two legs side by side (a person seen from the
//! side) is a person too. All buffers are fixed arrays: no allocation.

use glam::{Vec2, Vec3};
use sang_runtime::message::{LidarScan, MAX_BEAMS};

use super::boxes::PixelBox;
use super::project::{CameraModel, Pose2};
use crate::scene::MAX_PEOPLE;

/// Leg and pairing thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegDetectorConfig {
    /// Range jump that separates two segments, m.
    pub jump_m: f32,
    /// Width of one leg, m.
    pub leg_width_m: (f32, f32),
    /// Width of two legs seen as one segment, m.
    pub pair_width_m: (f32, f32),
    /// Farthest leg distance between two legs of one person, m.
    pub pair_max_m: f32,
    /// Farthest range considered, m.
    pub max_range_m: f32,
    /// LiDAR ahead of the robot's centre, m.
    pub mount_x_m: f32,
}

impl Default for LegDetectorConfig {
    fn default() -> Self {
        Self {
            jump_m: 0.12,
            leg_width_m: (0.03, 0.18),
            pair_width_m: (0.18, 0.4),
            pair_max_m: 0.45,
            max_range_m: 8.0,
            mount_x_m: 0.0,
        }
    }
}

const MAX_SEGMENTS: usize = MAX_BEAMS / 2 + 1;

/// Finds people's floor positions (world metres) in `scan` taken at `pose`; returns how many were
/// written to `out` (at most [`MAX_PEOPLE`]; more are dropped and counted in the second value).
pub fn people_from_scan(
    scan: &LidarScan,
    pose: Pose2,
    cfg: &LegDetectorConfig,
    out: &mut [Vec2; MAX_PEOPLE],
) -> (usize, u32) {
    let (c, s) = (pose.heading.cos(), pose.heading.sin());
    let origin = Vec2::new(pose.x + c * cfg.mount_x_m, pose.y + s * cfg.mount_x_m);
    let point = |i: usize, r: f32| {
        let a = pose.heading + scan.angle_min + i as f32 * scan.angle_increment;
        origin + Vec2::from_angle(a) * r
    };
    let valid = |r: f32| r.is_finite() && r >= scan.range_min && r <= cfg.max_range_m.min(scan.range_max);
    // Segments: (first beam, last beam).
    let mut segs = [(0usize, 0usize); MAX_SEGMENTS];
    let mut n_segs = 0;
    let ranges = scan.ranges();
    let mut start: Option<usize> = None;
    for i in 0..=ranges.len() {
        let r = ranges.get(i).copied().unwrap_or(f32::NAN);
        let continues = start.is_some() && valid(r) && (r - ranges[i - 1]).abs() <= cfg.jump_m;
        if !continues {
            if let Some(s0) = start.take() {
                if n_segs < MAX_SEGMENTS {
                    segs[n_segs] = (s0, i - 1);
                    n_segs += 1;
                }
            }
            if valid(r) {
                start = Some(i);
            }
        }
    }
    // Classify segments by their chord width.
    let mut legs = [Vec2::ZERO; MAX_SEGMENTS];
    let mut n_legs = 0;
    let (mut n, mut dropped) = (0usize, 0u32);
    let mut emit = |p: Vec2, n: &mut usize| {
        if *n < MAX_PEOPLE {
            out[*n] = p;
            *n += 1;
        } else {
            dropped += 1;
        }
    };
    for &(a, b) in &segs[..n_segs] {
        let (pa, pb) = (point(a, ranges[a]), point(b, ranges[b]));
        let width = pa.distance(pb);
        let centre = 0.5 * (pa + pb);
        if (cfg.leg_width_m.0..cfg.leg_width_m.1).contains(&width) {
            legs[n_legs] = centre;
            n_legs += 1;
        } else if (cfg.pair_width_m.0..=cfg.pair_width_m.1).contains(&width) {
            emit(centre, &mut n);
        }
    }
    // Pair legs greedily with their nearest free neighbour.
    let mut used = [false; MAX_SEGMENTS];
    for i in 0..n_legs {
        if used[i] {
            continue;
        }
        let mut best: Option<(usize, f32)> = None;
        for j in i + 1..n_legs {
            let d = legs[i].distance(legs[j]);
            if !used[j] && d <= cfg.pair_max_m && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        if let Some((j, _)) = best {
            used[i] = true;
            used[j] = true;
            emit(0.5 * (legs[i] + legs[j]), &mut n);
        }
    }
    (n, dropped)
}

/// The image box of a standing person (0.5 m wide, 1.75 m tall) at floor point `p`, clipped to the
/// image; `None` when it is behind the camera or outside the image.
pub fn box_for_floor_point(camera: &CameraModel, pose: Pose2, p: Vec2) -> Option<PixelBox> {
    let across = (p - camera.origin(pose).truncate()).normalize_or_zero().perp() * 0.25;
    let corners = [(p - across, 0.0), (p + across, 0.0), (p - across, 1.75), (p + across, 1.75)];
    let (mut u0, mut v0, mut u1, mut v1) =
        (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
    for (q, z) in corners {
        let (u, v, _) = camera.project(pose, Vec3::new(q.x, q.y, z))?;
        u0 = u0.min(u);
        u1 = u1.max(u);
        v0 = v0.min(v);
        v1 = v1.max(v);
    }
    let (w, h) = (camera.width as f32, camera.height as f32);
    let b = PixelBox::new(u0.clamp(0.0, w), v0.clamp(0.0, h), u1.clamp(0.0, w), v1.clamp(0.0, h), 1.0);
    (b.area() > 0.0).then_some(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scan of two circles (legs) 0.2 m apart at 3 m ahead, background at 8.5 m (beyond range).
    fn legs_scan(sideways: bool) -> LidarScan {
        let mut scan = LidarScan {
            count: 961,
            angle_min: (-120.0f32).to_radians(),
            angle_increment: 0.25f32.to_radians(),
            range_min: 0.05,
            range_max: 20.0,
            ..LidarScan::default()
        };
        let legs: &[Vec2] =
            if sideways { &[Vec2::new(3.0, 0.0)] } else { &[Vec2::new(3.0, 0.1), Vec2::new(3.0, -0.1)] };
        let radius = if sideways { 0.12 } else { 0.065 };
        for i in 0..961 {
            let a = scan.angle_min + i as f32 * scan.angle_increment;
            let d = Vec2::from_angle(a);
            let mut r = 8.5f32;
            for c in legs {
                let b = d.dot(*c);
                let disc = b * b - (c.length_squared() - radius * radius);
                if disc >= 0.0 {
                    r = r.min(b - disc.sqrt());
                }
            }
            scan.ranges[i] = r;
        }
        scan
    }

    #[test]
    fn two_legs_make_one_person_between_them() {
        let mut out = [Vec2::ZERO; MAX_PEOPLE];
        let (n, dropped) =
            people_from_scan(&legs_scan(false), Pose2::default(), &LegDetectorConfig::default(), &mut out);
        assert_eq!((n, dropped), (1, 0));
        assert!((out[0] - Vec2::new(2.94, 0.0)).length() < 0.1, "{}", out[0]);
    }

    #[test]
    fn legs_seen_as_one_wide_segment_make_a_person() {
        let mut out = [Vec2::ZERO; MAX_PEOPLE];
        let (n, _) =
            people_from_scan(&legs_scan(true), Pose2::default(), &LegDetectorConfig::default(), &mut out);
        assert_eq!(n, 1);
    }

    #[test]
    fn an_empty_or_invalid_scan_finds_nobody() {
        let mut out = [Vec2::ZERO; MAX_PEOPLE];
        let mut scan = legs_scan(false);
        scan.ranges[..961].fill(f32::NAN);
        assert_eq!(people_from_scan(&scan, Pose2::default(), &LegDetectorConfig::default(), &mut out).0, 0);
    }

    #[test]
    fn a_floor_point_ahead_gets_a_standing_box() {
        let cam = CameraModel::default();
        let b = box_for_floor_point(&cam, Pose2::default(), Vec2::new(4.0, 0.0)).unwrap();
        let (cx, _) = b.centre();
        assert!((cx - cam.cx).abs() < 1.0, "{b:?}");
        assert!(b.height() > b.width());
        assert!(box_for_floor_point(&cam, Pose2::default(), Vec2::new(-4.0, 0.0)).is_none());
    }
}
