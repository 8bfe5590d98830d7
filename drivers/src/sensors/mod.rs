//! Simulated sensors: a planar LiDAR and a pinhole depth camera on the robot, rendered from the same
//! world the simulator runs (the hall's walls, the floor and the people as articulated shapes,
//! [`body`]). Both carry the defects real sensors have: range noise, random dropouts, limited
//! range and occlusion (every ray reports only its first hit).
//!
//! A sensor is built once with its configuration and every buffer; [`Lidar::render`] and
//! [`DepthCamera::render`] allocate nothing, and their noise comes from a seeded generator carried
//! in the sensor, so a run is reproducible bit for bit.
//!
//! Frames: world x, y on the floor, z up; the robot at `(x, y)` facing `heading` (counter-clockwise
//! from +x). Sensor outputs are in the sensor's own frame (LiDAR beams counter-clockwise from the
//! robot's heading; depth as the camera's optical-axis distance, as depth cameras report it).

pub mod body;
pub mod depth;
pub mod lidar;

pub use body::Body;
pub use depth::{DepthCamera, DepthCameraConfig, PersonView};
pub use lidar::{Lidar, LidarConfig};

use glam::{Vec2, Vec3};
use sang_perception::{Person, MAX_PEOPLE};

/// Height of the hall's walls, m (rays passing over them see nothing).
pub const WALL_HEIGHT_M: f32 = 2.5;

pub use sang_perception::people::{CameraModel, Pose2};

/// A sensor configuration that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("sensor configuration: {0}")]
pub struct SensorConfigError(pub String);

/// What the sensors see: the hall (inner wall faces `x_min, y_min, x_max, y_max`) and its people.
/// Bodies are built into a fixed-capacity buffer, so setting a new frame allocates nothing.
#[derive(Debug, Clone)]
pub struct SensorScene {
    hall: [f32; 4],
    bodies: [Body; MAX_PEOPLE],
    centres: [Vec2; MAX_PEOPLE],
    count: usize,
}

impl Default for SensorScene {
    fn default() -> Self {
        let empty = Body::of(&Person::new(0, 0.0, 0.0, 0.0));
        Self {
            hall: [-50.0, -50.0, 50.0, 50.0],
            bodies: [empty; MAX_PEOPLE],
            centres: [Vec2::ZERO; MAX_PEOPLE],
            count: 0,
        }
    }
}

impl SensorScene {
    /// Sets the hall and the people (at most [`MAX_PEOPLE`]; non-finite people are skipped). Returns
    /// how many people were left out.
    pub fn set(&mut self, hall: [f32; 4], people: &[Person]) -> usize {
        self.hall = hall;
        self.count = 0;
        let mut left_out = 0;
        for p in people {
            if !p.is_finite() || self.count == MAX_PEOPLE {
                left_out += 1;
                continue;
            }
            self.bodies[self.count] = Body::of(p);
            self.centres[self.count] = Vec2::new(p.x, p.y);
            self.count += 1;
        }
        left_out
    }

    /// The hall's inner wall faces `x_min, y_min, x_max, y_max`.
    pub fn hall(&self) -> [f32; 4] {
        self.hall
    }

    /// The people's bodies.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies[..self.count]
    }

    /// Centres of the people on the floor.
    pub fn centres(&self) -> &[Vec2] {
        &self.centres[..self.count]
    }

    /// First hit of `o + t d` (t > `t_min`) with a wall or the floor: the distance parameter.
    pub fn hit_static(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<f32> {
        let [x0, y0, x1, y1] = self.hall;
        let mut best: Option<f32> = None;
        let mut take = |t: f32, ok: bool| {
            if ok && t > t_min && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        // Walls: the ray leaves the box through one of the four faces; a hit counts below the wall top.
        for (bound, along, other, lo, hi) in
            [(x0, 0, 1, y0, y1), (x1, 0, 1, y0, y1), (y0, 1, 0, x0, x1), (y1, 1, 0, x0, x1)]
        {
            let (oa, da) = (o[along], d[along]);
            if da.abs() > 1e-12 {
                let t = (bound - oa) / da;
                let p = o + d * t;
                take(t, (lo..=hi).contains(&p[other]) && (0.0..=WALL_HEIGHT_M).contains(&p.z));
            }
        }
        if d.z < -1e-12 {
            let t = -o.z / d.z;
            let p = o + d * t;
            take(t, (x0..=x1).contains(&p.x) && (y0..=y1).contains(&p.y));
        }
        best
    }

    /// First hit with anything: the distance parameter and the index of the person hit (if a person).
    pub fn hit(&self, o: Vec3, d: Vec3, t_min: f32) -> Option<(f32, Option<usize>)> {
        let mut best = self.hit_static(o, d, t_min).map(|t| (t, None));
        let (o2, d2) = (o.truncate(), d.truncate());
        let d2_len = d2.length();
        for (i, b) in self.bodies().iter().enumerate() {
            // Cheap rejection by the body's bounding circle before the exact tests.
            let rel = self.centres[i] - o2;
            let r = body::PERSON_BOUND_RADIUS_M;
            let off_line = if d2_len > 1e-9 { rel.perp_dot(d2).abs() / d2_len } else { rel.length() };
            if off_line > r || (d2_len > 1e-9 && rel.dot(d2) < -r * d2_len) {
                continue;
            }
            if let Some(t) = b.hit(o, d, t_min) {
                if best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, Some(i)));
                }
            }
        }
        best
    }
}
