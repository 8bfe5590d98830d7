//! GROWL's `detect` allocates nothing, for every frame size, ensemble size and decoder.

use std::collections::BTreeMap;
use std::f32::consts::PI;

use sang_perception::growl::{Decoder, GraphSpec, GrowlDetector, GrowlModel, MemberWeights, TENSORS};
use sang_perception::{Frame, Grouping, Person, MAX_PEOPLE};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn member(seed: u64) -> MemberWeights {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut w = MemberWeights::default();
    for (suffix, shape) in TENSORS {
        let v: Vec<f32> = (0..shape.iter().product::<usize>())
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            })
            .collect();
        w.set_tensor(suffix, &v).unwrap();
    }
    w
}

fn frame(n: usize, k: usize) -> Frame {
    let people: Vec<Person> = (0..n)
        .map(|i| {
            let a = (i * 7 + k * 13) as f32;
            Person::new(i as u32, (a * 0.37).sin() * 5.0, (a * 0.11).cos() * 4.0, (a * 0.7) % (2.0 * PI))
        })
        .collect();
    Frame::from_people(k as f64, &people).unwrap()
}

#[test]
fn detect_does_not_allocate() {
    for members in [1usize, 5] {
        let model =
            GrowlModel::new((0..members as u64).map(member).collect(), GraphSpec::default(), BTreeMap::new())
                .unwrap();
        for decoder in [Decoder::Threshold, Decoder::AverageLinkage] {
            let mut detector = GrowlDetector::new(&model, decoder);
            let frames: Vec<Frame> = (1..=MAX_PEOPLE).map(|n| frame(n, n + members)).collect();
            let mut out = Grouping::default();
            let mut groups = 0;
            let (result, allocs) = count_allocations(|| {
                for f in &frames {
                    detector.detect(f, &mut out)?;
                    groups += out.group_count();
                }
                Ok::<(), sang_perception::growl::GrowlError>(())
            });
            result.unwrap();
            assert_eq!(allocs, 0, "{members} members, {decoder:?}: {allocs} allocations over 64 frames");
            assert!(groups > 0);
        }
    }
}
