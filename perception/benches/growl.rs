//! `GrowlDetector::detect` on frames of 6, 18 and 64 people: GROWL (1 member) and iGROWL (5 members),
//! both decoders. Weights are random: the cost does not depend on their values.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use sang_perception::growl::{
    Decoder, GraphInputs, GraphSpec, GrowlDetector, GrowlModel, MemberWeights, TENSORS,
};
use sang_perception::{Frame, Grouping, Person};

#[path = "../tests/support/crowd.rs"]
mod crowd;
use crowd::Rng;

fn member(rng: &mut Rng) -> MemberWeights {
    let mut w = MemberWeights::default();
    for (suffix, shape) in TENSORS {
        let v: Vec<f32> = (0..shape.iter().product::<usize>()).map(|_| rng.uniform_f32(-0.4, 0.4)).collect();
        w.set_tensor(suffix, &v).expect("shape from TENSORS");
    }
    w
}

fn frame(rng: &mut Rng, n: usize) -> Frame {
    let mut f = Frame::new(0.0);
    for i in 0..n {
        let p = Person::new(
            i as u32,
            rng.uniform_f32(0.0, 14.0),
            rng.uniform_f32(0.0, 9.0),
            rng.uniform_f32(-3.1, 3.1),
        );
        f.push(p).expect("n <= MAX_PEOPLE");
    }
    f
}

fn bench(c: &mut Criterion) {
    let mut rng = Rng(7);
    let mut group = c.benchmark_group("growl_detect");
    group.measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    for members in [1usize, 5] {
        let weights = (0..members).map(|_| member(&mut rng)).collect();
        let model = GrowlModel::new(weights, GraphSpec::default(), BTreeMap::new()).expect("finite weights");
        for decoder in [Decoder::Threshold, Decoder::AverageLinkage] {
            let mut detector = GrowlDetector::new(&model, decoder);
            for n in [6usize, 18, 64] {
                let f = frame(&mut rng, n);
                let mut out = Grouping::default();
                let id = format!("{}m/{}", members, decoder.name());
                group.bench_with_input(BenchmarkId::new(id, n), &f, |b, f| {
                    b.iter(|| detector.detect(black_box(f), &mut out).expect("finite frame"))
                });
            }
        }
    }
    // The graph alone (shared by all members), to tell it apart from the per-member cost.
    let mut graph = GraphInputs::new_boxed();
    for n in [6usize, 18, 64] {
        let f = frame(&mut rng, n);
        group.bench_with_input(BenchmarkId::new("graph", n), &f, |b, f| {
            b.iter(|| graph.build(black_box(f.people()), &GraphSpec::default()).expect("finite frame"))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
