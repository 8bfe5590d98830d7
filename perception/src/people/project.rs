//! The camera model and the two ways of putting a detected person on the floor plan.
//!
//! - [`thesis_top_down`]: the thesis's representation (section 5.3.1, Fig. 5.1): `x` is the box
//!   centre's image column normalised by the image width, `y` the person's depth normalised by the
//!   camera's range. Robot-centric and unitless, as the thesis used it on RICA.
//! - [`CameraModel::to_floor`]: metric: the ray through the box centre, out to the measured depth,
//!   through the camera's mounting and the robot's pose into world metres, then pushed half a body
//!   depth further along the ray (the camera sees a person's front surface, the group detectors want
//!   the body's centre).

use glam::{Vec2, Vec3};

/// Half the depth of a body (front surface to centre), m.
pub const BODY_HALF_DEPTH_M: f32 = 0.12;

/// The robot's pose on the floor.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose2 {
    pub x: f32,
    pub y: f32,
    /// Heading, rad counter-clockwise from +x.
    pub heading: f32,
}

/// A pinhole camera on the robot: intrinsics and mounting. Pixel `u` spans `[u, u + 1)` in continuous
/// image coordinates, so pixel centres are at `u + 0.5`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub width: usize,
    pub height: usize,
    /// Focal lengths, pixels.
    pub fx: f32,
    pub fy: f32,
    /// Principal point, continuous pixel coordinates.
    pub cx: f32,
    pub cy: f32,
    /// Height of the optical centre above the floor, m.
    pub mount_height_m: f32,
    /// Optical centre ahead of the robot's centre, m.
    pub mount_x_m: f32,
    /// Downward tilt of the optical axis, rad (0 = level).
    pub tilt_rad: f32,
}

impl Default for CameraModel {
    /// An Xtion-class head camera as on the HSR-B: 640x480, 58 degrees across, 1.2 m up, level.
    fn default() -> Self {
        let f = 320.0 / 29f32.to_radians().tan();
        Self {
            width: 640,
            height: 480,
            fx: f,
            fy: f,
            cx: 320.0,
            cy: 240.0,
            mount_height_m: 1.2,
            mount_x_m: 0.0,
            tilt_rad: 0.0,
        }
    }
}

impl CameraModel {
    /// Direction of the ray through continuous pixel `(u, v)` in the robot's frame (x ahead, y left,
    /// z up), scaled so its optical-axis component is 1: the ray parameter is the depth.
    pub fn ray(&self, u: f32, v: f32) -> Vec3 {
        let xc = (u - self.cx) / self.fx;
        let yc = (v - self.cy) / self.fy;
        let (ct, st) = (self.tilt_rad.cos(), self.tilt_rad.sin());
        let (ahead, left, up) = (1.0, -xc, -yc);
        Vec3::new(ahead * ct + up * st, left, -ahead * st + up * ct)
    }

    /// The optical centre in the world for robot `pose`.
    pub fn origin(&self, pose: Pose2) -> Vec3 {
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        Vec3::new(pose.x + c * self.mount_x_m, pose.y + s * self.mount_x_m, self.mount_height_m)
    }

    /// A robot-frame direction turned into the world by `pose`'s heading.
    pub fn to_world_dir(pose: Pose2, d: Vec3) -> Vec3 {
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        Vec3::new(c * d.x - s * d.y, s * d.x + c * d.y, d.z)
    }

    /// Projects world point `p` seen from `pose`: continuous pixel `(u, v)` and depth, or `None`
    /// behind the camera.
    pub fn project(&self, pose: Pose2, p: Vec3) -> Option<(f32, f32, f32)> {
        let rel = p - self.origin(pose);
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let (ahead, left) = (c * rel.x + s * rel.y, -s * rel.x + c * rel.y);
        let (ct, st) = (self.tilt_rad.cos(), self.tilt_rad.sin());
        let depth = ahead * ct - rel.z * st;
        let up = ahead * st + rel.z * ct;
        if depth <= 1e-3 {
            return None;
        }
        Some((self.fx * (-left / depth) + self.cx, self.fy * (-up / depth) + self.cy, depth))
    }

    /// Floor position (world metres) of a person whose box centre is at pixel `(u, v)` with measured
    /// depth `depth_m`; `None` for a non-finite or non-positive depth.
    pub fn to_floor(&self, pose: Pose2, u: f32, v: f32, depth_m: f32) -> Option<Vec2> {
        if !(depth_m.is_finite() && depth_m > 0.0 && u.is_finite() && v.is_finite()) {
            return None;
        }
        let d = Self::to_world_dir(pose, self.ray(u, v));
        let surface = self.origin(pose) + d * depth_m;
        let along = d.truncate().normalize_or_zero();
        Some(surface.truncate() + along * BODY_HALF_DEPTH_M)
    }

    /// Bearing (world angle) from the camera to the floor point `p` for `pose`.
    pub fn bearing_to(&self, pose: Pose2, p: Vec2) -> f32 {
        let o = self.origin(pose).truncate();
        (p.y - o.y).atan2(p.x - o.x)
    }
}

/// The thesis's robot-centric top-down coordinates of a person: box centre column over the image
/// width, depth over `max_depth_m` (both in [0, 1] for people in view and in range).
pub fn thesis_top_down(
    camera: &CameraModel,
    box_centre_u: f32,
    depth_m: f32,
    max_depth_m: f32,
) -> (f32, f32) {
    (box_centre_u / camera.width as f32, depth_m / max_depth_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_back_projection_agree() {
        for tilt in [0.0, 0.25] {
            let cam = CameraModel { tilt_rad: tilt, ..CameraModel::default() };
            let pose = Pose2 { x: 1.0, y: -2.0, heading: 0.7 };
            let p = Vec3::new(3.0, 0.5, 1.1);
            let (u, v, depth) = cam.project(pose, p).unwrap();
            let back = cam.origin(pose) + CameraModel::to_world_dir(pose, cam.ray(u, v)) * depth;
            assert!((back - p).length() < 1e-4, "tilt {tilt}: {back} vs {p}");
        }
    }

    #[test]
    fn the_centre_pixel_at_depth_d_lands_d_plus_half_a_body_ahead() {
        let cam = CameraModel::default();
        let p = cam.to_floor(Pose2::default(), cam.cx, cam.cy, 3.0).unwrap();
        assert!((p - Vec2::new(3.0 + BODY_HALF_DEPTH_M, 0.0)).length() < 1e-5, "{p}");
        assert!(cam.to_floor(Pose2::default(), cam.cx, cam.cy, f32::NAN).is_none());
        assert!(cam.to_floor(Pose2::default(), cam.cx, cam.cy, 0.0).is_none());
    }

    #[test]
    fn thesis_top_down_is_column_and_depth_normalised() {
        let cam = CameraModel::default();
        assert_eq!(thesis_top_down(&cam, 320.0, 4.0, 8.0), (0.5, 0.5));
    }
}
