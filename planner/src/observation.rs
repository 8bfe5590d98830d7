//! The policy's observation: ray casting over the known map and the people, and the layout of the
//! observation vector. The simulator builds its observations with this module and the onboard
//! observation stage builds them with it too, so the policy sees onboard exactly the features it was
//! trained on.
//!
//! # Rays
//!
//! [`N_RAYS`] = 240 rays fan over the 240 degrees in front of the robot, one per degree, each at the
//! centre of its 1-degree sector: ray `i` points at `-120 + (i + 0.5)` degrees from the heading
//! (ray 0 on the right, ray 239 on the left; angles counter-clockwise). A ray reports the distance
//! from the robot's centre to the first hit, capped at [`RAY_RANGE_M`] = 10 m ("nothing"), in
//! four channels:
//!
//! | channel | what a ray hits |
//! | --- | --- |
//! | obstacles | the hall's walls (the [`KnownMap`]) |
//! | people | discs of radius [`HUMAN_RADIUS_M`] (0.25 m) around every person |
//! | group centres | a disc of radius [`GROUP_DISC_RADIUS_M`] (0.3 m) at the centroid of every group of two or more |
//! | group label | the group of the person hit in the people channel (SANG only, see below) |
//!
//! Group centres are small discs, not hulls: Do et al.'s and the thesis's input is the distance to
//! the *centres* of interaction groups (Fig. 6.4, `S^g`); the hull is what the people channel
//! already outlines, and the SANG reward (Eq. 6.2), not the input, is where the hull matters. A ray
//! starting inside a disc reads 0.
//!
//! # Observation layout ([`OBS_LEN`] = 965 floats)
//!
//! | offset | length | content |
//! | --- | --- | --- |
//! | [`OBS_OBSTACLE`] = 0 | 240 | wall distance / 10 m, in [0, 1] (1 = nothing within range) |
//! | [`OBS_PEOPLE`] = 240 | 240 | person distance / 10 m, in [0, 1] |
//! | [`OBS_GROUP_CENTRE`] = 480 | 240 | group-centre distance / 10 m, in [0, 1] |
//! | [`OBS_GROUP_LABEL`] = 720 | 240 | SANG: `(label + 1) / 64` of the person hit when that person is in a group of two or more, else 0; Do et al.: all 0 |
//! | [`OBS_ROBOT`] = 960 | 2 | robot position in the hall, `(x - x_min) / width`, `(y - y_min) / depth`, in [0, 1] |
//! | [`OBS_GOAL`] = 962 | 3 | goal in the robot's frame: distance / 10 m (not capped), cos and sin of its bearing from the heading (with route guidance, of the point ahead on the route, [`crate::route`]) |
//!
//! This is the thesis's 4x240 + 2 plus the goal, which the thesis does not spell out (its Unity
//! rays tagged the goal as a ray target; here it is given directly so it is visible from anywhere).
//! Both policies get the same layout and length; only SANG's group-label channel is filled. Labels
//! are the canonical labels of the ground-truth grouping of the current frame: equal values on
//! neighbouring rays mean the same group.

use core::f32::consts::PI;

use sang_perception::{Frame, Grouping, MAX_PEOPLE};

use crate::map::KnownMap;
use crate::robot::RobotState;

/// Rays per channel.
pub const N_RAYS: usize = 240;
/// Field of view, radians (240 degrees).
pub const FOV_RAD: f32 = 240.0 * PI / 180.0;
/// Angle between neighbouring rays, radians (1 degree).
pub const RAY_STEP_RAD: f32 = FOV_RAD / N_RAYS as f32;
/// Longest distance a ray reports, metres.
pub const RAY_RANGE_M: f32 = 10.0;
/// Radius of the disc standing for a group's centre, metres.
pub const GROUP_DISC_RADIUS_M: f32 = 0.3;
/// Radius of the disc standing for a person in the people channel, metres: a human's torso (the
/// thesis measures distances from the torso), the simulated humans' body.
pub const HUMAN_RADIUS_M: f32 = 0.25;

/// Ray channels in the observation (a network reads the first 3 or 4).
pub const OBS_CHANNELS: usize = 4;
/// Scalar features after the rays: robot x, y; goal distance, cos, sin.
pub const N_SCALARS: usize = 5;
pub const OBS_OBSTACLE: usize = 0;
pub const OBS_PEOPLE: usize = N_RAYS;
pub const OBS_GROUP_CENTRE: usize = 2 * N_RAYS;
pub const OBS_GROUP_LABEL: usize = 3 * N_RAYS;
/// Offset of the scalars, after the [`OBS_CHANNELS`] ray channels.
pub const OBS_SCALARS: usize = OBS_CHANNELS * N_RAYS;
pub const OBS_ROBOT: usize = OBS_SCALARS;
pub const OBS_GOAL: usize = OBS_ROBOT + 2;
/// Floats in one observation.
pub const OBS_LEN: usize = OBS_SCALARS + N_SCALARS;
const _: () = assert!(OBS_GOAL + 3 == OBS_LEN, "the goal's three floats end the observation");
/// Divisor of the group-label encoding.
pub const LABEL_SCALE: f32 = MAX_PEOPLE as f32;

/// Angle of ray `i` from the heading, radians.
pub fn ray_angle(i: usize) -> f32 {
    -0.5 * FOV_RAD + (i as f32 + 0.5) * RAY_STEP_RAD
}

/// One scan in metres (and the label channel already encoded).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayScan {
    pub obstacle: [f32; N_RAYS],
    pub people: [f32; N_RAYS],
    pub group_centre: [f32; N_RAYS],
    pub group_label: [f32; N_RAYS],
}

impl Default for RayScan {
    fn default() -> Self {
        Self {
            obstacle: [RAY_RANGE_M; N_RAYS],
            people: [RAY_RANGE_M; N_RAYS],
            group_centre: [RAY_RANGE_M; N_RAYS],
            group_label: [0.0; N_RAYS],
        }
    }
}

/// Precomputed ray directions; casts all four channels without allocating.
#[derive(Debug, Clone)]
pub struct RayCaster {
    /// (cos, sin) of each ray's angle from the heading.
    dirs: [[f32; 2]; N_RAYS],
}

impl Default for RayCaster {
    fn default() -> Self {
        Self::new()
    }
}

impl RayCaster {
    pub fn new() -> Self {
        let mut dirs = [[0.0; 2]; N_RAYS];
        for (i, d) in dirs.iter_mut().enumerate() {
            let a = ray_angle(i);
            *d = [a.cos(), a.sin()];
        }
        Self { dirs }
    }

    /// World-frame directions of the rays for heading `theta`.
    fn world_dirs(&self, theta: f32, out: &mut [[f32; 2]; N_RAYS]) {
        let (s, c) = theta.sin_cos();
        for (o, d) in out.iter_mut().zip(self.dirs.iter()) {
            *o = [c * d[0] - s * d[1], s * d[0] + c * d[1]];
        }
    }

    /// Casts every channel from `robot`'s pose in `map`. `labels` fills the label channel (SANG).
    pub fn scan(
        &self,
        robot: &RobotState,
        map: &KnownMap,
        people: &Frame,
        grouping: &Grouping,
        labels: bool,
        out: &mut RayScan,
    ) {
        let mut dirs = [[0.0f32; 2]; N_RAYS];
        self.world_dirs(robot.theta, &mut dirs);
        let (x, y) = (robot.x, robot.y);
        for (o, d) in out.obstacle.iter_mut().zip(dirs.iter()) {
            *o = wall_distance(map, x, y, *d).min(RAY_RANGE_M);
        }
        out.people = [RAY_RANGE_M; N_RAYS];
        out.group_centre = [RAY_RANGE_M; N_RAYS];
        out.group_label = [0.0; N_RAYS];
        let glabels = grouping.labels();
        // Group sizes and centroids by canonical label.
        let mut size = [0u32; MAX_PEOPLE];
        let mut cx = [0.0f32; MAX_PEOPLE];
        let mut cy = [0.0f32; MAX_PEOPLE];
        for (i, p) in people.people().iter().enumerate() {
            let l = glabels.get(i).map_or(usize::MAX, |&l| usize::from(l));
            if l < MAX_PEOPLE {
                size[l] += 1;
                cx[l] += p.x;
                cy[l] += p.y;
            }
        }
        for (i, p) in people.people().iter().enumerate() {
            let l = glabels.get(i).map_or(usize::MAX, |&l| usize::from(l));
            let code =
                if labels && l < MAX_PEOPLE && size[l] >= 2 { (l as f32 + 1.0) / LABEL_SCALE } else { 0.0 };
            self.cast_disc(
                robot,
                &dirs,
                p.x,
                p.y,
                HUMAN_RADIUS_M,
                &mut out.people,
                Some((&mut out.group_label, code)),
            );
        }
        for l in 0..grouping.group_count().min(MAX_PEOPLE) {
            if size[l] >= 2 {
                let n = size[l] as f32;
                self.cast_disc(
                    robot,
                    &dirs,
                    cx[l] / n,
                    cy[l] / n,
                    GROUP_DISC_RADIUS_M,
                    &mut out.group_centre,
                    None,
                );
            }
        }
    }

    /// Lowers `dist[i]` to the distance at which ray `i` enters the disc, for the rays that can
    /// reach it (found from the disc's angular span, then tested exactly).
    #[allow(clippy::too_many_arguments)]
    fn cast_disc(
        &self,
        robot: &RobotState,
        dirs: &[[f32; 2]; N_RAYS],
        cx: f32,
        cy: f32,
        r: f32,
        dist: &mut [f32; N_RAYS],
        mut label: Option<(&mut [f32; N_RAYS], f32)>,
    ) {
        if !(cx.is_finite() && cy.is_finite()) {
            return;
        }
        let (ox, oy) = (cx - robot.x, cy - robot.y);
        let d2 = ox * ox + oy * oy;
        let big_d = d2.sqrt();
        if big_d - r >= RAY_RANGE_M {
            return;
        }
        let mut hit = |i: usize, t: f32| {
            if t < dist[i] {
                dist[i] = t;
                if let Some((ch, code)) = label.as_mut() {
                    ch[i] = *code;
                }
            }
        };
        if big_d <= r {
            for i in 0..N_RAYS {
                hit(i, 0.0);
            }
            return;
        }
        let bearing = oy.atan2(ox) - robot.theta;
        let half = (r / big_d).asin();
        let c2 = d2 - r * r;
        for shift in [-2.0 * PI, 0.0, 2.0 * PI] {
            let b = bearing + shift;
            let lo = ((b - half + 0.5 * FOV_RAD) / RAY_STEP_RAD - 0.5).floor() as i64 - 1;
            let hi = ((b + half + 0.5 * FOV_RAD) / RAY_STEP_RAD - 0.5).ceil() as i64 + 1;
            let lo = lo.max(0);
            let hi = hi.min(N_RAYS as i64 - 1);
            let mut i = lo;
            while i <= hi {
                let k = i as usize;
                let d = dirs[k];
                let proj = d[0] * ox + d[1] * oy;
                let disc = proj * proj - c2;
                if proj > 0.0 && disc >= 0.0 {
                    let t = proj - disc.sqrt();
                    if t >= 0.0 {
                        hit(k, t.min(RAY_RANGE_M));
                    }
                }
                i += 1;
            }
        }
    }
}

/// Distance along unit direction `d` from `(x, y)` to the hall's walls (0 from outside the hall).
pub fn wall_distance(map: &KnownMap, x: f32, y: f32, d: [f32; 2]) -> f32 {
    if map.wall_clearance(x, y) <= 0.0 {
        return 0.0;
    }
    // Along one axis: to the face ahead, never for a direction along the faces.
    let to_face = |p: f32, d: f32, lo: f32, hi: f32| {
        if d > 0.0 {
            (hi - p) / d
        } else if d < 0.0 {
            (lo - p) / d
        } else {
            f32::INFINITY
        }
    };
    to_face(x, d[0], map.x_min, map.x_max).min(to_face(y, d[1], map.y_min, map.y_max))
}

/// Writes the observation of `scan` (see the module table) into `out[..OBS_LEN]`: the goal's
/// distance, and the bearing of `toward` (the goal itself, or a point on the route to it).
pub fn write_observation(
    scan: &RayScan,
    robot: &RobotState,
    map: &KnownMap,
    goal: [f32; 2],
    toward: [f32; 2],
    out: &mut [f32],
) {
    let out = &mut out[..OBS_LEN];
    let inv = 1.0 / RAY_RANGE_M;
    for i in 0..N_RAYS {
        out[OBS_OBSTACLE + i] = scan.obstacle[i] * inv;
        out[OBS_PEOPLE + i] = scan.people[i] * inv;
        out[OBS_GROUP_CENTRE + i] = scan.group_centre[i] * inv;
        out[OBS_GROUP_LABEL + i] = scan.group_label[i];
    }
    let w = map.width().max(1e-6);
    let dpt = map.depth().max(1e-6);
    out[OBS_ROBOT] = ((robot.x - map.x_min) / w).clamp(0.0, 1.0);
    out[OBS_ROBOT + 1] = ((robot.y - map.y_min) / dpt).clamp(0.0, 1.0);
    let (gx, gy) = (goal[0] - robot.x, goal[1] - robot.y);
    let gd = (gx * gx + gy * gy).sqrt();
    let bearing = (toward[1] - robot.y).atan2(toward[0] - robot.x) - robot.theta;
    out[OBS_GOAL] = gd * inv;
    out[OBS_GOAL + 1] = bearing.cos();
    out[OBS_GOAL + 2] = bearing.sin();
}
