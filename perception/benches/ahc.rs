//! `AhcDetector::detect` on crowd-like frames of 6, 18 and 64 people, for the default (thesis)
//! configuration and for ward linkage + Calinski-Harabasz. Compare with scikit-learn through
//! `tools/python/bench_sklearn.py --criterion-dir target/criterion`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use sang_perception::{AhcConfig, AhcDetector, Frame, Grouping, Linkage};

#[path = "../tests/support/crowd.rs"]
mod crowd;
use crowd::{crowd_frame, Rng};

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
            let frames: Vec<Frame> = (0..32).map(|_| crowd_frame(&mut rng, n, false)).collect();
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
