//! A planar LiDAR at leg height, by default as on the thesis's Toyota HSR-B: 240 degrees at 0.25
//! degrees (961 beams), 20 m. Beams follow ROS REP 117: a beam with no return within range reads
//! `+inf`, a dropped beam reads `NaN`; consumers (the safety governor) treat both as no data.

use super::{Pose2, SensorConfigError, SensorScene};
use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use sang_runtime::message::{LidarScan, MAX_BEAMS};

/// LiDAR geometry and defects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarConfig {
    /// Beams per scan (at most [`MAX_BEAMS`]).
    pub beams: usize,
    /// Angle of beam 0 from the robot's heading, rad (counter-clockwise).
    pub angle_min: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Height of the scan plane above the floor, m.
    pub height_m: f32,
    /// Sensor ahead of the robot's centre, m.
    pub mount_x_m: f32,
    /// Closest and farthest valid returns, m.
    pub range_min_m: f32,
    pub range_max_m: f32,
    /// Standard deviation of the range noise, m.
    pub noise_sigma_m: f32,
    /// Probability that a beam returns nothing (NaN).
    pub dropout: f32,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            beams: 961,
            angle_min: (-120.0f32).to_radians(),
            angle_increment: 0.25f32.to_radians(),
            height_m: 0.25,
            mount_x_m: 0.0,
            range_min_m: 0.05,
            range_max_m: 20.0,
            noise_sigma_m: 0.01,
            dropout: 0.002,
        }
    }
}

impl LidarConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        let bad = |m: String| Err(SensorConfigError(m));
        if self.beams == 0 || self.beams > MAX_BEAMS {
            return bad(format!("beams {} outside 1..={MAX_BEAMS}", self.beams));
        }
        let finite = [
            self.angle_min,
            self.angle_increment,
            self.height_m,
            self.mount_x_m,
            self.range_min_m,
            self.range_max_m,
            self.noise_sigma_m,
            self.dropout,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return bad(format!("non-finite value in {self:?}"));
        }
        if !(self.angle_increment > 0.0 && self.range_min_m >= 0.0 && self.range_max_m > self.range_min_m) {
            return bad(format!("need angle_increment > 0 and 0 <= range_min < range_max: {self:?}"));
        }
        if !(self.noise_sigma_m >= 0.0 && (0.0..=1.0).contains(&self.dropout) && self.height_m > 0.0) {
            return bad(format!("need noise >= 0, dropout in [0, 1], height > 0: {self:?}"));
        }
        Ok(())
    }
}

/// The LiDAR: configuration, precomputed beam directions and its noise generator.
#[derive(Debug, Clone)]
pub struct Lidar {
    cfg: LidarConfig,
    cos_sin: Box<[(f32, f32)]>,
    rng: ChaCha8Rng,
    noise: Normal<f32>,
}

impl Lidar {
    /// A LiDAR with `cfg`, its noise seeded by `seed`.
    pub fn new(cfg: LidarConfig, seed: u64) -> Result<Self, SensorConfigError> {
        cfg.validate()?;
        let cos_sin = (0..cfg.beams)
            .map(|i| {
                let a = cfg.angle_min + i as f32 * cfg.angle_increment;
                (a.cos(), a.sin())
            })
            .collect();
        let noise = Normal::new(0.0, cfg.noise_sigma_m).map_err(|e| SensorConfigError(e.to_string()))?;
        Ok(Self { cfg, cos_sin, rng: ChaCha8Rng::seed_from_u64(seed), noise })
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.cfg
    }

    /// Scans `scene` from `pose` into `out` (ranges, count and geometry). Allocates nothing.
    pub fn render(&mut self, scene: &SensorScene, pose: Pose2, out: &mut LidarScan) {
        let (c, s) = (pose.heading.cos(), pose.heading.sin());
        let o =
            Vec3::new(pose.x + c * self.cfg.mount_x_m, pose.y + s * self.cfg.mount_x_m, self.cfg.height_m);
        let n = self.cfg.beams.min(MAX_BEAMS);
        for (i, &(bc, bs)) in self.cos_sin.iter().take(n).enumerate() {
            let d = Vec3::new(c * bc - s * bs, s * bc + c * bs, 0.0);
            let true_range = scene.hit(o, d, 0.0).map(|(t, _)| t);
            // Draw both random numbers for every beam so the noise sequence does not depend on the scene.
            let drop = self.rng.random::<f32>() < self.cfg.dropout;
            let e = if self.cfg.noise_sigma_m > 0.0 { self.noise.sample(&mut self.rng) } else { 0.0 };
            out.ranges[i] = match true_range {
                _ if drop => f32::NAN,
                Some(r) if r <= self.cfg.range_max_m => (r + e).max(0.0),
                _ => f32::INFINITY,
            };
        }
        out.ranges[n..].fill(0.0);
        out.count = n as u32;
        out.angle_min = self.cfg.angle_min;
        out.angle_increment = self.cfg.angle_increment;
        out.range_min = self.cfg.range_min_m;
        out.range_max = self.cfg.range_max_m;
    }
}
