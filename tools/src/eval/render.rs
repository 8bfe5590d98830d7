//! Pictures of episodes: a top-down PNG of a whole episode and a GIF animation of it, alone or
//! beside another episode (the side-by-side videos of a Navigation Turing Test).
//!
//! Both draw from an [`EpisodeLog`], so a policy's evaluation episode and a person's teleoperated
//! one look the same. Drawn: the hall's walls (black), the goal (red ring), people (discs with a
//! tick along their body orientation, coloured by group, grey when alone), each group's convex
//! hull at that instant (a pair: the segment between them), the robot's path so far (blue line)
//! and the robot (blue ring with a heading tick). The PNG adds people's paths (light grey) and
//! marks the robot's start (square). An animation frame ends in a thin progress bar along the
//! bottom that turns green on reaching the goal, red on a collision, grey on a timeout.
//!
//! Plotters draws into an RGB buffer (no font backend: pictures carry no text; the command line
//! says what is where). PNGs are encoded by `train::plot::encode_png`, GIF frames by the `gif`
//! crate (per-frame palette, NeuQuant).
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

use std::path::Path;

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use sang_perception::group_space::convex_hull;

use super::episode_log::EpisodeLog;

const MARGIN: f64 = 12.0;

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const ROBOT: RGBColor = RGBColor(0, 60, 220);
const GOAL: RGBColor = RGBColor(220, 20, 20);

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e:?}")
}

/// Pixels per metre and the panel height for a panel `width` px wide showing `log`'s hall.
fn panel_geometry(log: &EpisodeLog, width: u32) -> (f64, u32) {
    let [x0, y0, x1, y1] = log.header.world;
    let scale = (f64::from(width) - 2.0 * MARGIN) / f64::from(x1 - x0).max(0.1);
    let height = (f64::from(y1 - y0) * scale + 2.0 * MARGIN).ceil() as u32;
    (scale, height.max(16))
}

/// What a panel shows besides the scene at step `k`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Extras {
    people_trails: bool,
    progress_bar: bool,
}

/// Draws `log` at step `k` (clamped to its last) into `area`, a panel of `log`'s geometry.
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    log: &EpisodeLog,
    k: usize,
    scale: f64,
    extras: Extras,
) -> anyhow::Result<()> {
    area.fill(&WHITE).map_err(err)?;
    let Some(last) = log.steps.len().checked_sub(1) else { return Ok(()) };
    let k = k.min(last);
    let [x0, y0, x1, y1] = log.header.world;
    let (_, h) = area.dim_in_pixel();
    let to_px = |x: f32, y: f32| -> (i32, i32) {
        let px = MARGIN + f64::from(x - x0) * scale;
        let py = f64::from(h) - MARGIN - f64::from(y - y0) * scale;
        (px.round() as i32, py.round() as i32)
    };
    let m = |metres: f64| -> i32 { ((metres * scale).round() as i32).max(1) };
    let wall = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
    area.draw(&PathElement::new(
        wall.iter().map(|&(x, y)| to_px(x, y)).collect::<Vec<_>>(),
        BLACK.stroke_width(3),
    ))
    .map_err(err)?;
    if extras.people_trails {
        let ids: Vec<u32> = log.steps.iter().flat_map(|s| s.people.iter().map(|p| p.0)).collect();
        let mut ids = ids;
        ids.sort_unstable();
        ids.dedup();
        for id in ids {
            let pts: Vec<(i32, i32)> = log.steps[..=k]
                .iter()
                .filter_map(|s| s.people.iter().find(|p| p.0 == id))
                .map(|p| to_px(p.1, p.2))
                .collect();
            area.draw(&PathElement::new(pts, RGBColor(200, 200, 200).stroke_width(1))).map_err(err)?;
        }
    }
    let g = log.header.goal;
    area.draw(&Circle::new(to_px(g[0], g[1]), m(0.3), GOAL.stroke_width(3))).map_err(err)?;

    let step = &log.steps[k];
    let max_label = step.people.iter().map(|p| p.4).max().unwrap_or(0);
    let mut group_size = [0usize; 256];
    for p in &step.people {
        group_size[usize::from(p.4)] += 1;
    }
    let mut hull = [[0.0f32; 2]; sang_perception::MAX_PEOPLE + 1];
    for l in 0..=max_label {
        if group_size[usize::from(l)] < 2 {
            continue;
        }
        let members: Vec<[f32; 2]> = step.people.iter().filter(|p| p.4 == l).map(|p| [p.1, p.2]).collect();
        let n = convex_hull(&members, &mut hull);
        let mut pts: Vec<(i32, i32)> = hull[..n].iter().map(|p| to_px(p[0], p[1])).collect();
        pts.push(to_px(hull[0][0], hull[0][1]));
        let c = PALETTE[usize::from(l) % PALETTE.len()];
        area.draw(&PathElement::new(pts, c.stroke_width(2))).map_err(err)?;
    }
    for p in &step.people {
        let c = if group_size[usize::from(p.4)] < 2 {
            RGBColor(90, 90, 90)
        } else {
            PALETTE[usize::from(p.4) % PALETTE.len()]
        };
        let centre = to_px(p.1, p.2);
        area.draw(&Circle::new(centre, m(f64::from(sang_planner::observation::HUMAN_RADIUS_M)), c.filled()))
            .map_err(err)?;
        let tip = to_px(p.1 + 0.4 * p.3.cos(), p.2 + 0.4 * p.3.sin());
        area.draw(&PathElement::new(vec![centre, tip], BLACK.stroke_width(2))).map_err(err)?;
    }

    let path: Vec<(i32, i32)> = log.steps[..=k].iter().map(|s| to_px(s.robot[0], s.robot[1])).collect();
    area.draw(&PathElement::new(path.clone(), ROBOT.stroke_width(2))).map_err(err)?;
    if extras.people_trails {
        if let Some(&s) = path.first() {
            area.draw(&Rectangle::new([(s.0 - 5, s.1 - 5), (s.0 + 5, s.1 + 5)], ROBOT.filled()))
                .map_err(err)?;
        }
    }
    let [rx, ry, rth] = step.robot;
    let centre = to_px(rx, ry);
    let r = log.header.robot_radius;
    area.draw(&Circle::new(centre, m(f64::from(r)), ROBOT.stroke_width(3))).map_err(err)?;
    let tip = to_px(rx + 1.6 * r * rth.cos(), ry + 1.6 * r * rth.sin());
    area.draw(&PathElement::new(vec![centre, tip], ROBOT.stroke_width(3))).map_err(err)?;

    if extras.progress_bar {
        let (w, _) = area.dim_in_pixel();
        let frac = k as f64 / f64::from(log.header.t_max_steps.max(1));
        let end = (MARGIN + frac.min(1.0) * (f64::from(w) - 2.0 * MARGIN)) as i32;
        let c = match (k == last, log.outcome()) {
            (true, Some("goal")) => RGBColor(30, 170, 30),
            (true, Some("human_collision" | "wall_collision")) => GOAL,
            _ => RGBColor(150, 150, 150),
        };
        let y = h as i32 - 4;
        area.draw(&Rectangle::new([(MARGIN as i32, y - 2), (end.max(MARGIN as i32 + 1), y + 2)], c.filled()))
            .map_err(err)?;
    }
    Ok(())
}

/// A top-down PNG of the whole episode, `width` px wide.
pub fn render_png(log: &EpisodeLog, width: u32, path: &Path) -> anyhow::Result<()> {
    let (scale, height) = panel_geometry(log, width);
    let mut buf = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let extras = Extras { people_trails: true, progress_bar: false };
        draw_panel(&root, log, usize::MAX, scale, extras)?;
        root.present().map_err(err)?;
    }
    let png = crate::train::plot::encode_png(&buf, width, height)?;
    std::fs::write(path, png).with_context(|| format!("writing {}", path.display()))
}

/// How an animation is sampled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AnimationOptions {
    /// Width of one panel, pixels.
    pub width: u32,
    /// Draw every `every`-th step (and the last); frames last `every` x 100 ms, i.e. real time.
    pub every: usize,
}

impl Default for AnimationOptions {
    fn default() -> Self {
        Self { width: 480, every: 2 }
    }
}

/// A looping GIF of `logs` side by side (one panel each, left to right, all stepping together; a
/// finished episode holds its last frame). Returns the number of frames.
pub fn render_gif(logs: &[&EpisodeLog], opts: AnimationOptions, path: &Path) -> anyhow::Result<usize> {
    anyhow::ensure!(!logs.is_empty(), "nothing to animate");
    anyhow::ensure!(opts.every >= 1, "--every must be at least 1");
    anyhow::ensure!((16..=2000).contains(&opts.width), "--width must be 16..=2000 px");
    let geo: Vec<(f64, u32)> = logs.iter().map(|l| panel_geometry(l, opts.width)).collect();
    let height = geo.iter().map(|g| g.1).max().unwrap_or(16);
    let width = opts.width * logs.len() as u32;
    anyhow::ensure!(width <= u32::from(u16::MAX) && height <= u32::from(u16::MAX), "animation too large");
    let last = logs.iter().map(|l| l.steps.len().saturating_sub(1)).max().unwrap_or(0);
    let mut ks: Vec<usize> = (0..=last).step_by(opts.every).collect();
    if ks.last() != Some(&last) {
        ks.push(last);
    }
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), width as u16, height as u16, &[])
        .context("starting the GIF")?;
    enc.set_repeat(gif::Repeat::Infinite).context("writing the GIF")?;
    let mut buf = vec![255u8; (width * height * 3) as usize];
    let extras = Extras { people_trails: false, progress_bar: true };
    for (i, &k) in ks.iter().enumerate() {
        {
            let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
            root.fill(&WHITE).map_err(err)?;
            let panels = root.split_evenly((1, logs.len()));
            for ((area, log), (scale, _)) in panels.iter().zip(logs).zip(&geo) {
                draw_panel(area, log, k, *scale, extras)?;
            }
            root.present().map_err(err)?;
        }
        let mut frame = gif::Frame::from_rgb_speed(width as u16, height as u16, &buf, 10);
        // Hundredths of a second: `every` steps of 0.1 s; the last frame holds 2 s.
        frame.delay = if i + 1 == ks.len() { 200 } else { (opts.every * 10).min(6000) as u16 };
        enc.write_frame(&frame).with_context(|| format!("writing {}", path.display()))?;
    }
    drop(enc);
    Ok(ks.len())
}
