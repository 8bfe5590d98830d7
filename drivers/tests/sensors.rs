//! The simulated LiDAR and depth camera: ranges and depths against hand-computed geometry,
//! occlusion, orientation-dependent appearance, noise statistics, determinism and no allocation
//! per frame.

use core::f32::consts::{FRAC_PI_2, PI};

use sang_drivers::sensors::{
    CameraModel, DepthCamera, DepthCameraConfig, Lidar, LidarConfig, Pose2, SensorScene,
};
use sang_drivers::synthetic::{generate, CrowdConfig};
use sang_perception::Person;
use sang_runtime::alloc_counter::{count_allocations, CountingAllocator};
use sang_runtime::message::LidarScan;

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const HALL: [f32; 4] = [-1.0, -5.0, 9.0, 5.0];

fn exact_lidar() -> Lidar {
    Lidar::new(LidarConfig { noise_sigma_m: 0.0, dropout: 0.0, ..LidarConfig::default() }, 0).unwrap()
}

fn exact_camera() -> DepthCamera {
    DepthCamera::new(DepthCameraConfig { noise_scale: 0.0, dropout: 0.0, ..DepthCameraConfig::default() }, 0)
        .unwrap()
}

fn scene(people: &[Person]) -> SensorScene {
    let mut s = SensorScene::default();
    assert_eq!(s.set(HALL, people), 0);
    s
}

/// Index of the beam nearest `angle` (rad from the heading).
fn beam(scan: &LidarScan, angle: f32) -> usize {
    ((angle - scan.angle_min) / scan.angle_increment).round() as usize
}

#[test]
fn lidar_ranges_match_the_geometry_of_legs_and_walls() {
    let mut lidar = exact_lidar();
    let mut scan = LidarScan::default();
    // A person 4 m ahead facing the robot: the centre beam passes between the legs to the far wall.
    lidar.render(&scene(&[Person::new(0, 4.0, 0.0, PI)]), Pose2::default(), &mut scan);
    assert_eq!(scan.count, 961);
    let centre = beam(&scan, 0.0);
    assert!((scan.ranges[centre] - 9.0).abs() < 1e-4, "between the legs: {}", scan.ranges[centre]);
    // The beam through a leg's centre (0.09 m to the side) meets the leg's surface.
    let a = (0.09f32 / 4.0).atan();
    let leg = scan.ranges[beam(&scan, a)];
    assert!((leg - 3.935).abs() < 0.01, "leg: {leg}");
    // Straight to the left the wall is 5 m away; behind the robot (outside 240 degrees) there is no beam.
    assert!((scan.ranges[beam(&scan, FRAC_PI_2)] - 5.0).abs() < 1e-4);
    assert!((scan.angle_min + 960.0 * scan.angle_increment - 120f32.to_radians()).abs() < 1e-5);
}

#[test]
fn a_nearer_person_occludes_a_farther_one() {
    let mut lidar = exact_lidar();
    let mut scan = LidarScan::default();
    let far = Person::new(0, 6.0, 0.0, FRAC_PI_2); // sideways: legs one behind the other
    lidar.render(&scene(&[far]), Pose2::default(), &mut scan);
    let alone = scan.ranges[beam(&scan, 0.0)];
    assert!(alone < 6.0, "sideways legs block the centre beam: {alone}");
    let near = Person::new(1, 3.0, 0.0, FRAC_PI_2);
    lidar.render(&scene(&[far, near]), Pose2::default(), &mut scan);
    let blocked = scan.ranges[beam(&scan, 0.0)];
    assert!(blocked < 3.0, "{blocked}");
}

#[test]
fn the_lidar_follows_the_robot_pose() {
    let mut lidar = exact_lidar();
    let mut scan = LidarScan::default();
    let s = scene(&[]);
    lidar.render(&s, Pose2 { x: 2.0, y: 1.0, heading: FRAC_PI_2 }, &mut scan);
    // Facing +y from y = 1: the wall at y = 5 is 4 m ahead; to the right (-90 degrees) is +x, 7 m.
    assert!((scan.ranges[beam(&scan, 0.0)] - 4.0).abs() < 1e-4);
    assert!((scan.ranges[beam(&scan, -FRAC_PI_2)] - 7.0).abs() < 1e-4);
}

#[test]
fn lidar_noise_has_the_configured_spread_and_dropouts_read_nan() {
    let cfg = LidarConfig { noise_sigma_m: 0.02, dropout: 0.05, ..LidarConfig::default() };
    let mut lidar = Lidar::new(cfg, 7).unwrap();
    let mut scan = LidarScan::default();
    let s = scene(&[]);
    let mut errors = Vec::new();
    let mut nan = 0;
    for _ in 0..20 {
        lidar.render(&s, Pose2::default(), &mut scan);
        let r = scan.ranges[beam(&scan, 0.0)];
        for (i, &x) in scan.ranges().iter().enumerate() {
            if x.is_nan() {
                nan += 1;
            } else if i == beam(&scan, 0.0) {
                errors.push(r - 9.0);
            }
        }
    }
    let frac = nan as f32 / (20.0 * 961.0);
    assert!((0.035..0.065).contains(&frac), "dropout fraction {frac}");
    let sd = (errors.iter().map(|e| e * e).sum::<f32>() / errors.len() as f32).sqrt();
    assert!(sd > 0.005 && sd < 0.05, "noise sd {sd}");
}

#[test]
fn a_depth_pixel_reads_the_torso_the_floor_and_the_wall() {
    let mut cam = exact_camera();
    let s = scene(&[Person::new(0, 3.0, 0.0, PI)]);
    cam.render(&s, Pose2::default());
    let cfg = *cam.config();
    let at = |u: usize, v: usize| cam.depth_mm()[v * cfg.camera.width + u];
    let mask = |u: usize, v: usize| cam.person_mask()[v * cfg.camera.width + u];
    // The centre pixel looks level at 1.2 m: the torso front, 3 - 0.11 m away (to the pixel's tiny offset).
    let (uc, vc) = (cfg.camera.width / 2, cfg.camera.height / 2);
    assert!((i32::from(at(uc, vc)) - 2890).abs() <= 2, "{}", at(uc, vc));
    assert_eq!(mask(uc, vc), 1);
    // The bottom row looks down at the floor: depth = 1.2 m * fy / (v + 0.5 - cy).
    let v = cfg.camera.height - 1;
    let floor = 1.2 * cfg.camera.fy / (v as f32 + 0.5 - cfg.camera.cy);
    assert!((f32::from(at(10, v)) - floor * 1000.0).abs() <= 1.0, "{} vs {floor}", at(10, v));
    assert_eq!(mask(10, v), 0);
    // A pixel at the horizon on the far left of the image sees the far wall through the open hall.
    let far = f32::from(at(0, vc));
    assert!(far > 8000.0 || far == 0.0, "beyond 8 m the camera reports nothing: {far}");
}

#[test]
fn a_person_seen_from_the_front_is_wider_than_from_the_side() {
    let mut cam = exact_camera();
    let width_of = |cam: &mut DepthCamera, theta: f32| {
        cam.render(&scene(&[Person::new(0, 3.0, 0.0, theta)]), Pose2::default());
        let w = cam.config().camera.width;
        let row = cam.config().camera.height / 2 - 20; // shoulders
        cam.person_mask()[row * w..(row + 1) * w].iter().filter(|&&m| m == 1).count()
    };
    let front = width_of(&mut cam, PI);
    let side = width_of(&mut cam, FRAC_PI_2);
    assert!(front as f32 > 1.5 * side as f32, "front {front} px, side {side} px");
}

#[test]
fn projection_and_rendering_agree() {
    let cfg = DepthCameraConfig {
        camera: CameraModel { tilt_rad: 0.3, ..CameraModel::default() },
        noise_scale: 0.0,
        dropout: 0.0,
        ..DepthCameraConfig::default()
    };
    let mut cam = DepthCamera::new(cfg, 0).unwrap();
    let p = Person::new(0, 2.5, 0.4, PI);
    cam.render(&scene(&[p]), Pose2 { x: 0.2, y: -0.1, heading: 0.1 });
    // The top of the head projects to a pixel whose mask is the person, the depth matches.
    let (u, v, d) = cam.project(glam::Vec3::new(p.x, p.y, 1.5)).unwrap();
    let k = (v as usize) * cfg.camera.width + u as usize;
    assert_eq!(cam.person_mask()[k], 1);
    assert!((f32::from(cam.depth_mm()[k]) / 1000.0 - d).abs() < 0.15, "{} vs {d}", cam.depth_mm()[k]);
    // Behind the camera nothing projects.
    assert!(cam.project(glam::Vec3::new(-3.0, 0.0, 1.0)).is_none());
}

#[test]
fn rendering_is_deterministic_per_seed() {
    let scenes = generate(&CrowdConfig::default(), 3, 2);
    let people: Vec<Person> =
        scenes[0].frame.people().iter().map(|p| Person::new(p.id, p.x + 4.0, p.y, p.theta)).collect();
    let s = scene(&people);
    let render = |seed| {
        let mut cam = DepthCamera::new(DepthCameraConfig::default(), seed).unwrap();
        let mut lidar = Lidar::new(LidarConfig::default(), seed).unwrap();
        let mut scan = LidarScan::default();
        cam.render(&s, Pose2::default());
        lidar.render(&s, Pose2::default(), &mut scan);
        (cam.depth_mm().to_vec(), scan.ranges().iter().map(|r| r.to_bits()).collect::<Vec<_>>())
    };
    assert_eq!(render(1), render(1));
    assert_ne!(render(1), render(2));
}

#[test]
fn rendering_allocates_nothing_per_frame() {
    let scenes = generate(&CrowdConfig::default(), 11, 20);
    let mut cam = DepthCamera::new(DepthCameraConfig::default(), 0).unwrap();
    let mut lidar = Lidar::new(LidarConfig::default(), 0).unwrap();
    let mut scan = LidarScan::default();
    let mut s = SensorScene::default();
    let mut buf = [Person::new(0, 0.0, 0.0, 0.0); 64];
    let (seen, allocs) = count_allocations(|| {
        let mut seen = 0usize;
        for (k, sc) in scenes.iter().enumerate() {
            let n = sc.frame.len().min(64);
            for (b, p) in buf.iter_mut().zip(sc.frame.people()) {
                *b = Person::new(p.id, p.x + 4.0, p.y, p.theta);
            }
            s.set(HALL, &buf[..n]);
            let pose = Pose2 { x: 0.0, y: 0.0, heading: 0.05 * k as f32 };
            cam.render(&s, pose);
            lidar.render(&s, pose, &mut scan);
            seen += cam.person_mask().iter().filter(|&&m| m != 0).count();
        }
        seen
    });
    assert_eq!(allocs, 0);
    assert!(seen > 1000, "people were in view: {seen} pixels");
}

#[test]
fn bad_configurations_are_refused() {
    assert!(Lidar::new(LidarConfig { beams: 5000, ..LidarConfig::default() }, 0).is_err());
    assert!(Lidar::new(LidarConfig { range_max_m: f32::NAN, ..LidarConfig::default() }, 0).is_err());
    assert!(DepthCamera::new(
        DepthCameraConfig {
            camera: CameraModel { fx: 0.0, ..CameraModel::default() },
            ..DepthCameraConfig::default()
        },
        0
    )
    .is_err());
    assert!(DepthCamera::new(DepthCameraConfig { range_max_m: 100.0, ..DepthCameraConfig::default() }, 0)
        .is_err());
    let mut s = SensorScene::default();
    assert_eq!(s.set(HALL, &[Person::new(0, f32::NAN, 0.0, 0.0), Person::new(1, 1.0, 0.0, 0.0)]), 1);
    assert_eq!(s.bodies().len(), 1);
}

#[test]
fn person_views_count_hidden_pixels_and_keep_the_amodal_box() {
    let mut cam = exact_camera();
    let near = Person::new(0, 2.0, 0.0, PI);
    let far = Person::new(1, 4.0, 0.1, PI);
    cam.render(&scene(&[near, far]), Pose2::default());
    let v = cam.views().to_vec();
    assert_eq!(v.len(), 2);
    assert!(v[0].visible_fraction() > 0.99, "{:?}", v[0]);
    assert!(v[1].visible_fraction() < 0.5, "mostly behind the near person: {:?}", v[1]);
    assert!(v[1].full_pixels > v[1].visible_pixels);
    // Alone, the far person covers exactly its full pixel count.
    cam.render(&scene(&[far]), Pose2::default());
    assert_eq!(cam.views()[0].full_pixels, v[1].full_pixels);
    assert_eq!(cam.views()[0].full_box, v[1].full_box);
    assert_eq!(cam.views()[0].visible_box, cam.views()[0].full_box);
}
