//! `AhcDetector::detect` on crowd-like frames of 6, 18 and 64 people, for the default (thesis)
//! configuration and for ward linkage + Calinski-Harabasz. Compare with scikit-learn through
//! `tools/python/bench_sklearn.py --criterion-dir target/criterion`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use sang_perception::{AhcConfig, AhcDetector, Frame, Grouping, Linkage, Person};

/// splitmix64: deterministic, dependency-free.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self, sd: f64) -> f64 {
        let (u, v) = (self.uniform(1e-12, 1.0), self.uniform(0.0, 1.0));
        sd * (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// People in a 14 m x 9 m room, in groups of 1-5 on a 0.35-0.8 m circle, facing their o-space centre
/// (the same recipe as tools/python/bench_sklearn.py).
fn crowd_frame(rng: &mut Rng, n: usize) -> Frame {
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
            let _ = f.push(Person::new(f.len() as u32, x as f32, y as f32, theta as f32));
        }
    }
    f
}

fn detect(c: &mut Criterion) {
    let mut group = c.benchmark_group("ahc_detect");
    let configs = [
        ("tuned_default", AhcConfig::tuned()),
        ("thesis_average_ch", AhcConfig::thesis()),
        ("ward_ch", AhcConfig { linkage: Linkage::Ward, ..AhcConfig::thesis() }),
    ];
    for (name, config) in configs {
        for n in [6usize, 18, 64] {
            let mut rng = Rng(42 + n as u64);
            // Several frames so one lucky layout does not decide the figure.
            let frames: Vec<Frame> = (0..32).map(|_| crowd_frame(&mut rng, n)).collect();
            let Ok(mut det) = AhcDetector::new(config) else { return };
            let mut out = Grouping::default();
            let mut i = 0;
            group.bench_with_input(BenchmarkId::new(name, n), &frames, |b, frames| {
                b.iter(|| {
                    i = (i + 1) % frames.len();
                    let r = det.detect(black_box(&frames[i]), &mut out);
                    black_box((r, out.group_count()))
                })
            });
        }
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(40);
    targets = detect
}
criterion_main!(benches);
