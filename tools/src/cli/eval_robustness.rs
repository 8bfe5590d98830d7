//! `sang eval robustness`: group F1@2/3 against added measurement noise (issue 20, item 3): seeded
//! Gaussian noise on every person's orientation (0-45 degrees) or position (0-30 cm per axis), for a
//! GROWL / iGROWL model and AHC, on every annotated frame of the given venues; one PNG per noise kind.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde_json::json;

use super::ahc_args::{flags_of, AhcArgs};
use super::growl_args::GrowlArgs;
use crate::data::{self, AnnotatedFrame};
use crate::detect::{run_ahc, run_growl_with};
use crate::eval::groups::{evaluate, FramePair};

#[derive(Debug, Args)]
pub struct EvalRobustnessArgs {
    /// Venues scored (dataset arguments); F1 is their mean, each venue weighing the same.
    #[arg(long, value_delimiter = ',', default_values_t = crate::eval::lovo::DEFAULT_VENUES.map(String::from))]
    pub venues: Vec<String>,
    /// Orientation noise levels, degrees (standard deviation, body and head alike).
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0])]
    pub orientation_deg: Vec<f64>,
    /// Position noise levels, centimetres (standard deviation per axis).
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0])]
    pub position_cm: Vec<f64>,
    /// Seed of the noise (the same draws for every detector).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The learnt detector: `--model F` (default: the shipped iGROWL) and its decoder.
    #[command(flatten)]
    pub growl: GrowlArgs,
    #[command(flatten)]
    pub ahc: AhcArgs,
    /// PNGs go to PREFIX-orientation.png and PREFIX-position.png (x: noise, y: F1@2/3 from 0 to 1;
    /// blue the learnt detector, orange AHC).
    #[arg(long, default_value = "docs/groups_robustness")]
    pub out_prefix: PathBuf,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Every frame of `frames` with Gaussian noise of `sigma` added to orientations (radians) or
/// positions (metres), from `seed`.
fn noisy(frames: &[AnnotatedFrame], orientation_rad: f64, position_m: f64, seed: u64) -> Vec<AnnotatedFrame> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let unit = Normal::new(0.0f64, 1.0).unwrap_or_else(|_| unreachable!("unit normal"));
    frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            for p in &mut f.people {
                let (dt, dx, dy) = (unit.sample(&mut rng), unit.sample(&mut rng), unit.sample(&mut rng));
                p.theta = sang_perception::wrap_angle(p.theta + (orientation_rad * dt) as f32);
                if p.has_head() {
                    p.theta_head = sang_perception::wrap_angle(p.theta_head + (orientation_rad * dt) as f32);
                }
                p.x += (position_m * dx) as f32;
                p.y += (position_m * dy) as f32;
            }
            f
        })
        .collect()
}

fn f1(groups: &[Vec<Vec<u32>>], frames: &[&AnnotatedFrame]) -> f64 {
    let pairs: Vec<FramePair> = groups
        .iter()
        .zip(frames)
        .filter_map(|(d, f)| f.groups.as_ref().map(|t| FramePair::new(d, t)))
        .collect();
    evaluate(&pairs).f1_t23
}

pub fn run(args: &EvalRobustnessArgs) -> anyhow::Result<()> {
    let venues: Vec<Vec<AnnotatedFrame>> = args
        .venues
        .iter()
        .map(|v| Ok(data::load(v)?.frames.into_iter().filter(|f| f.groups.is_some()).collect()))
        .collect::<anyhow::Result<_>>()?;
    let model = args.growl.load(true)?;
    let config = args.ahc.config();
    let learnt = format!(
        "{} ({})",
        args.growl.model.as_ref().map_or("shipped iGROWL".to_owned(), |p| p.display().to_string()),
        args.growl.decoder.name()
    );
    let mut out = serde_json::Map::new();
    for kind in ["orientation", "position"] {
        let levels = if kind == "orientation" { &args.orientation_deg } else { &args.position_cm };
        let (mut growl_curve, mut ahc_curve) = (Vec::new(), Vec::new());
        for &level in levels {
            let (rad, m) =
                if kind == "orientation" { (level.to_radians(), 0.0) } else { (0.0, level / 100.0) };
            let (mut g, mut a) = (0.0, 0.0);
            for (v, frames) in venues.iter().enumerate() {
                let noisy = noisy(frames, rad, m, args.seed.wrapping_add(v as u64));
                let refs: Vec<&AnnotatedFrame> = noisy.iter().collect();
                g += f1(&run_growl_with(&model, args.growl.decoder, &refs)?.groups, &refs);
                a += f1(&run_ahc(&config, &refs)?.groups, &refs);
            }
            let n = venues.len() as f64;
            eprintln!("{kind} noise {level:>4}: {learnt} F1@2/3 {:.4}, AHC {:.4}", g / n, a / n);
            growl_curve.push((level, g / n));
            ahc_curve.push((level, a / n));
        }
        let path = PathBuf::from(format!("{}-{kind}.png", args.out_prefix.display()));
        let png = crate::train::plot::encode_png(
            &crate::train::plot::render_xy_rgb(&[growl_curve.clone(), ahc_curve.clone()], Some(1.0))?,
            crate::train::plot::W,
            crate::train::plot::H,
        )?;
        std::fs::write(&path, png).with_context(|| format!("writing {}", path.display()))?;
        println!("{kind}: wrote {}", path.display());
        out.insert(
            kind.to_owned(),
            json!({"levels": levels, "learnt": growl_curve.iter().map(|p| p.1).collect::<Vec<_>>(),
                   "ahc": ahc_curve.iter().map(|p| p.1).collect::<Vec<_>>()}),
        );
    }
    out.insert("learnt".into(), json!(learnt));
    out.insert("ahc".into(), json!(flags_of(&config)));
    out.insert("venues".into(), json!(args.venues));
    if args.json {
        println!("{}", serde_json::Value::Object(out));
    }
    Ok(())
}
