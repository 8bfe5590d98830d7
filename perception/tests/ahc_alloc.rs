//! After construction, AHC detection allocates nothing: thousands of calls on varied frames, every
//! linkage and selection, 1..=64 people, top-down and image-space features, good and bad input.

use sang_perception::{
    AhcConfig, AhcDetector, BoxObservation, FeatureMatrix, Frame, Grouping, ImageFeatures, Linkage,
    Orientation, Person, Selection, TopDownFeatures, MAX_PEOPLE,
};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[path = "support/crowd.rs"]
mod crowd;
use crowd::{crowd_frame, Rng};

fn boxes(rng: &mut Rng, n: usize) -> Vec<BoxObservation> {
    (0..n)
        .map(|_| {
            let depth = rng.uniform(1.2, 7.5);
            let h = 900.0 / depth;
            BoxObservation { x: rng.uniform(0.0, 600.0), y: 240.0 - h / 2.0, w: 0.4 * h, h, depth }
        })
        .collect()
}

#[test]
fn detect_allocates_nothing_after_construction() {
    let mut rng = Rng(7);
    // Inputs are made before counting starts; the sizes sweep 1..=64 and back.
    let frames: Vec<Frame> =
        (0..256).map(|i| crowd_frame(&mut rng, 1 + (i * 37) % MAX_PEOPLE, true)).collect();
    let mut bad = crowd_frame(&mut rng, 10, true);
    bad.clear();
    let _ = bad.push(Person::new(0, 1.0, f32::NAN, 0.0));
    let image: Vec<Vec<BoxObservation>> =
        (0..64).map(|i| boxes(&mut rng, 1 + (i * 13) % MAX_PEOPLE)).collect();

    // The counter is live: construction allocates its two boxed matrices, and nothing else does.
    let (_, at_construction) = count_allocations(|| AhcDetector::new(AhcConfig::default()));
    assert_eq!(at_construction, 2);

    let mut detectors = Vec::new();
    let mut i = 0usize;
    for linkage in Linkage::ALL {
        for selection in [Selection::CalinskiHarabasz, Selection::DaviesBouldin, Selection::Cut(1.2)] {
            let config = AhcConfig {
                linkage,
                selection,
                features: TopDownFeatures::ALL[i % 3],
                orientation: if i & 1 == 0 { Orientation::Body } else { Orientation::Head },
                normalise: i % 4 >= 2,
                ..AhcConfig::default()
            };
            detectors.push(AhcDetector::new(config).unwrap());
            i += 1;
        }
    }
    let mut g = Grouping::default();
    let mut feats = FeatureMatrix::new();
    let mut calls = 0u64;
    let mut groups = 0usize;
    for det in &mut detectors {
        for (j, frame) in frames.iter().enumerate() {
            let (r, allocs) = count_allocations(|| det.detect(frame, &mut g));
            assert!(r.is_ok());
            assert_eq!(allocs, 0, "{:?} frame {j} ({} people) allocated", det.config(), frame.len());
            groups += g.group_count();
            calls += 1;
        }
        let (r, allocs) = count_allocations(|| det.detect(&bad, &mut g));
        assert!(r.is_err() && g.is_empty());
        assert_eq!(allocs, 0, "error path allocated");
        for (j, b) in image.iter().enumerate() {
            let set = [ImageFeatures::A, ImageFeatures::B, ImageFeatures::C][j % 3];
            let (r, allocs) = count_allocations(|| {
                feats.set_image(b, set, j % 2 == 0, j % 4 < 2)?;
                det.cluster_features(&feats, &mut g)
            });
            assert!(r.is_ok());
            assert_eq!(allocs, 0, "{:?} image case {j} allocated", det.config());
            calls += 1;
        }
    }
    assert!(calls > 5000, "{calls}");
    // The frames have real structure: neither all-alone nor one group on average.
    assert!(groups > calls as usize, "{groups}");
}
