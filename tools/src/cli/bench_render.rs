//! `sang bench render`: the simulated head camera's depth rendering, the fast renderer against the
//! reference ray caster it replaced, in one run, on the same pre-built crowds and poses, one thread.
//! Each frame is rendered by both (interleaved, so both see the same machine load) and the two
//! images compared bit for bit.

use std::time::Instant;

use anyhow::{ensure, Context};
use clap::Args;
use hdrhistogram::Histogram;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sang_drivers::sensors::{DepthCamera, DepthCameraConfig, Pose2, SensorScene};
use sang_drivers::synthetic::{generate, CrowdConfig};
use sang_perception::{Person, MAX_PEOPLE};
use serde_json::json;

use crate::eval::perception::thread_cpu_time;

#[derive(Debug, Args)]
pub struct RenderBenchArgs {
    /// Frames rendered by each renderer.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// People in every scene, all inside the camera's field of view.
    #[arg(long, default_value_t = 20)]
    pub people: usize,
    /// Distinct scenes (crowd and pose), rendered round-robin: consecutive frames never share a pose.
    #[arg(long, default_value_t = 50)]
    pub scenes: usize,
    /// Seed of the crowds, the poses and the camera noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON object as the last line.
    #[arg(long)]
    pub json: bool,
}

/// Crowds of `people` (synthetic receptions), each seen from where all of it falls inside the
/// camera's 58 degrees, looking at its centre.
fn scenes(a: &RenderBenchArgs) -> Vec<(SensorScene, Pose2)> {
    let crowd = CrowdConfig { people_min: a.people, people_max: a.people, ..CrowdConfig::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed ^ 0x0bec_4e7d);
    generate(&crowd, a.seed, a.scenes)
        .iter()
        .map(|sc| {
            let people: Vec<Person> = sc.people_about_centroid();
            let radius = people.iter().map(|p| p.x.hypot(p.y)).fold(0.0f32, f32::max) + 0.3;
            // Far enough that the whole crowd spans at most 52 of the camera's 58 degrees.
            let dist = radius / 26f32.to_radians().sin() + rng.random_range(0.0..1.0);
            let around = rng.random_range(-core::f32::consts::PI..core::f32::consts::PI);
            let (x, y) = (dist * around.cos(), dist * around.sin());
            let heading = (-y).atan2(-x) + rng.random_range(-0.03..0.03);
            let m = dist + rng.random_range(1.0..4.0);
            let mut s = SensorScene::default();
            s.set([-m, -m, m, m], &people);
            (s, Pose2 { x, y, heading })
        })
        .collect()
}

fn histogram() -> anyhow::Result<Histogram<u64>> {
    Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).context("histogram")
}

/// p50, p99 and max of `h` (ns), in µs.
fn quantiles(h: &Histogram<u64>) -> (f64, f64, f64) {
    (h.value_at_quantile(0.5) as f64 / 1e3, h.value_at_quantile(0.99) as f64 / 1e3, h.max() as f64 / 1e3)
}

pub fn bench(a: &RenderBenchArgs) -> anyhow::Result<()> {
    ensure!(a.frames >= 1 && a.scenes >= 1, "--frames and --scenes must be at least 1");
    ensure!((1..=MAX_PEOPLE).contains(&a.people), "--people must be within 1..={MAX_PEOPLE}");
    let scenes = scenes(a);
    let cfg = DepthCameraConfig::default();
    let new_cam = || DepthCamera::new(cfg, a.seed).map_err(|e| anyhow::anyhow!("{e}"));
    let (mut fast, mut reference) = (new_cam()?, new_cam()?);
    let (mut fast_wall, mut fast_cpu, mut ref_wall, mut ref_cpu) =
        (histogram()?, histogram()?, histogram()?, histogram()?);
    let (mut in_view_min, mut in_view_sum, mut visible_sum) = (usize::MAX, 0usize, 0usize);
    let mut differing = 0usize;
    let time = |cam: &mut DepthCamera, reference: bool, s: &SensorScene, pose: Pose2| {
        let (t0, c0) = (Instant::now(), thread_cpu_time());
        if reference {
            cam.render_reference(s, pose);
        } else {
            cam.render(s, pose);
        }
        (
            (t0.elapsed().as_nanos() as u64).max(1),
            (thread_cpu_time().saturating_sub(c0).as_nanos() as u64).max(1),
        )
    };
    for k in 0..a.frames {
        let (s, pose) = &scenes[k % scenes.len()];
        let (w, c) = time(&mut fast, false, s, *pose);
        fast_wall.saturating_record(w);
        fast_cpu.saturating_record(c);
        let (w, c) = time(&mut reference, true, s, *pose);
        ref_wall.saturating_record(w);
        ref_cpu.saturating_record(c);
        let same = fast.depth_mm() == reference.depth_mm()
            && fast.person_mask() == reference.person_mask()
            && fast.views() == reference.views();
        differing += usize::from(!same);
        let in_view = reference.views().iter().filter(|v| v.full_pixels > 0).count();
        in_view_min = in_view_min.min(in_view);
        in_view_sum += in_view;
        visible_sum += reference.views().iter().filter(|v| v.visible_pixels > 0).count();
    }
    let (f50, f99, fmax) = quantiles(&fast_wall);
    let (r50, r99, rmax) = quantiles(&ref_wall);
    let (fc50, fc99, _) = quantiles(&fast_cpu);
    let (rc50, rc99, _) = quantiles(&ref_cpu);
    let frames = a.frames as f64;
    println!(
        "depth camera {}x{}, {} people per scene ({}-{} in the field of view, {:.1} mean; {:.1} not fully hidden), \
         {} scenes, {} frames per renderer, one thread",
        cfg.camera.width,
        cfg.camera.height,
        a.people,
        in_view_min,
        a.people,
        in_view_sum as f64 / frames,
        visible_sum as f64 / frames,
        scenes.len(),
        a.frames
    );
    println!("fast:      p50 {f50:.0} us  p99 {f99:.0} us  max {fmax:.0} us  (thread CPU p50 {fc50:.0} us  p99 {fc99:.0} us)");
    println!("reference: p50 {r50:.0} us  p99 {r99:.0} us  max {rmax:.0} us  (thread CPU p50 {rc50:.0} us  p99 {rc99:.0} us)");
    println!("reference / fast: p50 {:.1}x  p99 {:.1}x", r50 / f50, r99 / f99);
    println!(
        "images bit-identical (depth, person mask, views): {}",
        if differing == 0 { "every frame".to_owned() } else { format!("NO, {differing} frames differ") }
    );
    if a.json {
        let side = |p50: f64, p99: f64, max: f64, c50: f64, c99: f64| json!({"p50_us": p50, "p99_us": p99, "max_us": max, "cpu_p50_us": c50, "cpu_p99_us": c99});
        println!(
            "{}",
            json!({
                "frames": a.frames, "people": a.people, "scenes": scenes.len(), "seed": a.seed,
                "people_in_view_min": in_view_min, "people_in_view_mean": in_view_sum as f64 / frames,
                "fast": side(f50, f99, fmax, fc50, fc99), "reference": side(r50, r99, rmax, rc50, rc99),
                "ratio_p50": r50 / f50, "ratio_p99": r99 / f99,
                "identical": differing == 0, "differing_frames": differing
            })
        );
    }
    ensure!(differing == 0, "the fast renderer's images differ from the reference's in {differing} frames");
    Ok(())
}
