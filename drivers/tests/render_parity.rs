//! The fast depth renderer against the reference ray caster it replaced, bit for bit: depth (with
//! the noise sequence), the per-pixel person labels and every person's view, over many seeded
//! crowds seen from many poses, people at or behind the camera, straddling its plane, a tilted
//! camera, a camera outside the hall and repeated poses. And: rendering allocates nothing.

use core::f32::consts::PI;

use sang_drivers::sensors::{CameraModel, DepthCamera, DepthCameraConfig, Pose2, SensorScene};
use sang_drivers::synthetic::{generate, CrowdConfig};
use sang_perception::Person;
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// A small deterministic generator for poses (SplitMix64), so the test needs no RNG crate setup.
struct Mix(u64);

impl Mix {
    fn next(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.next()
    }
}

/// One scene and pose to render.
struct Case {
    hall: [f32; 4],
    people: Vec<Person>,
    pose: Pose2,
    what: String,
}

/// Crowds from the synthetic generator, centred, seen from around them (as the perception
/// training set is), from inside them (people beside and behind the camera, bodies straddling the
/// image plane) and from right next to one person.
fn cases(seed: u64, scenes: usize) -> Vec<Case> {
    let mut mix = Mix(seed);
    let mut out = Vec::new();
    for (k, sc) in generate(&CrowdConfig::default(), seed, scenes).iter().enumerate() {
        let people: Vec<Person> = sc.people_about_centroid();
        let radius = people.iter().map(|p| p.x.hypot(p.y)).fold(0.0f32, f32::max);
        let margin = mix.range(1.0, 4.0);
        let m = radius + 5.0 + margin;
        let hall = [-m, -m * 0.8, m * 1.1, m];
        // Around the crowd, looking at it.
        let around = mix.range(-PI, PI);
        let dist = radius + mix.range(0.5, 4.5);
        let (x, y) = (dist * around.cos(), dist * around.sin());
        let heading = (-y).atan2(-x) + mix.range(-0.35, 0.35);
        out.push(Case {
            hall,
            people: people.clone(),
            pose: Pose2 { x, y, heading },
            what: format!("around {k}"),
        });
        // Inside the crowd, any heading.
        let pose = Pose2 {
            x: mix.range(-radius, radius) * 0.5,
            y: mix.range(-radius, radius) * 0.5,
            heading: mix.range(-PI, PI),
        };
        out.push(Case { hall, people: people.clone(), pose, what: format!("inside {k}") });
        // Right beside one person: the body crosses the camera plane, part of it behind.
        let p = people[k % people.len()];
        let a = mix.range(-PI, PI);
        let pose =
            Pose2 { x: p.x + 0.25 * a.cos(), y: p.y + 0.25 * a.sin(), heading: a + mix.range(-2.0, 2.0) };
        out.push(Case { hall, people, pose, what: format!("beside {k}") });
    }
    out
}

/// Renders every case with both renderers (cameras seeded alike, so the noise sequences are
/// compared too) and requires identical outputs.
fn assert_parity(cfg: DepthCameraConfig, cases: &[Case]) -> usize {
    let mut fast = DepthCamera::new(cfg, 7).unwrap();
    let mut reference = DepthCamera::new(cfg, 7).unwrap();
    let mut scene = SensorScene::default();
    let mut person_pixels = 0;
    for c in cases {
        scene.set(c.hall, &c.people);
        fast.render(&scene, c.pose);
        reference.render_reference(&scene, c.pose);
        let what = &c.what;
        assert!(fast.person_mask() == reference.person_mask(), "{what}: person mask differs");
        if let Some(k) = (0..fast.depth_mm().len()).find(|&k| fast.depth_mm()[k] != reference.depth_mm()[k]) {
            panic!(
                "{what}: depth differs at pixel {k}: {} vs {}",
                fast.depth_mm()[k],
                reference.depth_mm()[k]
            );
        }
        assert_eq!(fast.views(), reference.views(), "{what}: views differ");
        person_pixels += fast.views().iter().map(|v| v.visible_pixels as usize).sum::<usize>();
    }
    person_pixels
}

#[test]
fn fast_rendering_is_bit_identical_to_the_reference_on_seeded_crowds() {
    let cases = cases(3, 40);
    let pixels = assert_parity(DepthCameraConfig::default(), &cases);
    assert!(pixels > 1_000_000, "people were in view: {pixels} pixels");
}

#[test]
fn bit_identical_without_noise_tilted_and_from_outside_the_hall() {
    let exact = DepthCameraConfig { noise_scale: 0.0, dropout: 0.0, ..DepthCameraConfig::default() };
    assert_parity(exact, &cases(5, 12));
    // A tilted camera's rays share no column components: the static pass goes pixel by pixel.
    let tilted =
        DepthCameraConfig { camera: CameraModel { tilt_rad: 0.2, ..CameraModel::default() }, ..exact };
    assert_parity(tilted, &cases(6, 8));
    // The camera outside the hall (and exactly on a wall) sees the walls from behind.
    let mut outside = cases(8, 6);
    for (k, c) in outside.iter_mut().enumerate() {
        c.pose.x = if k % 2 == 0 { c.hall[2] + 1.0 } else { c.hall[0] - 0.4 };
        if k == 4 {
            c.pose = Pose2 { x: c.hall[0] - exact.camera.mount_x_m, y: 0.0, heading: 0.0 };
        }
    }
    assert_parity(DepthCameraConfig::default(), &outside);
}

#[test]
fn bit_identical_for_an_odd_image_size_and_a_low_camera() {
    // A width that is no multiple of 8 (the mask is scanned eight pixels at a time, then the rest),
    // and a camera below the shoulders (rows that see the caps from above and from below).
    let odd = CameraModel {
        width: 203,
        height: 157,
        fx: 180.0,
        fy: 181.0,
        cx: 101.3,
        cy: 77.9,
        ..CameraModel::default()
    };
    assert_parity(DepthCameraConfig { camera: odd, ..DepthCameraConfig::default() }, &cases(11, 10));
    let low = CameraModel { mount_height_m: 0.9, ..CameraModel::default() };
    assert_parity(DepthCameraConfig { camera: low, ..DepthCameraConfig::default() }, &cases(12, 10));
}

#[test]
fn bit_identical_when_the_pose_repeats_and_the_people_move() {
    // Same pose frame after frame (the static pass is reused) while the people change.
    let mut cases = cases(9, 10);
    let pose = Pose2 { x: -6.0, y: 0.5, heading: 0.1 };
    for c in &mut cases {
        c.pose = pose;
        c.hall = [-9.0, -8.0, 9.0, 8.0];
    }
    assert_parity(DepthCameraConfig::default(), &cases);
}

#[test]
fn bit_identical_for_people_at_the_edges_of_the_view() {
    // People on the camera plane, just behind it, at the image border and straight overhead.
    let cam = CameraModel::default();
    let mut people = Vec::new();
    for (k, (x, y)) in [
        (0.0, 0.0),
        (cam.mount_x_m, 0.35),
        (cam.mount_x_m - 0.2, -0.4),
        (0.9, 0.5),
        (2.0, 1.2),
        (3.0, -1.75),
        (0.45, 0.0),
    ]
    .into_iter()
    .enumerate()
    {
        people.push(Person::new(k as u32, x, y, k as f32 * 0.9).with_head(k as f32 * 1.3));
    }
    let cases: Vec<Case> = (0..12)
        .map(|k| Case {
            hall: [-5.0, -5.0, 8.0, 5.0],
            people: people.clone(),
            pose: Pose2 { x: 0.0, y: 0.0, heading: k as f32 * 0.08 - 0.4 },
            what: format!("edges {k}"),
        })
        .collect();
    assert_parity(DepthCameraConfig::default(), &cases);
}

#[test]
fn rendering_twenty_people_allocates_nothing() {
    let crowd = CrowdConfig { people_min: 20, people_max: 20, ..CrowdConfig::default() };
    let scenes: Vec<SensorScene> = generate(&crowd, 4, 30)
        .iter()
        .map(|sc| {
            let people: Vec<Person> =
                sc.frame.people().iter().map(|p| Person::new(p.id, p.x + 3.0, p.y - 4.0, p.theta)).collect();
            let mut s = SensorScene::default();
            s.set([-2.0, -12.0, 25.0, 12.0], &people);
            s
        })
        .collect();
    let mut cam = DepthCamera::new(DepthCameraConfig::default(), 0).unwrap();
    // The first frame out of the timed loop: nothing is lazily allocated, but say so if it were.
    cam.render(&scenes[0], Pose2::default());
    let (seen, allocs) = count_allocations(|| {
        let mut seen = 0usize;
        for (k, s) in scenes.iter().enumerate() {
            cam.render(s, Pose2 { x: 0.0, y: 0.0, heading: 0.02 * k as f32 });
            seen += cam.views().iter().filter(|v| v.visible_pixels > 0).count();
        }
        seen
    });
    assert_eq!(allocs, 0, "{allocs} allocations rendering {} frames", scenes.len());
    assert!(seen > 100, "people were in view: {seen}");
}
