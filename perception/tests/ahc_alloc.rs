//! After construction, AHC detection allocates nothing: thousands of calls on varied frames, every
//! linkage and selection, 1..=64 people, top-down and image-space features, good and bad input.

use sang_perception::{
    AhcConfig, AhcDetector, BoxObservation, FeatureMatrix, Frame, Grouping, ImageFeatures, Linkage,
    Orientation, Person, Selection, TopDownFeatures, MAX_PEOPLE,
};
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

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

/// People in a 14 m x 9 m room, in groups of 1-5 facing their o-space centre.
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
            let mut p = Person::new(f.len() as u32, x as f32, y as f32, theta as f32);
            if rng.next() & 1 == 0 {
                p = p.with_head((theta + rng.normal(0.4)) as f32);
            }
            let _ = f.push(p);
        }
    }
    f
}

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
    let frames: Vec<Frame> = (0..256).map(|i| crowd_frame(&mut rng, 1 + (i * 37) % MAX_PEOPLE)).collect();
    let mut bad = crowd_frame(&mut rng, 10);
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
