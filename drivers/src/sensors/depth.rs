//! A pinhole depth camera on the robot's head, by default an Xtion-class sensor as on the thesis's
//! HSR-B: 640x480, about 58 x 45 degrees, 1.2 m above the floor, no tilt. Each pixel holds the depth
//! along the optical axis in millimetres (0 = no return: out of range, nothing hit or dropped). The
//! renderer also keeps, per pixel, which person it saw (the ground truth detectors train on).
//!
//! Noise follows the axial model measured for structured-light sensors by Nguyen, Izadi and Lovell
//! (3DIMPVT 2012): sigma(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2 / m^2, plus random pixel dropouts.
//!
//! Rendering casts one ray per pixel: against the hall and the floor for every pixel, against a
//! person only inside the image box its bounding cylinder projects to. Ray directions are computed
//! once at construction with unit optical-axis component, so the ray parameter *is* the depth.

use super::body::{PERSON_BOUND_RADIUS_M, PERSON_HEIGHT_M};
use super::{SensorConfigError, SensorScene};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use sang_perception::people::{CameraModel, Pose2};
use sang_perception::MAX_PEOPLE;

/// The depth camera: its pinhole model and mounting (shared with perception's projection, so the
/// renderer and the detector agree on geometry) and its defects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthCameraConfig {
    pub camera: CameraModel,
    /// Closest and farthest depth reported, m.
    pub range_min_m: f32,
    pub range_max_m: f32,
    /// Scale of the axial noise model (1 = the published model, 0 = none).
    pub noise_scale: f32,
    /// Probability that a pixel returns nothing.
    pub dropout: f32,
}

impl Default for DepthCameraConfig {
    fn default() -> Self {
        Self {
            camera: CameraModel::default(),
            range_min_m: 0.4,
            range_max_m: 8.0,
            noise_scale: 1.0,
            dropout: 0.005,
        }
    }
}

impl DepthCameraConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        let bad = |m: String| Err(SensorConfigError(m));
        let c = &self.camera;
        if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
            return bad(format!("image {}x{} outside 1..=4096", c.width, c.height));
        }
        let v = [
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.mount_height_m,
            c.mount_x_m,
            c.tilt_rad,
            self.range_min_m,
            self.range_max_m,
            self.noise_scale,
            self.dropout,
        ];
        if v.iter().any(|x| !x.is_finite()) {
            return bad(format!("non-finite value in {self:?}"));
        }
        if !(c.fx > 0.0 && c.fy > 0.0 && c.mount_height_m > 0.0) {
            return bad(format!("need positive focal lengths and mount height: {self:?}"));
        }
        if !(self.range_min_m > 0.0 && self.range_max_m > self.range_min_m && self.range_max_m < 65.0) {
            return bad(format!("need 0 < range_min < range_max < 65 m (u16 millimetres): {self:?}"));
        }
        if !(c.tilt_rad.abs() < 1.2 && self.noise_scale >= 0.0 && (0.0..=1.0).contains(&self.dropout)) {
            return bad(format!("need |tilt| < 1.2 rad, noise_scale >= 0, dropout in [0, 1]: {self:?}"));
        }
        Ok(())
    }
}

/// How one person appears in the last rendered image (pixel boxes are `u0, v0, u1, v1`, ends
/// exclusive; empty when `pixels == 0`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PersonView {
    /// Box of the pixels the person's body covers, ignoring other people (the amodal box).
    pub full_box: [u16; 4],
    /// Pixels the body covers, ignoring other people.
    pub full_pixels: u32,
    /// Box of the pixels where the person is the nearest thing.
    pub visible_box: [u16; 4],
    /// Pixels where the person is the nearest thing.
    pub visible_pixels: u32,
}

impl PersonView {
    /// Fraction of the person's pixels not hidden by other people (0 when out of view).
    pub fn visible_fraction(&self) -> f32 {
        if self.full_pixels == 0 {
            0.0
        } else {
            self.visible_pixels as f32 / self.full_pixels as f32
        }
    }
}

fn grow(b: &mut [u16; 4], empty: bool, u: usize, v: usize) {
    let (u, v) = (u as u16, v as u16);
    if empty {
        *b = [u, v, u + 1, v + 1];
    } else {
        *b = [b[0].min(u), b[1].min(v), b[2].max(u + 1), b[3].max(v + 1)];
    }
}

/// The camera with its buffers. Built once; [`DepthCamera::render`] allocates nothing.
#[derive(Debug, Clone)]
pub struct DepthCamera {
    cfg: DepthCameraConfig,
    /// Per-pixel ray direction in the robot's frame (x ahead, y left, z up), optical component 1.
    rays: Box<[Vec3]>,
    depth_mm: Box<[u16]>,
    person: Box<[u8]>,
    zbuf: Box<[f32]>,
    zstatic: Box<[f32]>,
    views: [PersonView; MAX_PEOPLE],
    view_count: usize,
    rng: ChaCha8Rng,
    pose: Pose2,
}

impl DepthCamera {
    /// A camera with `cfg`, its noise seeded by `seed`.
    pub fn new(cfg: DepthCameraConfig, seed: u64) -> Result<Self, SensorConfigError> {
        cfg.validate()?;
        let cam = cfg.camera;
        let n = cam.width * cam.height;
        let mut rays = Vec::with_capacity(n);
        for v in 0..cam.height {
            for u in 0..cam.width {
                rays.push(cam.ray(u as f32 + 0.5, v as f32 + 0.5));
            }
        }
        Ok(Self {
            cfg,
            rays: rays.into_boxed_slice(),
            depth_mm: vec![0; n].into_boxed_slice(),
            person: vec![0; n].into_boxed_slice(),
            zbuf: vec![f32::INFINITY; n].into_boxed_slice(),
            zstatic: vec![f32::INFINITY; n].into_boxed_slice(),
            views: [PersonView::default(); MAX_PEOPLE],
            view_count: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pose: Pose2::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DepthCameraConfig {
        &self.cfg
    }

    /// Depth in mm, row-major (`width * height`), 0 = no return.
    pub fn depth_mm(&self) -> &[u16] {
        &self.depth_mm
    }

    /// Per pixel: 0 for no person, `i + 1` for the scene's person `i` (ground truth, before
    /// dropouts).
    pub fn person_mask(&self) -> &[u8] {
        &self.person
    }

    /// How each of the scene's people appears in the last render (parallel to the scene's people).
    pub fn views(&self) -> &[PersonView] {
        &self.views[..self.view_count]
    }

    /// Projects the world point `p` as seen at the last render's pose: continuous pixel
    /// coordinates and depth, or `None` when it lies behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        self.cfg.camera.project(self.pose, p)
    }

    /// Image box `(u0, v0, u1, v1)` (exclusive ends) holding person `centre`'s bounding cylinder.
    fn person_box(&self, centre: glam::Vec2) -> Option<(usize, usize, usize, usize)> {
        let (w, h) = (self.cfg.camera.width as f32, self.cfg.camera.height as f32);
        let r = PERSON_BOUND_RADIUS_M;
        let (mut u0, mut v0, mut u1, mut v1) =
            (f32::INFINITY, f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        let mut behind = 0;
        for (dx, dy, z) in [(-r, -r, 0.0), (r, -r, 0.0), (-r, r, 0.0), (r, r, 0.0)]
            .into_iter()
            .flat_map(|(dx, dy, _)| [(dx, dy, 0.0), (dx, dy, PERSON_HEIGHT_M + 0.05)])
        {
            match self.project(Vec3::new(centre.x + dx, centre.y + dy, z)) {
                Some((u, v, _)) => {
                    u0 = u0.min(u);
                    u1 = u1.max(u);
                    v0 = v0.min(v);
                    v1 = v1.max(v);
                }
                None => behind += 1,
            }
        }
        if behind == 8 {
            return None;
        }
        if behind > 0 {
            // Straddles the camera plane: the projection is unbounded, take the whole image.
            return Some((0, 0, self.cfg.camera.width, self.cfg.camera.height));
        }
        let clamp = |x: f32, hi: f32| x.clamp(0.0, hi) as usize;
        let b = (
            clamp(u0.floor() - 1.0, w),
            clamp(v0.floor() - 1.0, h),
            clamp(u1.ceil() + 1.0, w),
            clamp(v1.ceil() + 1.0, h),
        );
        (b.0 < b.2 && b.1 < b.3).then_some(b)
    }

    /// Renders `scene` from `pose`. Allocates nothing.
    pub fn render(&mut self, scene: &SensorScene, pose: Pose2) {
        self.pose = pose;
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let o = self.cfg.camera.origin(pose);
        let turn = |r: Vec3| Vec3::new(c * r.x - s * r.y, s * r.x + c * r.y, r.z);
        for (((z, zs), label), r) in self
            .zbuf
            .iter_mut()
            .zip(self.zstatic.iter_mut())
            .zip(self.person.iter_mut())
            .zip(self.rays.iter())
        {
            *zs = scene.hit_static(o, turn(*r), 0.0).unwrap_or(f32::INFINITY);
            *z = *zs;
            *label = 0;
        }
        let width = self.cfg.camera.width;
        self.view_count = scene.bodies().len().min(MAX_PEOPLE);
        for (i, (body, centre)) in scene.bodies().iter().zip(scene.centres()).enumerate().take(MAX_PEOPLE) {
            let mut view = PersonView::default();
            if let Some((u0, v0, u1, v1)) = self.person_box(*centre) {
                for v in v0..v1 {
                    for u in u0..u1 {
                        let k = v * width + u;
                        let Some(t) = body.hit(o, turn(self.rays[k]), 0.0) else { continue };
                        if t < self.zstatic[k] {
                            grow(&mut view.full_box, view.full_pixels == 0, u, v);
                            view.full_pixels += 1;
                        }
                        if t < self.zbuf[k] {
                            self.zbuf[k] = t;
                            self.person[k] = (i + 1) as u8;
                        }
                    }
                }
            }
            self.views[i] = view;
        }
        for (k, &m) in self.person.iter().enumerate() {
            if m > 0 {
                let view = &mut self.views[usize::from(m - 1)];
                grow(&mut view.visible_box, view.visible_pixels == 0, k % width, k / width);
                view.visible_pixels += 1;
            }
        }
        let (lo, hi) = (self.cfg.range_min_m, self.cfg.range_max_m);
        for (out, &z) in self.depth_mm.iter_mut().zip(self.zbuf.iter()) {
            // Both draws happen for every pixel so the noise sequence does not depend on the scene.
            let drop = self.rng.random::<f32>() < self.cfg.dropout;
            let n: f32 = StandardNormal.sample(&mut self.rng);
            *out = if drop || !(lo..=hi).contains(&z) {
                0
            } else {
                let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
                let noisy = z + self.cfg.noise_scale * sigma * n;
                (noisy * 1000.0).round().clamp(1.0, f32::from(u16::MAX)) as u16
            };
        }
    }
}
