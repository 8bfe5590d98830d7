//! Renders the simulated LiDAR and depth camera over seeded synthetic crowds and reports the time per
//! frame (release build: `cargo run --release -p sang-drivers --example sensor_render [-- OUT.pgm]`).
//! With an output path it also writes the first depth image as a 16-bit PGM (viewable with any image
//! tool) so the rendering can be inspected.

use std::time::Instant;

use sang_drivers::sensors::{DepthCamera, DepthCameraConfig, Lidar, LidarConfig, Pose2, SensorScene};
use sang_drivers::synthetic::{generate, CrowdConfig};
use sang_perception::Person;
use sang_runtime::message::LidarScan;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1);
    let scenes = generate(&CrowdConfig::default(), 0, 200);
    let mut cam = DepthCamera::new(DepthCameraConfig::default(), 0)?;
    let mut lidar = Lidar::new(LidarConfig::default(), 0)?;
    let mut scan = LidarScan::default();
    let mut scene = SensorScene::default();
    let mut people = Vec::with_capacity(64);
    let (mut t_cam, mut t_lidar, mut n_people) = (0.0f64, 0.0f64, 0usize);
    for (k, s) in scenes.iter().enumerate() {
        // Put the crowd 1.5 m ahead of the robot, centred on its heading.
        let f = s.frame.people();
        let (mx, my) = f.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
        let (mx, my) = (mx / f.len().max(1) as f32, my / f.len().max(1) as f32);
        let min_x = f.iter().map(|p| p.x - mx).fold(f32::INFINITY, f32::min);
        people.clear();
        people.extend(f.iter().map(|p| Person::new(p.id, p.x - mx - min_x + 1.5, p.y - my, p.theta)));
        n_people += people.len();
        scene.set([-1.0, -10.0, 30.0, 10.0], &people);
        let t0 = Instant::now();
        cam.render(&scene, Pose2::default());
        let t1 = Instant::now();
        lidar.render(&scene, Pose2::default(), &mut scan);
        t_cam += (t1 - t0).as_secs_f64();
        t_lidar += t1.elapsed().as_secs_f64();
        if k == 0 {
            if let Some(path) = &out {
                let c = cam.config();
                let mut bytes = format!("P5\n{} {}\n65535\n", c.camera.width, c.camera.height).into_bytes();
                for d in cam.depth_mm() {
                    bytes.extend_from_slice(&d.to_be_bytes());
                }
                std::fs::write(path, bytes)?;
            }
        }
    }
    let n = scenes.len() as f64;
    println!(
        "{} frames, {:.1} people/frame: depth {}x{} {:.2} ms/frame, lidar {} beams {:.3} ms/frame",
        scenes.len(),
        n_people as f64 / n,
        cam.config().camera.width,
        cam.config().camera.height,
        1e3 * t_cam / n,
        lidar.config().beams,
        1e3 * t_lidar / n
    );
    Ok(())
}
