//! Deterministic crowd-like frames shared by perception's tests and benchmarks (included with
//! `#[path]`, since benches and integration tests cannot share a module otherwise).
#![allow(dead_code)] // each includer uses part of it

use sang_perception::{Frame, Person};

/// splitmix64: deterministic, dependency-free.
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// 24-bit uniform in f32.
    pub fn uniform_f32(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn normal(&mut self, sd: f64) -> f64 {
        let (u, v) = (self.uniform(1e-12, 1.0), self.uniform(0.0, 1.0));
        sd * (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// People in a 14 m x 9 m room, in groups of 1-5 on a 0.35-0.8 m circle, facing their o-space centre
/// (the same recipe as tools/python/bench_sklearn.py). With `heads`, about half the people also get a
/// noisy head orientation.
pub fn crowd_frame(rng: &mut Rng, n: usize, heads: bool) -> Frame {
    let mut f = Frame::new(0.0);
    while f.len() < n {
        let size = [1, 1, 2, 2, 3, 3, 4, 5][(rng.next() % 8) as usize];
        let (cx, cy) = (rng.uniform(0.0, 14.0), rng.uniform(0.0, 9.0));
        let (radius, phase) = (rng.uniform(0.35, 0.8), rng.uniform(0.0, 6.3));
        for m in 0..size {
            if f.len() == n {
                break;
            }
            let a = phase + std::f64::consts::TAU * m as f64 / size as f64 + rng.normal(0.2);
            let r = if size == 1 { 0.0 } else { radius };
            let (x, y) = (cx + r * a.cos() + rng.normal(0.06), cy + r * a.sin() + rng.normal(0.06));
            let theta =
                if size == 1 { rng.uniform(-3.1, 3.1) } else { (cy - y).atan2(cx - x) + rng.normal(0.3) };
            let mut p = Person::new(f.len() as u32, x as f32, y as f32, theta as f32);
            if heads && rng.next() & 1 == 0 {
                p = p.with_head((theta + rng.normal(0.4)) as f32);
            }
            let _ = f.push(p);
        }
    }
    f
}
